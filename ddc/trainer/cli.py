"""``ddc train`` — the FastSAC learner; ``ddc train worker`` — a rollout worker.

    ddc train --name run1                                   # cpu preset, one local rollout worker
    ddc train --preset paper --device cuda --name paper1    # the paper's configuration
    ddc train --name run1 --resume --total-updates 400000   # continue (and extend) a run
    ddc train --rollout.workers -1 --rollout.env ddc.trainer.tasks:make_pendulum --sac.action-bound 2
    ddc train --rollout.workers 0 --rollout.listen tcp/0.0.0.0:7447    # workers on other machines:
    ddc train worker --connect tcp/<learner-host>:7447 --id box2 --num-envs 64
"""

from __future__ import annotations

import dataclasses
import logging
import sys
from typing import Any

from ddc.trainer.config import PRESETS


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
        raise SystemExit(f"ddc train: unknown --preset {name!r}; known: {', '.join(PRESETS)}")
    return name, rest


def _worker_main(argv: list[str]) -> int:
    import tyro

    from ddc.runtime.session import open_session, zenoh_cfg_from_env
    from ddc.trainer.rollout import WorkerCfg, run_worker

    cfg = tyro.cli(WorkerCfg, args=argv, prog="ddc train worker",
                   description="A rollout worker: K envs stepped with the learner's latest actor.")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    zcfg = zenoh_cfg_from_env()
    if cfg.connect:
        zcfg = dataclasses.replace(zcfg, connect=cfg.connect)
    try:
        from ddc.trainer.rollout import load_env_factory

        load_env_factory(cfg.env)
    except ValueError as exc:
        print(f"ddc train worker: {exc}", file=sys.stderr)
        return 2
    with open_session(zcfg) as session:
        stats = run_worker(cfg, session)
    print(stats.summary(), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``ddc train [--preset cpu|paper] [TrainCfg flags]`` or ``ddc train worker [WorkerCfg flags]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "worker":
        return _worker_main(args[1:])
    import tyro

    from ddc.trainer.config import TrainCfg

    preset, rest = _preset(args)
    cfg: Any = tyro.cli(TrainCfg, args=rest, default=PRESETS[preset](), prog="ddc train",
                        description=f"FastSAC learner (preset {preset}; --preset cpu|paper). "
                        "`ddc train worker --help` for rollout workers.")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from ddc.trainer.rollout import load_env_factory
    from ddc.trainer.run import run

    try:
        load_env_factory(cfg.rollout.env)
        state = run(cfg)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"ddc train: {exc}", file=sys.stderr)
        return 2
    print(state.summary(), flush=True)
    return 0
