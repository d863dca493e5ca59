"""The reward library on constructed states whose answers are known."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from ddc.robot import feet, g1
from ddc.robot.support import signed_distance_2d, support_points
from ddc.trainer import rewards as R

NB = len(g1.CRITIC_BODIES)
LEFT_ANKLE = np.array([0.0, 0.1, feet.SOLE_HEIGHT])
RIGHT_ANKLE = np.array([0.0, -0.1, feet.SOLE_HEIGHT])
LEFT_SOLE = LEFT_ANKLE + feet.SOLE_CENTER_FOOT  # (0.035, 0.1, 0)
CFG = R.RewardCfg()


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def state(k: int = 1, **changes: Any) -> R.RewardState:
    """K identical envs standing on both feet with the robot exactly on its reference."""
    rng = np.random.default_rng(0)
    body_pos = rng.uniform(-0.3, 0.3, (NB, 3)) + [0.0, 0.0, 0.5]
    body_rot = np.stack([rot_z(a) for a in rng.uniform(-1, 1, NB)])
    body_lin = rng.normal(size=(NB, 3))
    body_ang = rng.normal(size=(NB, 3))
    lo, hi = -np.ones(g1.NUM_DOF), np.ones(g1.NUM_DOF)
    base: dict[str, Any] = dict(
        com_pos=np.tile([LEFT_SOLE[0], 0.0, 0.7], (k, 1)), com_vel=np.zeros((k, 3)), xcom_vel=np.zeros((k, 2)),
        support=np.ones((k, 2)), foot_pos=np.tile([LEFT_ANKLE, RIGHT_ANKLE], (k, 1, 1)),
        foot_rot=np.tile(np.eye(3), (k, 2, 1, 1)), sole_vel=np.zeros((k, 2, 3)), contact=np.ones((k, 2), bool),
        undesired_contacts=np.zeros(k), action=np.zeros((k, g1.NUM_DOF)), prev_action=np.zeros((k, g1.NUM_DOF)),
        prev_prev_action=np.zeros((k, g1.NUM_DOF)), joint_pos=np.zeros((k, g1.NUM_DOF)), joint_lower=lo,
        joint_upper=hi, body_pos=np.tile(body_pos, (k, 1, 1)), body_rot=np.tile(body_rot, (k, 1, 1, 1)),
        body_lin_vel=np.tile(body_lin, (k, 1, 1)), body_ang_vel=np.tile(body_ang, (k, 1, 1)),
        ref_body_pos=np.tile(body_pos, (k, 1, 1)), ref_body_rot=np.tile(body_rot, (k, 1, 1, 1)),
        ref_body_lin_vel=np.tile(body_lin, (k, 1, 1)), ref_body_ang_vel=np.tile(body_ang, (k, 1, 1)))
    base.update(changes)
    return R.RewardState(**base)


def raw(name: str, s: R.RewardState) -> np.ndarray:
    return R.raw_terms(CFG, s, (name,))[name]


def left_support(k: int) -> np.ndarray:
    return np.tile([1.0, 0.0], (k, 1))


def test_mos_zero_deep_inside_rising_to_one_on_the_edge_and_capped_outside() -> None:
    # single support on the left foot; the CoM at rest, moved laterally from the sole centre
    offsets = np.array([0.0, 0.015, 0.02, 0.05, 0.5])
    com = np.tile([LEFT_SOLE[0], LEFT_SOLE[1], 0.7], (5, 1))
    com[:, 1] += offsets
    s = state(5, com_pos=com, support=left_support(5))
    polygon = support_points(LEFT_ANKLE, np.eye(3))[:, :2]
    d = signed_distance_2d(com[:, :2], np.tile(polygon, (5, 1, 1)))
    want = np.clip((0.02 - d) / 0.02, 0.0, CFG.mos_cap)
    got = raw("mos", s)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert got[0] == 0.0 and d[0] > 0.02  # deep inside: no penalty
    assert 0.0 < got[1] < 1.0  # within the 2 cm margin: a partial penalty
    assert got[3] > 1.0 and got[4] == CFG.mos_cap  # outside: more, up to the cap


def test_mos_uses_the_double_support_hull_and_its_3cm_margin() -> None:
    toe_x = LEFT_ANKLE[0] + feet.SUPPORT_POLYGON_FOOT[2, 0]
    com = np.array([[LEFT_SOLE[0], 0.0, 0.7], [toe_x - 0.015, 0.0, 0.7], [toe_x + 0.03, 0.0, 0.7]])
    got = raw("mos", state(3, com_pos=com))
    np.testing.assert_allclose(got, [0.0, 0.5, 2.0], atol=1e-9)  # between the feet is inside the hull


def test_mos_uses_the_capture_point_not_the_com() -> None:
    # CoM at the sole centre but moving sideways: ξ = c + ċ/ω₀ leaves the foot
    s = state(1, support=left_support(1), com_pos=np.array([[*LEFT_SOLE[:2], 0.7]]),
              com_vel=np.array([[0.0, 0.5, 0.0]]))
    assert raw("mos", s)[0] == CFG.mos_cap


def test_ttb_zero_when_the_capture_point_is_still_or_slow() -> None:
    s = state(2, support=left_support(2), com_pos=np.tile([*LEFT_SOLE[:2], 0.7], (2, 1)),
              xcom_vel=np.array([[0.0, 0.0], [0.01, 0.0]]))
    np.testing.assert_array_equal(raw("ttb", s), [0.0, 0.0])


def test_ttb_ramps_below_the_reaction_threshold() -> None:
    com = np.tile([*LEFT_SOLE[:2], 0.7], (3, 1))
    heel, toe = feet.SUPPORT_POLYGON_FOOT[0], feet.SUPPORT_POLYGON_FOOT[3]  # the left edge, heel to toe
    x = feet.SOLE_CENTER_FOOT[0]
    half_width = heel[1] + (toe[1] - heel[1]) * (x - heel[0]) / (toe[0] - heel[0]) - feet.SOLE_CENTER_FOOT[1]
    v = half_width / np.array([0.6, 0.15, 0.0001])  # 0.6 s, 0.15 s, 0.1 ms from the lateral edge, along +y
    s = state(3, support=left_support(3), com_pos=com, xcom_vel=np.stack([np.zeros(3), v], axis=1))
    ttb = R.time_to_boundary(R.xcom(com, np.zeros((3, 3)), np.zeros(3), CFG), s.xcom_vel,
                             R.support_boundary(s.foot_pos, s.foot_rot, s.support))
    np.testing.assert_allclose(ttb, [0.6, 0.15, 0.0001], rtol=1e-9)
    np.testing.assert_allclose(raw("ttb", s), [0.0, 0.5, (0.3 - 0.0001) / 0.3], atol=1e-9)
    double = state(1, com_pos=np.array([[LEFT_SOLE[0], 0.0, 0.7]]), xcom_vel=np.array([[1.0, 0.0]]))
    toe = LEFT_ANKLE[0] + feet.SUPPORT_POLYGON_FOOT[2, 0]
    assert raw("ttb", double)[0] == pytest.approx((0.2 - (toe - LEFT_SOLE[0])) / 0.2)  # double: τ = 0.2 s


def test_ttb_is_one_outside_the_boundary() -> None:
    s = state(1, support=left_support(1), com_pos=np.array([[0.5, 0.5, 0.7]]), xcom_vel=np.array([[-1.0, 0.0]]))
    assert raw("ttb", s)[0] == 1.0


def test_stance_ankle_and_knee_rates_only_on_support_legs() -> None:
    a = np.zeros((3, g1.NUM_DOF))
    a[:, g1.JOINT_INDEX["left_ankle_pitch_joint"]] = 0.5
    a[:, g1.JOINT_INDEX["right_ankle_roll_joint"]] = 0.2
    a[:, g1.JOINT_INDEX["left_knee_joint"]] = 0.3
    a[:, g1.JOINT_INDEX["left_hip_pitch_joint"]] = 1.0  # the hip is free of a stance term
    support = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    s = state(3, action=a, support=support)
    np.testing.assert_allclose(raw("stance_ankle_rate", s), [0.25, 0.04, 0.29], atol=1e-12)
    np.testing.assert_allclose(raw("stance_knee_rate", s), [0.09, 0.0, 0.09], atol=1e-12)
    np.testing.assert_allclose(raw("action_rate", s), 0.25 + 0.04 + 0.09 + 1.0, atol=1e-12)


def test_jerk_zero_for_a_constant_rate_action_sequence() -> None:
    rate = np.random.default_rng(1).normal(size=(1, g1.NUM_DOF))
    s = state(1, prev_prev_action=1.0 * rate, prev_action=2.0 * rate, action=3.0 * rate)
    assert raw("jerk", s)[0] == pytest.approx(0.0, abs=1e-12)
    assert raw("action_rate", s)[0] == pytest.approx(float((rate**2).sum()))
    step = state(1, action=np.full((1, g1.NUM_DOF), 0.1))
    assert raw("jerk", step)[0] == pytest.approx(g1.NUM_DOF * 0.01)


def test_contact_terms() -> None:
    contact = np.array([[True, False], [True, True], [False, True], [True, False]])
    sole_vel = np.zeros((4, 2, 3))
    sole_vel[:, 0] = [0.3, 0.4, 5.0]  # the left sole slides at 0.5 m/s horizontally
    sole_vel[:, 1] = [1.0, 0.0, 0.0]  # the right one too, but it never is a support foot in contact here
    s = state(4, support=left_support(4), contact=contact, sole_vel=sole_vel,
              undesired_contacts=np.array([0.0, 2.0, 0.0, 1.0]))
    np.testing.assert_array_equal(raw("contact_mismatch", s), [0, 1, 2, 0])
    np.testing.assert_allclose(raw("support_slip", s), [0.5, 0.5, 0.0, 0.5], atol=1e-12)
    np.testing.assert_array_equal(raw("undesired_contacts", s), [0, 2, 0, 1])


@pytest.mark.parametrize("term", ["body_pos_rel", "body_pos_global", "body_ori_rel", "body_ori_global",
                                  "body_lin_vel", "body_ang_vel"])
def test_tracking_terms_are_one_on_the_reference(term: str) -> None:
    np.testing.assert_allclose(raw(term, state(2)), 1.0, atol=1e-12)


def test_tracking_relative_terms_ignore_a_floor_shift_and_heading_the_global_ones_do_not() -> None:
    s0 = state(1)
    Rz = rot_z(0.3)
    root = s0.body_pos[0, R.ROOT]
    moved = (s0.body_pos[0] - [root[0], root[1], 0.0]) @ Rz.T + [root[0] + 0.1, root[1] - 0.2, 0.0]
    s = dataclasses.replace(s0, body_pos=moved[None], body_rot=(Rz @ s0.body_rot[0])[None])
    assert raw("body_pos_rel", s)[0] == pytest.approx(1.0)
    assert raw("body_ori_rel", s)[0] == pytest.approx(1.0)
    shift = moved[R.ROOT] - root
    assert raw("body_pos_global", s)[0] == pytest.approx(np.exp(-(shift @ shift) / 0.3**2))
    assert raw("body_ori_global", s)[0] == pytest.approx(np.exp(-(0.3**2) / 0.4**2))
    up = dataclasses.replace(s0, body_pos=s0.body_pos + [0.0, 0.0, 0.1])  # squatting 10 cm less deep
    assert raw("body_pos_rel", up)[0] == pytest.approx(np.exp(-0.01 / 0.3**2))


def test_tracking_velocity_kernels() -> None:
    s0 = state(1)
    s = dataclasses.replace(s0, body_lin_vel=s0.body_lin_vel + [1.0, 0.0, 0.0],
                            body_ang_vel=s0.body_ang_vel + [0.0, 0.0, 3.14])
    assert raw("body_lin_vel", s)[0] == pytest.approx(np.exp(-1.0))
    assert raw("body_ang_vel", s)[0] == pytest.approx(np.exp(-1.0))


def test_dof_limits_beyond_the_soft_range() -> None:
    q = np.zeros((3, g1.NUM_DOF))
    q[1, 0] = 0.85  # inside the soft limit 0.9
    q[2, 0], q[2, 1] = 1.0, -1.2  # 0.1 and 0.3 beyond
    np.testing.assert_allclose(raw("dof_limits", state(3, joint_pos=q)), [0.0, 0.0, 0.4], atol=1e-12)


def test_compute_weights_scales_and_sums() -> None:
    s = state(2, action=np.full((2, g1.NUM_DOF), 0.1))
    reward, terms = R.compute(CFG, s)
    assert set(terms) == set(R.PAPER_TERMS)
    rawv = R.raw_terms(CFG, s)
    for name, value in terms.items():
        np.testing.assert_allclose(value, getattr(CFG, name) * CFG.dt * rawv[name], rtol=1e-6)
        assert value.dtype == np.float32 and value.shape == (2,)
    np.testing.assert_allclose(reward, sum(terms.values()), rtol=1e-6)
    unscaled = dataclasses.replace(CFG, dt_scale=False)
    assert R.compute(unscaled, s)[1]["action_rate"][0] == pytest.approx(-1.0 * g1.NUM_DOF * 0.01, rel=1e-6)


def test_switching_a_term_off_removes_exactly_it() -> None:
    cfg = CFG.without("ttb", "jerk")
    assert cfg.ttb == 0.0 and cfg.jerk == 0.0
    assert set(cfg.enabled()) == set(R.PAPER_TERMS) - {"ttb", "jerk"}
    _, terms = R.compute(cfg, state(1))
    assert set(terms) == set(R.PAPER_TERMS) - {"ttb", "jerk"}
    with pytest.raises(ValueError, match="unknown reward terms"):
        CFG.without("nope")
    with pytest.raises(ValueError, match="mos_margin_single"):
        R.RewardCfg(mos_margin_single=0.0)


def test_paper_weights_are_the_defaults() -> None:
    assert CFG.weights() == {
        "mos": -20.0, "ttb": -15.0, "stance_ankle_rate": -0.3, "stance_knee_rate": -0.1, "jerk": -0.1,
        "contact_mismatch": -2.0, "support_slip": -1.0, "undesired_contacts": -0.1, "body_pos_rel": 2.0,
        "body_pos_global": 1.0, "body_ori_rel": 1.0, "body_ori_global": 0.5, "body_lin_vel": 1.0,
        "body_ang_vel": 1.0, "action_rate": -1.0, "dof_limits": -10.0, "alive": 0.0}
    assert CFG.rate_units == "action"
    assert (CFG.mos_margin_single, CFG.mos_margin_double) == (0.02, 0.03)
    assert (CFG.ttb_threshold_single, CFG.ttb_threshold_double) == (0.3, 0.2)


def test_alive_is_one_per_step_and_off_by_default() -> None:
    assert "alive" not in CFG.enabled()
    cfg = dataclasses.replace(CFG, alive=50.0)
    reward, terms = R.compute(cfg, state(3))
    np.testing.assert_allclose(terms["alive"], 50.0 * CFG.dt, rtol=1e-6)
    np.testing.assert_allclose(reward - R.compute(CFG, state(3))[0], 50.0 * CFG.dt, rtol=1e-5)


def test_range_units_divide_each_joint_by_its_reach() -> None:
    lo, hi = g1.DEFAULT_POSE - 1.0, g1.DEFAULT_POSE + 2.0  # reach 2 rad on every joint
    reach = R.action_reach(lo, hi)
    np.testing.assert_allclose(reach, 2.0 / g1.ACTION_SCALE)
    a = np.zeros((2, g1.NUM_DOF))
    wrist, ankle = g1.JOINT_INDEX["left_wrist_pitch_joint"], g1.JOINT_INDEX["left_ankle_roll_joint"]
    a[0, wrist] = reach[wrist]  # a full-reach step of the wrist ...
    a[1, ankle] = reach[ankle]  # ... and of the ankle roll cost the same in range units
    s = state(2, action=a, joint_lower=lo, joint_upper=hi, support=left_support(2))
    rng = dataclasses.replace(CFG, rate_units="range")
    got = R.raw_terms(rng, s, ("action_rate", "jerk", "stance_ankle_rate"))
    np.testing.assert_allclose(got["action_rate"], [1.0, 1.0])
    np.testing.assert_allclose(got["jerk"], [1.0, 1.0])
    np.testing.assert_allclose(got["stance_ankle_rate"], [0.0, 1.0])
    paper = R.raw_terms(CFG, s, ("action_rate",))["action_rate"]
    assert paper[0] / paper[1] == pytest.approx((reach[wrist] / reach[ankle]) ** 2)
    # the G1's own limits: the wrist's reach is the actor's largest bound, the ankle roll's the smallest
    from ddc.robot import kinematics
    g1_reach = R.action_reach(*kinematics.joint_limits())
    assert g1_reach[wrist] == pytest.approx(g1_reach.max()) and g1_reach[ankle] == pytest.approx(g1_reach.min())
    with pytest.raises(ValueError, match="rate_units"):
        R.RewardCfg(rate_units="radians")
