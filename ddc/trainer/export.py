"""A training checkpoint to the deployable ONNX actor (``ddc export``): the learner rebuilt from the
checkpoint, written by the one ONNX writer (`ddc.deploy.export`) with the controller's contract, the
training step and reward, and — for an observation ablation — its mask baked in front of the normalizer."""

from __future__ import annotations

import pathlib

import numpy as np
import numpy.typing as npt

from ddc.deploy.export import export_actor


def observation_mask(env_kwargs: str) -> npt.NDArray[np.float32] | None:
    """The actor-observation mask of a run's env (None when the run ablates no observation)."""
    from ddc.controller.obs import actor_mask
    from ddc.trainer.ablations import ABLATIONS
    from ddc.trainer.rollout import env_kwargs as parse_kwargs

    name = str(parse_kwargs(env_kwargs).get("ablation", "full"))
    kind, what = ABLATIONS.get(name, ("none", ""))
    return actor_mask(what) if kind == "obs" else None


def export_checkpoint(ckpt: str | pathlib.Path, out: str | pathlib.Path | None = None) -> pathlib.Path:
    """``ddc export``: a training checkpoint -> ONNX (default: next to it, ``.onnx`` instead of ``.pt``)."""
    from ddc.trainer.run import learner_from_checkpoint

    ckpt = pathlib.Path(ckpt)
    if not ckpt.is_file():
        raise FileNotFoundError(f"checkpoint {ckpt} does not exist")
    learner, cfg, payload = learner_from_checkpoint(ckpt, "cpu")
    target = pathlib.Path(out) if out is not None else ckpt.with_suffix(".onnx")
    extra = {"run": cfg.name, "env": cfg.rollout.env}
    if cfg.rollout.env_kwargs:
        extra["env_kwargs"] = cfg.rollout.env_kwargs
    return export_actor(learner, target, train_reward=float(payload.get("mean_return", float("nan"))),
                        extra=extra, input_mask=observation_mask(cfg.rollout.env_kwargs))
