"""The learner solves a task whose solution is known, within a bounded number of updates."""

from __future__ import annotations

import pathlib

from ddc.trainer.config import PENDULUM_ENV
from ddc.trainer.run import evaluate, run
from tests.trainer.conftest import pendulum_cfg

SOLVED_RETURN = 90.0
"""Balance for 100 steps scores at most 100; doing nothing falls within about a second (≈ 20)."""
UPDATES = 800


def test_pendulum_balance_is_learned_within_a_bounded_number_of_updates(tmp_path: pathlib.Path) -> None:
    cfg = pendulum_cfg(tmp_path, total_updates=UPDATES)
    state = run(cfg)
    assert state.learner.updates == UPDATES
    untrained = run(pendulum_cfg(tmp_path, name="untrained", total_updates=0)).learner
    assert evaluate(untrained, PENDULUM_ENV) < 50.0  # the task is not solved by the initial actor
    ret = evaluate(state.learner, PENDULUM_ENV)
    print(f"pendulum balance: deterministic return {ret:.1f} after {UPDATES} updates")
    assert ret >= SOLVED_RETURN, f"deterministic return {ret:.1f} after {UPDATES} updates"
    # the run folder has what it promises
    run_dir = tmp_path / "pend"
    assert (run_dir / "config.json").is_file() and (run_dir / "curves.png").is_file()
    header = (run_dir / "curves.csv").read_text().splitlines()[0].split(",")
    for col in ("episode_return", "episode_length", "updates_per_s", "env_steps_per_s", "term/alive",
                "term/upright", "term/velocity", "term/effort"):
        assert col in header
    assert sorted(p.name for p in (run_dir / "checkpoints").glob("*.pt"))[-1] == f"ckpt_{UPDATES:09d}.pt"
