"""Every policy shipped under ``policies/`` loads in the controller and comes with its card."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from ddc.controller.policies import OnnxPolicy
from ddc.robot import g1, kinematics
from ddc.trainer.rewards import action_reach

ROOT = pathlib.Path(__file__).resolve().parents[1] / "policies"
SHIPPED = sorted(p for p in ROOT.iterdir() if p.is_dir()) if ROOT.is_dir() else []


def test_policies_are_shipped() -> None:
    assert SHIPPED, f"no policy under {ROOT}"


@pytest.mark.parametrize("folder", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_policy_loads_acts_within_its_bound_and_has_its_card(folder: pathlib.Path) -> None:
    onnx = folder / f"{folder.name}.onnx"
    policy = OnnxPolicy(onnx)  # the controller's contract and graph checks
    obs = np.random.default_rng(0).normal(size=(4, 463)).astype(np.float32)
    a = policy.run(obs)
    assert a.shape == (4, g1.NUM_DOF) and np.isfinite(a).all()
    assert not np.allclose(a[0], a[1])  # it reads its observation
    reach = action_reach(*kinematics.joint_limits())  # the actor's b · tanh bound
    assert (np.abs(a) <= reach + 1e-4).all()
    card = (folder / "README.md").read_text()
    for split in ("clean", "noisy"):
        report = folder / "scorecard" / split / "report.md"
        assert report.is_file(), f"{folder.name}: no {split} scorecard"
        assert "balance" in report.read_text() and folder.name in card
