"""The MuJoCo plant and the pinocchio model are the same robot."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from ddc.robot import feet, g1, kinematics, plant, rotations


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return plant.build_model()


def test_dimensions_and_joint_order(model: mujoco.MjModel) -> None:
    assert (model.nq, model.nv, model.nu) == (36, 35, 29)
    idx = plant.plant_index()
    np.testing.assert_array_equal(idx.qpos_adr, np.arange(7, 36))
    np.testing.assert_array_equal(idx.dof_adr, np.arange(6, 35))
    for i, name in enumerate(g1.JOINT_NAMES):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert model.jnt_qposadr[jid] == 7 + i
        assert model.dof_armature[model.jnt_dofadr[jid]] == pytest.approx(g1.ARMATURE[i])
        aid = idx.actuator_id[i]
        assert model.actuator_forcerange[aid, 1] == pytest.approx(g1.EFFORT_LIMIT[i])
    assert model.opt.timestep == pytest.approx(0.005)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_total_mass_agrees(model: mujoco.MjModel) -> None:
    pm = kinematics.pin_model()
    pin_mass = sum(inertia.mass for inertia in pm.inertias)
    assert float(model.body_mass.sum()) == pytest.approx(pin_mass, abs=1e-9)
    assert kinematics.total_mass() == pytest.approx(33.34, abs=0.01)


def test_joint_limits_from_urdf(model: mujoco.MjModel) -> None:
    lo, hi = kinematics.joint_limits()
    idx = plant.plant_index()
    for i, name in enumerate(g1.JOINT_NAMES):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        np.testing.assert_allclose(model.jnt_range[jid], [lo[i], hi[i]], atol=1e-9)
    assert lo[g1.JOINT_INDEX["left_knee_joint"]] == pytest.approx(-0.087267)
    assert idx.root_body == 1


def test_link_origins_and_com_match_for_random_configurations(model: mujoco.MjModel) -> None:
    rng = np.random.default_rng(0)
    pm = kinematics.pin_model()
    pd = pm.createData()
    md = mujoco.MjData(model)
    names = kinematics.link_frames()
    body_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    assert min(body_ids) > 0
    for _ in range(50):
        q = kinematics.random_configuration(rng)
        md.qpos[:] = kinematics.pin_to_mj_q(q)
        mujoco.mj_kinematics(model, md)
        mujoco.mj_comPos(model, md)
        pin.framesForwardKinematics(pm, pd, q)
        for name, bid in zip(names, body_ids):
            fid = pm.getFrameId(name, pin.FrameType.BODY)
            np.testing.assert_allclose(pd.oMf[fid].translation, md.xpos[bid], atol=1e-9, err_msg=name)
            np.testing.assert_allclose(pd.oMf[fid].rotation, md.xmat[bid].reshape(3, 3), atol=1e-9)
        com = pin.centerOfMass(pm, pd, q)
        np.testing.assert_allclose(com, md.subtree_com[1], atol=1e-9)


def test_velocity_conventions_round_trip() -> None:
    rng = np.random.default_rng(1)
    q = kinematics.random_configuration(rng)
    v = rng.normal(size=35)
    qpos = kinematics.pin_to_mj_q(q)
    np.testing.assert_allclose(kinematics.mj_to_pin_q(qpos), q)
    qvel = kinematics.pin_to_mj_v(q, v)
    np.testing.assert_allclose(kinematics.mj_to_pin_v(qpos, qvel), v, atol=1e-12)


def test_base_velocity_convention_matches_mujoco(model: mujoco.MjModel) -> None:
    """A world-frame linear velocity in MuJoCo qvel moves every body by that velocity."""
    md = mujoco.MjData(model)
    md.qpos[:] = plant.stand_qpos()
    md.qpos[3:7] = [np.cos(0.3), 0.0, 0.0, np.sin(0.3)]  # yawed base
    md.qvel[0:3] = [0.4, -0.2, 0.1]
    mujoco.mj_forward(model, md)
    vel = np.zeros(6)
    foot = plant.plant_index().foot_bodies[0]
    mujoco.mj_objectVelocity(model, md, mujoco.mjtObj.mjOBJ_BODY, foot, vel, 0)
    np.testing.assert_allclose(vel[3:], [0.4, -0.2, 0.1], atol=1e-12)


def test_stand_pose_rests_on_the_floor_and_feet_carry_the_weight(model: mujoco.MjModel) -> None:
    md = mujoco.MjData(model)
    md.qpos[:] = plant.stand_qpos()
    assert 0.7 < md.qpos[2] < 0.8
    idx = plant.plant_index()
    plant.set_motor_command(model, md, idx, q=g1.DEFAULT_POSE, dq=np.zeros(29), kp=g1.KP * 3, kd=g1.KD * 3,
                            tau=np.zeros(29))
    for _ in range(40):
        mujoco.mj_step(model, md)
    force = md.sensordata[list(idx.foot_touch_adr)]
    weight = float(model.body_mass.sum()) * 9.81
    assert force.sum() == pytest.approx(weight, rel=0.15)
    assert abs(force[0] - force[1]) < 0.3 * weight
    # the plant must be private when gains change
    model.actuator_biasprm[idx.actuator_id, 1] = -g1.KP
    model.actuator_biasprm[idx.actuator_id, 2] = -g1.KD


def test_motor_model_is_clipped_pd(model: mujoco.MjModel) -> None:
    """actuator_force = clip(tau + kp (q* − q) + kd (dq* − dq), ±effort) — docs/robot.md §2."""
    m = plant.copy_model()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    q = kinematics.random_configuration(rng)
    d.qpos[:] = kinematics.pin_to_mj_q(q)
    d.qvel[:] = rng.normal(size=35)
    idx = plant.plant_index()
    q_t, dq_t = rng.normal(size=29), rng.normal(size=29)
    kp, kd, tau = rng.uniform(0, 80, 29), rng.uniform(0, 5, 29), rng.normal(size=29) * 5
    plant.set_motor_command(m, d, idx, q=q_t, dq=dq_t, kp=kp, kd=kd, tau=tau)
    mujoco.mj_forward(m, d)
    qm, dqm = d.qpos[idx.qpos_adr], d.qvel[idx.dof_adr]
    expected = np.clip(tau + kp * (q_t - qm) + kd * (dq_t - dqm), -g1.EFFORT_LIMIT, g1.EFFORT_LIMIT)
    np.testing.assert_allclose(d.actuator_force[idx.actuator_id], expected, atol=1e-9)
    assert np.any(np.abs(expected) == g1.EFFORT_LIMIT)  # the clip was exercised


def test_support_polygon_geometry() -> None:
    poly = feet.SUPPORT_POLYGON_FOOT
    assert np.ptp(poly[:, 0]) == pytest.approx(0.17)
    assert feet.signed_distance_to_polygon(feet.SOLE_CENTER_FOOT, poly) == pytest.approx(0.0275, abs=1e-3)
    assert feet.signed_distance_to_polygon([0.3, 0.0], poly) == pytest.approx(-0.18)
    R = rotations.quat_wxyz_to_matrix([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])  # 90° yaw
    world = feet.support_polygon_world([1.0, 2.0, 0.035], R)
    np.testing.assert_allclose(world[0], [1.0 - 0.025, 2.0 - 0.05, 0.0], atol=1e-12)
    hull = feet.convex_hull_xy(np.vstack([poly, poly + [0.0, 0.2, 0.0]]))
    # two feet side by side: the hull is the outer quadrilateral, the inner edges vanish
    np.testing.assert_allclose(hull, [[-0.05, -0.025], [0.12, -0.03], [0.12, 0.23], [-0.05, 0.225]])
    assert feet.signed_distance_to_polygon([0.035, 0.1], hull) > 0.05


def test_gains_match_g1_facts() -> None:
    assert g1.KP[0] == pytest.approx(40.1792, abs=1e-4)
    assert g1.KD[3] == pytest.approx(6.3088, abs=1e-4)
    assert g1.ACTION_SCALE[20] == pytest.approx(0.074501, abs=1e-6)
    assert g1.ACTION_SCALE[4] == pytest.approx(0.438577, abs=1e-6)
    np.testing.assert_allclose(g1.mirror_joints(g1.mirror_joints(g1.DEFAULT_POSE)), g1.DEFAULT_POSE)
    np.testing.assert_allclose(g1.mirror_joints(g1.DEFAULT_POSE), g1.DEFAULT_POSE)
