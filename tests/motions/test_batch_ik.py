"""The vectorized kinematics and IK (`batch_ik`) against pinocchio and the per-frame solver."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from ddc.motions import batch_ik as bik
from ddc.motions.config import GeneratorCfg
from ddc.motions.design import SolePredictor, leg_indices, sample_design
from ddc.motions.ik import SupportFootIK
from ddc.robot import feet, g1, kinematics


def _random_joints(rng: np.random.Generator, n: int) -> np.ndarray:
    lo, hi = kinematics.joint_limits()
    return lo + (hi - lo) * rng.uniform(0.25, 0.75, size=(n, lo.shape[0]))


@pytest.mark.parametrize("support", [0, 1])
def test_forward_kinematics_and_com_match_pinocchio(support: int) -> None:
    rng = np.random.default_rng(support)
    qj = _random_joints(rng, 12)
    pose = pin.SE3(pin.rpy.rpyToMatrix(0.02, -0.01, 0.4), np.array([0.1, -0.05, 0.04]))
    ik = SupportFootIK(support, pose)
    k = bik.forward(qj, support, pose.rotation, pose.translation)
    q36 = bik.BatchIK(support, pose.rotation, pose.translation).configurations(qj)
    for b in range(len(qj)):
        q = ik.place_base(qj[b])
        pin.forwardKinematics(ik.model, ik.data, q)
        np.testing.assert_allclose(pin.centerOfMass(ik.model, ik.data, q, False), k.com[b], atol=1e-12)
        for j in range(1, ik.model.njoints):
            np.testing.assert_allclose(ik.data.oMi[j].translation, k.world_p(j)[b], atol=1e-12)
            np.testing.assert_allclose(ik.data.oMi[j].rotation, k.world_R(j)[b], atol=1e-12)
        np.testing.assert_allclose(q36[b, :3], q[:3], atol=1e-12)
        assert abs(abs(float(np.dot(q36[b, 3:7], q[3:7]))) - 1.0) < 1e-12  # the same rotation


def test_joint_placements_of_free_base_configurations_match_pinocchio() -> None:
    rng = np.random.default_rng(11)
    model = kinematics.pin_model()
    data = model.createData()
    q = np.stack([kinematics.random_configuration(rng) for _ in range(6)])
    R, p = bik.joint_placements(q)
    for b in range(len(q)):
        pin.forwardKinematics(model, data, q[b])
        for j in range(1, model.njoints):
            np.testing.assert_allclose(R[j, b], data.oMi[j].rotation, atol=1e-12)
            np.testing.assert_allclose(p[j, b], data.oMi[j].translation, atol=1e-12)


def test_constrained_jacobians_match_finite_differences() -> None:
    rng = np.random.default_rng(3)
    qj = _random_joints(rng, 1)
    pose = pin.SE3(np.eye(3), np.array([0.0, 0.1, 0.04]))
    support = 0
    k = bik.forward(qj, support, pose.rotation, pose.translation)
    Jp, Jsw, Jc, p_sw, R_sw = bik.jacobians(k, support)
    f_sw = bik._tree().foot[1]
    eps = 1e-7
    for i in range(qj.shape[1]):
        d = np.zeros_like(qj)
        d[0, i] = eps
        k2 = bik.forward(qj + d, support, pose.rotation, pose.translation)
        np.testing.assert_allclose((k2.com - k.com)[0] / eps, Jc[0, :, i], atol=2e-6)
        np.testing.assert_allclose((k2.base_p - k.base_p)[0] / eps, Jp[0, :3, i], atol=2e-6)
        np.testing.assert_allclose(bik.log3(k2.base_R @ np.swapaxes(k.base_R, 1, 2))[0] / eps, Jp[0, 3:, i], atol=2e-6)
        np.testing.assert_allclose((k2.world_p(f_sw) - p_sw)[0] / eps, Jsw[0, :3, i], atol=2e-6)
        np.testing.assert_allclose(bik.log3(k2.world_R(f_sw) @ np.swapaxes(R_sw, 1, 2))[0] / eps, Jsw[0, 3:, i],
                                   atol=2e-6)
    assert np.abs(Jsw[0, :, leg_indices("right")]).max() > 0.1  # the swing leg moves its foot ...
    assert np.abs(Jp[0, :, leg_indices("right")]).max() == 0.0  # ... but not the pelvis


def test_log3_and_leg_kinematics() -> None:
    rng = np.random.default_rng(5)
    R = np.stack([pin.exp3(rng.normal(size=3) * s) for s in (1e-9, 1e-3, 0.5, 2.0, np.pi - 1e-4)])
    for i in range(len(R)):
        np.testing.assert_allclose(bik.log3(R[i : i + 1])[0], pin.log3(R[i]), atol=1e-7)
    model = kinematics.pin_model()
    data = model.createData()
    for side in ("left", "right"):
        legs = rng.uniform(-1.0, 1.0, size=(4, 6))
        pos, rot = SolePredictor(side).sole_in_pelvis(legs)
        frame = model.getFrameId(f"{side}_ankle_roll_link", pin.FrameType.BODY)
        for b in range(4):
            q = np.zeros(model.nq)
            q[6] = 1.0
            q[[7 + i for i in leg_indices(side)]] = legs[b]
            pin.forwardKinematics(model, data, q)
            placement = pin.updateFramePlacement(model, data, frame)
            np.testing.assert_allclose(placement.act(feet.SOLE_CENTER_FOOT), pos[b], atol=1e-12)
            np.testing.assert_allclose(placement.rotation, rot[b], atol=1e-12)


def test_batched_solve_matches_the_per_frame_solver() -> None:
    """Double-support frames of a real design: the batched solve from a crude warm start reaches the
    per-frame solver's solutions, with the hard constraints exact."""
    cfg = GeneratorCfg()
    design = sample_design(np.random.default_rng(0), "P1F1", 0, cfg)
    plan = design.double_support_plan()
    frames = list(range(0, design.ss_start, 4))
    ik = SupportFootIK(design.support, design.support_pose)
    ref = []
    prev = None
    for k in frames:
        from ddc.motions.ik import IKSettings
        from ddc.robot import g1

        ik.settings = IKSettings(max_iters=300)
        res = ik.solve(g1.DEFAULT_POSE if prev is None else prev, plan.targets(k))
        prev = res.q[7:]
        ref.append(res.q)
    batch = bik.BatchIK(design.support, np.asarray(design.support_pose.rotation),
                        np.asarray(design.support_pose.translation))
    targets = bik.stack_targets([plan.targets(k) for k in frames])
    init = np.tile(np.asarray(ref[0])[7:], (len(frames), 1))  # every frame from the first one's solution
    qj, residual = batch.solve(init, targets, max_steps=60, rel_tol=1e-10)
    assert residual.max() < 1e-9
    np.testing.assert_allclose(qj, np.array(ref)[:, 7:], atol=2e-4)
    q36 = batch.configurations(qj)
    np.testing.assert_allclose(q36[:, :3], np.array(ref)[:, :3], atol=1e-4)


def test_batched_targets_match_the_per_frame_ones() -> None:
    """`Plan.batch_targets` (vectorized) gives exactly what stacking `Plan.targets` frame by frame does,
    in double support and in the air."""
    from ddc.motions.design import draw_leg_keys

    cfg = GeneratorCfg()
    rng = np.random.default_rng(4)
    design = sample_design(rng, "P2F2", 1, cfg)
    keyed = draw_leg_keys(rng, design).with_lift_off(np.array([-0.3, -0.1, -0.08, 0.65, -0.35, 0.0]))
    for plan, (a, b) in ((design.double_support_plan(), (0, design.ss_start)), (keyed.plan(0.7), (20, 249))):
        got = plan.batch_targets(a, b)
        want = bik.stack_targets([plan.targets(k) for k in range(a, b)])
        assert got.double.any() and (b == design.ss_start or not got.double.all())
        for name, value in vars(want).items():
            np.testing.assert_allclose(np.asarray(getattr(got, name), float), np.asarray(value, float), atol=1e-15,
                                       err_msg=name)


def test_strided_solve_interpolates_exactly_on_cubics_and_keeps_the_hard_constraints() -> None:
    """`interpolate_frames` is exact on cubics (the in-between frames of a strided solve), and a strided
    window solve leaves every frame — solved or interpolated — on the hard constraints (CoM over the
    sole, the swing foot's pose in double support), checked by pinocchio."""
    from ddc.motions import generator as gen
    from ddc.motions.design import draw_leg_keys

    rows = np.array([0, 3, 6, 7, 8, 9, 12, 15, 18, 19])
    t = np.arange(20.0)
    cubic = np.stack([1.0 + 0.5 * t - 0.02 * t**2 + 0.003 * t**3, 2.0 - 0.1 * t**2], axis=1)
    np.testing.assert_allclose(gen.interpolate_frames(rows, cubic[rows], 20), cubic, atol=1e-10)
    cfg = GeneratorCfg()
    rng = np.random.default_rng(1)
    design = sample_design(rng, "P1F1", 0, cfg)
    q = np.empty((cfg.num_frames, 36))
    ok, ds_init = gen.knot_init(design.double_support_plan(), q, 0, design.ss_start)
    assert ok.ok
    solved, _ = gen.solve_range(design.double_support_plan(), q, 0, design.ss_start, cfg, init=ds_init)
    assert solved.ok
    leg = q[design.lift_off_frame, 7:][leg_indices(design.swing_side)]
    found = draw_leg_keys(rng, design).with_lift_off(leg, pin.Quaternion(q[design.lift_off_frame, 3:7]).matrix())
    plan = found.plan(0.6)
    ok, init = gen.knot_init(plan, q, found.ss_start, cfg.num_frames)
    assert ok.ok
    kept = gen.solved_frames(found, found.ss_start, cfg.num_frames, 3)
    assert 0.3 < kept.size / (cfg.num_frames - found.ss_start) < 0.6  # most frames interpolated
    solved, _ = gen.solve_range(plan, q, found.ss_start, cfg.num_frames, cfg, init=init, stride=3, check_rates=False)
    assert solved.ok
    model = kinematics.pin_model()
    data = model.createData()
    swing_body = model.getFrameId(g1.FOOT_BODIES[1 - design.support])
    for k in range(found.ss_start, cfg.num_frames):
        com = pin.centerOfMass(model, data, q[k])
        np.testing.assert_allclose(com[:2], design.com_xy[k], atol=1e-8)
        if k >= found.ss_end:  # double support again: the swing foot back exactly on its spot
            pin.framesForwardKinematics(model, data, q[k])
            np.testing.assert_allclose(data.oMf[swing_body].translation, design.swing_floor_pose.translation,
                                       atol=1e-8)
