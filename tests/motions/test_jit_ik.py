"""The compiled per-frame IK (`jit_ik`) against the numpy one (`batch_ik`, itself checked against pinocchio)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from ddc.motions import batch_ik as bik
from ddc.motions import jit_ik
from ddc.motions.config import GeneratorCfg
from ddc.motions.design import LEG_REST, draw_leg_keys, leg_signs, sample_design
from ddc.robot import g1, kinematics


def _random_joints(rng: np.random.Generator, n: int) -> np.ndarray:
    lo, hi = kinematics.joint_limits()
    return lo + (hi - lo) * rng.uniform(0.25, 0.75, size=(n, lo.shape[0]))


def _problem(cls: str, support: int, seed: int) -> tuple[bik.BatchIK, jit_ik.JitIK, bik.BatchTargets, np.ndarray]:
    """A design's targets over a double-support and an air stretch, and crude warm starts for them."""
    rng = np.random.default_rng(seed)
    design = sample_design(rng, cls, support, GeneratorCfg())
    keyed = draw_leg_keys(rng, design).with_lift_off(LEG_REST * leg_signs(design.swing_side))
    plan = keyed.plan(0.6)
    targets = plan.batch_targets(design.ss_start - 8, design.ss_start + 40)
    R, p = np.asarray(design.support_pose.rotation), np.asarray(design.support_pose.translation)
    init = plan.posture[design.ss_start - 8 : design.ss_start + 40] + 0.03 * rng.standard_normal((48, g1.NUM_DOF))
    return bik.BatchIK(support, R, p), jit_ik.JitIK(support, R, p), targets, init


@pytest.mark.parametrize("support", [0, 1])
def test_kinematics_and_jacobians_match_batch_ik(support: int) -> None:
    rng = np.random.default_rng(10 + support)
    qj = _random_joints(rng, 8)
    pose = pin.SE3(pin.rpy.rpyToMatrix(0.03, -0.02, 0.5), np.array([0.05, 0.1, 0.04]))
    k = bik.forward(qj, support, pose.rotation, pose.translation)
    Jp, Jsw, Jc, _, _ = bik.jacobians(k, support)
    Jp2, Jsw2, Jc2, com2 = jit_ik.JitIK(support, pose.rotation, pose.translation).jacobians(qj)
    np.testing.assert_allclose(com2, k.com, atol=1e-13)
    np.testing.assert_allclose(Jp2, Jp, atol=1e-13)
    np.testing.assert_allclose(Jsw2, Jsw, atol=1e-13)
    np.testing.assert_allclose(Jc2, Jc, atol=1e-13)
    assert np.abs(Jsw2).max() > 0.1 and np.abs(Jc2).max() > 0.01  # not trivially zero


@pytest.mark.parametrize(("cls", "support"), [("P1F1", 0), ("P0F2", 1)])
def test_cost_and_solution_match_batch_ik(cls: str, support: int) -> None:
    """Same cost and hard residuals at arbitrary joints, in double support and in the air; the same
    solutions from the same warm starts, with the hard constraints exact."""
    batch, jit, targets, init = _problem(cls, support, 3)
    assert targets.double.any() and not targets.double.all()
    cost, c, _ = batch.cost(init, targets)
    cost2, c2 = jit.cost(init, targets)
    np.testing.assert_allclose(cost2, cost, rtol=1e-12)
    np.testing.assert_allclose(c2, c, atol=1e-14)
    q_ref, res_ref = batch.solve(init, targets, max_steps=40, rel_tol=1e-7)
    q, res = jit.solve(init, targets, max_steps=40, rel_tol=1e-7)
    assert res.max() < 1e-10 and res_ref.max() < 1e-10
    np.testing.assert_allclose(q, q_ref, atol=1e-7)
    assert jit.cost(q, targets)[0].sum() < 0.5 * cost.sum()  # it did descend
    assert jit.last_steps.min() >= 1


def test_chained_solve_warm_starts_each_frame_from_the_one_before() -> None:
    _, jit, targets, init = _problem("P2F1", 0, 5)
    rows = np.arange(0, 48, 6)
    sub = bik._take(targets, rows)
    chained, res = jit.solve_chain(init[0], sub, max_steps=30, rel_tol=1e-6, first_steps=100)
    prev = init[0]
    for n, r in enumerate(rows):
        one, res1 = jit.solve(prev[None], bik._take(targets, np.array([r])), max_steps=100 if n == 0 else 30,
                              rel_tol=1e-6)
        np.testing.assert_array_equal(chained[n], one[0])
        assert res1[0] == res[n]
        prev = one[0]
    assert res.max() < 1e-10


def test_projection_meets_the_hard_constraints_with_a_small_correction() -> None:
    batch, jit, targets, init = _problem("P1F0", 1, 7)
    q, _ = jit.solve(init, targets)
    shaken = q + 1e-3 * np.random.default_rng(0).standard_normal(q.shape)
    _, c0, _ = batch.cost(shaken, targets)
    assert np.abs(c0).max() > 1e-5
    projected, res = jit.project(shaken, targets)
    assert res.max() < 1e-10
    _, c1, _ = batch.cost(projected, targets)
    assert np.abs(c1).max() < 1e-10  # checked by the numpy kinematics too
    assert np.abs(projected - shaken).max() < 0.05


def test_log3_matches_pinocchio_near_zero_and_pi() -> None:
    rng = np.random.default_rng(2)
    out = np.empty(3)
    for s in (1e-9, 1e-3, 0.7, 2.5, np.pi - 1e-4):
        w = rng.normal(size=3)
        R = pin.exp3(w / np.linalg.norm(w) * s)
        jit_ik._log3(np.ascontiguousarray(R), out)
        np.testing.assert_allclose(out, pin.log3(R), atol=1e-9)
        # batch_ik.log3's axis near π (from R + I) is off by ≈ (π − θ)/2 rad, which changes v6 clips if fixed
        np.testing.assert_allclose(bik.log3(R[None])[0], pin.log3(R), atol=max(1e-9, np.pi - s))


def test_bad_shapes_are_a_clear_error() -> None:
    _, jit, targets, init = _problem("P2F0", 0, 1)
    with pytest.raises(ValueError, match="joints must be"):
        jit.solve(init[:, :10], targets)
    with pytest.raises(ValueError, match="target rows"):
        jit.solve(init[:5], targets)


def test_config_hash_covers_the_generator_constants(monkeypatch: pytest.MonkeyPatch) -> None:
    """A pre-check or solver constant changes the build's config hash (it changes clips), as a
    `GeneratorCfg` field does."""
    from ddc.motions import generator
    from ddc.motions.config import MotionsCfg

    cfg = MotionsCfg()
    base = cfg.config_hash()
    assert cfg.config_hash() == base  # deterministic
    monkeypatch.setattr(generator, "PRECHECK_SLACK", generator.PRECHECK_SLACK + 0.01)
    assert cfg.config_hash() != base
    monkeypatch.undo()
    monkeypatch.setattr(bik, "BATCH_REL_TOL", 1e-6)
    assert cfg.config_hash() != base
    monkeypatch.undo()
    assert cfg.config_hash() == base
    assert cfg.config_hash(dataclasses.replace(GeneratorCfg(), max_joint_acc=300.0)) != base
