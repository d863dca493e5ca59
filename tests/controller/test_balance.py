"""The model-based balance controller: its feedforward is right, and closed loop it does the work — with
exact sensors and under the noisy protocol.

Closed loop in process: `ControllerCore` around the runner, `SimEnv` as the robot, LowCmd/LowState between
them exactly as over Zenoh (no Zenoh here); the noisy protocol's corruption is the core's, as in scoring.
The single-leg reference is built in this file with a small pinocchio IK, so the test does not depend on
the motion set.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from ddc.controller.balance import (
    BalanceCfg,
    BalanceController,
    balance_model,
    dcm_preview,
    project_into_polygon,
    reference_table,
    static_contact_torques,
)
from ddc.controller.core import ControllerCore
from ddc.controller.noise import NoiseCfg
from ddc.controller.obs import Proprio
from ddc.controller.policies import HoldPolicy, Policy, StepInput
from ddc.controller.safety import tilt_of
from ddc.motions.reference import Reference
from ddc.robot import feet, g1, kinematics, plant
from ddc.robot.rotations import quat_wxyz_to_matrix
from ddc.schemas.messages import SimTruth
from ddc.sim_worker.env import SimEnv

MG = kinematics.total_mass() * 9.81


# --------------------------------------------------------------------------------------------------
# helpers


def _pin_q(qpos: np.ndarray) -> np.ndarray:
    return kinematics.mj_to_pin_q(qpos)


def _closed_loop(policy: Policy, reference: Reference, qpos: np.ndarray, ticks: int,
                 *, stop_on_fall: bool = False, noise: NoiseCfg | None = None, seed: int = 0) -> list[SimTruth]:
    """Run ``ticks`` control ticks of policy + robot (the noisy protocol with ``noise``); the truth after
    each tick."""
    env = SimEnv()
    core = ControllerCore(policy=policy, noise=noise)
    env.reset(qpos)
    t = 0.0
    core.on_lowstate(t, env.lowstate())
    core.start_episode(t, 0, reference, skip_ramp=True, seed=seed)
    out = []
    for _ in range(ticks):
        core.on_lowstate(t, env.lowstate())
        cmd = core.step(t)[0]
        env.control_tick(cmd)
        t += 0.02
        out.append(env.truth())
        if stop_on_fall and _fallen(out[-1]):
            break
    return out


def _fallen(tr: SimTruth) -> bool:
    return bool(tr.base_pos[2] <= 0.7 or tilt_of(tr.base_quat) >= 0.2)


def _com_margin(tr: SimTruth, foot: int) -> float:
    """Signed distance (m) of the true CoM's ground projection to a foot's support polygon."""
    poly = feet.support_polygon_world(tr.foot_pos[foot], quat_wxyz_to_matrix(tr.foot_quat[foot]))
    return feet.signed_distance_to_polygon(tr.com_pos[:2], poly[:, :2])


def _ik(q: np.ndarray, soles: list[pin.SE3], com_xy: np.ndarray, pelvis_z: float) -> np.ndarray:
    """Gauss–Newton IK over the base and the 12 leg joints: both sole frames at their poses, the CoM's
    ground projection at ``com_xy``, the pelvis level at height ``pelvis_z``."""
    model, sole_ids = balance_model()
    data = model.createData()
    pelvis = model.getFrameId("pelvis", pin.FrameType.BODY)
    cols = np.r_[0:18]
    q = q.copy()
    for _ in range(40):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J_c = pin.jacobianCenterOfMass(model, data, False)
        J_p = pin.getFrameJacobian(model, data, pelvis, pin.LOCAL_WORLD_ALIGNED)
        rows = [pin.getFrameJacobian(model, data, f, pin.LOCAL) for f in sole_ids] + [J_c[:2], J_p[2:6]]
        errs = [pin.log6(data.oMf[f].inverse() * T).vector for f, T in zip(sole_ids, soles)]
        errs += [com_xy - data.com[0][:2], [pelvis_z - data.oMf[pelvis].translation[2]],
                 -pin.log3(data.oMf[pelvis].rotation)]
        A = np.vstack(rows)[:, cols]
        reg = np.diag(np.r_[np.zeros(6), np.full(12, 1e-3)])
        step = np.linalg.solve(A.T @ A + reg + 1e-9 * np.eye(18), A.T @ np.concatenate(errs))
        full = np.zeros(model.nv)
        full[cols] = step
        q = pin.integrate(model, q, full)
    return q


@dataclass(frozen=True)
class SingleLeg:
    reference: Reference
    qpos: np.ndarray
    stance: int
    lift_window: tuple[int, int]
    """Frames during which the swing foot is fully up."""


def single_leg_reference(stance: str = "left", lift: float = 0.10, hold_s: float = 2.5) -> SingleLeg:
    """Stand 0.5 s; shift the CoM over the stance sole in double support (1 s); settle 0.5 s; lift the
    other foot ``lift`` m (0.5 s), hold ``hold_s``, put it down (0.5 s); settle; shift back (1 s)."""
    model, sole_ids = balance_model()
    data = model.createData()
    q0 = _pin_q(plant.stand_qpos())
    pin.framesForwardKinematics(model, data, q0)
    soles = [data.oMf[f].copy() for f in sole_ids]
    i = 0 if stance == "left" else 1
    com_xy = soles[i].translation[:2].copy()
    q_shift = _ik(q0, soles, com_xy, q0[2] - 0.01)
    lifted = [s.copy() for s in soles]
    lifted[1 - i].translation[2] += lift
    q_lift = _ik(q_shift, lifted, com_xy, q0[2] - 0.01)
    hold = int(round(hold_s * 50))
    segments = [(25, q0, q0), (50, q0, q_shift), (25, q_shift, q_shift), (25, q_shift, q_lift),
                (hold, q_lift, q_lift), (25, q_lift, q_shift), (25, q_shift, q_shift), (50, q_shift, q0),
                (25, q0, q0)]
    qs = [q0]
    for n, a, b in segments:
        for k in range(1, n + 1):
            s = k / n
            qs.append(pin.interpolate(model, a, b, 10 * s**3 - 15 * s**4 + 6 * s**5))
    Q = np.array(qs)
    lift_start = 25 + 50 + 25 + 25
    ss = (25 + 50 + 25 + 1, lift_start + hold + 25)
    support = np.ones((len(Q), 2))
    support[ss[0]:ss[1], 1 - i] = 0.0
    qpos = kinematics.pin_to_mj_q(Q)
    ref = Reference(joint_pos=Q[:, 7:], joint_vel=np.gradient(Q[:, 7:], 1 / 50, axis=0),
                    root_quat=qpos[:, 3:7], root_pos=Q[:, :3], support=support,
                    clip_id=f"single_leg_{stance}", ss_window=ss)
    return SingleLeg(reference=ref, qpos=qpos[0], stance=i, lift_window=(lift_start, lift_start + hold))


# --------------------------------------------------------------------------------------------------
# feedforward


@pytest.mark.parametrize("weights", [(0.5, 0.5), (0.8, 0.2), (1.0, 0.0), (0.0, 1.0)])
def test_feedforward_balances_gravity(weights: tuple[float, float]) -> None:
    """τ and the contact wrenches together balance gravity in every row of the floating-base dynamics
    (pinocchio), and pinocchio's gravity is MuJoCo's (``mj_rne``) in MuJoCo's conventions."""
    rng = np.random.default_rng(3)
    model, sole_ids = balance_model()
    data = model.createData()
    q = g1.DEFAULT_POSE + rng.uniform(-0.1, 0.1, g1.NUM_DOF)
    quat = np.array([0.99, 0.03, -0.05, 0.02])
    quat /= np.linalg.norm(quat)
    sol = static_contact_torques(q, quat, weights)

    qp = _pin_q(np.r_[0.0, 0.0, 0.0, quat, q])
    g = pin.computeGeneralizedGravity(model, data, qp)
    pin.computeJointJacobians(model, data, qp)
    pin.updateFramePlacements(model, data)
    generalized = np.r_[np.zeros(6), sol.tau]
    for f, lam in zip(sole_ids, sol.wrenches):
        generalized += pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED).T @ lam
    np.testing.assert_allclose(generalized, g, atol=1e-9)
    # the feet carry the weight as asked: vertical forces by the weights, none horizontal
    np.testing.assert_allclose(sol.wrenches[:, 2], np.asarray(weights) * MG, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(sol.wrenches[:, :2], 0.0, atol=1e-9)

    # MuJoCo: the bias force at rest is gravity; joint rows equal, base rows map (R F, N)
    mj = plant.build_model(plant.PlantCfg(visual_meshes=False))
    md = mujoco.MjData(mj)
    md.qpos[:] = np.r_[0.0, 0.0, 0.8, quat, q]
    mujoco.mj_forward(mj, md)
    R = quat_wxyz_to_matrix(quat)
    np.testing.assert_allclose(md.qfrc_bias[6:], g[6:], atol=1e-6)
    np.testing.assert_allclose(md.qfrc_bias[0:3], R @ g[0:3], atol=1e-6)
    np.testing.assert_allclose(md.qfrc_bias[3:6], g[3:6], atol=1e-6)


def test_feedforward_single_support_cop_is_com_projection() -> None:
    """Holding still on one foot, the sole's CoP is the CoM's ground projection."""
    model, sole_ids = balance_model()
    data = model.createData()
    q = g1.DEFAULT_POSE.copy()
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    sol = static_contact_torques(q, quat, (1.0, 0.0))
    qp = _pin_q(np.r_[0.0, 0.0, 0.0, quat, q])
    com = pin.centerOfMass(model, data, qp)
    pin.updateFramePlacements(model, data)
    sole = data.oMf[sole_ids[0]].translation
    f, n = sol.wrenches[0, :3], sol.wrenches[0, 3:]
    cop = sole[:2] + np.array([-n[1], n[0]]) / f[2]
    np.testing.assert_allclose(cop, com[:2], atol=1e-9)


def test_project_into_polygon() -> None:
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(project_into_polygon(np.array([0.3, 0.4]), square), [0.3, 0.4])
    np.testing.assert_allclose(project_into_polygon(np.array([2.0, 0.5]), square), [1.0, 0.5])
    np.testing.assert_allclose(project_into_polygon(np.array([-1.0, -2.0]), square), [0.0, 0.0])


def test_dcm_preview_looks_ahead() -> None:
    """ξ of a constant CMP is that CMP; before a CMP step ξ moves towards it as exp(−ω·time-to-go)."""
    omega, dt = 4.0, 0.02
    cmp = np.zeros((100, 2))
    cmp[60:] = [0.0, 0.1]
    xi = dcm_preview(cmp, np.full(100, omega), dt)
    np.testing.assert_allclose(xi[60:], cmp[60:])
    for k in (59, 50, 30):
        assert xi[k, 1] == pytest.approx(0.1 * np.exp(-omega * dt * (60 - k)), rel=1e-12)


def test_reference_table_of_a_static_reference() -> None:
    """Holding still, the capture-point target is the CoM itself and no joint accelerates."""
    table = reference_table(Reference.hold(frames=5))
    np.testing.assert_allclose(table.dcm_in_sole, table.com_in_sole, atol=1e-12)
    np.testing.assert_allclose(table.joint_acc, 0.0)
    # the default stand's CoM is midway between the soles, within a centimetre of their centre line
    np.testing.assert_allclose(table.com_in_sole[0, :, 1], [-0.1185, 0.1185], atol=2e-3)
    assert np.all(np.abs(table.com_in_sole[0, :, 0]) < 0.01)


# --------------------------------------------------------------------------------------------------
# the runner


def test_runner_interface_and_identity() -> None:
    ctrl = BalanceController()
    assert ctrl.name == "balance" and ctrl.needs_obs is False
    ident = ctrl.identity()
    assert ident.startswith("builtin:balance:") and ident == BalanceController().identity()
    assert BalanceController(BalanceCfg(dcm_gain=2.0)).identity() != ident
    ref = Reference.hold(frames=3)
    prop = Proprio(q=g1.DEFAULT_POSE.copy(), dq=np.zeros(g1.NUM_DOF), gyro=np.zeros(3),
                   quat=np.array([1.0, 0.0, 0.0, 0.0]))
    steps = [StepInput(proprio=prop, reference=ref, frame=k, obs=None) for k in range(2)]
    targets, actions = ctrl.act(steps)
    assert len(targets) == 2 and actions.shape == (2, g1.NUM_DOF)
    for t in targets:
        assert np.all(np.isfinite(t.tau)) and np.all(np.abs(t.tau) <= g1.EFFORT_LIMIT)
        assert np.all(t.kp >= 0) and np.all(t.kd >= 0) and t.enable
    with pytest.raises(ValueError):
        BalanceCfg(kp_stance=(1.0, 2.0))
    with pytest.raises(ValueError):
        BalanceCfg(com_target="nowhere")


# --------------------------------------------------------------------------------------------------
# closed loop


def test_holds_the_default_stand_where_pd_alone_falls() -> None:
    """10 s of the default stand: the balance controller holds it; the default PD alone does not."""
    ref = Reference.hold(frames=1)
    held = _closed_loop(BalanceController(), ref, plant.stand_qpos(), 500)
    assert min(tr.base_pos[2] for tr in held) > 0.7
    assert max(tilt_of(tr.base_quat) for tr in held) < 0.2
    np.testing.assert_allclose(held[-1].foot_force_z.sum(), MG, rtol=0.05)

    pd = _closed_loop(HoldPolicy(), ref, plant.stand_qpos(), 500, stop_on_fall=True)
    assert _fallen(pd[-1]), "the default PD alone was expected to fall (docs/robot.md §1)"


def _single_leg_failures(case: SingleLeg, log: list[SimTruth]) -> list[str]:
    """What went wrong in a single-leg trial (empty: it was held)."""
    ref = case.reference
    i, o = case.stance, 1 - case.stance
    lift = log[case.lift_window[0]:case.lift_window[1]]
    a, b = ref.ss_window or (0, 0)
    margins = np.array([_com_margin(tr, i) for tr in log[a:b]])
    checks = {
        "fell": all(tr.base_pos[2] > 0.65 for tr in log) and max(tilt_of(tr.base_quat) for tr in log) < 0.2,
        "not back on two feet": not _fallen(log[-1]) and log[-1].foot_force_z.min() > 0.3 * MG,
        "stance foot unloaded": min(tr.foot_force_z[i] for tr in lift) > 0.85 * MG,
        "swing foot touched": max(tr.foot_force_z[o] for tr in lift) < 0.05 * MG,
        "CoM off the stance sole": np.mean(margins > 0.0) > 0.9,
    }
    return [name for name, ok in checks.items() if not ok]


@pytest.mark.parametrize("stance", ["left", "right"])
def test_single_leg_stance(stance: str) -> None:
    """Shift onto one foot, lift the other 10 cm for ~3 s, put it down, shift back: the robot ends
    standing, the stance foot carries the weight while the other is up, and the true CoM stays over the
    stance sole through single support."""
    case = single_leg_reference(stance)
    log = _closed_loop(BalanceController(), case.reference, case.qpos, case.reference.num_frames + 25)
    assert _single_leg_failures(case, log) == []


def test_exact_sensors_leave_the_controller_as_it_was() -> None:
    """With exact sensors (the clean protocol) the estimator passes them through: the closed loop is the
    same, bit for bit, as the controller's without the estimator."""
    case = single_leg_reference("left")
    ticks = case.reference.num_frames
    with_estimator = _closed_loop(BalanceController(), case.reference, case.qpos, ticks)
    without = _closed_loop(BalanceController(BalanceCfg(estimate=False)), case.reference, case.qpos, ticks)
    assert all(np.array_equal(a.qpos, b.qpos) for a, b in zip(with_estimator, without))


# --------------------------------------------------------------------------------------------------
# closed loop, noisy protocol


def test_holds_the_default_stand_under_noise() -> None:
    """10 s of the default stand in the noisy protocol (IMU attitude and gyro wander, joint velocities
    noisy and a tick late): held with the estimator, which finds both sensors noisy; without it the
    capture-point law turns the velocity noise into a jumping CoP and the robot falls within seconds."""
    ref = Reference.hold(frames=1)
    ctrl = BalanceController()
    held = _closed_loop(ctrl, ref, plant.stand_qpos(), 500, noise=NoiseCfg(), seed=0)
    assert min(tr.base_pos[2] for tr in held) > 0.7
    assert max(tilt_of(tr.base_quat) for tr in held) < 0.2
    np.testing.assert_allclose(held[-1].foot_force_z.sum(), MG, rtol=0.05)
    est = ctrl.estimator(0)
    assert est.velocity.trust < 0.2 and est.tilt.level > 0.5

    raw = _closed_loop(BalanceController(BalanceCfg(estimate=False)), ref, plant.stand_qpos(), 500,
                       noise=NoiseCfg(), seed=0, stop_on_fall=True)
    assert _fallen(raw[-1]), "without the estimator the noisy stand was expected to fall"


@pytest.mark.parametrize("stance", ["left", "right"])
def test_single_leg_stance_under_noise(stance: str) -> None:
    """The single-leg reference in the noisy protocol, seeds 0–2: held (as in the clean test) in at least
    two of the three. Measured on seeds 0–9: 8 of 10 left and 8 of 10 right held by these criteria."""
    case = single_leg_reference(stance)
    failures = {}
    for seed in range(3):
        log = _closed_loop(BalanceController(), case.reference, case.qpos, case.reference.num_frames + 25,
                           noise=NoiseCfg(), seed=seed)
        failures[seed] = _single_leg_failures(case, log)
    assert sum(not f for f in failures.values()) >= 2, failures


# --------------------------------------------------------------------------------------------------
# one controller for K envs (the lockstep path) is K controllers of one env, bit for bit


def _lockstep(policy: Policy, cases: list[tuple[Reference, np.ndarray, int]], ticks: int,
              noise: NoiseCfg | None) -> list[list[bytes]]:
    """Run the envs of ``cases`` (reference, initial qpos, seed) on one core with one policy, every env's
    commands in one `act` call per tick; per env, the bytes of its commands."""
    envs = [SimEnv() for _ in cases]
    core = ControllerCore(policy=policy, num_envs=len(cases), noise=noise)
    t = 0.0
    for i, (ref, qpos, seed) in enumerate(cases):
        envs[i].reset(qpos)
        core.on_lowstate(t, envs[i].lowstate(), env=i)
        core.start_episode(t, i, ref, skip_ramp=True, seed=seed)
    out: list[list[bytes]] = [[] for _ in cases]
    for _ in range(ticks):
        for i, env in enumerate(envs):
            core.on_lowstate(t, env.lowstate(), env=i)
        for i, (env, cmd) in enumerate(zip(envs, core.step(t))):
            assert cmd is not None
            env.control_tick(cmd)
            out[i].append(np.concatenate([cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau]).tobytes())
        t += 0.02
    return out


@pytest.mark.parametrize("noise", [None, NoiseCfg()], ids=["clean", "noisy"])
def test_one_controller_for_k_envs_is_k_controllers(noise: NoiseCfg | None) -> None:
    """Three envs on different references and seeds, stepped together by one `BalanceController` (the
    lockstep scoring path: one `act` per tick for all envs, shared pinocchio data and table cache), give
    each env the commands, bit for bit, that a controller of its own gives it — per-env state (estimator,
    reference table) never leaks between envs, and nothing depends on which envs share a call."""
    left, right = single_leg_reference("left"), single_leg_reference("right")
    cases = [(left.reference, left.qpos, 0), (right.reference, right.qpos, 1),
             (Reference.hold(frames=1), plant.stand_qpos(), 2)]
    ticks = 160  # through the weight shift into single support
    together = _lockstep(BalanceController(), cases, ticks, noise)
    for i, case in enumerate(cases):
        alone = _lockstep(BalanceController(), [case], ticks, noise)[0]
        assert together[i] == alone, f"env {i}: first differing tick " + str(
            next(k for k, (a, b) in enumerate(zip(together[i], alone)) if a != b))
    assert together[0] != together[1]  # the envs did run different motions


def _project_reference(point: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """The array formulation `project_into_polygon` had (kept here as the reference for its float one)."""
    a = poly
    e = np.roll(poly, -1, axis=0) - a
    normal = np.stack([-e[:, 1], e[:, 0]], axis=1)
    if np.all(((point - a) * normal).sum(axis=1) >= 0.0):
        return point.copy()
    t = np.clip(((point - a) * e).sum(axis=1) / (e * e).sum(axis=1), 0.0, 1.0)
    closest = a + t[:, None] * e
    return np.asarray(closest[np.argmin(((closest - point) ** 2).sum(axis=1))])


def test_polygon_helpers_match_their_array_formulations() -> None:
    """The float versions of the polygon projection and of the support hull give the bits of the array
    versions (`feet.convex_hull_xy`), on random feet placements and points inside and outside."""
    from ddc.controller.balance import _convex_hull, _sole_polygon

    rng = np.random.default_rng(0)
    sole = _sole_polygon(0.005)
    for _ in range(300):
        pts = []
        for _foot in range(2):
            yaw = rng.uniform(-0.5, 0.5)
            c, s = np.cos(yaw), np.sin(yaw)
            pts.append(rng.normal(0.0, 0.12, 2) + sole @ np.array(((c, -s), (s, c))).T)
        cloud = np.concatenate(pts)
        hull = np.array(_convex_hull([(x, y) for x, y in cloud.tolist()]))
        ref_hull = feet.convex_hull_xy(cloud)
        assert hull.tobytes() == ref_hull.tobytes()
        for poly in (hull, pts[0]):
            point = rng.normal(0.0, 0.15, 2)
            assert project_into_polygon(point, poly).tobytes() == _project_reference(point, poly).tobytes()


def _split_reference(net: np.ndarray, s: np.ndarray, soles: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The array formulation `_split_wrench` had (the reference for its float one)."""
    from ddc.controller.estimator import cross3

    lam = np.zeros((2, 6))
    f = net[:3]
    resid = net[3:].copy()
    for i in range(2):
        if w[i] <= 0.0:
            continue
        lam[i, :3] = w[i] * f
        resid -= cross3(soles[i] - s, w[i] * f)
    for i in range(2):
        if w[i] > 0.0:
            lam[i, 3:] = w[i] * resid
    return lam


def _distribute_reference(ctl: BalanceController, net: np.ndarray, s: np.ndarray, pos: np.ndarray,
                          yaw: list[np.ndarray], stance: tuple[bool, bool], cop: np.ndarray) -> np.ndarray:
    """The array formulation `BalanceController._distribute` had."""
    from ddc.controller.balance import _project_xy

    if stance[0] and stance[1]:
        d = pos[0, :2] - pos[1, :2]
        alpha = float(np.clip(((cop + s[:2] - pos[1, :2]) @ d) / max(float(d @ d), 1e-9), 0.0, 1.0))
        w = np.array([alpha, 1.0 - alpha])
    else:
        w = np.array([1.0 if stance[0] else 0.0, 1.0 if stance[1] else 0.0])
    lam = _split_reference(net, s, pos, w)
    for i in range(2):
        fz = lam[i, 2]
        if w[i] <= 0.0 or fz <= 1e-6:
            lam[i, 3:5] = 0.0
            continue
        d_w = np.array([-lam[i, 4], lam[i, 3]]) / fz
        lx, ly = (yaw[i].T @ d_w).tolist()
        d_w = yaw[i] @ np.array(_project_xy(lx, ly, ctl._poly.tolist()))
        lam[i, 3] = fz * d_w[1]
        lam[i, 4] = -fz * d_w[0]
    return lam


def test_wrench_helpers_match_their_array_formulations() -> None:
    """The plain-float wrench split, distribution and CoP margins give the bits of the array formulas they
    replace, on random wrenches, feet placements, yaws and supports (single and double)."""
    from ddc.controller.balance import _split_wrench, _yaw2

    rng = np.random.default_rng(1)
    ctl = BalanceController()
    for k in range(400):
        stance = [(True, True), (True, False), (False, True)][k % 3]
        pos = np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]]) + rng.normal(0.0, 0.03, (2, 3))
        weights = np.array(stance, dtype=np.float64) / sum(stance)
        s = weights @ pos
        net = np.r_[rng.normal(0.0, 20.0, 2), rng.uniform(-50.0, 400.0), rng.normal(0.0, 10.0, 3)]
        rots = [quat_wxyz_to_matrix(np.r_[1.0, 0.0, 0.0, rng.uniform(-0.4, 0.4)]) for _ in range(2)]
        yaw = [_yaw2(np.asfortranarray(R)) for R in rots]
        cop = rng.normal(0.0, 0.05, 2)
        w = np.array([rng.uniform(-0.2, 1.2), rng.uniform(-0.2, 1.2)])
        assert _split_wrench(net, s, pos, w).tobytes() == _split_reference(net, s, pos, w).tobytes()
        lam = ctl._distribute(net, s, pos, yaw, stance, cop)
        assert lam.tobytes() == _distribute_reference(ctl, net, s, pos, yaw, stance, cop).tobytes()
        inside = ctl._cop_inside(lam, yaw)
        for i in range(2):
            if lam[i, 2] > 1e-6:
                lx, ly = (yaw[i].T @ np.array([-lam[i, 4], lam[i, 3]]) / lam[i, 2]).tolist()
                ref = min((lx - px) * nx + (ly - py) * ny for px, py, nx, ny in ctl._poly_edges)
                assert inside[i] == ref
            else:
                assert inside[i] == -np.inf


def test_capture_point_filter_matches_its_array_formulation() -> None:
    """`CapturePointFilter.update` in plain floats gives the bits of its array formulas, over a run of
    random measurements, support shifts and noise levels (and resets)."""
    import math

    from ddc.controller.estimator import CapturePointFilter, EstimatorCfg

    cfg = EstimatorCfg()
    rng = np.random.default_rng(2)
    filt = CapturePointFilter(cfg)
    ref_xi: np.ndarray | None = None
    ref_P = np.zeros(2)
    prev_cmp = np.zeros(2)
    for k in range(600):
        if k % 60 == 0:
            filt.reset()
            ref_xi = None
        cmp = rng.normal(0.0, 0.05, 2)
        meas, omega = rng.normal(0.0, 0.05, 2), rng.uniform(2.0, 5.0)
        shift = rng.normal(0.0, 0.01, 2) * (k % 4 == 0)
        noise, double = abs(rng.normal(0.0, 0.01)) * (k % 7 != 0), bool(k % 2)
        got = filt.update(meas, omega, shift, noise, double)
        if ref_xi is None or k % 60 == 0 or noise <= 0.0:  # what update does without a state or noise
            ref_xi, ref_P = meas.copy(), np.full(2, noise**2)
        else:
            A = math.exp(omega * cfg.dt)
            c = prev_cmp - shift
            xi = c + A * (ref_xi - shift - c)
            err = cfg.cmp_error_std_double if double else cfg.cmp_error_std
            P = A * A * ref_P + (err * (A - 1.0)) ** 2
            K = P / (P + noise**2)
            ref_xi, ref_P = xi + K * (meas - xi), (1.0 - K) * P
        assert got.tobytes() == ref_xi.tobytes() and filt.P.tobytes() == ref_P.tobytes()
        filt.command(cmp)
        prev_cmp = cmp
