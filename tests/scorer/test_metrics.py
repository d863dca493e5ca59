"""Metric suite on scripted trials whose answers are known by hand."""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ddc.scorer import metrics as M
from ddc.scorer.metrics import DEFAULT_CFG, MetricCfg, Tier, TrialMetrics, aggregate, score_trial
from tests.support.synthetic import (
    COM_HEIGHT,
    HEEL_X,
    MASS,
    NOMINAL_BASE_HEIGHT,
    SOLE_X,
    SOLE_XY,
    TOE_X,
    G,
    build,
    half_width_at,
    heading_to_world,
    roll_quat,
    standing_fields,
    standing_trial,
)

OMEGA0 = math.sqrt(G / COM_HEIGHT)
DT = 0.02
POSES = [("left", 0.0), ("left", 0.7), ("right", -2.0), ("right", math.pi)]


def place_com(kw: dict, offset_heading: np.ndarray, yaw: float) -> None:
    """CoM xy at a heading-frame offset (T, 2) or (2,) from the sole centre."""
    kw["com_pos"][:, :2] = SOLE_XY + heading_to_world(offset_heading, yaw)


# ---------------------------------------------------------------------------------------------- config


def test_cfg_defaults_are_the_papers() -> None:
    cfg = MetricCfg()
    assert (cfg.contact_force_fraction, cfg.fall_height_fraction, cfg.fall_tilt_rad) == (0.05, 0.5, 1.0)
    assert (cfg.touchdown_trim_s, cfg.keypoint_gate_m, cfg.gravity) == (0.2, 0.5, 9.81)
    with pytest.raises(ValueError, match="gravity"):
        MetricCfg(gravity=0.0)
    with pytest.raises(ValueError, match="contact_force_fraction"):
        MetricCfg(contact_force_fraction=1.5)


def test_batched_quaternions_match_mujoco_and_the_single_path() -> None:
    import mujoco

    from ddc.robot.rotations import quat_wxyz_to_matrix

    q = np.random.default_rng(1).normal(size=(20, 4)) * 3.0  # not unit: normalized first
    want = np.zeros((20, 9))
    for x, out in zip(q, want):
        mujoco.mju_quat2Mat(out, x / np.linalg.norm(x))
    batched = quat_wxyz_to_matrix(q.reshape(4, 5, 4)).reshape(20, 3, 3)
    np.testing.assert_allclose(batched, want.reshape(20, 3, 3), atol=1e-12)
    np.testing.assert_array_equal(batched, np.stack([quat_wxyz_to_matrix(x) for x in q]))
    with pytest.raises(ValueError, match="4 components"):
        quat_wxyz_to_matrix(np.zeros(3))


# ---------------------------------------------------------------------------------------------- margins


@pytest.mark.parametrize(("side", "yaw"), POSES)
def test_static_com_margins_both_axes(side: str, yaw: float) -> None:
    dx, dy = 0.02, 0.01
    kw = standing_fields(60, support_side=side, yaw=yaw)
    place_com(kw, np.array([dx, dy]), yaw)
    trial = build(kw)
    want_ml = half_width_at(SOLE_X + dx) - dy
    want_ap = min(TOE_X - (SOLE_X + dx), (SOLE_X + dx) - HEEL_X)
    assert M.margin_of_stability(trial) == pytest.approx((want_ml, want_ap), abs=1e-12)
    assert M.com_margin(trial) == pytest.approx((want_ml, want_ap), abs=1e-12)
    assert M.xcom_out_time(trial) == 0.0
    m = score_trial(trial)
    assert (m.mos_ml, m.mos_ap, m.mc_ml, m.mc_ap) == pytest.approx((want_ml, want_ap) * 2, abs=1e-12)
    # the 2-D distance is the perpendicular distance to the slanted left edge
    slope = 0.005 / (TOE_X - HEEL_X)
    assert m.mos_2d == pytest.approx(want_ml / math.hypot(1.0, slope), abs=1e-12)
    assert m.tier is Tier.PERFECT
    # at rest, ξ never reaches the boundary
    assert (m.ttb_ml, m.ttb_ap) == (DEFAULT_CFG.ttb_cap_s, DEFAULT_CFG.ttb_cap_s)


def test_centred_com_has_the_paper_half_width() -> None:
    """At the sole centre the lateral margin is the ≈2.75 cm half-width the paper quotes."""
    assert M.com_margin(standing_trial(10))[0] == pytest.approx(0.0275, abs=1e-12)


@pytest.mark.parametrize(("side", "yaw"), POSES)
def test_velocity_moves_capture_point_not_com(side: str, yaw: float) -> None:
    v_ml, v_ap = 0.1, -0.2
    kw = standing_fields(30, support_side=side, yaw=yaw)
    kw["com_vel"][:, :2] = heading_to_world(np.array([v_ap, v_ml]), yaw)
    # hold c still (an inconsistent but legal script): only ξ = c + ċ/ω₀ moves off centre
    trial = build(kw)
    dx, dy = v_ap / OMEGA0, v_ml / OMEGA0
    want_ml = half_width_at(SOLE_X + dx) - abs(dy)
    want_ap = min(TOE_X - (SOLE_X + dx), (SOLE_X + dx) - HEEL_X)
    assert M.margin_of_stability(trial) == pytest.approx((want_ml, want_ap), abs=1e-12)
    assert M.com_margin(trial) == pytest.approx((0.0275, 0.085), abs=1e-12)
    xi = M.capture_point(trial)
    want_xi = SOLE_XY + heading_to_world(np.array([dx, dy]), yaw)
    np.testing.assert_allclose(xi, np.broadcast_to(want_xi, xi.shape), atol=1e-12)


def test_capture_point_outside_counts_seconds() -> None:
    kw = standing_fields(100)
    kw["com_pos"][30:, 1] += 0.05  # outside the 2.75 cm half-width from tick 30 on
    trial = build(kw)
    assert M.xcom_out_time(trial) == pytest.approx(70 * DT)
    assert M.margin_of_stability(trial)[0] == pytest.approx(0.0275 - 0.05)
    # only the window counts
    kw["ss_window"] = (0, 40)
    assert M.xcom_out_time(build(kw)) == pytest.approx(10 * DT)


def test_com_height_is_above_the_stance_sole() -> None:
    """Lift the whole scene by 0.3 m: ω₀ uses h above the sole, so ξ is unchanged."""
    kw = standing_fields(10)
    kw["com_vel"][:, 1] = 0.1
    base = M.capture_point(build(kw))
    for name in ("com_pos", "foot_pos", "base_pos"):
        kw[name][..., 2] += 0.3
    np.testing.assert_allclose(M.capture_point(build(kw)), base, atol=1e-12)


# ---------------------------------------------------------------------------------------------- TTB


def moving_xi(n: int, v_heading: tuple[float, float], yaw: float, start_heading=(0.0, 0.0)) -> dict:
    """ξ moving at constant heading-frame velocity v from start (offsets from the sole centre)."""
    kw = standing_fields(n, yaw=yaw)
    t = np.arange(n) * DT
    v = np.array(v_heading)
    xi = np.array(start_heading) + t[:, None] * v  # heading frame, ξ offset
    com = xi - v / OMEGA0  # c = ξ − ċ/ω₀
    place_com(kw, com, yaw)
    kw["com_vel"][:, :2] = heading_to_world(v, yaw)
    return kw


@pytest.mark.parametrize("yaw", [0.0, 1.1])
def test_time_to_boundary_constant_velocity_ml(yaw: float) -> None:
    v = 0.01  # towards the left edge, 2.75 cm away: TTB(t) = 2.75 − t
    trial = build(moving_xi(50, (0.0, v), yaw))
    t = np.arange(50) * DT
    series = M.time_to_boundary_series(trial)
    np.testing.assert_allclose(series[:, 0], 2.75 - t, atol=1e-9)
    np.testing.assert_allclose(series[:, 1], DEFAULT_CFG.ttb_cap_s)  # no fore-aft motion
    assert M.time_to_boundary(trial) == pytest.approx((2.75 - t.mean(), DEFAULT_CFG.ttb_cap_s))


def test_time_to_boundary_towards_right_edge_and_crossing() -> None:
    v = -0.05  # reaches the right edge (2.75 cm) at t = 0.55 s, then outside: 0
    series = M.time_to_boundary_series(build(moving_xi(50, (0.0, v), 0.4)))[:, 0]
    t = np.arange(50) * DT
    want = np.where(t < 0.55, 0.55 - t, 0.0)
    np.testing.assert_allclose(series, want, atol=1e-9)


def test_time_to_boundary_fore_aft_and_cap() -> None:
    v = 0.1  # toe is 0.085 m ahead of the sole centre: TTB = 0.85 − t
    series = M.time_to_boundary_series(build(moving_xi(20, (v, 0.0), -0.3)))
    np.testing.assert_allclose(series[:, 1], 0.85 - np.arange(20) * DT, atol=1e-9)
    slow = M.time_to_boundary_series(build(moving_xi(20, (-0.001, 0.0), 0.0)))
    # heel at 0.085 m, 1 mm/s: 85 s, capped at 10 s
    np.testing.assert_allclose(slow[:, 1], DEFAULT_CFG.ttb_cap_s)


# ---------------------------------------------------------------------------------------------- contact


def test_contact_threshold_is_strict() -> None:
    kw = standing_fields(10)
    thr = 0.05 * MASS * G
    kw["foot_force_z"][:, 0] = thr
    kw["foot_force_z"][5:, 0] = np.nextafter(thr, np.inf)
    c = M.foot_contact(build(kw))
    assert not c[:5, 0].any() and c[5:, 0].all()


def test_hop_count_and_marginal() -> None:
    kw = standing_fields(100)
    kw["foot_force_z"][20:25, 0] = 0.0  # hop 1
    kw["foot_force_z"][40:42, 0] = 1.0  # hop 2: below the 17 N threshold
    m = score_trial(build(kw))
    assert (m.hop_count, m.hop, m.touchdown, m.tier) == (2, True, False, Tier.MARGINAL)
    assert not m.stance_lost


def test_lift_off_without_return_is_not_a_hop() -> None:
    kw = standing_fields(100)
    kw["foot_force_z"][20:25, 0] = 0.0
    kw["foot_force_z"][90:, 0] = 0.0  # leaves and never comes back
    m = score_trial(build(kw))
    assert (m.hop_count, m.stance_lost) == (1, True)


def test_landing_after_an_unloaded_start_is_not_a_hop() -> None:
    kw = standing_fields(100)
    kw["foot_force_z"][:5, 0] = 0.0
    m = score_trial(build(kw))
    assert (m.hop_count, m.tier) == (0, Tier.PERFECT)


def test_hops_outside_the_window_are_ignored() -> None:
    kw = standing_fields(100, window=(30, 100))
    kw["foot_force_z"][10:15, 0] = 0.0
    kw["foot_force_z"][28:32, 0] = 0.0  # leaves before the window, returns inside: not a hop
    assert M.hop_count(build(kw)) == 0


@pytest.mark.parametrize(
    ("window", "ticks", "want"),
    [
        ((0, 100), [0, 5, 9, 90, 95, 99], False),  # all in the 0.2 s trims
        ((0, 100), [50], True),
        ((0, 100), [10], True),  # first untrimmed tick
        ((0, 100), [89], True),  # last untrimmed tick
        ((20, 100), [25], False),
        ((20, 100), [30], True),
        ((20, 100), [5], False),  # before the window
        ((0, 15), [7], False),  # a window under 0.4 s has no touchdown check
    ],
)
def test_touchdown_trims_window_ends(window: tuple[int, int], ticks: list[int], want: bool) -> None:
    kw = standing_fields(100, window=window)
    kw["foot_force_z"][ticks, 1] = 0.5 * MASS * G
    m = score_trial(build(kw))
    assert m.touchdown is want
    assert m.tier is (Tier.MARGINAL if want else Tier.PERFECT)
    assert not m.hop


# ---------------------------------------------------------------------------------------------- falls


def test_base_height_fall_and_time_to_fall() -> None:
    kw = standing_fields(100, window=(20, 100))
    kw["base_pos"][60:, 2] = 0.3  # < 0.5 × 0.75
    kw["foot_force_z"][30:35, 0] = 0.0  # a hop before the fall: the fall wins
    m = score_trial(build(kw))
    assert (m.tier, m.fall, m.hop) == (Tier.FAILURE, True, True)
    assert m.ttf_s == pytest.approx(40 * DT)
    assert m.fall_time_s == pytest.approx(60 * DT)


def test_half_height_exactly_is_not_a_fall() -> None:
    kw = standing_fields(50)
    kw["base_pos"][:, 2] = 0.5 * NOMINAL_BASE_HEIGHT
    m = score_trial(build(kw))
    assert (m.tier, m.ttf_s) == (Tier.PERFECT, None)


@pytest.mark.parametrize(("tilt", "fell"), [(1.1, True), (-1.05, True), (0.9, False)])
def test_tilt_fall(tilt: float, fell: bool) -> None:
    kw = standing_fields(100, window=(20, 100))
    kw["base_quat"][70:] = roll_quat(tilt)
    m = score_trial(build(kw))
    assert m.fall is fell
    assert m.ttf_s == (pytest.approx(50 * DT) if fell else None)
    np.testing.assert_allclose(M.base_tilt(build(kw))[70:], abs(tilt), atol=1e-12)


def _deep_squat_fields(ref_pelvis: float, n_ticks: int = 100) -> dict[str, Any]:
    """A clip whose reference squats from the nominal stand down to ``ref_pelvis`` (m) between ticks 10 and
    30 and holds it; window (20, T)."""
    kw = standing_fields(n_ticks, window=(20, n_ticks))
    t = np.arange(n_ticks)
    depth = np.clip((t - 10) / 20.0, 0.0, 1.0)  # down from tick 10 to 30, then held
    ref_z = NOMINAL_BASE_HEIGHT + depth * (ref_pelvis - NOMINAL_BASE_HEIGHT)
    kw["ref_keypoint_pos"][:, :, 2] += (ref_z - NOMINAL_BASE_HEIGHT)[:, None]
    kw["base_pos"][:, 2] = ref_z
    kw["keypoint_pos"] = kw["ref_keypoint_pos"].copy()
    return kw


def test_a_well_tracked_deep_squat_is_not_a_fall() -> None:
    """The fall rule is relative to the reference: a tracker 2 cm below a 0.36 m squat is fine, though it
    is below half the nominal standing height (the fixed-threshold rule would call it a fall)."""
    kw = _deep_squat_fields(0.36)
    kw["base_pos"][30:, 2] -= 0.02
    kw["keypoint_pos"][30:, :, 2] -= 0.02
    trial = build(kw)
    assert float(trial.base_pos[50, 2]) < 0.5 * NOMINAL_BASE_HEIGHT  # the old rule's "fallen"
    m = score_trial(trial)
    assert (m.tier, m.fall, m.ttf_s) == (Tier.PERFECT, False, None)
    np.testing.assert_allclose(M.reference_pelvis_height(trial)[50], 0.36)


def test_a_collapsing_deep_squat_is_a_fall() -> None:
    """Collapse from a 0.40 m squat: fallen at the first tick below half the reference (0.20 m)."""
    kw = _deep_squat_fields(0.40)
    kw["base_pos"][60:, 2] = np.linspace(0.40, 0.10, 40)
    m = score_trial(build(kw))
    first = 60 + int(np.flatnonzero(np.linspace(0.40, 0.10, 40) < 0.20)[0])
    assert (m.tier, m.fall) == (Tier.FAILURE, True)
    assert m.fall_time_s == pytest.approx(first * DT)
    assert m.ttf_s == pytest.approx((first - 20) * DT)


def test_fall_threshold_follows_the_reference_frame_by_frame() -> None:
    """The same true height is fallen against a standing reference and not against a squatting one."""
    stand = standing_fields(40)
    stand["base_pos"][:, 2] = 0.3
    squat = _deep_squat_fields(0.45, 40)
    squat["base_pos"][:, 2] = 0.3
    assert M.fall_mask(build(stand)).all()
    mask = M.fall_mask(build(squat))
    ref = M.reference_pelvis_height(build(squat))
    np.testing.assert_array_equal(mask, 0.5 * ref > 0.3)
    assert mask[0] and not mask[-1]


def test_fall_after_the_window_does_not_count_but_before_does() -> None:
    kw = standing_fields(100, window=(20, 80))
    kw["base_pos"][85:, 2] = 0.1
    assert score_trial(build(kw)).tier is Tier.PERFECT
    kw["base_pos"][10:, 2] = 0.1  # down before the window and still down at its start
    m = score_trial(build(kw))
    assert (m.tier, m.ttf_s) == (Tier.FAILURE, 0.0)


# ---------------------------------------------------------------------------------------------- tracking


def test_constant_keypoint_offset() -> None:
    kw = standing_fields(40)
    kw["keypoint_pos"] += [0.03, 0.04, 0.0]  # 50 mm at every keypoint
    e_pos, e_vel, e_acc = M.keypoint_errors(build(kw))
    assert e_pos == pytest.approx(50.0)
    assert e_vel == pytest.approx(0.0, abs=1e-9)
    assert e_acc == pytest.approx(0.0, abs=1e-9)


def test_ramp_keypoint_error() -> None:
    kw = standing_fields(60, window=(10, 50))
    t = np.arange(60)
    kw["keypoint_pos"][..., 0] += 0.001 * t[:, None]  # error grows 1 mm per frame
    e_pos, e_vel, e_acc = M.keypoint_errors(build(kw))
    assert e_pos == pytest.approx(np.arange(10, 50).mean())
    assert e_vel == pytest.approx(1.0)
    assert e_acc == pytest.approx(0.0, abs=1e-9)
    kw["keypoint_pos"][..., 1] += 0.0005 * t[:, None] ** 2  # second difference 1 mm/frame²
    assert M.keypoint_errors(build(kw))[2] == pytest.approx(1.0)


@pytest.mark.parametrize(("offset", "tier"), [(0.4, Tier.PERFECT), (0.5, Tier.PERFECT), (0.6, Tier.MARGINAL)])
def test_keypoint_gate(offset: float, tier: Tier) -> None:
    kw = standing_fields(30)
    kw["keypoint_pos"][..., 2] += offset
    m = score_trial(build(kw))
    assert m.tier is tier
    assert m.track_fail is (offset > 0.5)
    assert not (m.hop or m.touchdown)


# ---------------------------------------------------------------------------------------------- slip, jerk


@pytest.mark.parametrize("yaw", [0.0, 2.5])
def test_support_slip(yaw: float) -> None:
    kw = standing_fields(100, yaw=yaw)
    t = np.arange(100) * DT
    speed = np.full(100, 0.05)  # 50 mm/s along the heading
    speed[40:50] = 1.0  # fast, but the foot is off the ground then
    kw["foot_force_z"][41:50, 0] = 0.0
    travel = np.concatenate([[0.0], np.cumsum(speed[:-1] * DT)])
    kw["foot_pos"][:, 0, :2] += heading_to_world(np.stack([travel, np.zeros(100)], axis=1), yaw)
    assert M.support_slip(build(kw)) == pytest.approx(50.0)
    assert t.size == 100


def test_slip_is_nan_without_contact() -> None:
    kw = standing_fields(20)
    kw["foot_force_z"][:, 0] = 0.0
    assert math.isnan(M.support_slip(build(kw)))


def test_jerk_is_rms_second_difference_not_divided_by_dt() -> None:
    kw = standing_fields(30)
    kw["qvel"][:, 6:] = 0.01 * np.arange(30)[:, None] ** 2  # second difference 0.02 per frame²
    kw["qvel"][:, :6] = np.random.default_rng(0).normal(size=(30, 6))  # base velocity: not counted
    assert M.joint_jerk(build(kw)) == pytest.approx(0.02)
    kw["qvel"][:, 6:] = 0.3 * np.arange(30)[:, None]  # constant joint acceleration: no jerk
    assert M.joint_jerk(build(kw)) == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------------------------- tiers


def reference_hops(contact: np.ndarray) -> int:
    """Independent oracle: runs of no-contact with contact on both sides."""
    s = "".join("1" if c else "0" for c in contact)
    return len(re.findall(r"(?<=1)0+(?=1)", s))


@settings(max_examples=60, deadline=None)
@given(
    stance=st.lists(st.booleans(), min_size=40, max_size=40),
    swing=st.lists(st.booleans(), min_size=40, max_size=40),
    fall_tick=st.none() | st.integers(0, 39),
    kp_offset=st.sampled_from([0.0, 0.6]),
    start=st.integers(0, 10),
)
def test_exactly_one_tier(
    stance: list[bool], swing: list[bool], fall_tick: int | None, kp_offset: float, start: int
) -> None:
    kw = standing_fields(40, window=(start, 40))
    kw["foot_force_z"][:, 0] = np.where(stance, MASS * G, 0.0)
    kw["foot_force_z"][:, 1] = np.where(swing, MASS * G, 0.0)
    if fall_tick is not None:
        kw["base_pos"][fall_tick:, 2] = 0.1
    kw["keypoint_pos"][..., 0] += kp_offset
    m = score_trial(build(kw))
    tiers = [m.tier is t for t in Tier]
    assert sum(tiers) == 1
    fell = fall_tick is not None  # a fall before the window is still down inside it
    assert m.hop_count == reference_hops(np.array(stance[start:]))
    touched = any(swing[start + 10 : 40 - 10])
    assert m.touchdown is touched
    if fell:
        assert m.tier is Tier.FAILURE
        assert m.ttf_s == pytest.approx(max(fall_tick - start, 0) * DT)
    elif m.hop_count or touched or kp_offset > 0.5:
        assert m.tier is Tier.MARGINAL
    else:
        assert m.tier is Tier.PERFECT
    agg = aggregate([m])
    assert agg["perfect"] + agg["marginal"] + agg["failure"] == pytest.approx(100.0)


# ---------------------------------------------------------------------------------------------- aggregate


def metrics_of(clip: str, seed: int, tier: Tier, **kw: object) -> TrialMetrics:
    base = score_trial(standing_trial(50))
    fields = {"clip_id": clip, "seed": seed, "tier": tier, **kw}
    if tier is Tier.FAILURE:
        fields.setdefault("fall", True)
        fields.setdefault("ttf_s", 0.4)
        fields.setdefault("fall_time_s", 0.4)
    return dataclasses.replace(base, **fields)


def test_aggregate_rates_and_means_over_clips() -> None:
    trials = [
        metrics_of("a", 0, Tier.PERFECT, mos_ml=0.02),
        metrics_of("a", 1, Tier.FAILURE, mos_ml=-0.02),
        metrics_of("b", 0, Tier.MARGINAL, hop=True, touchdown=True, hop_count=3, mos_ml=-0.1),
        metrics_of("c", 0, Tier.MARGINAL, track_fail=True, slip_mm_s=math.nan),
    ]
    agg = aggregate(trials)
    assert list(agg) == list(M.AGGREGATE_KEYS)
    assert (agg["n_trials"], agg["n_clips"]) == (4, 3)
    # clip a: 50 % perfect / 50 % failure; b, c marginal
    assert agg["perfect"] == pytest.approx(100 * 0.5 / 3)
    assert agg["failure"] == pytest.approx(100 * 0.5 / 3)
    assert agg["marginal"] == pytest.approx(100 * 2 / 3)
    assert agg["perfect"] + agg["marginal"] + agg["failure"] == pytest.approx(100.0)
    assert agg["hop_rate"] == agg["touchdown_rate"] == agg["hop_and_touchdown_rate"] == pytest.approx(100 / 3)
    assert agg["drift_rate"] == pytest.approx(100 / 3)
    assert agg["marginal"] == pytest.approx(
        agg["hop_rate"] + agg["touchdown_rate"] - agg["hop_and_touchdown_rate"] + agg["drift_rate"]
    )
    assert agg["track_fail"] == pytest.approx(100 / 3)
    assert agg["mos_ml"] == pytest.approx((0.0 - 0.1 + trials[3].mos_ml) / 3)
    assert agg["hop_count"] == pytest.approx(1.0)
    assert not math.isnan(agg["slip_mm_s"])  # a NaN is left out, not propagated
    window = trials[0].window_s
    assert agg["ttf_window_s"] == pytest.approx(((window + 0.4) / 2 + window + window) / 3)
    # one name, one quantity: the aggregate of a name is the mean of the trials' values of that name
    assert agg["ttf_episode_s"] == pytest.approx(((trials[0].episode_s + 0.4) / 2 + 2 * trials[0].episode_s) / 3)
    assert trials[1].ttf_window_s == 0.4 and trials[0].ttf_window_s == window
    assert agg["ttf_fail_s"] == pytest.approx(0.4)


def test_aggregate_refuses_mixed_policies_and_empty() -> None:
    a = metrics_of("a", 0, Tier.PERFECT)
    with pytest.raises(ValueError, match="policies"):
        aggregate([a, dataclasses.replace(a, policy="other")])
    with pytest.raises(ValueError, match="no trials"):
        aggregate([])
    assert math.isnan(aggregate([a])["ttf_fail_s"])


def test_to_dict_is_plain_json_and_rebuilds_the_metrics() -> None:
    import json

    m = score_trial(standing_trial(30))
    d = m.to_dict()
    assert d["tier"] == "perfect"
    back = json.loads(json.dumps(d))  # only JSON types: no numpy scalars, no enums
    assert all(isinstance(v, (str, int, float, bool)) or v is None for v in back.values())
    assert back["ttf_episode_s"] == m.episode_s and back["ttf_window_s"] == m.window_s  # no fall: censored
    rebuilt = TrialMetrics.from_dict(back)
    assert json.dumps(rebuilt.to_dict(), sort_keys=True) == json.dumps(d, sort_keys=True)  # NaN == NaN here
    assert rebuilt.tier is m.tier and rebuilt.clip_id == m.clip_id


def test_vectorized_signed_distance_matches_feet() -> None:
    from ddc.robot import feet

    rng = np.random.default_rng(2)
    n = 200
    yaw = rng.uniform(-np.pi, np.pi, n)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((n, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    polys = np.stack([feet.support_polygon_world(rng.normal(0, 0.1, 3), r)[:, :2] for r in R])
    pts = rng.normal(0, 0.12, (n, 2))
    want = np.array([feet.signed_distance_to_polygon(p, q) for p, q in zip(pts, polys)])
    np.testing.assert_allclose(M.signed_distance_2d(pts, polys), want, atol=1e-12)
    # clockwise (foot upside down) gives the same answer
    np.testing.assert_allclose(M.signed_distance_2d(pts, polys[:, ::-1]), want, atol=1e-12)
    assert M.signed_distance_2d(pts[:1], np.zeros((1, 4, 2)))[0] == -np.inf


def test_margins_stay_geometric_for_a_foot_rolled_onto_its_side() -> None:
    """A fallen robot's stance foot lies on its edge: its floor projection is a sliver whose extended
    edges meet the axes far away. Margins must stay of the size of the scene, not of that far point."""
    from tests.support.synthetic import build, roll_quat, standing_fields

    kw = standing_fields(20)
    kw["foot_quat"][:, 0] = roll_quat(np.pi / 2 - 1e-3)  # stance (left) foot on its side
    kw["com_pos"][:, :2] += [0.3, 0.2]
    kw["com_vel"][:, :2] = [1.0, -2.0]
    trial = build(kw)
    mos_ml, mos_ap = M.margin_of_stability(trial)
    mc_ml, mc_ap = M.com_margin(trial)
    for value in (mos_ml, mos_ap, mc_ml, mc_ap):
        assert -3.0 < value < 0.0
