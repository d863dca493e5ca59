"""``ddc bench <what>`` — speed figures printed as ratios against a baseline measured in the same run.

Never a pass/fail threshold: these machines are shared and noisy; the ratios are what to compare.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

from ddc import verbs
from ddc.scorer.config import DEFAULT_ENVS, DEFAULT_WORKERS
from ddc.tools.bench.all import AllBenchCfg

PROG = "ddc bench"
DESCRIPTION = ("Speed figures printed as ratios against a baseline measured in the same run; never a pass/fail "
               "threshold (machines are shared and noisy).")


@dataclass(frozen=True, kw_only=True)
class ModelBenchCfg:
    """Raw mj_step rate, dynamic-CoM, CRC, LowState encode/decode."""

    seconds: float = 1.0
    """Length of the mj_step measurement (s)."""


@dataclass(frozen=True, kw_only=True)
class LoopBenchCfg:
    """LowState→LowCmd latency over Zenoh; lockstep ticks/s for K envs."""

    seconds: float = 5.0
    """Length of the realtime latency run (s)."""
    ticks: int = 300
    """Lockstep ticks per measurement."""
    envs: tuple[int, ...] = (1, 16)
    """Lockstep batch sizes K."""


@dataclass(frozen=True, kw_only=True)
class ScoreBenchCfg:
    """Wall time to score the test split vs its physics-only lower bound."""

    policy: str = "playback"
    """Policy to score (built-in or .onnx)."""
    envs: int = DEFAULT_ENVS
    """Envs per lockstep sim worker (as ``ddc score``)."""
    workers: int = DEFAULT_WORKERS
    """Scoring workers, sim + controller pairs (as ``ddc score``)."""
    limit: int = 0
    """Only the first N test clips (0: all)."""
    motions: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Motion-set folder (default: the built default set)."""


@dataclass(frozen=True, kw_only=True)
class DdsBenchCfg:
    """LowState→LowCmd latency through ddc bridge (DDS) vs the Zenoh path."""

    seconds: float = 5.0
    """Length of each latency run (s)."""


@dataclass(frozen=True, kw_only=True)
class TrainBenchCfg:
    """Learner updates/s (cpu preset, paper nets) and env steps/s, as ratios to raw mj_step."""

    env: Annotated[str, verbs.DOC_DEFAULT] = ""
    """VecEnv factory MODULE:FACTORY (default: the G1 training env)."""
    num_envs: int = 32
    """Envs K of the rollout measurement."""
    seconds: float = 3.0
    """Length of the rollout measurement (s)."""
    paper_batch: int = 1024
    """Batch of the paper-network update timing."""
    loop_updates: int = 30
    """Updates of the rollout + learner measurement."""


@dataclass(frozen=True, kw_only=True)
class MotionsBenchCfg:
    """Motion-set build from nothing: wall, CPU-s, attempts per class."""

    per_class: int = 100
    """Clips per class (100: the 900-clip set)."""
    workers: int = 2
    """Worker processes."""
    classes: tuple[str, ...] = ()
    """Only these classes (default: all nine)."""
    out: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Keep the build here (default: a temporary folder)."""


SUBCOMMANDS: dict[str, tuple[type, str]] = {
    "all": (AllBenchCfg, "every figure of the scoring and control paths with its goal, vs raw mj_step"),
    "model": (ModelBenchCfg, "raw mj_step rate, dynamic-CoM, CRC, LowState encode/decode"),
    "loop": (LoopBenchCfg, "LowState→LowCmd latency over Zenoh; lockstep ticks/s for K envs"),
    "score": (ScoreBenchCfg, "wall time to score the test split vs its physics-only lower bound"),
    "train": (TrainBenchCfg, "learner updates/s and env steps/s vs raw mj_step"),
    "motions": (MotionsBenchCfg, "motion-set build from nothing: wall, CPU-s, attempts per class"),
    "dds": (DdsBenchCfg, "LowState→LowCmd latency through ddc bridge (DDS) vs the Zenoh path"),
}


def parse(argv: list[str]) -> tuple[str, Any]:
    """(subcommand, its config); raises `verbs.UsageError`."""
    return verbs.parse_subcommand(SUBCOMMANDS, argv, prog=PROG, description=DESCRIPTION)


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    what, cfg = parse(argv)
    if what == "all":
        import ddc.tools.bench.all as all_

        return all_.main(cfg)
    if what == "score":
        import ddc.tools.bench.score as score

        return score.main(policy=cfg.policy, envs=cfg.envs, workers=cfg.workers, limit=cfg.limit,
                          motions=cfg.motions)
    if what == "train":
        import ddc.tools.bench.train as train

        return train.main(env=cfg.env, num_envs=cfg.num_envs, seconds=cfg.seconds, paper_batch=cfg.paper_batch,
                          loop_updates=cfg.loop_updates)
    if what == "motions":
        import ddc.tools.bench.motions as motions

        return motions.main(per_class=cfg.per_class, workers=cfg.workers, classes=cfg.classes, out=cfg.out)
    if what == "dds":
        import ddc.tools.bench.dds as dds

        return dds.main(seconds=cfg.seconds)
    if what == "model":
        import ddc.tools.bench.model as model

        return model.main(cfg.seconds)
    import ddc.tools.bench.loop as loop

    return loop.main(seconds=cfg.seconds, ticks=cfg.ticks, envs=tuple(cfg.envs))
