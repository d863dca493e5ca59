"""The reward library (docs/training.md §3, paper Sec. "A Human-Science Reward Library" and Appendix "Training
Hyperparameters"): every term a pure numpy function on batched arrays (first axis: the K envs).

Terms, with the paper's weights as `RewardCfg` defaults (a weight of 0 switches a term off):

========================  ======  ================================================================
term                      weight  raw value (per env, per control step)
========================  ======  ================================================================
``mos``                   −20     soft capture-point margin: ``clip((m − d)/m, 0, cap)`` with d the
                                  signed distance of ξ to the support boundary and m the safety
                                  margin, 2 cm in single / 3 cm in double support
``ttb``                   −15     soft time-to-boundary: ``clip((τ − t_b)/τ, 0, 1)`` with t_b the time ξ
                                  needs to reach the boundary at its current velocity, τ = 0.3 s
                                  single / 0.2 s double support (ξ at rest: t_b = ∞, no penalty)
``stance_ankle_rate``     −0.3    Σ (Δa)² over the stance legs' ankle pitch/roll actions
``stance_knee_rate``      −0.1    Σ (Δa)² over the stance legs' knee actions (hip: no stance term)
``jerk``                  −0.1    Σ (a_t − 2a_{t−1} + a_{t−2})² over all joints
``contact_mismatch``      −2      Σ_feet |contact − reference support|
``support_slip``          −1      Σ over support feet in contact of the sole centre's horizontal speed
``undesired_contacts``    −0.1    number of bodies other than the feet touching anything
``body_pos_rel``          +2      exp(−ē/σ²), ē = mean over the 14 bodies of the squared position error
                                  in the root's heading frame (xy about the root, heights absolute)
``body_pos_global``       +1      exp(−e/σ²), e = squared world position error of the root
``body_ori_rel``          +1      exp(−ē/σ²), ē = mean squared rotation angle of the bodies relative to
                                  the root's heading frame
``body_ori_global``       +0.5    exp(−e/σ²), e = squared world rotation angle of the root
``body_lin_vel``          +1      exp(−ē/σ²), ē = mean squared world linear-velocity error of the bodies
``body_ang_vel``          +1      exp(−ē/σ²), ē = mean squared world angular-velocity error
``action_rate``           −1      Σ (a_t − a_{t−1})² over all joints
``dof_limits``            −10     Σ joint excursion (rad) beyond the soft limits (90 % of the range)
``alive``                 0       1 per step (not in the paper; off by default): see below
========================  ======  ================================================================

Choices the paper leaves open (stated here, in one place):

- **ξ** is the true whole-body CoM extrapolated by ``ċ/ω₀``, ``ω₀ = √(g/h)`` with h the CoM height
  above the support centre (`ddc.robot.support.capture_point`). Its velocity (for the TTB) is the
  finite difference over the control step, supplied by the environment (zero at an episode's start).
- **Support boundary**: the support polygon(s) of the feet the *reference* says support (single support:
  the stance foot's polygon; double: the convex hull of both), at the feet's true poses — the boundary the
  benchmark measures MoS against in its single-support window. Whether the robot's feet actually touch
  is what ``contact_mismatch`` scores.
- **Soft and normalised**: MoS and TTB penalties are hinge ramps normalised by their margin/threshold, so a
  capture point on the boundary costs 1 (the weight's scale) on either term; MoS keeps growing outside,
  up to ``mos_cap``. "Stance legs" are those of the reference's support feet (both in double support).
- **Tracking kernels** follow BeyondMimic / Holosoma's motion-tracking terms (σ = 0.3 m, 0.4 rad,
  1 m/s, π rad/s); "rel" compares body poses in each root's heading frame, "global" the root in the world.
- **Survival and rate units** (not in the paper, both off by default): every balance and regularization
  term is a penalty and the paper's table has no termination penalty, so for an actor that is not yet
  good (its per-step reward below 0) a shorter life has the higher return, and SAC learns to fall
  (docs/training.md §7). ``alive`` (a constant 1 per step) lets a run make living worth something.
  ``rate_units = "range"`` measures the three action-rate terms and the jerk in units of each joint's
  reach (`action_reach`: |limit − default| / ACTION_SCALE, the actor's bound b), so a full swing costs the
  same on every joint; in the paper's action units a wrist (b = 21.7) swinging through its range costs
  ~1,300 times what an ankle roll (b = 0.6) does, and an exploring actor's action rate drowns every
  other term.
- **Scaling**: like the IsaacLab / Holosoma reward manager, each weighted term is multiplied by the control
  period (``dt_scale``), so the paper's weights give per-step rewards whose discounted return fits the
  critic's [−20, 20] value support.

`compute` evaluates the enabled terms from a `RewardState`; it returns each term already weighted (what
goes into `ddc.trainer.vecenv.StepResult.terms`), and their sum is the reward.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ddc.robot import g1
from ddc.robot.support import HullEdges, capture_point, hull_edges, ray_exit_distance, signed_distance_hull

Array = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]

PAPER_TERMS: tuple[str, ...] = (
    "mos",
    "ttb",
    "stance_ankle_rate",
    "stance_knee_rate",
    "jerk",
    "contact_mismatch",
    "support_slip",
    "undesired_contacts",
    "body_pos_rel",
    "body_pos_global",
    "body_ori_rel",
    "body_ori_global",
    "body_lin_vel",
    "body_ang_vel",
    "action_rate",
    "dof_limits",
)
"""The paper's terms (its reward table), in the order `compute` returns them."""
EXTRA_TERMS: tuple[str, ...] = ("alive",)
"""Terms the paper does not have (weight 0 by default)."""
TERMS: tuple[str, ...] = PAPER_TERMS + EXTRA_TERMS
"""Every term of the library, in the order `compute` returns them."""
RATE_UNITS: tuple[str, ...] = ("action", "range")
"""Units of the action-rate and jerk terms: the actor's action (the paper), or each joint's reach."""
RATE_TERMS: frozenset[str] = frozenset({"stance_ankle_rate", "stance_knee_rate", "jerk", "action_rate"})
"""The terms `RewardCfg.rate_units` applies to."""

ANKLE_JOINTS: tuple[tuple[int, ...], tuple[int, ...]] = (
    (g1.JOINT_INDEX["left_ankle_pitch_joint"], g1.JOINT_INDEX["left_ankle_roll_joint"]),
    (g1.JOINT_INDEX["right_ankle_pitch_joint"], g1.JOINT_INDEX["right_ankle_roll_joint"]),
)
"""(left, right) ankle joints of the stance-ankle rate term."""
KNEE_JOINTS: tuple[tuple[int, ...], tuple[int, ...]] = (
    (g1.JOINT_INDEX["left_knee_joint"],),
    (g1.JOINT_INDEX["right_knee_joint"],),
)
"""(left, right) knee joints of the stance-knee rate term."""
ROOT = g1.CRITIC_BODIES.index(g1.ROOT_BODY)
"""Index of the root (pelvis) among the tracked bodies."""


@dataclass(frozen=True, kw_only=True)
class RewardCfg:
    """Weights (the paper's by default; 0 switches a term off) and the shape of each term."""

    mos: float = -20.0
    """Capture-point margin (Margin of Stability) penalty weight."""
    ttb: float = -15.0
    """Capture-point time-to-boundary penalty weight."""
    stance_ankle_rate: float = -0.3
    """Stance-leg ankle action-rate weight (the heaviest of the ankle → knee → hip hierarchy)."""
    stance_knee_rate: float = -0.1
    """Stance-leg knee action-rate weight (hip: no stance-specific term)."""
    jerk: float = -0.1
    """Action jerk (second difference of the action) weight."""
    contact_mismatch: float = -2.0
    """Support-contact mismatch weight (a foot's contact differs from the reference support phase)."""
    support_slip: float = -1.0
    """Support-foot slip weight."""
    undesired_contacts: float = -0.1
    """Undesired contacts weight (bodies other than the feet touching)."""
    body_pos_rel: float = 2.0
    """Tracking: body positions relative to the root."""
    body_pos_global: float = 1.0
    """Tracking: root position in the world."""
    body_ori_rel: float = 1.0
    """Tracking: body orientations relative to the root."""
    body_ori_global: float = 0.5
    """Tracking: root orientation in the world."""
    body_lin_vel: float = 1.0
    """Tracking: body linear velocities."""
    body_ang_vel: float = 1.0
    """Tracking: body angular velocities."""
    action_rate: float = -1.0
    """Regularization: L2 action rate over all joints."""
    dof_limits: float = -10.0
    """Regularization: joint excursion beyond the soft position limits."""
    alive: float = 0.0
    """Survival: a constant 1 per step of an episode (not in the paper; 0 = off). With the paper's
    all-penalty balance terms, falling early otherwise pays for an actor that is not yet good."""
    rate_units: str = "action"
    """Units of the action-rate and jerk terms: ``action`` (the paper: the actor's ``a``) or ``range``
    (``a`` divided per joint by its reach |limit − default| / ACTION_SCALE, so every joint's full swing
    costs the same)."""

    mos_margin_single: float = 0.02
    """Safety margin of the MoS term in single support (m)."""
    mos_margin_double: float = 0.03
    """Safety margin of the MoS term in double support (m)."""
    mos_cap: float = 3.0
    """Largest raw MoS penalty (in margins): ξ further outside costs no more."""
    ttb_threshold_single: float = 0.3
    """Reaction threshold of the TTB term in single support (s)."""
    ttb_threshold_double: float = 0.2
    """Reaction threshold of the TTB term in double support (s)."""
    sigma_body_pos_rel: float = 0.3
    """Kernel width of ``body_pos_rel`` (m)."""
    sigma_body_pos_global: float = 0.3
    """Kernel width of ``body_pos_global`` (m)."""
    sigma_body_ori_rel: float = 0.4
    """Kernel width of ``body_ori_rel`` (rad)."""
    sigma_body_ori_global: float = 0.4
    """Kernel width of ``body_ori_global`` (rad)."""
    sigma_body_lin_vel: float = 1.0
    """Kernel width of ``body_lin_vel`` (m/s)."""
    sigma_body_ang_vel: float = 3.14
    """Kernel width of ``body_ang_vel`` (rad/s)."""
    soft_dof_limit: float = 0.9
    """Fraction of each joint's range (about its centre) beyond which ``dof_limits`` penalizes."""
    gravity: float = 9.81
    """g for ω₀ = √(g/h) (m/s²)."""
    min_com_height: float = 0.1
    """Floor on the pendulum length h of the capture point (m)."""
    dt: float = 0.02
    """Control period (s): the time step of the finite differences and of ``dt_scale``."""
    dt_scale: bool = True
    """Multiply each weighted term by ``dt`` (IsaacLab / Holosoma convention)."""

    def __post_init__(self) -> None:
        positive = ("mos_margin_single", "mos_margin_double", "mos_cap", "ttb_threshold_single",
                    "ttb_threshold_double", "sigma_body_pos_rel", "sigma_body_pos_global", "sigma_body_ori_rel",
                    "sigma_body_ori_global", "sigma_body_lin_vel", "sigma_body_ang_vel", "gravity",
                    "min_com_height", "dt")
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"RewardCfg.{name} must be positive and finite, got {value}")
        for name in TERMS:
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"RewardCfg.{name}: weight must be finite")
        if self.rate_units not in RATE_UNITS:
            raise ValueError(f"RewardCfg.rate_units must be one of {list(RATE_UNITS)}, got {self.rate_units!r}")
        if not 0.0 < self.soft_dof_limit <= 1.0:
            raise ValueError(f"RewardCfg.soft_dof_limit must be in (0, 1], got {self.soft_dof_limit}")

    def weights(self) -> dict[str, float]:
        """Term → weight, for every term (0 where switched off)."""
        return {name: float(getattr(self, name)) for name in TERMS}

    def enabled(self) -> tuple[str, ...]:
        """The terms with a non-zero weight, in `TERMS` order."""
        return tuple(name for name in TERMS if getattr(self, name) != 0.0)

    def without(self, *terms: str) -> RewardCfg:
        """A copy with these terms switched off (weight 0)."""
        unknown = [t for t in terms if t not in TERMS]
        if unknown:
            raise ValueError(f"unknown reward terms {unknown}; terms are {list(TERMS)}")
        zeros: dict[str, Any] = dict.fromkeys(terms, 0.0)
        return dataclasses.replace(self, **zeros)


@dataclass(frozen=True, kw_only=True)
class RewardState:
    """Everything the terms read for K envs at the end of one control step (world frame, SI units)."""

    com_pos: Array
    """(K, 3) true whole-body CoM."""
    com_vel: Array
    """(K, 3) true whole-body CoM velocity."""
    xcom_vel: Array
    """(K, 2) velocity of the capture point ξ over the step (finite difference; 0 at an episode start)."""
    support: Array
    """(K, 2) reference support phase (left, right), 1 where that foot should support."""
    foot_pos: Array
    """(K, 2, 3) ankle-roll positions (left, right)."""
    foot_rot: Array
    """(K, 2, 3, 3) ankle-roll rotation matrices (foot → world)."""
    sole_vel: Array
    """(K, 2, 3) world velocities of the sole centres."""
    contact: BoolArray
    """(K, 2) a foot is in contact (vertical force above 0.05·m·g)."""
    undesired_contacts: Array
    """(K,) bodies other than the feet in contact."""
    action: Array
    """(K, 29) this step's action a_t."""
    prev_action: Array
    """(K, 29) a_{t−1} (0 at an episode's first step)."""
    prev_prev_action: Array
    """(K, 29) a_{t−2} (0 before the episode)."""
    joint_pos: Array
    """(K, 29) true joint positions."""
    joint_lower: Array
    """(29,) joint lower limits."""
    joint_upper: Array
    """(29,) joint upper limits."""
    body_pos: Array
    """(K, 14, 3) positions of `g1.CRITIC_BODIES`."""
    body_rot: Array
    """(K, 14, 3, 3) their rotation matrices."""
    body_lin_vel: Array
    """(K, 14, 3) their world linear velocities (at the body origins)."""
    body_ang_vel: Array
    """(K, 14, 3) their world angular velocities."""
    ref_body_pos: Array
    """(K, 14, 3) the reference's body positions at this step's frame."""
    ref_body_rot: Array
    """(K, 14, 3, 3) the reference's body rotations."""
    ref_body_lin_vel: Array
    """(K, 14, 3) the reference's body linear velocities."""
    ref_body_ang_vel: Array
    """(K, 14, 3) the reference's body angular velocities."""


# --------------------------------------------------------------------------------------------------
# Balance: the capture point against the support boundary


def support_weights(support: npt.ArrayLike) -> Array:
    """(K, 2) weights (left, right) of the support feet, summing to 1 (both feet when none is marked)."""
    s = np.asarray(support, dtype=np.float64)
    s = np.where(s.sum(-1, keepdims=True) > 0, s, 1.0)
    return np.asarray(s / s.sum(-1, keepdims=True))


def double_support(support: npt.ArrayLike) -> BoolArray:
    """(K,) both feet support (or none is marked: treated as double support)."""
    s = np.asarray(support) > 0.5
    return np.asarray(s[:, 0] == s[:, 1])


def support_boundary(foot_pos: npt.ArrayLike, foot_rot: npt.ArrayLike, support: npt.ArrayLike) -> HullEdges:
    """The support boundary of each env: the hull of the supporting feet's floor polygons.

    A single-support row lists its stance foot's four vertices twice (so every row has 8 points and the
    hull is built in one vectorized call)."""
    from ddc.robot.support import support_points

    pts = support_points(foot_pos, foot_rot)[..., :2]  # (K, 2, 4, 2)
    s = np.asarray(support) > 0.5
    left_only = s[:, 0] & ~s[:, 1]
    right_only = s[:, 1] & ~s[:, 0]
    first = np.where(right_only[:, None, None], pts[:, 1], pts[:, 0])
    second = np.where(left_only[:, None, None], pts[:, 0], pts[:, 1])
    return hull_edges(np.concatenate([first, second], axis=1))


def support_centre(foot_pos: npt.ArrayLike, foot_rot: npt.ArrayLike, support: npt.ArrayLike) -> Array:
    """(K, 3) the support centre: the support-weighted sole centres (`support_weights`)."""
    from ddc.robot.support import sole_centres

    soles = sole_centres(foot_pos, foot_rot)  # (K, 2, 3)
    return np.asarray(np.einsum("kf,kfi->ki", support_weights(support), soles))


def xcom(com_pos: npt.ArrayLike, com_vel: npt.ArrayLike, ground_z: npt.ArrayLike, cfg: RewardCfg) -> Array:
    """(K, 2) the capture point ξ of the true CoM over the support (see `support.capture_point`)."""
    return capture_point(com_pos, com_vel, ground_z, gravity=cfg.gravity, min_height=cfg.min_com_height)


def mos_penalty(xi: npt.ArrayLike, boundary: HullEdges, double: npt.ArrayLike, *, margin_single: float,
                margin_double: float, cap: float) -> Array:
    """(K,) soft MoS penalty: 0 while ξ is deeper than the margin inside the boundary, rising linearly to 1
    on the boundary and on outside it, up to ``cap``: ``clip((m − d)/m, 0, cap)``."""
    d = signed_distance_hull(xi, boundary)
    m = np.where(np.asarray(double, dtype=bool), margin_double, margin_single)
    return np.asarray(np.clip((m - d) / m, 0.0, cap))


def time_to_boundary(xi: npt.ArrayLike, xi_vel: npt.ArrayLike, boundary: HullEdges) -> Array:
    """(K,) time (s) ξ needs to reach the boundary moving at ``xi_vel``: 0 outside, +inf at rest."""
    v = np.asarray(xi_vel, dtype=np.float64)
    speed = np.hypot(v[:, 0], v[:, 1])
    moving = speed > 1e-9
    u = np.where(moving[:, None], v / np.where(moving, speed, 1.0)[:, None], 0.0)
    dist = ray_exit_distance(xi, u, boundary)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(moving, dist / np.where(moving, speed, 1.0), np.inf)
    return np.asarray(np.where(dist <= 0.0, 0.0, t))


def ttb_penalty(ttb: npt.ArrayLike, double: npt.ArrayLike, *, threshold_single: float,
                threshold_double: float) -> Array:
    """(K,) soft TTB penalty ``clip((τ − t_b)/τ, 0, 1)``: 0 with more than τ left to react, 1 at t_b = 0."""
    tau = np.where(np.asarray(double, dtype=bool), threshold_double, threshold_single)
    return np.asarray(np.clip((tau - np.asarray(ttb, dtype=np.float64)) / tau, 0.0, 1.0))


# --------------------------------------------------------------------------------------------------
# Smoothness and the ankle → knee → hip hierarchy


def stance_rate(action: npt.ArrayLike, prev_action: npt.ArrayLike, support: npt.ArrayLike,
                joints: tuple[tuple[int, ...], tuple[int, ...]]) -> Array:
    """(K,) Σ (Δa)² over ``joints`` (left, right) of the legs whose foot supports."""
    da2 = (np.asarray(action, dtype=np.float64) - np.asarray(prev_action, dtype=np.float64)) ** 2
    s = np.asarray(support) > 0.5
    left = da2[:, list(joints[0])].sum(-1)
    right = da2[:, list(joints[1])].sum(-1)
    return np.asarray(np.where(s[:, 0], left, 0.0) + np.where(s[:, 1], right, 0.0))


def action_jerk(action: npt.ArrayLike, prev_action: npt.ArrayLike, prev_prev_action: npt.ArrayLike) -> Array:
    """(K,) Σ (a_t − 2 a_{t−1} + a_{t−2})²: zero for an action changing at a constant rate."""
    d2 = (np.asarray(action, dtype=np.float64) - 2.0 * np.asarray(prev_action, dtype=np.float64)
          + np.asarray(prev_prev_action, dtype=np.float64))
    return np.asarray((d2 * d2).sum(-1))


def action_rate(action: npt.ArrayLike, prev_action: npt.ArrayLike) -> Array:
    """(K,) Σ (a_t − a_{t−1})² over all joints."""
    d = np.asarray(action, dtype=np.float64) - np.asarray(prev_action, dtype=np.float64)
    return np.asarray((d * d).sum(-1))


# --------------------------------------------------------------------------------------------------
# Contact


def contact_mismatch(contact: npt.ArrayLike, support: npt.ArrayLike) -> Array:
    """(K,) number of feet whose contact differs from the reference support phase (0, 1 or 2)."""
    c = np.asarray(contact, dtype=bool)
    s = np.asarray(support) > 0.5
    return np.asarray((c != s).sum(-1).astype(np.float64))


def support_slip(sole_vel: npt.ArrayLike, contact: npt.ArrayLike, support: npt.ArrayLike) -> Array:
    """(K,) Σ over feet that support and touch of the sole centre's horizontal speed (m/s)."""
    v = np.asarray(sole_vel, dtype=np.float64)
    speed = np.hypot(v[..., 0], v[..., 1])
    on = np.asarray(contact, dtype=bool) & (np.asarray(support) > 0.5)
    return np.asarray(np.where(on, speed, 0.0).sum(-1))


# --------------------------------------------------------------------------------------------------
# Tracking


def _heading(R: Array) -> Array:
    """(K, 3, 3) yaw-only rotation of rotation matrices (K, 3, 3)."""
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    H = np.zeros_like(R)
    H[:, 0, 0], H[:, 0, 1], H[:, 1, 0], H[:, 1, 1], H[:, 2, 2] = c, -s, s, c, 1.0
    return H


def _rotation_angle(A: Array, B: Array) -> Array:
    """Angle (rad) of ``Aᵀ B`` for stacks of rotation matrices (..., 3, 3)."""
    cos = (np.einsum("...ij,...ij->...", A, B) - 1.0) / 2.0
    return np.asarray(np.arccos(np.clip(cos, -1.0, 1.0)))


def _kernel(err: Array, sigma: float) -> Array:
    return np.asarray(np.exp(-err / (sigma * sigma)))


def body_pos_rel_error(body_pos: Array, body_rot: Array, ref_pos: Array, ref_rot: Array) -> Array:
    """(K,) mean over bodies of the squared position error in each root's heading frame: positions taken
    about the root's floor point (xy) and rotated by the root's heading, heights kept absolute."""
    def local(pos: Array, rot: Array) -> Array:
        H = _heading(rot[:, ROOT])
        origin = pos[:, ROOT].copy()
        origin[:, 2] = 0.0
        return np.asarray(np.einsum("kji,kbj->kbi", H, pos - origin[:, None]))

    d = local(body_pos, body_rot) - local(ref_pos, ref_rot)
    return np.asarray((d * d).sum(-1).mean(-1))


def body_ori_rel_error(body_rot: Array, ref_rot: Array) -> Array:
    """(K,) mean over bodies of the squared angle between the bodies' orientations in their roots' heading
    frames."""
    def local(rot: Array) -> Array:
        H = _heading(rot[:, ROOT])
        return np.asarray(np.einsum("kji,kbjl->kbil", H, rot))

    return np.asarray((_rotation_angle(local(body_rot), local(ref_rot)) ** 2).mean(-1))


def root_pos_error(body_pos: Array, ref_pos: Array) -> Array:
    """(K,) squared world position error of the root."""
    d = body_pos[:, ROOT] - ref_pos[:, ROOT]
    return np.asarray((d * d).sum(-1))


def root_ori_error(body_rot: Array, ref_rot: Array) -> Array:
    """(K,) squared world rotation angle between the root and the reference root."""
    return np.asarray(_rotation_angle(body_rot[:, ROOT], ref_rot[:, ROOT]) ** 2)


def mean_sq_error(value: Array, ref: Array) -> Array:
    """(K,) mean over bodies of the squared norm of (value − ref), arrays (K, B, 3)."""
    d = value - ref
    return np.asarray((d * d).sum(-1).mean(-1))


# --------------------------------------------------------------------------------------------------
# Regularization


def dof_limit_excess(joint_pos: npt.ArrayLike, lower: npt.ArrayLike, upper: npt.ArrayLike,
                     soft: float) -> Array:
    """(K,) Σ over joints of the excursion (rad) beyond the soft limits: the range shrunk about its centre
    to the fraction ``soft``."""
    q = np.asarray(joint_pos, dtype=np.float64)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0 * soft
    return np.asarray((np.maximum(q - (mid + half), 0.0) + np.maximum((mid - half) - q, 0.0)).sum(-1))


def action_reach(lower: npt.ArrayLike, upper: npt.ArrayLike) -> Array:
    """(29,) each joint's reach in action units: the larger of |limit − default| over ACTION_SCALE (the
    actor's ``joint_limits`` bound b)."""
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    reach = np.maximum(np.abs(lo - g1.DEFAULT_POSE), np.abs(hi - g1.DEFAULT_POSE)) / g1.ACTION_SCALE
    return np.asarray(reach)


# --------------------------------------------------------------------------------------------------
# All terms


def raw_terms(cfg: RewardCfg, s: RewardState, terms: tuple[str, ...] | None = None) -> dict[str, Array]:
    """The unweighted value (K,) of each requested term (default: the enabled ones)."""
    wanted = cfg.enabled() if terms is None else terms
    out: dict[str, Array] = {}
    balance = {"mos", "ttb"} & set(wanted)
    if balance:
        boundary = support_boundary(s.foot_pos, s.foot_rot, s.support)
        centre = support_centre(s.foot_pos, s.foot_rot, s.support)
        xi = xcom(s.com_pos, s.com_vel, centre[:, 2], cfg)
        double = double_support(s.support)
        if "mos" in balance:
            out["mos"] = mos_penalty(xi, boundary, double, margin_single=cfg.mos_margin_single,
                                     margin_double=cfg.mos_margin_double, cap=cfg.mos_cap)
        if "ttb" in balance:
            out["ttb"] = ttb_penalty(time_to_boundary(xi, s.xcom_vel, boundary), double,
                                     threshold_single=cfg.ttb_threshold_single,
                                     threshold_double=cfg.ttb_threshold_double)
    action, prev_action, prev_prev_action = s.action, s.prev_action, s.prev_prev_action
    if cfg.rate_units == "range" and RATE_TERMS & set(wanted):
        reach = action_reach(s.joint_lower, s.joint_upper)
        action, prev_action, prev_prev_action = (np.asarray(a) / reach for a in (action, prev_action,
                                                                                  prev_prev_action))
    for name in wanted:
        if name in out:
            continue
        if name == "alive":
            out[name] = np.ones(s.com_pos.shape[0])
        elif name == "stance_ankle_rate":
            out[name] = stance_rate(action, prev_action, s.support, ANKLE_JOINTS)
        elif name == "stance_knee_rate":
            out[name] = stance_rate(action, prev_action, s.support, KNEE_JOINTS)
        elif name == "jerk":
            out[name] = action_jerk(action, prev_action, prev_prev_action)
        elif name == "contact_mismatch":
            out[name] = contact_mismatch(s.contact, s.support)
        elif name == "support_slip":
            out[name] = support_slip(s.sole_vel, s.contact, s.support)
        elif name == "undesired_contacts":
            out[name] = np.asarray(s.undesired_contacts, dtype=np.float64)
        elif name == "body_pos_rel":
            err = body_pos_rel_error(s.body_pos, s.body_rot, s.ref_body_pos, s.ref_body_rot)
            out[name] = _kernel(err, cfg.sigma_body_pos_rel)
        elif name == "body_pos_global":
            out[name] = _kernel(root_pos_error(s.body_pos, s.ref_body_pos), cfg.sigma_body_pos_global)
        elif name == "body_ori_rel":
            out[name] = _kernel(body_ori_rel_error(s.body_rot, s.ref_body_rot), cfg.sigma_body_ori_rel)
        elif name == "body_ori_global":
            out[name] = _kernel(root_ori_error(s.body_rot, s.ref_body_rot), cfg.sigma_body_ori_global)
        elif name == "body_lin_vel":
            out[name] = _kernel(mean_sq_error(s.body_lin_vel, s.ref_body_lin_vel), cfg.sigma_body_lin_vel)
        elif name == "body_ang_vel":
            out[name] = _kernel(mean_sq_error(s.body_ang_vel, s.ref_body_ang_vel), cfg.sigma_body_ang_vel)
        elif name == "action_rate":
            out[name] = action_rate(action, prev_action)
        elif name == "dof_limits":
            out[name] = dof_limit_excess(s.joint_pos, s.joint_lower, s.joint_upper, cfg.soft_dof_limit)
        else:
            raise ValueError(f"unknown reward term {name!r}; terms are {list(TERMS)}")
    return {name: out[name] for name in wanted}


def compute(cfg: RewardCfg, s: RewardState) -> tuple[F32, dict[str, F32]]:
    """The reward (K,) and each enabled term weighted (×dt with ``dt_scale``); the terms sum to the reward."""
    scale = cfg.dt if cfg.dt_scale else 1.0
    raw = raw_terms(cfg, s)
    terms = {name: (getattr(cfg, name) * scale * value).astype(np.float32) for name, value in raw.items()}
    k = s.com_pos.shape[0]
    total = np.zeros(k, np.float32)
    for value in terms.values():
        total += value
    return total, terms
