"""``ddc score sweep``: score every checkpoint of a training run on the validation split and pick the
one to deploy — the paper's point that training reward does not rank checkpoints, the benchmark does.

Checkpoints are exported ``.onnx`` actors; the step comes from the ONNX metadata key ``step`` (else the
last number in the file name) and the training reward, when present, from ``train_reward``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re
from dataclasses import dataclass
from typing import Annotated, Literal

from ddc import verbs
from ddc.scorer.config import DEFAULT_ENVS, DEFAULT_WORKERS


@dataclass(frozen=True, kw_only=True)
class SweepCfg:
    """A checkpoint sweep."""

    checkpoints: Annotated[pathlib.Path, verbs.POSITIONAL] = pathlib.Path("runs/train/checkpoints")
    """Folder of exported .onnx checkpoints."""
    split: Literal["train", "val", "test"] = "val"
    """Split to select on; selection must never touch test."""
    protocol: Literal["clean", "noisy"] = "clean"
    """Protocol to select under."""
    out: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """Output folder (default: CHECKPOINTS/sweep)."""
    envs: int = DEFAULT_ENVS
    """Envs per lockstep sim worker."""
    workers: int = DEFAULT_WORKERS
    """Local scoring workers."""
    motions: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Motion-set folder (default: the built default set)."""
    limit: int = 0
    """Score only the first N clips of the split (0: all)."""


def checkpoint_meta(path: pathlib.Path) -> tuple[int, float | None]:
    """(step, training reward or None) of an exported checkpoint."""
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
    if "step" in meta:
        step = int(meta["step"])
    else:
        numbers = re.findall(r"\d+", path.stem)
        if not numbers:
            raise ValueError(f"{path}: no 'step' in the ONNX metadata and no number in the file name")
        step = int(numbers[-1])
    reward = float(meta["train_reward"]) if "train_reward" in meta else None
    return step, reward


def run_sweep(cfg: SweepCfg):  # type: ignore[no-untyped-def]
    """Score each checkpoint, select the best, write ``sweep.json`` and ``sweep.png``; returns the best."""
    from ddc.scorer.cli import run as score_run
    from ddc.scorer.config import ScoreCfg
    from ddc.scorer.metrics import aggregate
    from ddc.scorer.sweep_plot import SweepPoint, plot_sweep, select_best

    if not cfg.checkpoints.is_dir():
        raise FileNotFoundError(f"checkpoint folder {cfg.checkpoints} does not exist")
    paths = sorted(cfg.checkpoints.glob("*.onnx"))
    if not paths:
        raise FileNotFoundError(f"no .onnx checkpoints in {cfg.checkpoints}")
    out = cfg.out or cfg.checkpoints / "sweep"
    score = ScoreCfg(policy=tuple(str(p) for p in paths), split=cfg.split, protocol=cfg.protocol, out=out,
                     envs=cfg.envs, workers=cfg.workers, motions=cfg.motions, limit=cfg.limit)
    records, _files = score_run(score)
    points = []
    for path in paths:
        step, reward = checkpoint_meta(path)
        mine = [r.metrics for r in records if r.policy == path.stem]
        agg = aggregate(mine)
        points.append(SweepPoint(step=step, path=str(path), perfect=float(agg["perfect"]),
                                 mos_ml=float(agg["mos_ml"]), mos_ap=float(agg["mos_ap"]), reward=reward))
    best = select_best(points)
    plot_sweep(points, out / "sweep.png", best=best)
    (out / "sweep.json").write_text(json.dumps({"best": dataclasses.asdict(best),
                                                "points": [dataclasses.asdict(p) for p in points]}, indent=2))
    return best
