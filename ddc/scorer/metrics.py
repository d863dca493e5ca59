"""The benchmark's metric suite: outcome tiers and continuous balance / tracking diagnostics of a trial.

Pure functions on a recorded `Trial` (numpy only: no Zenoh, no MuJoCo, no pinocchio). Definitions follow
the paper's "Metric Suite" and "Metric Suite: Full Definitions" sections and docs/metrics.md
(§3–§6); where the paper leaves a choice open, the choice is stated in the function's docstring and
in `MetricCfg`.

Every quantity is read from the robot's *true* state (true whole-body CoM, true contact forces), over the
single-support window ``trial.ss_window`` unless said otherwise.

Conventions used throughout:

- **Support boundary**: the stance foot's support polygon (`ddc.robot.feet.SUPPORT_POLYGON_FOOT`, the
  ground contact points of its four contact spheres) placed in the world by the stance ankle-roll pose at
  each tick and projected to the floor (xy).
- **Heading frame** of the stance foot: origin at its sole centre, x = the foot's forward axis projected
  to the floor (fore–aft, AP), y = its left axis (mediolateral, ML), z up.
- **Per-axis margins** of a point p: ML = min over the two lateral (left/right) edges of the distance
  from p to the edge's line measured along y; AP = min over the toe and heel edges of the distance
  measured along x. Positive inside, negative outside on that axis. The full 2-D signed distance to the
  polygon (`feet.signed_distance_to_polygon`) is reported too (``mos_2d``, ``mc_2d``).
"""

from __future__ import annotations

import enum
import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from ddc.robot.g1 import GRAVITY
from ddc.robot.rotations import quat_wxyz_to_matrix
from ddc.robot.support import signed_distance_2d
from ddc.scorer.support import (  # the support-polygon geometry
    _heading_sides,
    _to_heading,
    axis_margins,
    stance_heading,
    stance_sole_center,
    support_polygons_3d,
    support_polygons_xy,
)
from ddc.scorer.trial import Trial

__all__ = [
    "AGGREGATE_KEYS",
    "DEFAULT_CFG",
    "DERIVED_KEYS",
    "FALL_RULE",
    "MetricCfg",
    "Tier",
    "TrialMetrics",
    "aggregate",
    "axis_margins",
    "base_tilt",
    "capture_point",
    "classify",
    "com_margin",
    "contact_threshold",
    "fall_mask",
    "fallen",
    "first_fall_tick",
    "foot_contact",
    "hop_count",
    "joint_jerk",
    "keypoint_errors",
    "margin_of_stability",
    "mean_keypoint_error",
    "reference_pelvis_height",
    "score_trial",
    "signed_distance_2d",
    "stance_heading",
    "stance_lost",
    "stance_sole_center",
    "support_polygons_3d",
    "support_polygons_xy",
    "support_slip",
    "tilt_of",
    "time_to_boundary",
    "time_to_boundary_series",
    "time_to_fall",
    "touchdown",
    "xcom_out_time",
]

Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


# --------------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class MetricCfg:
    """The constants of the evaluation, fixed for every method (paper, "Thresholds and windows")."""

    gravity: float = GRAVITY
    """Gravitational acceleration g, m/s² (contact threshold and ω₀ = √(g/h))."""
    contact_force_fraction: float = 0.05
    """A foot is in contact when its vertical ground-reaction force exceeds this fraction of m·g."""
    fall_height_fraction: float = 0.5
    """A fall: the base (pelvis) height drops below this fraction of the *reference* pelvis height at the
    same frame (see `fall_mask`; the paper's wording is "of its nominal standing value")."""
    fall_tilt_rad: float = 1.0
    """A fall: the base tilt (angle between the pelvis z axis and the world vertical) exceeds this, rad."""
    touchdown_trim_s: float = 0.2
    """The swing-foot touchdown check ignores this much time at each end of the single-support window, s
    (a foot lifted slightly late or set down slightly early at the window edges is not a touchdown)."""
    keypoint_gate_m: float = 0.5
    """HuB's gate on the mean 12-keypoint position error over the window, m: Perfect needs ≤ gate;
    TrackFail is > gate."""
    ttb_cap_s: float = 10.0
    """Time-to-boundary values are clipped to [0, cap] before averaging (a point at rest or moving away
    from a side never reaches it: its time is infinite), s."""
    min_com_height_m: float = 0.1
    """Floor on the CoM height h above the stance sole used in ω₀ = √(g/h), m; only binds once the robot
    has collapsed onto its foot, where the pendulum model is meaningless anyway."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"MetricCfg.{f.name}: expected a positive finite value, got {value}")
        if self.contact_force_fraction >= 1.0:
            raise ValueError("MetricCfg.contact_force_fraction: must be < 1 (a fraction of body weight)")
        if self.fall_height_fraction >= 1.0:
            raise ValueError(
                "MetricCfg.fall_height_fraction: must be < 1 (a fraction of the standing height)"
            )


DEFAULT_CFG = MetricCfg()
"""The paper's constants."""


class Tier(enum.StrEnum):
    """Outcome tier of a trial; exactly one per trial."""

    PERFECT = "perfect"
    MARGINAL = "marginal"
    FAILURE = "failure"


# --------------------------------------------------------------------------------------------------
# Contact, falls, tiers
# --------------------------------------------------------------------------------------------------


def contact_threshold(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> float:
    """Vertical-force threshold of contact, 0.05·m·g, N."""
    return cfg.contact_force_fraction * trial.mass * cfg.gravity


def foot_contact(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> BoolArray:
    """(T, 2) contact of the (left, right) foot: "a foot counts as in contact when its vertical
    ground-reaction force exceeds 0.05 mg" (strictly greater)."""
    return trial.foot_force_z > contact_threshold(trial, cfg)


def tilt_of(base_quat: npt.ArrayLike) -> Array:
    """(...,) tilt of (..., 4) pelvis orientations (w, x, y, z): the angle between the pelvis z axis and
    the world vertical, rad."""
    R = quat_wxyz_to_matrix(np.asarray(base_quat, dtype=np.float64))
    return np.arccos(np.clip(R[..., 2, 2], -1.0, 1.0))


def base_tilt(trial: Trial) -> Array:
    """(T,) base tilt: the angle between the pelvis z axis and the world vertical, rad."""
    return tilt_of(trial.base_quat)


FALL_RULE = "reference-pelvis"
"""Which height the fall rule compares the base with (part of the scorer's config hash, so results
under another rule never mix with these)."""
PELVIS_KEYPOINT = 0
"""Index of the pelvis (root) origin among the 12 keypoints (`g1.KEYPOINT_BODIES`)."""


def reference_pelvis_height(trial: Trial) -> Array:
    """(T,) pelvis height of the reference clip at each tick (its pelvis keypoint's z), m."""
    return np.asarray(trial.ref_keypoint_pos[:, PELVIS_KEYPOINT, 2])


def fall_mask(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> BoolArray:
    """(T,) fallen at a tick, on the true state against the clip.

    Paper ("Thresholds and windows"): "a trial is scored as a fall when the base height drops below half
    its nominal standing value or the base tilt exceeds 1 rad". Here the height reference is the clip's
    own pelvis height *at that frame*: fallen when the true base (pelvis) height is below
    ``fall_height_fraction`` (½) × the reference pelvis height, or the base tilt exceeds
    ``fall_tilt_rad`` (1 rad). For a standing clip the two readings agree (the reference pelvis is at
    the nominal stand height, ≈ 0.76 m); a fixed threshold of half the standing height (0.379 m) would
    instead call a well-tracked deep squat (pelvis ≈ 0.40 m, the deep bin starts at 0.38 m) a fall,
    whereas against the reference that squat falls only below ≈ 0.20 m — the robot has collapsed
    (docs/metrics.md §4). Base height = pelvis z in the world, floor at z = 0.
    """
    return fallen(trial.base_pos[:, 2], trial.base_quat, reference_pelvis_height(trial), cfg)


def fallen(base_height: npt.ArrayLike, base_quat: npt.ArrayLike, ref_pelvis_height: npt.ArrayLike,
           cfg: MetricCfg = DEFAULT_CFG) -> BoolArray:
    """(...,) the fall rule of `fall_mask` on arrays: the pelvis below ``fall_height_fraction`` × the
    reference pelvis height, or tilted more than ``fall_tilt_rad`` (what a live view or the demo checks
    tick by tick, before a whole trial exists)."""
    low = np.asarray(base_height, dtype=np.float64) < cfg.fall_height_fraction * np.asarray(ref_pelvis_height)
    return np.asarray(low | (tilt_of(base_quat) > cfg.fall_tilt_rad))


def first_fall_tick(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> int | None:
    """First tick of the single-support window at which the robot is fallen, or None.

    A fall that began before the window (in the preceding double support) is still fallen at the window
    start, so it is found at ``start``. A fall after the window end does not count (tiers are over the
    window).
    """
    start, end = trial.ss_window
    hits = np.flatnonzero(fall_mask(trial, cfg)[start:end])
    return int(start + hits[0]) if len(hits) else None


def time_to_fall(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> float | None:
    """Time-to-fall, s: from the window start to the first fallen tick, ``(tick − start)·dt``; None if no
    fall in the window."""
    tick = first_fall_tick(trial, cfg)
    return None if tick is None else (tick - trial.ss_window[0]) * trial.dt


def hop_count(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> int:
    """Number of hops of the stance foot in the window: "the stance foot briefly leaves and returns".

    A hop is one contact → no-contact → contact sequence of the stance foot within the window (counted
    at the return), so a foot that is not yet loaded at the window start and then lands is not a hop, and
    a foot that leaves and never returns within the window is *not* a hop (see `stance_lost`; such a
    robot either falls — Failure — or stands on the swing foot, which is a touchdown unless it happens in
    the trimmed window ends).
    """
    contact = foot_contact(trial, cfg)[trial.window, trial.stance]
    hops = 0
    seen_contact = False
    airborne = False
    for c in contact:
        if c:
            if airborne:
                hops += 1
            seen_contact, airborne = True, False
        elif seen_contact:
            airborne = True
    return hops


def stance_lost(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> bool:
    """True when the stance foot was in contact during the window but is out of contact at its last tick
    (a lift-off with no return; diagnostic only, it does not change the tier)."""
    contact = foot_contact(trial, cfg)[trial.window, trial.stance]
    return bool(contact.any() and not contact[-1])


def touchdown(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> bool:
    """True when the swing foot is in contact at any tick of the window trimmed by 0.2 s at each end
    ("touchdown-recovery: the swing foot lands"). A window shorter than twice the trim has no check."""
    start, end = trial.ss_window
    trim = round(cfg.touchdown_trim_s / trial.dt)
    lo, hi = start + trim, end - trim
    if lo >= hi:
        return False
    return bool(foot_contact(trial, cfg)[lo:hi, trial.swing].any())


def classify(*, fell: bool, hopped: bool, touched_down: bool, track_fail: bool) -> Tier:
    """The outcome tier from its ingredients (mutually exclusive, in this order of precedence).

    - **Failure**: a fall in the window ("the robot loses balance and goes down").
    - **Marginal**: no fall, but a hop or a touchdown ("stays upright only by breaking the clean
      single-leg constraint"); also a clean stance whose mean keypoint error exceeds the 0.5 m gate ("a
      held leg that drifts outside the 0.5 m gate scores Marginal, not Failure").
    - **Perfect**: no fall, no hop, no touchdown, mean keypoint error within the gate.
    """
    if fell:
        return Tier.FAILURE
    if hopped or touched_down or track_fail:
        return Tier.MARGINAL
    return Tier.PERFECT


# --------------------------------------------------------------------------------------------------
# Balance margins
# --------------------------------------------------------------------------------------------------


def capture_point(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> Array:
    """(T, 2) extrapolated CoM / capture point (Hof 2005) on the floor, m: ξ = c + ċ/ω₀, ω₀ = √(g/h).

    c, ċ are the true CoM position and velocity (xy); h is the CoM height above the stance sole centre
    *at each tick* (the instantaneous linear-inverted-pendulum length, floored at
    ``cfg.min_com_height_m``).
    """
    h = trial.com_pos[:, 2] - stance_sole_center(trial)[:, 2]
    omega0 = np.sqrt(cfg.gravity / np.maximum(h, cfg.min_com_height_m))
    return trial.com_pos[:, :2] + trial.com_vel[:, :2] / omega0[:, None]


def margin_of_stability(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> tuple[float, float]:
    """MoS (ML, AP), m: per-axis margin of the capture point ξ to the support boundary, minimum over the
    single-support window ("per-motion minimum over the window"; positive inside, less negative better).
    """
    m = axis_margins(capture_point(trial, cfg), trial)[trial.window]
    return float(np.nanmin(m[:, 0])), float(np.nanmin(m[:, 1]))


def com_margin(trial: Trial) -> tuple[float, float]:
    """m_c (ML, AP), m: per-axis margin of the actual (true) CoM's floor projection to the support
    boundary, minimum over the window."""
    m = axis_margins(trial.com_pos[:, :2], trial)[trial.window]
    return float(np.nanmin(m[:, 0])), float(np.nanmin(m[:, 1]))


def xcom_out_time(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> float:
    """xCoM-out, s: time the capture point spends strictly outside the support polygon (2-D point in
    polygon) over the window, ticks outside × dt."""
    w = trial.window
    d = signed_distance_2d(capture_point(trial, cfg)[w], support_polygons_xy(trial)[w])
    return float(np.count_nonzero(d < 0) * trial.dt)


def time_to_boundary_series(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> Array:
    """(T, 2) per-tick time-to-boundary (Hertel 2006) of the capture point ξ, (ML, AP), s.

    The time ξ would take to reach the support boundary moving at its instantaneous velocity, the
    boundary held at its current pose, per heading axis: along y towards the left or right edge (the
    one it moves toward), along x towards the toe or heel. ξ̇ is the finite-difference (central, one-sided
    at the trial ends) derivative of ξ, rotated into the foot's heading frame. A point already outside on
    that axis scores 0; a point at rest on that axis or moving away never reaches the side and scores the
    cap; all values are clipped to [0, ``cfg.ttb_cap_s``].

    ξ rather than the CoM because it is the quantity balance is about (and the one the paper's reward
    uses: xCoM time-to-boundary).
    """
    xi = capture_point(trial, cfg)
    to_left, to_right, to_toe, to_heel = _heading_sides(xi, trial)
    vel = np.gradient(xi, trial.dt, axis=0) if trial.n_ticks > 1 else np.zeros_like(xi)
    v = _to_heading(vel, stance_heading(trial))
    out = np.empty((trial.n_ticks, 2))
    for axis, (d_pos, d_neg) in enumerate(((to_left, to_right), (to_toe, to_heel))):
        speed = v[:, 1] if axis == 0 else v[:, 0]
        toward = np.where(speed > 0, d_pos, d_neg)  # distance to the side ξ moves toward
        with np.errstate(divide="ignore", invalid="ignore"):
            ttb = toward / np.abs(speed)
        ttb = np.where(speed == 0, cfg.ttb_cap_s, ttb)
        outside = np.fmin(d_pos, d_neg) < 0
        ttb = np.where(outside, 0.0, ttb)
        out[:, axis] = np.clip(np.nan_to_num(ttb, nan=0.0, posinf=cfg.ttb_cap_s), 0.0, cfg.ttb_cap_s)
    return out


def time_to_boundary(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> tuple[float, float]:
    """Time-to-boundary (ML, AP), s: the mean over the window of the per-tick capped values of
    `time_to_boundary_series` (mean rather than minimum: the minimum is 0 as soon as ξ touches the
    boundary once, which the MoS and xCoM-out already report)."""
    ttb = time_to_boundary_series(trial, cfg)[trial.window]
    return float(ttb[:, 0].mean()), float(ttb[:, 1].mean())


# --------------------------------------------------------------------------------------------------
# Tracking, contact quality, smoothness
# --------------------------------------------------------------------------------------------------


def mean_keypoint_error(trial: Trial) -> float:
    """Mean 12-keypoint position error over the window, m: mean over window ticks of the mean over the
    12 keypoints of the Euclidean distance to the reference (world frame). The quantity of HuB's
    0.5 m gate."""
    w = trial.window
    err = np.linalg.norm(trial.keypoint_pos[w] - trial.ref_keypoint_pos[w], axis=-1)
    return float(err.mean())


def keypoint_errors(trial: Trial) -> tuple[float, float, float]:
    """HuB tracking errors over the window: (E_pos mm, E_vel mm/frame, E_acc mm/frame²).

    E_pos: `mean_keypoint_error` in mm. E_vel: mean over keypoints and over the window's consecutive tick
    pairs of ‖Δp − Δp_ref‖ (first differences per frame, *not* per second). E_acc: likewise with second
    differences. Differences are taken inside the window only; a window too short for a difference gives
    NaN.
    """
    w = trial.window
    p, ref = trial.keypoint_pos[w], trial.ref_keypoint_pos[w]
    e_pos = 1000.0 * mean_keypoint_error(trial)
    e = []
    for order in (1, 2):
        if len(p) <= order:
            e.append(math.nan)
            continue
        d = np.diff(p, n=order, axis=0) - np.diff(ref, n=order, axis=0)
        e.append(1000.0 * float(np.linalg.norm(d, axis=-1).mean()))
    return e_pos, e[0], e[1]


def support_slip(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> float:
    """Support-foot slip, mm/s: mean horizontal speed of the stance foot's sole centre while in contact.

    Speed per tick pair (t, t+1) inside the window with the stance foot in contact at both ticks:
    ‖Δ(sole centre)_xy‖ / dt. NaN when there is no such pair.
    """
    start, end = trial.ss_window
    sole = stance_sole_center(trial)[start:end, :2]
    contact = foot_contact(trial, cfg)[start:end, trial.stance]
    both = contact[1:] & contact[:-1]
    if not both.any():
        return math.nan
    speed = np.linalg.norm(np.diff(sole, axis=0), axis=-1) / trial.dt
    return 1000.0 * float(speed[both].mean())


def joint_jerk(trial: Trial) -> float:
    """Jerk proxy: RMS over the window (all 29 joints × ticks) of the second difference of the true joint
    velocities qvel[6:], rad/s per frame², *not* divided by dt (the paper's smoothness probe). NaN for a
    window under 3 ticks."""
    qd = trial.qvel[trial.window, 6:]
    if len(qd) < 3:
        return math.nan
    d2 = np.diff(qd, n=2, axis=0)
    return float(np.sqrt(np.mean(d2 * d2)))


# --------------------------------------------------------------------------------------------------
# One trial
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class TrialMetrics:
    """Every metric of one trial. Lengths in m unless the name says mm; times in s."""

    clip_id: str
    """Motion clip id."""
    seed: int
    """Episode seed."""
    policy: str
    """Policy name."""
    support_side: str
    """Stance leg, 'left' or 'right'."""
    tier: Tier
    """Outcome tier (exactly one of perfect / marginal / failure)."""
    fall: bool
    """A fall happened in the single-support window."""
    hop: bool
    """Sub-mode: at least one stance-foot hop in the window (``hop_count > 0``)."""
    touchdown: bool
    """Sub-mode: the swing foot was in contact inside the trimmed window."""
    track_fail: bool
    """Mean keypoint error over the window > 0.5 m."""
    hop_count: int
    """Stance-foot hops (contact → no contact → contact) in the window."""
    stance_lost: bool
    """Stance foot out of contact at the window's last tick after having been in contact (diagnostic)."""
    ttf_s: float | None
    """Time-to-fall from the window start, s; None when no fall."""
    fall_time_s: float | None
    """Time of the first fallen tick from the episode start (tick 0), s; None when no fall in window."""
    window_s: float
    """Single-support window length, s."""
    episode_s: float
    """Episode length T·dt, s."""
    mos_ml: float
    """Capture-point margin, mediolateral, window minimum, m."""
    mos_ap: float
    """Capture-point margin, fore–aft, window minimum, m."""
    mc_ml: float
    """Actual-CoM margin, mediolateral, window minimum, m."""
    mc_ap: float
    """Actual-CoM margin, fore–aft, window minimum, m."""
    mos_2d: float
    """Capture-point 2-D signed distance to the support polygon, window minimum, m."""
    mc_2d: float
    """Actual-CoM 2-D signed distance to the support polygon, window minimum, m."""
    xcom_out_s: float
    """Time the capture point is outside the support polygon, s."""
    ttb_ml: float
    """Capture-point time-to-boundary, mediolateral, window mean of per-tick values capped at 10 s, s."""
    ttb_ap: float
    """Capture-point time-to-boundary, fore–aft, window mean of capped per-tick values, s."""
    e_pos_mm: float
    """Mean 12-keypoint position error, mm."""
    e_vel: float
    """Mean 12-keypoint velocity error, mm/frame."""
    e_acc: float
    """Mean 12-keypoint acceleration error, mm/frame²."""
    slip_mm_s: float
    """Support-foot slip: mean horizontal sole-centre speed in contact, mm/s (NaN: never in contact)."""
    jerk: float
    """RMS second difference of the joint velocities, rad/s per frame² (not divided by dt)."""

    @property
    def ttf_window_s(self) -> float:
        """Time survived in the single-support window, s: `ttf_s` for a fall, the window length otherwise
        (the mean over trials is `aggregate`'s ``ttf_window_s``)."""
        return self.window_s if self.ttf_s is None else self.ttf_s

    @property
    def ttf_episode_s(self) -> float:
        """Time survived from the episode start, s: `fall_time_s` for a fall, the episode length otherwise
        (the mean over trials is `aggregate`'s ``ttf_episode_s``, the report's TTF column)."""
        return self.episode_s if self.fall_time_s is None else self.fall_time_s

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-friendly dict (tier as its string, NaN left as float NaN), with the derived
        `DERIVED_KEYS` after ``fall_time_s``."""
        out: dict[str, Any] = {}
        for key, value in asdict(self).items():
            out[key] = value
            if key == "fall_time_s":
                out.update({k: getattr(self, k) for k in DERIVED_KEYS})
        out["tier"] = self.tier.value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrialMetrics:
        """Inverse of `to_dict` (the derived keys are recomputed, so they may be absent)."""
        values = {k: v for k, v in data.items() if k not in DERIVED_KEYS}
        values["tier"] = Tier(values["tier"])
        return cls(**values)


DERIVED_KEYS = ("ttf_window_s", "ttf_episode_s")
"""`TrialMetrics` values computed from its fields (in `TrialMetrics.to_dict`, the CSV and the JSON)."""


def score_trial(trial: Trial, cfg: MetricCfg = DEFAULT_CFG) -> TrialMetrics:
    """Every metric of one trial (see the module docstring and each metric's function)."""
    fall_tick = first_fall_tick(trial, cfg)
    hops = hop_count(trial, cfg)
    td = touchdown(trial, cfg)
    track_fail = mean_keypoint_error(trial) > cfg.keypoint_gate_m
    tier = classify(fell=fall_tick is not None, hopped=hops > 0, touched_down=td, track_fail=track_fail)
    mos_ml, mos_ap = margin_of_stability(trial, cfg)
    mc_ml, mc_ap = com_margin(trial)
    w = trial.window
    polys = support_polygons_xy(trial)[w]
    mos_2d = float(np.min(signed_distance_2d(capture_point(trial, cfg)[w], polys)))
    mc_2d = float(np.min(signed_distance_2d(trial.com_pos[w, :2], polys)))
    ttb_ml, ttb_ap = time_to_boundary(trial, cfg)
    e_pos, e_vel, e_acc = keypoint_errors(trial)
    return TrialMetrics(
        clip_id=trial.clip_id,
        seed=trial.seed,
        policy=trial.policy,
        support_side=trial.support_side,
        tier=tier,
        fall=fall_tick is not None,
        hop=hops > 0,
        touchdown=td,
        track_fail=bool(track_fail),
        hop_count=hops,
        stance_lost=stance_lost(trial, cfg),
        ttf_s=time_to_fall(trial, cfg),
        fall_time_s=None if fall_tick is None else fall_tick * trial.dt,
        window_s=trial.window_s,
        episode_s=trial.n_ticks * trial.dt,
        mos_ml=mos_ml,
        mos_ap=mos_ap,
        mc_ml=mc_ml,
        mc_ap=mc_ap,
        mos_2d=mos_2d,
        mc_2d=mc_2d,
        xcom_out_s=xcom_out_time(trial, cfg),
        ttb_ml=ttb_ml,
        ttb_ap=ttb_ap,
        e_pos_mm=e_pos,
        e_vel=e_vel,
        e_acc=e_acc,
        slip_mm_s=support_slip(trial, cfg),
        jerk=joint_jerk(trial),
    )


# --------------------------------------------------------------------------------------------------
# Aggregation over trials (one table row)
# --------------------------------------------------------------------------------------------------

_MEAN_KEYS = (
    "mos_ml",
    "mos_ap",
    "mc_ml",
    "mc_ap",
    "mos_2d",
    "mc_2d",
    "xcom_out_s",
    "ttb_ml",
    "ttb_ap",
    "e_pos_mm",
    "e_vel",
    "e_acc",
    "slip_mm_s",
    "jerk",
    "hop_count",
)
_RATE_KEYS = (
    "perfect",
    "marginal",
    "failure",
    "hop_rate",
    "touchdown_rate",
    "hop_and_touchdown_rate",
    "drift_rate",
    "track_fail",
)
AGGREGATE_KEYS: tuple[str, ...] = (
    "n_trials",
    "n_clips",
    *_RATE_KEYS,
    *_MEAN_KEYS,
    "ttf_window_s",
    "ttf_fail_s",
    "ttf_episode_s",
)
"""Keys of `aggregate`'s dict, in table order. Each name means one quantity everywhere: a trial's
``ttf_window_s`` / ``ttf_episode_s`` (CSV, JSON) average to the aggregate's of the same name."""


def _nanmean(values: Iterable[float]) -> float:
    arr = np.asarray(list(values), dtype=np.float64)
    arr = arr[~np.isnan(arr)]
    return float(arr.mean()) if len(arr) else math.nan


def _per_trial_values(m: TrialMetrics) -> dict[str, float]:
    marginal = m.tier is Tier.MARGINAL
    row: dict[str, float] = {
        "perfect": float(m.tier is Tier.PERFECT),
        "marginal": float(marginal),
        "failure": float(m.tier is Tier.FAILURE),
        "hop_rate": float(marginal and m.hop),
        "touchdown_rate": float(marginal and m.touchdown),
        "hop_and_touchdown_rate": float(marginal and m.hop and m.touchdown),
        "drift_rate": float(marginal and not m.hop and not m.touchdown),
        "track_fail": float(m.track_fail),
    }
    for key in _MEAN_KEYS:
        row[key] = float(getattr(m, key))
    # time survived in the window (censored at the window length) and in the episode
    row["ttf_window_s"] = m.ttf_window_s
    row["ttf_fail_s"] = math.nan if m.ttf_s is None else m.ttf_s
    row["ttf_episode_s"] = m.ttf_episode_s
    return row


def aggregate(metrics: Sequence[TrialMetrics]) -> dict[str, float | int]:
    """One table row from the trials of one policy: rates in %, continuous metrics as means over clips.

    Trials are grouped by ``clip_id``: each clip's K trials (K = 1 clean, K = 10 noisy seeds) are
    averaged first, then the clips are averaged, so every clip weighs the same ("averaged over the 90
    clips"). NaN values (e.g. slip of a foot never in contact) are left out of a mean.

    Keys (see `AGGREGATE_KEYS`):

    - ``perfect``, ``marginal``, ``failure``: tier rates, % (they add to 100).
    - ``hop_rate``, ``touchdown_rate``: % of trials that are Marginal *and* show the sub-mode;
      ``hop_and_touchdown_rate``: both; ``drift_rate``: Marginal by the keypoint gate alone (the paper's
      "static drift"). So marginal = hop + touchdown − both + drift.
    - ``track_fail``: % of trials with mean keypoint error > 0.5 m (TrackFail).
    - ``mos_ml``, ``mos_ap``, ``mc_ml``, ``mc_ap``, ``mos_2d``, ``mc_2d`` (m), ``xcom_out_s`` (s),
      ``ttb_ml``, ``ttb_ap`` (s), ``e_pos_mm`` (mm), ``e_vel`` (mm/frame), ``e_acc`` (mm/frame²),
      ``slip_mm_s`` (mm/s), ``jerk`` (rad/s per frame²), ``hop_count`` (hops per trial): means.
    - ``ttf_window_s``: mean time survived in the window, s — the time-to-fall for a Failure and the window
      length for a trial that does not fall (a right-censored mean; defined for every policy, larger
      is better, and it cannot reward falling late over not falling).
      ``ttf_fail_s``: mean time-to-fall over the failed trials only (NaN without failures).
      ``ttf_episode_s``: the same censored mean measured from the episode start (fall time from tick 0,
      episode length for non-falls), the convention the paper's TTF column appears to use (its DDC
      entry, 5.0 s, exceeds the ≈3.3 s window).
    - ``n_trials``, ``n_clips``: counts.

    Raises:
        ValueError: no trials, or trials of more than one policy.
    """
    if len(metrics) == 0:
        raise ValueError("aggregate: no trials")
    policies = {m.policy for m in metrics}
    if len(policies) > 1:
        raise ValueError(f"aggregate: trials of several policies {sorted(policies)}; aggregate one at a time")
    by_clip: dict[str, list[dict[str, float]]] = defaultdict(list)
    for m in metrics:
        by_clip[m.clip_id].append(_per_trial_values(m))
    keys = [k for k in AGGREGATE_KEYS if k not in ("n_trials", "n_clips")]
    per_clip = [{k: _nanmean(row[k] for row in rows) for k in keys} for rows in by_clip.values()]
    out: dict[str, float | int] = {"n_trials": len(metrics), "n_clips": len(by_clip)}
    for k in keys:
        value = _nanmean(c[k] for c in per_clip)
        out[k] = 100.0 * value if k in _RATE_KEYS else value
    return {k: out[k] for k in AGGREGATE_KEYS}
