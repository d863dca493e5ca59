"""The on-board dynamic-CoM reconstruction equals the simulator value (docs/robot.md §6)."""

from __future__ import annotations

import subprocess
import sys

import mujoco
import numpy as np
import pytest

from ddc.controller import dyncom
from ddc.robot import feet, g1, kinematics, plant
from ddc.scorer import simcom

MASKS: dict[str, tuple[float, float]] = {"left": (1.0, 0.0), "right": (0.0, 1.0), "double": (0.5, 0.5)}
FIELDS = ("r_b", "rdot_b", "r_h", "rdot_h", "obs", "proxy_com_b", "foot_height", "support_weights")


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return plant.build_model()


@pytest.fixture(scope="module")
def index(model: mujoco.MjModel) -> simcom.SimComIndex:
    return simcom.SimComIndex.of(model)


@pytest.fixture(scope="module")
def dyn() -> dyncom.DynamicCom:
    return dyncom.DynamicCom()


def _random_state(rng: np.random.Generator, data: mujoco.MjData) -> None:
    """Random joints within limits, random base pose, random base linear and angular velocity."""
    data.qpos[:] = kinematics.pin_to_mj_q(kinematics.random_configuration(rng))
    data.qvel[0:3] = rng.normal(scale=1.0, size=3)  # world-frame base linear velocity
    data.qvel[3:6] = rng.normal(scale=2.0, size=3)  # body-frame base angular velocity
    data.qvel[6:] = rng.normal(scale=2.0, size=g1.NUM_DOF)


def _max_diff(a: dyncom.DynComResult, b: dyncom.DynComResult) -> float:
    return max(float(np.abs(getattr(a, f) - getattr(b, f)).max()) for f in FIELDS)


def _sole_world(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Sole-centre world positions (left, right), straight from MuJoCo's body frames."""
    idx = plant.plant_index()
    return np.array([data.xpos[b] + data.xmat[b].reshape(3, 3) @ feet.SOLE_CENTER_FOOT
                     for b in idx.foot_bodies])


def test_module_imports_neither_mujoco_nor_zenoh() -> None:
    code = "import sys, ddc.controller.dyncom; print('mujoco' in sys.modules or 'zenoh' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_onboard_equals_sim_over_random_states(
    model: mujoco.MjModel, index: simcom.SimComIndex, dyn: dyncom.DynamicCom
) -> None:
    """(a) 1200 random states × a fixed support mask: on-board == simulator to ≤ 1e-6."""
    rng = np.random.default_rng(0)
    data = mujoco.MjData(model)
    worst = {mode: 0.0 for mode in MASKS}
    for i in range(1200):
        _random_state(rng, data)
        simcom.refresh_kinematics(model, data)
        mode = tuple(MASKS)[i % 3]
        onboard = dyn.compute(*simcom.onboard_inputs(data), support_weights=MASKS[mode])
        sim = simcom.dyncom_from_sim(model, data, MASKS[mode], index=index)
        assert onboard.support_mode == sim.support_mode == mode
        worst[mode] = max(worst[mode], _max_diff(onboard, sim))
        # the observation is the xy of the heading-frame pair
        np.testing.assert_array_equal(onboard.obs, [*onboard.r_h[:2], *onboard.rdot_h[:2]])
    assert max(worst.values()) <= 1e-6, worst


def test_onboard_equals_sim_with_the_support_rule(
    model: mujoco.MjModel, index: simcom.SimComIndex, dyn: dyncom.DynamicCom
) -> None:
    """Without a mask both sides apply the same gravity-aligned rule and pick the same feet."""
    rng = np.random.default_rng(1)
    data = mujoco.MjData(model)
    modes = set()
    for _ in range(200):
        _random_state(rng, data)
        simcom.refresh_kinematics(model, data)
        onboard = dyn.compute(*simcom.onboard_inputs(data))
        sim = simcom.dyncom_from_sim(model, data, index=index)
        assert onboard.support_mode == sim.support_mode
        assert _max_diff(onboard, sim) <= 1e-6
        modes.add(onboard.support_mode)
    assert modes == {"left", "right", "double"}


def test_sim_value_ignores_base_linear_velocity_position_and_yaw(
    model: mujoco.MjModel, index: simcom.SimComIndex, dyn: dyncom.DynamicCom
) -> None:
    """(b) The physics claim: the simulator value does not change with the base linear velocity or the
    base position, although every body's velocity does; the heading-frame pair ignores yaw too."""
    rng = np.random.default_rng(2)
    data = mujoco.MjData(model)
    for i in range(30):
        mask = MASKS[tuple(MASKS)[i % 3]]
        _random_state(rng, data)
        simcom.refresh_kinematics(model, data)
        ref = simcom.dyncom_from_sim(model, data, mask, index=index)
        _, proxy_vel = simcom.proxy_com(model, data, index)

        data.qvel[0:3] = rng.normal(scale=3.0, size=3)
        data.qpos[0:3] = rng.uniform(-5.0, 5.0, size=3)
        simcom.refresh_kinematics(model, data)
        moved = simcom.dyncom_from_sim(model, data, mask, index=index)
        assert _max_diff(ref, moved) <= 1e-12
        _, proxy_vel_moved = simcom.proxy_com(model, data, index)
        assert np.abs(proxy_vel_moved - proxy_vel).max() > 0.1  # the cancellation is not vacuous

        # yaw the whole robot about world z: base-frame and heading-frame values are unchanged
        yaw = rng.uniform(-np.pi, np.pi)
        turn = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, turn, data.qpos[3:7])
        data.qpos[3:7] = quat
        simcom.refresh_kinematics(model, data)
        yawed = simcom.dyncom_from_sim(model, data, mask, index=index)
        assert _max_diff(ref, yawed) <= 1e-12
        assert _max_diff(ref, dyn.compute(*simcom.onboard_inputs(data), support_weights=mask)) <= 1e-9


def test_onboard_inputs_match_the_imu_sensors(model: mujoco.MjModel) -> None:
    """The IMU is aligned with the pelvis: gyro = qvel[3:6] and IMU quaternion = qpos[3:7]."""
    rng = np.random.default_rng(3)
    data = mujoco.MjData(model)
    idx = plant.plant_index()
    for _ in range(5):
        _random_state(rng, data)
        mujoco.mj_forward(model, data)
        inputs = simcom.onboard_inputs(data, idx)
        np.testing.assert_allclose(data.sensordata[idx.imu_gyro_adr:idx.imu_gyro_adr + 3], inputs.gyro,
                                   atol=1e-12)
        sensor_quat = data.sensordata[idx.imu_quat_adr:idx.imu_quat_adr + 4]
        assert abs(abs(sensor_quat @ inputs.imu_quat) - 1.0) < 1e-12
        np.testing.assert_array_equal(inputs.q, simcom.onboard_inputs(data).q)


def test_sim_point_velocities_match_mj_object_velocity(
    model: mujoco.MjModel, index: simcom.SimComIndex
) -> None:
    """The cvel shift to body origins equals MuJoCo's own per-body origin velocity."""
    rng = np.random.default_rng(4)
    data = mujoco.MjData(model)
    _random_state(rng, data)
    simcom.refresh_kinematics(model, data)
    vel = np.zeros(6)
    expected = np.zeros(3)
    for body, mass in zip(index.link_bodies, index.link_masses):
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, int(body), vel, 0)
        expected += mass * vel[3:]
    _, proxy_vel = simcom.proxy_com(model, data, index)
    np.testing.assert_allclose(proxy_vel, expected / index.link_masses.sum(), atol=1e-12)


def test_jacobians_reproduce_the_velocity(dyn: dyncom.DynamicCom) -> None:
    """ṙᴮ = ωᴮ × rᴮ + (J_c − J_s) q̇ with the module's own Jacobians."""
    rng = np.random.default_rng(5)
    for mask in MASKS.values():
        q = kinematics.random_configuration(rng)[7:]
        dq, gyro = rng.normal(size=g1.NUM_DOF), rng.normal(size=3)
        res = dyn.compute(q, dq, gyro, [1.0, 0.0, 0.0, 0.0], support_weights=mask)
        J_c, J_sole = dyn.jacobians(q)
        J_s = mask[0] * J_sole[0] + mask[1] * J_sole[1]
        np.testing.assert_allclose(res.rdot_b, np.cross(gyro, res.r_b) + (J_c - J_s) @ dq, atol=1e-12)


def test_heading_frame_removes_only_the_yaw() -> None:
    """R_tilt(Rz(ψ) Ry(θ) Rx(φ)) = Ry(θ) Rx(φ): gravity stays along z, the base x axis in the xz-plane."""
    rng = np.random.default_rng(8)

    def rot(axis: int, angle: float) -> np.ndarray:
        c, s = np.cos(angle), np.sin(angle)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        R = np.eye(3)
        R[i, i] = R[j, j] = c
        R[i, j], R[j, i] = -s, s
        return R

    for _ in range(50):
        yaw, pitch, roll = rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5), rng.uniform(-np.pi, np.pi)
        R = rot(2, yaw) @ rot(1, pitch) @ rot(0, roll)
        tilt = dyncom.heading_tilt(R)
        np.testing.assert_allclose(tilt, rot(1, pitch) @ rot(0, roll), atol=1e-12)
        np.testing.assert_allclose(tilt[2], R[2], atol=1e-15)  # heights are untouched
        assert abs(tilt[1, 0]) < 1e-12 and tilt[0, 0] > 0  # base x projects onto +x of H
    np.testing.assert_allclose(dyncom.heading_tilt(rot(1, np.pi / 2)), rot(1, np.pi / 2))  # x vertical


def test_support_weights_are_validated(dyn: dyncom.DynamicCom) -> None:
    q, z = g1.DEFAULT_POSE, np.zeros(g1.NUM_DOF)
    for bad in ((0.6, 0.6), (1.2, -0.2), (1.0,)):
        with pytest.raises(ValueError, match="support_weights"):
            dyn.compute(q, z, np.zeros(3), [1.0, 0.0, 0.0, 0.0], support_weights=bad)
    res = dyn.compute(q, z, np.zeros(3), [1.0, 0.0, 0.0, 0.0], support_weights=(0.3, 0.7))
    assert res.support_mode == "double"


# ------------------------------------------------------------------------------------------- support rule


def _pose_with_lifted_foot(model: mujoco.MjModel, side: int, lift: float) -> np.ndarray:
    """Stand pose with one foot raised by ``lift`` along the (upright) pelvis z axis, foot kept parallel:
    bend that knee by k and take k/2 from both hip and ankle pitch. Bisection on k, heights from MuJoCo."""
    data = mujoco.MjData(model)
    hip, knee, ankle = (g1.JOINT_INDEX[f"{('left', 'right')[side]}_{j}_joint"]
                        for j in ("hip_pitch", "knee", "ankle_pitch"))

    def lifted(k: float) -> float:
        data.qpos[:] = plant.stand_qpos()
        data.qpos[7 + knee] += k
        data.qpos[7 + hip] -= k / 2
        data.qpos[7 + ankle] -= k / 2
        mujoco.mj_kinematics(model, data)
        z = _sole_world(model, data)[:, 2]
        return float(z[side] - z[1 - side])

    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if lifted(mid) < lift else (lo, mid)
    assert lifted(lo) == pytest.approx(lift, abs=1e-9)
    return np.array(data.qpos)


def _roll_to_height_difference(model: mujoco.MjModel, qpos: np.ndarray, target: float,
                               yaw: float = 0.0) -> np.ndarray:
    """Roll the base about its x axis (after a world yaw) until the gravity-aligned height difference
    left − right of the sole centres equals ``target``."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos

    def difference(roll: float) -> float:
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)],
                           [np.cos(roll / 2), np.sin(roll / 2), 0, 0])
        data.qpos[3:7] = quat
        mujoco.mj_kinematics(model, data)
        z = _sole_world(model, data)[:, 2]
        return float(z[0] - z[1])

    lo, hi = -0.6, 0.6  # difference grows with roll: the left foot sits at +y
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if difference(mid) < target else (lo, mid)
    assert difference(lo) == pytest.approx(target, abs=1e-9)
    return np.array(data.qpos)


def _classify(model: mujoco.MjModel, dyn: dyncom.DynamicCom, qpos: np.ndarray) -> dyncom.DynComResult:
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    simcom.refresh_kinematics(model, data)
    res = dyn.compute(*simcom.onboard_inputs(data))
    sim = simcom.dyncom_from_sim(model, data)
    assert sim.support_mode == res.support_mode
    z = _sole_world(model, data)[:, 2] - data.xpos[plant.plant_index().root_body][2]
    np.testing.assert_allclose(res.foot_height, z, atol=1e-12)
    return res


def _base_frame_heights(dyn: dyncom.DynamicCom, qpos: np.ndarray) -> np.ndarray:
    """Sole heights along the pelvis z axis — what a rule that ignored the IMU would use."""
    return dyn.compute(qpos[7:], np.zeros(g1.NUM_DOF), np.zeros(3), [1.0, 0.0, 0.0, 0.0]).foot_height


def test_support_rule_upright(model: mujoco.MjModel, dyn: dyncom.DynamicCom) -> None:
    """(c) A foot 2 cm up is still double support; 4 cm up is single support on the other foot."""
    stand = _classify(model, dyn, plant.stand_qpos())
    assert stand.support_mode == "double"
    np.testing.assert_array_equal(stand.support_weights, [0.5, 0.5])
    for side, other in ((0, "right"), (1, "left")):
        low = _classify(model, dyn, _pose_with_lifted_foot(model, side, 0.02))
        assert low.support_mode == "double"
        high = _classify(model, dyn, _pose_with_lifted_foot(model, side, 0.04))
        assert high.support_mode == other
        np.testing.assert_array_equal(high.support_weights, MASKS[other])


def test_support_rule_uses_gravity_not_the_base_frame(model: mujoco.MjModel, dyn: dyncom.DynamicCom) -> None:
    """(c) On a tilted base the base-frame heights give the wrong answer; gravity-aligned ones do not."""
    # both feet level in the base frame, base rolled (and yawed) so the left sole is 4 cm lower
    qpos = _roll_to_height_difference(model, plant.stand_qpos(), -0.04, yaw=0.7)
    hb = _base_frame_heights(dyn, qpos)
    assert abs(hb[0] - hb[1]) < 1e-3  # a base-frame rule would say "double"
    assert _classify(model, dyn, qpos).support_mode == "left"
    # ... and 2 cm lower: double
    qpos = _roll_to_height_difference(model, plant.stand_qpos(), -0.02, yaw=-1.2)
    assert _classify(model, dyn, qpos).support_mode == "double"

    # the left foot 4 cm up in the base frame, base rolled so that it is only 1 cm up along gravity
    lifted = _pose_with_lifted_foot(model, 0, 0.04)
    qpos = _roll_to_height_difference(model, lifted, 0.01, yaw=2.0)
    hb = _base_frame_heights(dyn, qpos)
    assert hb[0] - hb[1] == pytest.approx(0.04, abs=1e-9)  # a base-frame rule would say "right"
    assert _classify(model, dyn, qpos).support_mode == "double"
    # and rolled the other way, 5 cm up along gravity: right support
    qpos = _roll_to_height_difference(model, lifted, 0.05)
    assert _classify(model, dyn, qpos).support_mode == "right"


# -------------------------------------------------------------------------------------------- the proxy


def test_proxy_is_link_origins_and_centimetres_from_the_true_com(
    model: mujoco.MjModel, index: simcom.SimComIndex, dyn: dyncom.DynamicCom
) -> None:
    """(d) The proxy is the mass-weighted link origins — centimetres from the true CoM, never equal."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(6)
    pm, _ = dyncom.proxy_model()
    assert sum(inertia.mass for inertia in pm.inertias) == pytest.approx(kinematics.total_mass(), abs=1e-9)
    states = [plant.stand_qpos()] + [kinematics.pin_to_mj_q(kinematics.random_configuration(rng))
                                     for _ in range(10)]
    for k, qpos in enumerate(states):
        data.qpos[:] = qpos
        data.qvel[:] = 0.0
        simcom.refresh_kinematics(model, data)
        proxy, _ = simcom.proxy_com(model, data, index)
        com, _ = simcom.true_com(model, data)
        origins = index.link_masses @ data.xpos[index.link_bodies] / index.link_masses.sum()
        np.testing.assert_allclose(proxy, origins, atol=1e-12)
        link_coms = index.link_masses @ data.xipos[index.link_bodies] / index.link_masses.sum()
        np.testing.assert_allclose(com, link_coms, atol=1e-9)
        offset = float(np.linalg.norm(proxy - com))
        assert 0.005 < offset < 0.1, offset
        if k == 0:  # the stand: the offset is mostly fore–aft, small laterally
            R = data.xmat[index.root_body].reshape(3, 3)
            d = R.T @ (proxy - com)
            assert abs(d[1]) < 0.01
        res = dyn.compute(*simcom.onboard_inputs(data))
        R = data.xmat[index.root_body].reshape(3, 3)
        np.testing.assert_allclose(R @ res.proxy_com_b + data.xpos[index.root_body], proxy, atol=1e-12)


# -------------------------------------------------------------------------------- finite differences


def test_velocity_is_the_time_derivative_of_the_world_offset(
    model: mujoco.MjModel, index: simcom.SimComIndex, dyn: dyncom.DynamicCom
) -> None:
    """(e) ṙᵂ ≈ (rᵂ(t + dt) − rᵂ(t − dt)) / 2dt along ``mj_integratePos``, for both computations."""
    rng = np.random.default_rng(7)
    data = mujoco.MjData(model)
    dt = 1e-6

    def world_offset(qpos: np.ndarray, mask: tuple[float, float]) -> tuple[np.ndarray, ...]:
        """(rᵂ, ṙᵂ) of the simulator value and of the on-board reconstruction at ``qpos``."""
        data.qpos[:] = qpos
        simcom.refresh_kinematics(model, data)
        R = data.xmat[index.root_body].reshape(3, 3)
        sim = simcom.dyncom_from_sim(model, data, mask, index=index)
        onboard = dyn.compute(*simcom.onboard_inputs(data), support_weights=mask)
        return R @ sim.r_b, R @ sim.rdot_b, R @ onboard.r_b, R @ onboard.rdot_b

    for i in range(24):
        mask = MASKS[tuple(MASKS)[i % 3]]
        _random_state(rng, data)
        qpos0 = np.array(data.qpos)
        r_sim, rdot_sim, r_on, rdot_on = world_offset(qpos0, mask)
        ends = []
        for sign in (1.0, -1.0):
            qpos = qpos0.copy()
            mujoco.mj_integratePos(model, qpos, data.qvel, sign * dt)
            ends.append(world_offset(qpos, mask))
        fd_sim = (ends[0][0] - ends[1][0]) / (2 * dt)
        fd_on = (ends[0][2] - ends[1][2]) / (2 * dt)
        np.testing.assert_allclose(rdot_sim, fd_sim, atol=1e-6)
        np.testing.assert_allclose(rdot_on, fd_on, atol=1e-6)
        np.testing.assert_allclose(r_on, r_sim, atol=1e-12)
        assert np.linalg.norm(rdot_sim) > 0.1  # a real motion, not a vacuous zero
