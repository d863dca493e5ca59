"""Shared fixtures and configs of the trainer tests: a tiny real motion set (one class, six clips:
two train, two validation, two test) and the pendulum balance task with small, fast networks."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

import pytest

from ddc.motions.config import MotionsCfg
from ddc.motions.dataset import build
from ddc.trainer.config import PENDULUM_ENV, NetCfg, RolloutCfg, SacCfg, TrainCfg


@pytest.fixture(scope="session")
def motions(tmp_path_factory: pytest.TempPathFactory) -> str:
    out: pathlib.Path = tmp_path_factory.mktemp("trainer-motions") / "set"
    return str(build(MotionsCfg(per_class=6, classes=("P2F0",), out=out, workers=1, progress=False)))

def pendulum_cfg(tmp: pathlib.Path, **overrides: Any) -> TrainCfg:
    """The known-solution test task (`ddc.trainer.tasks.PendulumEnv`, balance) with 32-wide nets."""
    cfg = TrainCfg(
        name="pend", runs_dir=tmp, seed=3, threads=1, progress=False, log_every=100, checkpoint_every=200,
        plot_every=1000, total_updates=800,
        net=NetCfg(actor_width=32, critic_width=32, num_atoms=51, v_min=-5.0, v_max=25.0),
        sac=SacCfg(gamma=0.95, batch_size=128, updates_per_step=1.0, buffer_size=20_000, learning_starts=10,
                   init_alpha=0.01, lr_actor=3e-3, lr_critic=3e-3, lr_alpha=3e-3, action_bound="2.0"),
        rollout=RolloutCfg(env=PENDULUM_ENV, num_envs=4, workers=-1, chunk_steps=4, publish_every=10),
    )
    return dataclasses.replace(cfg, **overrides)
