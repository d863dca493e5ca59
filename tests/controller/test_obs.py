"""The 463-d actor observation, term by term, on constructed states: each term's slice, frame and sign."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ddc.controller.dyncom import DynamicCom
from ddc.controller.obs import ACTOR_LAYOUT, CRITIC_LAYOUT, ObservationBuilder, Privileged, Proprio
from ddc.motions.reference import FUTURE_OFFSETS, Reference
from ddc.robot import g1

S = ACTOR_LAYOUT.slices()
T = 40


def quat_axis(axis: str, angle: float) -> np.ndarray:
    """w x y z of a rotation by ``angle`` about the x, y or z axis."""
    q = np.zeros(4)
    q[0] = np.cos(angle / 2)
    q["xyz".index(axis) + 1] = np.sin(angle / 2)
    return q


def ramp_reference(frames: int = T) -> Reference:
    """A reference whose every frame is distinguishable: joint positions default + 0.001 t (joint j
    + 0.0001 j), velocities −t, support alternating."""
    t = np.arange(frames, dtype=np.float64)[:, None]
    j = np.arange(g1.NUM_DOF, dtype=np.float64)[None, :]
    support = np.stack([t[:, 0] % 2, 1 - t[:, 0] % 2], axis=1)
    return Reference(joint_pos=g1.DEFAULT_POSE + 0.001 * t + 0.0001 * j, joint_vel=-t + 0.0 * j,
                     root_quat=np.tile([1.0, 0, 0, 0], (frames, 1)), root_pos=np.tile([0.0, 0, 0.75], (frames, 1)),
                     support=support, clip_id="ramp")


def proprio(quat: np.ndarray | None = None, *, q_off: float = 0.0, dq: float = 0.0,
            gyro: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Proprio:
    return Proprio(q=g1.DEFAULT_POSE + q_off, dq=np.full(g1.NUM_DOF, dq), gyro=np.array(gyro, np.float64),
                   quat=np.array([1.0, 0, 0, 0]) if quat is None else quat)


@pytest.fixture(scope="module")
def dyn() -> DynamicCom:
    return DynamicCom()


def test_layout_slices_tile_the_463_and_593_vectors() -> None:
    for layout, dim in ((ACTOR_LAYOUT, 463), (CRITIC_LAYOUT, 593)):
        slices = list(layout.slices().values())
        assert slices[0].start == 0 and slices[-1].stop == dim == layout.dim
        assert all(a.stop == b.start for a, b in itertools.pairwise(slices))
    assert S["dyn_com"] == slice(0, 4)  # o_bal first, as the paper's actor


def test_proprioceptive_terms_are_relative_to_the_default_pose(dyn: DynamicCom) -> None:
    b = ObservationBuilder(reference=ramp_reference(), dyncom=dyn)
    p = proprio(q_off=0.05, dq=0.3, gyro=(0.1, -0.2, 0.3))
    b.reset(None, p)
    b.record_action(np.arange(g1.NUM_DOF) * 0.01)
    o = b.actor(p, 0)
    assert o.dtype == np.float32 and o.shape == (463,)
    np.testing.assert_allclose(o[S["base_ang_vel"]], [0.1, -0.2, 0.3], rtol=1e-6)
    np.testing.assert_allclose(o[S["joint_pos"]], 0.05, rtol=1e-5)
    np.testing.assert_allclose(o[S["joint_vel"]], 0.3, rtol=1e-6)
    np.testing.assert_allclose(o[S["prev_action"]], np.arange(g1.NUM_DOF) * 0.01, rtol=1e-6)


@pytest.mark.parametrize(("axis", "angle", "want"), [
    ("x", 0.3, (0.0, -np.sin(0.3), -np.cos(0.3))),  # rolled: gravity gains a −y component in the base
    ("y", 0.3, (np.sin(0.3), 0.0, -np.cos(0.3))),  # pitched nose-down: gravity points forward (+x)
    ("z", 1.0, (0.0, 0.0, -1.0)),  # yaw changes nothing
])
def test_a_known_base_tilt_gives_a_known_projected_gravity(dyn: DynamicCom, axis: str, angle: float,
                                                           want: tuple[float, float, float]) -> None:
    b = ObservationBuilder(reference=ramp_reference(), dyncom=dyn)
    p = proprio(quat_axis(axis, angle))
    b.reset(None, p)
    np.testing.assert_allclose(b.actor(p, 0)[S["projected_gravity"]], want, atol=1e-6)


def test_reference_terms_of_the_current_frame(dyn: DynamicCom) -> None:
    ref = ramp_reference()
    b = ObservationBuilder(reference=ref, dyncom=dyn)
    p = proprio()
    b.reset(None, p)
    o = b.actor(p, 7)
    np.testing.assert_allclose(o[S["ref_joint_pos"]], ref.joint_pos[7] - g1.DEFAULT_POSE, atol=1e-7)
    np.testing.assert_allclose(o[S["ref_joint_vel"]], -7.0)
    np.testing.assert_array_equal(o[S["ref_support"]], [1.0, 0.0])  # frame 7: odd → left flag 1
    np.testing.assert_allclose(o[S["ref_orientation"]], [1, 0, 0, 0, 1, 0], atol=1e-7)


def test_the_reference_heading_is_anchored_to_the_robot_at_reset(dyn: DynamicCom) -> None:
    b = ObservationBuilder(reference=ramp_reference(), dyncom=dyn)
    b.reset(None, proprio(quat_axis("z", 0.5)))  # the robot starts facing 0.5 rad, the reference 0
    assert b.yaw_offset == pytest.approx(0.5)
    same = b.actor(proprio(quat_axis("z", 0.5)), 0)
    np.testing.assert_allclose(same[S["ref_orientation"]], [1, 0, 0, 0, 1, 0], atol=1e-6)
    turned = b.actor(proprio(quat_axis("z", 0.7)), 0)  # the robot turned 0.2 rad left of the reference
    # R_baseᵀ R_ref = R_z(−0.2): columns (cos, −sin, 0) and (sin, cos, 0)
    c, s = np.cos(0.2), np.sin(0.2)
    np.testing.assert_allclose(turned[S["ref_orientation"]], [c, -s, 0, s, c, 0], atol=1e-6)


def test_future_window_offsets_and_the_end_of_the_clip(dyn: DynamicCom) -> None:
    ref = ramp_reference()
    b = ObservationBuilder(reference=ref, dyncom=dyn)
    p = proprio()
    b.reset(None, p)
    n = g1.NUM_DOF
    for frame in (0, 30, T - 1, T + 5):
        o = b.actor(p, frame)
        cmd = o[S["future_command"]].reshape(len(FUTURE_OFFSETS), 2, n)
        sup = o[S["future_support"]].reshape(len(FUTURE_OFFSETS), 2)
        for i, k in enumerate(FUTURE_OFFSETS):
            f = min(frame + k, T - 1)  # past the end: the last frame repeats
            np.testing.assert_allclose(cmd[i, 0], ref.joint_pos[f] - g1.DEFAULT_POSE, atol=1e-7)
            np.testing.assert_allclose(cmd[i, 1], -f)
            np.testing.assert_array_equal(sup[i], ref.support[f])
    assert FUTURE_OFFSETS == (1, 2, 4, 8, 16)  # 20 … 320 ms ahead at 50 Hz


def test_o_bal_is_the_heading_frame_com_offset_and_its_rotation_rate(dyn: DynamicCom) -> None:
    b = ObservationBuilder(reference=ramp_reference(), dyncom=dyn)
    still = b.actor(proprio(), 0)[S["dyn_com"]].astype(np.float64)
    # the default pose is left/right symmetric and both soles are on the floor: the proxy CoM sits on the
    # sagittal plane over the support centre's line, a few cm off it fore/aft at most
    assert abs(still[1]) < 1e-4 and 0.0 < abs(still[0]) < 0.08
    np.testing.assert_allclose(still[2:], 0.0, atol=1e-9)  # nothing moves
    # yawing the whole robot changes nothing in the heading frame
    yawed = b.actor(proprio(quat_axis("z", 1.2)), 0)[S["dyn_com"]]
    np.testing.assert_allclose(yawed, still, atol=1e-6)
    # spinning about the vertical at ω with frozen joints: ṙ = ω ẑ × r, i.e. (−ω r_y, ω r_x)
    w = 0.5
    spun = b.actor(proprio(gyro=(0.0, 0.0, w)), 0)[S["dyn_com"]]
    np.testing.assert_allclose(spun[:2], still[:2], atol=1e-7)
    np.testing.assert_allclose(spun[2:], [-w * still[1], w * still[0]], atol=1e-6)


def test_critic_privileged_terms_in_the_base_frame(dyn: DynamicCom) -> None:
    c = CRITIC_LAYOUT.slices()
    b = ObservationBuilder(reference=ramp_reference(), dyncom=dyn)
    quat = quat_axis("z", np.pi / 2)  # base turned 90° left
    p = proprio(quat)
    b.reset(None, p)
    k = len(g1.CRITIC_BODIES)
    priv = Privileged(base_pos=np.array([1.0, 2.0, 0.75]), base_quat=quat, base_lin_vel=np.array([1.0, 0, 0]),
                      com_pos=np.array([1.0, 2.0, 0.75]), com_vel=np.zeros(3),
                      body_pos=np.tile([1.0, 3.0, 0.75], (k, 1)), body_quat=np.tile(quat, (k, 1)),
                      support_center=np.array([1.0, 2.0, 0.0]))
    o = b.critic(p, 0, priv)
    assert o.shape == (593,)
    np.testing.assert_allclose(o[c["base_lin_vel"]], [0.0, -1.0, 0.0], atol=1e-6)  # world +x is base −y
    np.testing.assert_allclose(o[c["body_pos"]].reshape(k, 3), np.tile([1.0, 0.0, 0.0], (k, 1)), atol=1e-6)
    np.testing.assert_allclose(o[c["body_ori"]].reshape(k, 6), np.tile([1, 0, 0, 0, 1, 0], (k, 1)), atol=1e-6)
    np.testing.assert_allclose(o[c["xcom_rel_support"]], 0.0, atol=1e-6)  # CoM over the support, at rest
    np.testing.assert_array_equal(o[: c["base_ang_vel"].stop], b.actor(p, 0)[S["base_ang_vel"]])
