"""``ddc train`` — the FastSAC learner; ``ddc train worker`` — a rollout worker.

    ddc train --name run1                                   # cpu preset, one local rollout worker
    ddc train --preset paper --device cuda --name paper1    # the paper's configuration
    ddc train --name run1 --resume --total-updates 400000   # continue (and extend) a run
    ddc train --rollout.workers -1 --rollout.env ddc.trainer.tasks:make_pendulum --sac.action-bound 2
    ddc train --rollout.workers 0 --rollout.listen tcp/0.0.0.0:7447    # workers on other machines:
    ddc train worker --connect tcp/<learner-host>:7447 --id box2 --num-envs 64
    ddc train distill --name bc1 --motions <set>           # warm start: DAgger from the balance controller
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

from ddc import verbs
from ddc.trainer.config import PRESETS

PROG = "ddc train"


def _preset(argv: list[str]) -> tuple[str, list[str]]:
    rest: list[str] = []
    name = "cpu"
    it = iter(argv)
    for a in it:
        if a == "--preset":
            name = next(it, "")
        elif a.startswith("--preset="):
            name = a.split("=", 1)[1]
        else:
            rest.append(a)
    if name not in PRESETS:
        raise verbs.UsageError(f"unknown --preset {name!r}; known: {', '.join(PRESETS)}", prog=PROG)
    return name, rest


def parse(argv: list[str]) -> tuple[str, Any]:
    """(``"train"``, ``"worker"`` or ``"distill"``, the parsed config); raises `verbs.UsageError`."""
    from ddc.trainer.config import TrainCfg
    from ddc.trainer.rollout import WorkerCfg

    if argv and argv[0] == "distill":
        from ddc.trainer.distill import DistillCfg

        return "distill", verbs.parse(DistillCfg, argv[1:], prog=f"{PROG} distill",
                                      description="Warm-start the actor by DAgger from the default-gain balance "
                                      "controller (a distilled policy: report it as its own row).")

    if argv and argv[0] == "worker":
        return "worker", verbs.parse(WorkerCfg, argv[1:], prog=f"{PROG} worker",
                                     description="A rollout worker: K envs stepped with the learner's latest actor.")
    preset, rest = _preset(argv)
    return "train", verbs.parse(TrainCfg, rest, prog=PROG, default=PRESETS[preset](),
                                description=f"FastSAC learner (preset {preset}; --preset cpu|paper). "
                                "`ddc train worker --help` for rollout workers, `ddc train distill --help` for the "
                                "behaviour-cloning warm start.")


def _worker(cfg: Any) -> int:
    from ddc.runtime.session import open_session, zenoh_cfg_from_env
    from ddc.trainer.rollout import env_kwargs, load_env_factory, run_worker

    zcfg = zenoh_cfg_from_env()
    if cfg.connect:
        zcfg = dataclasses.replace(zcfg, connect=cfg.connect)
    try:
        load_env_factory(cfg.env)
        env_kwargs(cfg.env_kwargs)
    except ValueError as exc:
        raise verbs.UsageError(str(exc), prog=f"{PROG} worker") from None
    with open_session(zcfg) as session:
        stats = run_worker(cfg, session)
    print(stats.summary(), flush=True)
    return 0


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    """``ddc train [--preset cpu|paper] [TrainCfg flags]`` or ``ddc train worker [WorkerCfg flags]``."""
    what, cfg = parse(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if what == "worker":
        return _worker(cfg)
    if what == "distill":
        from ddc.trainer import distill

        try:
            result = distill.run(cfg)
        except (ValueError, FileNotFoundError, FileExistsError) as exc:
            raise verbs.UsageError(str(exc), prog=f"{PROG} distill") from None
        print(result.summary(), flush=True)
        return 0
    from ddc.trainer.rollout import env_kwargs, load_env_factory
    from ddc.trainer.run import run

    try:
        load_env_factory(cfg.rollout.env)
        env_kwargs(cfg.rollout.env_kwargs)
        state = run(cfg)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        raise verbs.UsageError(str(exc), prog=PROG) from None
    print(state.summary(), flush=True)
    return 0
