"""A periodic validation probe through the scorer: every ``every`` updates, export the current actor and score
it on the first ``clips`` clips of a split (clean protocol); Perfect (%) goes into ``probe.csv`` and into the
next row of ``curves.csv`` (``val_perfect``). The paper's point: training reward does not rank checkpoints,
the benchmark does — this puts the benchmark's verdict next to the reward curve while training.

Only for the G1 actor (its input is the controller's 463-d observation); other tasks skip the probe.
"""

from __future__ import annotations

import logging
import math
import pathlib
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

ScoreFn = Callable[[pathlib.Path, str, int, pathlib.Path], float]
"""(onnx, split, clips, out folder) -> Perfect in %."""


def score_perfect(onnx: pathlib.Path, split: Any, clips: int, out: pathlib.Path, *, motions: str = "",
                  workers: int = 1, envs: int = 8) -> float:
    """Perfect (%) of one exported actor on the first ``clips`` clips of ``split`` (the scorer's Python API)."""
    from ddc.scorer.cli import run as score_run
    from ddc.scorer.config import ScoreCfg
    from ddc.scorer.metrics import aggregate

    cfg = ScoreCfg(policy=(str(onnx),), split=split, protocol="clean", out=out, envs=envs, workers=workers,
                   motions=motions, limit=clips)
    records, _ = score_run(cfg, quiet=True)
    return float(aggregate([r.metrics for r in records])["perfect"])


class ValidationProbe:
    """A `ddc.trainer.run.Callback`; see the module docstring."""

    def __init__(self, every: int, *, clips: int = 3, split: str = "val", motions: str = "",
                 score: ScoreFn | None = None) -> None:
        if every < 1 or clips < 1:
            raise ValueError("probe every >= 1 and clips >= 1 are required")
        self.every, self.clips, self.split = every, clips, split
        self.score: ScoreFn = score or (lambda p, s, n, o: score_perfect(p, s, n, o, motions=motions))
        self.last = -1

    def __call__(self, state: Any) -> None:
        from ddc.controller.obs import ACTOR_LAYOUT
        from ddc.deploy.export import export_actor

        learner = state.learner
        if learner.spec.obs_dim != ACTOR_LAYOUT.dim or learner.updates // self.every == self.last // self.every:
            return
        self.last = learner.updates
        folder = state.run_dir / "probe"
        onnx = export_actor(learner, folder / f"probe_{learner.updates:09d}.onnx", train_reward=state.mean_return)
        try:
            perfect = self.score(onnx, self.split, self.clips, folder / "score")
        except Exception as exc:  # a failed probe must not end a long run
            log.warning("validation probe at update %d failed: %s", learner.updates, exc)
            perfect = math.nan
        state.extra["val_perfect"] = perfect
        path = folder / "probe.csv"
        new = not path.is_file()
        with path.open("a") as f:
            if new:
                f.write("update,env_steps,train_reward,val_perfect\n")
            f.write(f"{learner.updates},{learner.env_steps},{state.mean_return:.6g},{perfect:.6g}\n")
