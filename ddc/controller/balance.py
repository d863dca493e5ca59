"""A model-based balance controller: the classical alternative to a learned single-leg-stance policy.

`BalanceController` is a `policies.Policy` runner (built-in name ``balance``) that sees exactly what a
learned actor sees on the robot — one `LowState` (encoders, gyro, IMU quaternion) and the motion
reference — and writes the same LowCmd fields (q, dq, kp, kd, tau). No simulator truth, no base linear
velocity. Per env and control tick (50 Hz):

1. **Support phase** from the reference's support flags, cross-checked with the on-board rule (the
   gravity-aligned lower sole supports; within `dyncom.DOUBLE_SUPPORT_BAND` both do): where the
   measurement says one foot is clearly up, or the robot clearly stands on the other foot, the
   measurement wins; where it says "both feet near the floor" the reference's single support wins, so
   the swing foot is unloaded *before* it lifts; a landing foot gets load only once it is within 1 cm.
2. **State estimate** (`estimator.ProprioEstimator`, one per env, reset at each episode): joint
   velocities from the reported ones and the encoder difference, gravity direction and gyro bias from
   the IMU, the gyro and the soles that stand flat, each weighted by the noise the estimator *measures*
   in its sensors. With exact sensors (the clean protocol) it passes them through and the controller is
   exactly the one described here; in the noisy protocol it is what keeps the stand and single support.
3. **Model state.** The pinocchio model of the URDF (true link inertias) is placed with its base at the
   origin, oriented by the estimated attitude, joints at the encoders. In this gravity-aligned frame, with
   the base twist ``[0, ωᴮ, q̇]``, every *relative* position and velocity is exact without the base linear
   velocity (it cancels, as in `dyncom`): the CoM ``c``, the sole centres ``sᵢ`` and ``ṙ = (J_c − J_s) v``
   of ``r = c − s``. The true-model CoM is used rather than the link-origin proxy of the observation: it
   is just as deployable (same model, same encoders) and it is the point the contact forces must balance.
   Where the IMU is found to wander, the base rate comes from the flat soles' kinematics instead of the
   (biased) gyro.
4. **Capture-point (DCM) law → CMP.** ``ω = √(g / r_z)``, ``ξ = r + ṙ/ω`` (xy, relative to the
   support centre ``s``), filtered along its own dynamics with the last commanded CMP where the joint
   velocities are the encoder difference (`estimator.CapturePointFilter`). The target ``ξ_d`` is
   precomputed per clip (`reference_table`): the DCM whose CMP follows the reference CoM's ground
   projection (`dcm_preview`, a ≈ 1/ω look-ahead of the clip), shifted where the clip's own ZMP would
   leave the stance sole, stored per sole frame, placed on the measured soles and clipped into the support
   polygon. ``cmp = ξ_d + (1 + k_ξ)(ξ − ξ_d)`` makes the DCM error decay at ``k_ξ ω`` (``ξ̇ = ω(ξ − cmp)``);
   ``k_ξ`` goes from `BalanceCfg.dcm_gain` to `BalanceCfg.dcm_gain_uncertain` as the estimator's trust in
   the current joint velocities goes from 1 to 0.
5. **Contact wrench.** The floating-base rows of the inverse dynamics at the measured state (with the
   reference's accelerations on the joints that carry no weight) give the net contact wrench that
   holds the robot; its CoP is the CoM projection plus the swing motion's reaction. The commanded CoP
   is that CoP moved by ``cmp − r``, clipped into the support polygon inset by a margin — the *ankle
   strategy*, bounded by what the foot can physically do — and the horizontal force of the inverted
   pendulum, ``M ω² (r − cmp)``, is added. Optionally (``hip_strategy``) a capped share of what the
   clipping removed is asked of the horizontal force as well, i.e. of angular momentum. In double
   support the wrench is split between the soles by the lever rule on the CoP, each sole's CoP kept
   in its own polygon.
6. **Joint torques** from the full floating-base dynamics: the joint accelerations the wrench implies
   (base rows of ``M a + h = Sᵀ τ + Σ Jᵢᵀ λᵢ``, support soles fixed) as the weighted least-norm
   deviation from the reference accelerations, then ``τ = (M a + h)_j − Σ J_{i,j}ᵀ λᵢ`` — gravity and
   inertia compensation with the feet carrying the weight plus the balance torques, in one formula —
   sent as ``tau``, clipped to the effort limits.
7. **Joint PD on the reference posture** through the motors' own 200 Hz PD: a stiff stance leg (a rigid
   strut), a softer swing leg that follows the reference, waist and arms. The stance ankles are
   torque-controlled: their PD is anchored at the measured angle (``q* = q``, ``q̇* = 0``), so the
   motor delivers exactly the balance torque at the sample instant and only resists fast deviations
   between samples — the CoM, not the ankle angle, is what the ankle regulates. In double support the
   legs close a kinematic loop with the floor; their PD targets are shifted along the CoM direction
   (feet fixed, pelvis orientation kept) to the measured CoM offset, so the PD holds the posture and
   leaves the CoM to the capture-point law instead of dragging it along the kinematic reference.

Per env the controller remembers only its estimator (`estimator`, cleared by `reset`); the other cache
is the per-clip reference table (≈ 15 ms to build for a 249-frame clip).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import weakref
from collections import OrderedDict
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ddc.controller.dyncom import DOUBLE_SUPPORT_BAND
from ddc.controller.estimator import EstimatorCfg, ProprioEstimator, attitude_batch, norm3
from ddc.controller.policies import StepInput
from ddc.controller.safety import MotorTargets
from ddc.motions.reference import FPS, Reference
from ddc.robot import feet, g1, kinematics
from ddc.robot.rotations import quat_wxyz_to_matrix

Array = npt.NDArray[np.float64]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_NB = 6  # floating-base velocity coordinates in pinocchio's v
_LEGS = [*g1.LEFT_LEG, *g1.RIGHT_LEG]
_LANDING_FRAMES = 25  # reference frames after single support during which a foot is still "landing"
_SOLVE1 = getattr(getattr(np.linalg, "_umath_linalg", None), "solve1", None)
"""The LAPACK gufunc behind ``np.linalg.solve`` (numpy-private: where a numpy lacks it, `_solve` uses the
public function, with the same bits and ≈ 10 µs more per call)."""


def _leg(hip_pitch: float, hip_roll: float, hip_yaw: float, knee: float, ankle_pitch: float,
         ankle_roll: float) -> tuple[float, ...]:
    return (hip_pitch, hip_roll, hip_yaw, knee, ankle_pitch, ankle_roll)


@dataclass(frozen=True, kw_only=True)
class BalanceCfg:
    """Gains and options of `BalanceController` (joint order within a group as in `g1.JOINT_NAMES`)."""

    dcm_gain: float = 5.0
    """``k_ξ``: the capture-point error decays at rate ``k_ξ ω`` (≈ 19 1/s, a 50 ms time constant, at
    ω ≈ 3.8 rad/s: 2.5 control periods, so the 20 ms sample-and-hold still adds little lag). Textbook
    values are 1–3; single stance on a 5.5 cm wide sole under fast swing motions wants the tight loop:
    on 31 generated clips (P1/P2 × F0/F1) k = 3 / 4 / 5 / 6 gave 22 / 24 / 25 / 25 perfect (on a first
    16: 1.5 → 2, 2.5 → 6, 8 → 12 of 16, i.e. too high a gain loses again)."""
    cop_margin: float = 0.005
    """Inset (m) of the support polygon into which the commanded CoP is clipped. The sole is ≈ 2.75 cm
    wide either side of its centre line; 5 mm keeps the foot flat under model error and the 20 ms hold
    while leaving ≈ 80 % of the width to the ankle (3 mm and 8 mm measured worse: 8 mm 22 vs 25/31)."""
    hip_strategy: float = 0.0
    """Share of the CoP the foot cannot deliver (the clipping excess, capped by `hip_excess_max`) asked
    of the horizontal ground force instead, i.e. of angular momentum (hip strategy), realised by the
    whole-body dynamics through the stance hip and waist. Off by default: it did not extend lateral push
    recovery (0.08–0.10 m/s either way) and cost clips (22 vs 25 of 31 at 1.0), because the upper body
    rotates against the stiff stance-hip PD and the burst cannot be reversed in time."""
    hip_excess_max: float = 0.03
    """Cap (m) on the excess the hip strategy takes over: the upper body can only give a bounded burst
    of angular momentum (M g · 3 cm ≈ 10 N·m about the CoM)."""
    horizontal_force: float = 1.0
    """Scale of the inverted-pendulum horizontal ground force ``M ω² (c − p)`` added to the contact
    wrench, which gives the stance-leg joints the torques that move the CoM as a rigid body; 0 keeps
    only the vertical force and the CoP moment."""
    reference_acceleration: bool = True
    """Add the reference's joint accelerations (finite differences of its joint velocities) to the
    inverse dynamics, on the joints that do not carry weight (swing leg, waist, arms)."""
    velocity_terms: bool = True
    """Include the Coriolis/centrifugal terms of the measured joint and angular velocities."""
    preview: bool = True
    """Steer the capture point along the DCM of the reference (`dcm_preview`: the DCM whose CMP follows
    the reference CoM's ground projection, which looks ahead ≈ 1/ω) rather than to the reference CoM
    itself. Kinematic clips rarely respect the CoP limits — a 0.8 s, 11 cm weight shift followed at once
    by a lift needs the CoP centimetres off the foot if the CoM must follow it — the preview moves the CoM
    early and smoothly instead, and arrives over the stance foot by lift-off. (With the tight default
    gain the generated clips barely care, 25 vs 26 of 31 without; a 0.5 s, 12 cm shift is held only
    with it.)"""
    momentum_preview: bool = True
    """Shift the previewed CMP by how far the clip's own ZMP leaves the stance sole (`reference_table`),
    so the CoM leans against a fast swing's reaction before it comes (31 generated clips: 25 perfect
    with, 23 without)."""
    momentum_preview_cap: float = 0.03
    """Cap (m) on that shift per frame: generated clips' ZMP leaves the sole by up to 25 cm for ~0.1 s
    at lift-off and touchdown, more than any lean can pay back; uncapped, the preview did worse."""
    com_target: str = "reference"
    """``'reference'``: steer the capture point to the reference's own CoM offset from its support;
    ``'support'``: to the support centre (sole centre, or the middle of the two soles)."""
    effort_fraction: float = 0.95
    """Feedforward torques are clipped to this fraction of `g1.EFFORT_LIMIT` (the PD keeps a reserve)."""
    kp_stance: tuple[float, ...] = _leg(250.0, 300.0, 150.0, 300.0, 40.0, 40.0)
    """Stance-leg stiffness (N·m/rad). Stiff hips and knee so the leg is a rigid strut the ankle can
    rotate (well above the 40–99 armature gains, which let the leg sag under the body weight). The
    ankle value acts only between control samples (torque mode, see module doc)."""
    kd_stance: tuple[float, ...] = _leg(8.0, 10.0, 5.0, 10.0, 2.0, 2.0)
    """Stance-leg damping (N·m·s/rad)."""
    kp_swing: tuple[float, ...] = _leg(120.0, 150.0, 80.0, 150.0, 40.0, 40.0)
    """Swing-leg stiffness: tracks the reference lift with gravity compensation doing the holding."""
    kd_swing: tuple[float, ...] = _leg(4.0, 5.0, 3.0, 5.0, 1.5, 1.5)
    """Swing-leg damping."""
    kp_waist: tuple[float, ...] = (200.0, 200.0, 200.0)
    """Waist (yaw, roll, pitch) stiffness: the torso is ≈ 40 % of the mass and must not wobble."""
    kd_waist: tuple[float, ...] = (6.0, 6.0, 6.0)
    """Waist damping."""
    kp_arm: tuple[float, ...] = (40.0, 40.0, 40.0, 40.0, 20.0, 10.0, 10.0)
    """Arm stiffness per arm (shoulder pitch/roll/yaw, elbow, wrist roll/pitch/yaw)."""
    kd_arm: tuple[float, ...] = (1.5, 1.5, 1.5, 1.5, 1.0, 0.5, 0.5)
    """Arm damping per arm."""
    whole_body_dynamics: bool = True
    """Compute the feedforward from the full floating-base dynamics (mass matrix, the joint accelerations
    the commanded contact wrench implies) instead of the quasi-static inverse dynamics (measured: 25 vs
    22 perfect of 31)."""
    accel_weights: tuple[float, ...] = (5.0, 5.0, 5.0, 20.0, 1.0, 1.0, 5.0, 50.0)
    """Costs of joint acceleration for `whole_body_dynamics`: stance hip pitch, roll, yaw, knee, ankle
    pitch, roll; waist; every other joint (which follows its reference acceleration)."""
    double_support_com_release: bool = True
    """In double support, shift the legs' PD targets along the CoM direction (feet fixed, pelvis
    orientation kept) so they hold the *measured* CoM offset: the two legs and the floor close a
    kinematic loop, and stiff PD on reference angles would otherwise drag the CoM along the kinematic
    reference against the capture-point law. The PD keeps the posture in the null space (without it:
    8 instead of 25 perfect of 31)."""
    estimate: bool = True
    """Run the per-env `estimator.ProprioEstimator` on the proprioception (joint velocities from the
    encoders where the reported ones are noisy, gravity direction and gyro bias from the IMU, the gyro and
    the flat soles, the capture point along its dynamics) instead of taking the LowState's values as they
    come. With exact sensors it changes nothing (bit for bit); False: the controller as it was before the
    estimator (the noisy protocol's stand falls within seconds)."""
    estimator: EstimatorCfg = dataclasses.field(default_factory=EstimatorCfg)
    """Models and tuning of the estimator."""
    dcm_gain_uncertain: float = 1.5
    """``k_ξ`` when the estimator finds the reported joint velocities unusable (velocity trust 0, as in the
    noisy protocol); the gain moves linearly to `dcm_gain` as the trust goes to 1. The encoder difference
    then stands in for them, and it is the mean velocity of the last period, while the tight loop of
    `dcm_gain` needs the current one: with exact attitude and gyro but encoder-difference velocities,
    31 generated clips: 5 held at 5, 15 / 20 / 18 / 14 at 1 / 1.5 / 2 / 2.5 (noisy protocol, 90 clips of
    the built set: 1.0 / 1.5 / 2.0 / 2.5 → 3 / 6 / 4 / 6 perfect, within the seed-to-seed spread)."""
    ankle_torque_mode: bool = True
    """Anchor the stance ankles' PD at the measured angle, so they deliver the balance torque (module
    doc, step 6). False: the stance ankles track the reference angle with the stance gains (22 vs 25
    perfect of 31)."""
    support_band: float = DOUBLE_SUPPORT_BAND
    """Gravity-aligned sole-height difference (m) within which the measurement says both feet are down."""
    landing_band: float = 0.01
    """Within 0.5 s after the reference's single support, a sole this much (m) or more above the other
    (though within `support_band`) has not landed yet and gets no load (a swing foot hovering 2 cm up
    would otherwise be handed half the weight)."""
    gravity: float = g1.GRAVITY
    """Gravitational acceleration (m/s²)."""

    def __post_init__(self) -> None:
        for name, n in (("kp_stance", 6), ("kd_stance", 6), ("kp_swing", 6), ("kd_swing", 6),
                        ("kp_waist", 3), ("kd_waist", 3), ("kp_arm", 7), ("kd_arm", 7), ("accel_weights", 8)):
            value = getattr(self, name)
            if len(value) != n or min(value) < 0.0:
                raise ValueError(f"BalanceCfg.{name} needs {n} non-negative gains, got {value!r}")
        if not 0.0 <= self.landing_band <= self.support_band:
            raise ValueError("BalanceCfg.landing_band must be in [0, support_band]")
        if min(self.dcm_gain, self.dcm_gain_uncertain, self.cop_margin, self.hip_strategy) < 0.0:
            raise ValueError("BalanceCfg: dcm_gain, dcm_gain_uncertain, cop_margin and hip_strategy must be ≥ 0")
        if not 0.0 < self.effort_fraction <= 1.0:
            raise ValueError("BalanceCfg.effort_fraction must be in (0, 1]")
        if self.com_target not in ("reference", "support"):
            raise ValueError(f"BalanceCfg.com_target must be 'reference' or 'support', got {self.com_target!r}")

    def accel_weight_vector(self, stance: tuple[bool, bool]) -> Array:
        """Per-joint cost of deviating from the desired joint acceleration (see `accel_weights`)."""
        w_leg, w_waist, w_free = self.accel_weights[:6], self.accel_weights[6], self.accel_weights[7]
        w = np.full(g1.NUM_DOF, w_free)
        for leg, on in zip((g1.LEFT_LEG, g1.RIGHT_LEG), stance):
            if on:
                w[list(leg)] = w_leg
        w[list(g1.WAIST)] = w_waist
        return w

    def gains(self, stance: tuple[bool, bool]) -> tuple[Array, Array]:
        """Per-joint (kp, kd) for a support state (left, right in stance)."""
        kp = np.empty(g1.NUM_DOF)
        kd = np.empty(g1.NUM_DOF)
        for leg, on in zip((g1.LEFT_LEG, g1.RIGHT_LEG), stance):
            kp[list(leg)] = self.kp_stance if on else self.kp_swing
            kd[list(leg)] = self.kd_stance if on else self.kd_swing
        kp[list(g1.WAIST)], kd[list(g1.WAIST)] = self.kp_waist, self.kd_waist
        for arm in (g1.LEFT_ARM, g1.RIGHT_ARM):
            kp[list(arm)], kd[list(arm)] = self.kp_arm, self.kd_arm
        return kp, kd


# --------------------------------------------------------------------------------------------------
# The model


@functools.cache
def balance_model() -> tuple[pin.Model, tuple[int, int]]:
    """A copy of the G1 pinocchio model (true inertias) with an operational frame at each sole centre,
    and those frames' ids (left, right). Cached; do not mutate."""
    model = pin.Model(kinematics.pin_model())
    return model, kinematics.add_sole_frames(model)


class ContactWrenches(NamedTuple):
    """Quasi-static contact solution of one configuration."""

    tau: Array
    """(29,) joint torques (N·m)."""
    wrenches: Array
    """(2, 6) contact wrench (force, moment) at each sole centre, gravity-aligned axes."""


def static_contact_torques(
    q: npt.ArrayLike,
    imu_quat: npt.ArrayLike,
    weights: npt.ArrayLike,
    *,
    data: pin.Data | None = None,
) -> ContactWrenches:
    """Joint torques that hold a configuration still with the feet carrying the weight.

    Solves the floating-base rows of ``g(q) = Sᵀ τ + Σᵢ J_iᵀ λᵢ`` for the net contact wrench, splits it
    between the soles (force in proportion to ``weights``, moments so that both soles' CoPs lie on the
    same perpendicular to the line between them), and returns the joint rows ``τ = g_j − Σ J_{i,j}ᵀ λᵢ``.

    Args:
        q: (29,) joint positions.
        imu_quat: (4,) base orientation w, x, y, z.
        weights: (left, right) share of the weight on each sole (sum 1); a zero weight is a swing foot.
        data: pinocchio data of `balance_model` to reuse.

    Returns:
        The `ContactWrenches`.
    """
    model, soles = balance_model()
    data = data if data is not None else model.createData()
    qp = _pin_q(np.asarray(q, dtype=np.float64), np.asarray(imu_quat, dtype=np.float64))
    tau_full = pin.computeGeneralizedGravity(model, data, qp)
    pin.computeJointJacobians(model, data, qp)
    pin.updateFramePlacements(model, data)
    w = np.asarray(weights, dtype=np.float64)
    pos = np.stack([data.oMf[f].translation for f in soles])
    s = w @ pos
    R = quat_wxyz_to_matrix(np.asarray(imu_quat, dtype=np.float64))
    net = _net_wrench(tau_full[:_NB], R, s)
    lam = _split_wrench(net, s, pos, w)
    J = [pin.getFrameJacobian(model, data, f, _LWA) for f in soles]
    tau = tau_full[_NB:] - sum(J[i][:, _NB:].T @ lam[i] for i in range(2))
    return ContactWrenches(tau=np.asarray(tau), wrenches=lam)


def _pin_q(q: Array, quat_wxyz: Array) -> Array:
    """pinocchio configuration: base at the origin, oriented by the IMU, joints from the encoders."""
    qp = np.zeros(7 + g1.NUM_DOF)
    n = math.sqrt(float(quat_wxyz @ quat_wxyz))
    qp[3:6] = quat_wxyz[1:4] / n
    qp[6] = quat_wxyz[0] / n
    qp[7:] = q
    return qp


@functools.cache
def _next_vertex(n: int) -> npt.NDArray[np.int64]:
    return np.r_[1:n, 0]


def _net_wrench(base_rows: Array, R: Array, point: Array) -> Array:
    """The contact wrench (force, moment about ``point``; gravity-aligned axes) whose generalized force
    on the free-flyer rows equals ``base_rows``.

    pinocchio's free-flyer velocity is (linear, angular) in the base frame, so a point ``p`` (base at the
    origin) has base Jacobian ``[[R, −[p]× R], [0, R]]``; its transpose maps a wrench ``(f, n)`` at ``p`` to
    ``(Rᵀ f, Rᵀ (p × f + n))``. Inverting: ``f = R F``, ``n = R N − p × f``.
    """
    return np.array(_net_wrench_list(base_rows, R, point))


def _net_wrench_list(base_rows: Array, R: Array, point: Array) -> list[float]:
    """`_net_wrench` as a list of plain floats: the products with ``R`` numpy's, the cross product and the
    difference in floats (the same operations as `cross3` and the array difference: the same bits)."""
    f0, f1, f2 = (R @ base_rows[:3]).tolist()
    m0, m1, m2 = (R @ base_rows[3:]).tolist()
    p0, p1, p2 = point[0:3].tolist()
    return [f0, f1, f2, m0 - (p1 * f2 - p2 * f1), m1 - (p2 * f0 - p0 * f2), m2 - (p0 * f1 - p1 * f0)]


def _split_wrench(net: Array, s: Array, soles: Array, w: Array) -> Array:
    """Distribute a net wrench at ``s`` over the soles: forces by ``w``; each sole's moment so that the
    net moment is reproduced with both CoPs offset alike from their sole centres."""
    # plain floats: the same IEEE operations in the same order as on the arrays, so the same bits
    f0, f1, f2, r0, r1, r2 = net.tolist()
    s0, s1, s2 = s[0:3].tolist()
    rows = [[0.0] * 6, [0.0] * 6]
    for i, (wi, (p0, p1, p2)) in enumerate(zip(w.tolist(), soles.tolist())):
        if wi <= 0.0:
            continue
        g0, g1, g2 = wi * f0, wi * f1, wi * f2
        a0, a1, a2 = p0 - s0, p1 - s1, p2 - s2
        rows[i][0:3] = g0, g1, g2
        r0, r1, r2 = r0 - (a1 * g2 - a2 * g1), r1 - (a2 * g0 - a0 * g2), r2 - (a0 * g1 - a1 * g0)
    for i, wi in enumerate(w.tolist()):
        if wi > 0.0:
            rows[i][3:6] = wi * r0, wi * r1, wi * r2
    return np.array(rows)


# --------------------------------------------------------------------------------------------------
# Support polygons


def _inset_polygon(poly: Array, margin: float) -> Array:
    """A convex CCW polygon (n, 2) with every edge moved inwards by ``margin`` (collapses to its
    centroid if the margin is too large)."""
    a = poly
    e = poly[_next_vertex(len(poly))] - a
    normal = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
    offset = (a * normal).sum(axis=1) + margin  # half-planes normal·x ≥ offset
    out = np.empty_like(poly)
    n = len(poly)
    for k in range(n):
        n1, n2 = normal[k - 1], normal[k]
        det = n1[0] * n2[1] - n1[1] * n2[0]
        if abs(det) < 1e-12:
            out[k] = a[k] + margin * n2
            continue
        o1, o2 = offset[k - 1], offset[k]
        out[k] = ((o1 * n2[1] - o2 * n1[1]) / det, (n1[0] * o2 - n2[0] * o1) / det)
    # a margin wider than the polygon turns the offset polygon inside out
    if not np.all(out @ normal.T >= offset[None, :] - 1e-12):
        return poly.mean(axis=0)[None, :]
    return out


def project_into_polygon(point: Array, poly: Array) -> Array:
    """The closest point of a convex CCW polygon (n, 2) to a 2-D point (the point itself if inside)."""
    return np.array(_project_xy(float(point[0]), float(point[1]), poly.tolist()))


def _project_xy(px: float, py: float, verts: list[list[float]]) -> tuple[float, float]:
    """`project_into_polygon` on plain floats (CCW; a single vertex is its own projection): the same
    operations in the same order as the array version, so the same bits, without numpy's per-call
    overhead on 4–8 vertices."""
    n = len(verts)
    if n == 1:
        x, y = verts[0]
        return x, y
    edges = []
    inside = True
    for k in range(n):
        ax, ay = verts[k]
        bx, by = verts[k + 1 if k + 1 < n else 0]
        ex, ey = bx - ax, by - ay
        edges.append((ax, ay, ex, ey))
        if not (px - ax) * -ey + (py - ay) * ex >= 0.0:
            inside = False
    if inside:
        return px, py
    best = (0.0, 0.0)
    best_d = math.inf
    for ax, ay, ex, ey in edges:
        t = ((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey)
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        cx, cy = ax + t * ex, ay + t * ey
        d = (cx - px) * (cx - px) + (cy - py) * (cy - py)
        if d < best_d:
            best, best_d = (cx, cy), d
    return best


def _soles_mean_xy(w0: float, w1: float, pos: Array, rot: list[Array], in_sole: Array, s0: float,
                   s1: float) -> tuple[float, float]:
    """xy of ``w0 (pos₀ + rot₀ in_sole₀) + w1 (pos₁ + rot₁ in_sole₁)`` minus ``(s0, s1)``: a point given in
    each sole's frame, weighted over the soles, relative to the support centre (the products with the
    rotations numpy's, the rest in plain floats: the array formula's operations, the same bits)."""
    (p00, p01, _), (p10, p11, _) = pos.tolist()
    a0, a1, _ = (rot[0] @ in_sole[0]).tolist()
    b0, b1, _ = (rot[1] @ in_sole[1]).tolist()
    return w0 * (p00 + a0) + w1 * (p10 + b0) - s0, w0 * (p01 + a1) + w1 * (p11 + b1) - s1


def _convex_hull(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """`feet.convex_hull_xy` on plain float pairs: the same vertices in the same (CCW) order."""
    pts = sorted(set(points))
    if len(pts) <= 2:
        return pts

    def turn(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and turn(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and turn(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


@functools.cache
def _sole_polygon(margin: float) -> Array:
    """The sole's support polygon in the sole-centre frame (xy), inset by ``margin``."""
    poly = np.asarray(feet.SUPPORT_POLYGON_FOOT[:, :2] - feet.SOLE_CENTER_FOOT[:2])
    out = _inset_polygon(poly, margin)
    out.flags.writeable = False
    return out


# --------------------------------------------------------------------------------------------------
# Per-clip reference table


@dataclass(frozen=True)
class ReferenceTable:
    """What the controller precomputes once per clip."""

    com_in_sole: Array
    """(T, 2, 3) the reference's CoM relative to each sole centre, in that sole's frame (m)."""
    dcm_in_sole: Array
    """(T, 2, 3) the capture-point target relative to each sole centre, in that sole's frame (m): the
    DCM whose CMP follows the reference CoM's ground projection (`dcm_preview`), at the CoM's height."""
    joint_acc: Array
    """(T, 29) reference joint accelerations (rad/s²), from the joint velocities."""
    support: tuple[tuple[bool, bool], ...] = ()
    """Per frame, the reference's support flags (left, right) (``support ≥ 0.5``), as plain bools."""
    landing: tuple[bool, ...] = ()
    """Per frame, whether one of the `_LANDING_FRAMES` frames before it had a foot off the support (a foot
    may still be landing)."""


def dcm_preview(cmp: Array, omega: Array, dt: float) -> Array:
    """The divergent component of motion whose centroidal moment pivot follows ``cmp``.

    Integrates ``ξ̇ = ω (ξ − p)`` backwards from ``ξ(T) = p(T)`` with ``p`` held over each step:
    ``ξ_k = p_k + (ξ_{k+1} − p_k) e^{−ω_k dt}``, i.e. ξ is an exponentially weighted average of the
    *future* CMP with time constant 1/ω. Steering the robot's ξ along it makes the CoM move before the
    reference does (the anticipatory postural adjustment) and stay within a feasible CoP throughout,
    where tracking a kinematic clip's CoM directly can demand CoPs far off the foot.

    Args:
        cmp: (T, 2) CMP trajectory (m).
        omega: (T,) pendulum frequency per frame (rad/s).
        dt: frame period (s).

    Returns:
        (T, 2) the DCM trajectory.
    """
    xi = np.empty_like(cmp)
    xi[-1] = cmp[-1]
    decay = np.exp(-omega * dt)
    for k in range(len(cmp) - 2, -1, -1):
        xi[k] = cmp[k] + (xi[k + 1] - cmp[k]) * decay[k]
    return xi


def reference_table(reference: Reference, *, gravity: float = g1.GRAVITY, cop_margin: float = 0.0,
                    momentum_preview: bool = True, momentum_cap: float = 0.03) -> ReferenceTable:
    """Precompute a clip's CoM and capture-point targets and joint accelerations (≈ 60 µs per frame).

    With ``momentum_preview`` the CMP the capture-point target follows is the reference CoM's ground
    projection, shifted in single support by however far the reference's own ZMP (its full multibody
    dynamics, `pin.rnea` on the clip's finite-difference velocities and accelerations) leaves the
    stance sole inset by ``cop_margin``: a fast swing whose reaction would push the CoP off the foot
    is met by moving the CoM against it beforehand.
    """
    model, soles = balance_model()
    data = model.createData()
    T = reference.num_frames
    Q = np.zeros((T, model.nq))
    com_w = np.zeros((T, 3))
    sole_pos = np.zeros((T, 2, 3))
    sole_rot = np.zeros((T, 2, 3, 3))
    for t in range(T):
        Q[t] = _pin_q(reference.joint_pos[t], reference.root_quat[t])
        Q[t, :3] = reference.root_pos[t]
        com_w[t] = pin.centerOfMass(model, data, Q[t], False)
        pin.updateFramePlacements(model, data)
        for i, f in enumerate(soles):
            sole_pos[t, i] = data.oMf[f].translation
            sole_rot[t, i] = data.oMf[f].rotation
    ja = np.gradient(reference.joint_vel, 1.0 / FPS, axis=0) if T > 1 else np.zeros_like(reference.joint_vel)
    height = np.maximum(com_w[:, 2] - sole_pos[:, :, 2].min(axis=1), 0.2)
    cmp = com_w[:, :2].copy()
    if momentum_preview and T > 2:
        cmp += _zmp_excess(reference, Q, sole_pos, sole_rot, cop_margin, momentum_cap)
    xi = com_w.copy()
    xi[:, :2] = dcm_preview(cmp, np.sqrt(gravity / height), 1.0 / FPS)
    com = np.einsum("tiba,tib->tia", sole_rot, com_w[:, None, :] - sole_pos)
    dcm = np.einsum("tiba,tib->tia", sole_rot, xi[:, None, :] - sole_pos)
    for arr in (com, dcm, ja):
        arr.flags.writeable = False
    flags = reference.support >= 0.5
    single = (reference.support.min(axis=1) < 0.5).tolist()
    landing = tuple(any(single[max(f - _LANDING_FRAMES, 0):f]) for f in range(T))
    return ReferenceTable(com_in_sole=com, dcm_in_sole=dcm, joint_acc=ja,
                          support=tuple((bool(a), bool(b)) for a, b in flags.tolist()), landing=landing)


def _zmp_excess(reference: Reference, Q: Array, sole_pos: Array, sole_rot: Array, margin: float,
                cap: float) -> Array:
    """(T, 2) how far (world xy) the clip's ZMP must move back to lie in the stance sole, inset by
    ``margin``, per single-support frame (zero elsewhere), at most ``cap``."""
    model, _ = balance_model()
    data = model.createData()
    T = len(Q)
    dt = 1.0 / FPS
    V = np.array([pin.difference(model, Q[max(t - 1, 0)], Q[min(t + 1, T - 1)]) / (dt * (min(t + 1, T - 1)
                  - max(t - 1, 0))) for t in range(T)])
    A = np.gradient(V, dt, axis=0)
    poly = _sole_polygon(margin)
    out = np.zeros((T, 2))
    for t in range(T):
        on = reference.support[t] >= 0.5
        if on.sum() != 1:
            continue
        i = int(np.argmax(on))
        base_rows = pin.rnea(model, data, Q[t], V[t], A[t])[:_NB]
        R = pin.Quaternion(Q[t, 6], Q[t, 3], Q[t, 4], Q[t, 5]).normalized().toRotationMatrix()
        w = _net_wrench(base_rows, R, sole_pos[t, i] - Q[t, :3])
        if w[2] <= 1e-6:
            continue
        zmp = np.array([-w[4], w[3]]) / w[2]  # from the sole centre, world axes
        yaw = _yaw2(sole_rot[t, i])
        local = yaw.T @ zmp
        e = project_into_polygon(local, poly) - local
        n = float(np.linalg.norm(e))
        out[t] = yaw @ (e * min(1.0, cap / max(n, 1e-12)))
    return out


# --------------------------------------------------------------------------------------------------
# The controller


class BalanceDiagnostics(NamedTuple):
    """What one control step computed (for tests, logging and tuning)."""

    stance: tuple[bool, bool]
    """Which feet the controller treats as support (left, right)."""
    weights: Array
    """(2,) support weights of the support centre."""
    capture_point: Array
    """(2,) ξ (as estimated) relative to the support centre, gravity-aligned axes with the IMU's yaw (m)."""
    capture_target: Array
    """(2,) ξ_d, same frame (m)."""
    cop: Array
    """(2,) commanded CoP relative to the support centre, after clipping (m)."""
    cop_excess: Array
    """(2,) part of the demanded CoP shift the support polygon could not take (m)."""
    wrenches: Array
    """(2, 6) commanded contact wrench at each sole centre."""
    tau: Array
    """(29,) feedforward joint torques (N·m)."""
    dcm_gain: float = 0.0
    """``k_ξ`` used this tick."""
    velocity_trust: float = 1.0
    """The estimator's weight of the reported joint velocities (1: found exact, or no estimator)."""
    imu_noise: float = 0.0
    """The estimator's measured IMU error relative to its reference level (0: exact, or no estimator)."""


class BalanceController:
    """Inverse-dynamics feedforward + capture-point (ankle/hip strategy) balance, PD on the reference.

    A `policies.Policy`: ``name = "balance"``, no actor observation needed.
    """

    name = "balance"
    needs_obs = False

    def __init__(self, cfg: BalanceCfg | None = None, *, table_cache: int = 16) -> None:
        self.cfg = cfg or BalanceCfg()
        self._model, self._soles = balance_model()
        self._data = self._model.createData()
        self._mass = float(sum(inertia.mass for inertia in self._model.inertias))
        self._poly = _sole_polygon(self.cfg.cop_margin)
        edge = self._poly[_next_vertex(len(self._poly))] - self._poly
        self._poly_normal = np.stack([-edge[:, 1], edge[:, 0]], axis=1) / np.linalg.norm(edge, axis=1)[:, None]
        self._poly_list = self._poly.tolist()
        self._poly_edges = [(*p, *n) for p, n in zip(self._poly.tolist(), self._poly_normal.tolist())]
        self._tables: OrderedDict[int, tuple[weakref.ref[Reference], ReferenceTable]] = OrderedDict()
        self._table_cache = table_cache
        """Tables kept for references no longer alive elsewhere (those in use are always kept)."""
        self._gains = {st: self.cfg.gains(st) for st in ((True, True), (True, False), (False, True),
                                                           (False, False))}
        self._limit = self.cfg.effort_fraction * g1.EFFORT_LIMIT
        self._neg_limit = -self._limit
        self._accel_weights = {st: self.cfg.accel_weight_vector(st) for st in self._gains}
        self._q_base = pin.neutral(self._model)
        self._estimators: dict[int, ProprioEstimator] = {}
        self._dt = 1.0 / FPS
        # double-support CoM release: base (6) + leg (12) columns, base-orientation rows, weights
        self._shift_cols = np.r_[0:_NB, [_NB + j for j in _LEGS]]
        self._base_rot_rows = np.zeros((3, len(self._shift_cols)))
        self._base_rot_rows[:, 3:6] = np.eye(3)
        self._shift_hinv = np.r_[np.full(_NB, 1e3), np.ones(len(_LEGS))]
        self._shift_reg = 1e-8 * np.eye(2 * 6 + 2 + 3)
        # per support state: the joints that follow the reference acceleration, the stance ankles, the
        # whole-body solve's inverse weights (constants, looked up instead of rebuilt every tick)
        self._free = {st: _free_joints(st) for st in self._gains}
        self._ankles = {st: [j for leg, on in zip((g1.LEFT_LEG, g1.RIGHT_LEG), st) if on for j in leg[4:6]]
                        for st in self._gains}
        self._hinv = {st: np.concatenate([np.full(_NB, 1e3), 1.0 / w]) for st, w in self._accel_weights.items()}
        self._lower = np.tril_indices(self._model.nv, -1)
        self._com = self._data.com  # the container itself: attribute lookups cost µs each
        self.last: list[BalanceDiagnostics] = []
        """Diagnostics of the envs of the last `act` call, in order."""

    # -- Policy interface -----------------------------------------------------------------------
    def reset(self, env: int = 0) -> None:
        """A new episode in ``env``: its estimator starts over."""
        est = self._estimators.get(env)
        if est is not None:
            est.reset()

    def estimator(self, env: int = 0) -> ProprioEstimator:
        """The state estimator of ``env`` (made on first use)."""
        est = self._estimators.get(env)
        if est is None:
            est = self._estimators[env] = ProprioEstimator(self.cfg.estimator)
        return est

    def identity(self) -> str:
        blob = json.dumps(dataclasses.asdict(self.cfg), sort_keys=True)
        return f"builtin:balance:{hashlib.sha256(blob.encode()).hexdigest()[:16]}"

    def act(self, steps: list[StepInput]) -> tuple[list[MotorTargets], Array]:
        """`compute` for each env, bit for bit, with the two steps that are the same small linear algebra in
        every env run for all the envs at once: the estimators' attitude (the tilt EKF,
        `estimator.attitude_batch`) and the whole-body torques (`_whole_body_batch`). Every env's control law
        runs to the first, the batch runs, every law goes on to the second, and so on (`_law`)."""
        out: list[MotorTargets] = []
        actions = np.zeros((len(steps), g1.NUM_DOF))
        self.last = []
        laws = [self._law(step) for step in steps]
        asks = [next(law) for law in laws]
        attitudes = _batched(asks, lambda a: attitude_batch(*zip(*a)))
        asks = [law.send(answer) for law, answer in zip(laws, attitudes)]
        torques = _batched(asks, self._whole_body_batch)
        for k, (law, answer) in enumerate(zip(laws, torques)):
            targets, diag = _finish(law, answer)
            out.append(targets)
            self.last.append(diag)
            actions[k] = (targets.q - g1.DEFAULT_POSE) / g1.ACTION_SCALE
        return out, actions

    # -- the control law ------------------------------------------------------------------------
    def table(self, reference: Reference) -> ReferenceTable:
        """The (cached) `ReferenceTable` of a clip.

        The cache holds the table of every reference still alive (K envs on K clips never evict each
        other, whatever K: an LRU of fixed size would recompute every table on every tick once K exceeds
        it), and drops those of references gone."""
        key = id(reference)
        hit = self._tables.get(key)
        if hit is not None and hit[0]() is reference:
            self._tables.move_to_end(key)
            return hit[1]
        table = reference_table(reference, gravity=self.cfg.gravity, cop_margin=self.cfg.cop_margin,
                                momentum_preview=self.cfg.momentum_preview,
                                momentum_cap=self.cfg.momentum_preview_cap)
        self._tables[key] = (weakref.ref(reference), table)
        if len(self._tables) > self._table_cache:
            for k in [k for k, (ref, _) in self._tables.items() if ref() is None]:
                del self._tables[k]
        return table

    def compute(self, step: StepInput) -> tuple[MotorTargets, BalanceDiagnostics]:
        """Motor targets for one env at one tick, and what the controller computed on the way."""
        law = self._law(step)
        ask = next(law)
        ask = law.send(None if ask is None else ask[0].attitude(*ask[1:]))
        return _finish(law, None if ask is None else self._whole_body_torques(*ask))

    def _law(self, step: StepInput) -> Generator[Any, Any, tuple[MotorTargets, BalanceDiagnostics]]:
        """The control law of `compute` as a generator, so that `act` can run two of its steps for all envs
        at once: it yields what the estimator's attitude step needs (an `_AttitudeAsk`; None without an
        estimator) and is sent that step's (attitude, angular velocity); it yields the arguments of
        `_whole_body_torques` (a `_TorquesAsk`; None without `BalanceCfg.whole_body_dynamics`) and is sent
        the torques; it returns the targets and diagnostics. Nothing it reads of the shared pinocchio data
        is computed before a yield and read after it."""
        cfg = self.cfg
        model, data = self._model, self._data
        ref = step.reference
        f = ref.clamp(step.frame)
        table = self.table(ref)
        q = np.asarray(step.proprio.q, dtype=np.float64)
        dq = np.asarray(step.proprio.dq, dtype=np.float64)
        gyro = np.asarray(step.proprio.gyro, dtype=np.float64)
        quat = np.asarray(step.proprio.quat, dtype=np.float64)
        R_imu = quat_wxyz_to_matrix(quat)

        # 1. support phase: reference flags cross-checked with the gravity-aligned lower-sole rule (the up
        # axis of the IMU, or of the estimator where the IMU is found to wander: 1° over the 24 cm between
        # the soles is 4 mm, a good part of the 1 cm landing band)
        est = self.estimator(step.env) if cfg.estimate else None
        qp = self._q_base.copy()
        qp[7:] = q
        pin.forwardKinematics(model, data, qp)  # the soles' frames only (framesForwardKinematics' values)
        soles = [pin.updateFramePlacement(model, data, fid).homogeneous for fid in self._soles]
        sole_b = np.array([m[:3, 3] for m in soles])
        up = R_imu[2] if est is None else est.up_prediction(R_imu, gyro)
        stance = self._stance(table, f, sole_b @ up)

        # 2. state estimate (`estimator`): joint velocities, gravity direction, gyro bias; with exact
        # sensors it passes them through
        R = R_imu
        answer = None
        if est is not None:
            dq = est.joint_velocity(q, dq)
            normals = np.array([m[:3, 2] for m in soles])
            answer = yield est, R_imu, gyro, stance, normals
        else:
            yield None
        if answer is not None:
            R, gyro = answer
        trust = est.velocity.trust if est is not None else 1.0

        # 3. kinematics in the gravity-aligned frame at the base origin
        qp[3:7] = pin.Quaternion(R).coeffs()
        v = np.zeros(model.nv)
        v[3:6] = gyro
        v[_NB:] = dq
        pin.computeJointJacobians(model, data, qp)
        frames = [pin.updateFramePlacement(model, data, fid).homogeneous for fid in self._soles]  # only these
        J_c = pin.jacobianCenterOfMass(model, data, False).copy()
        c = np.array(self._com[0])
        pos = np.array([m[:3, 3] for m in frames])
        # column-major, as pinocchio's rotations come: a C-ordered copy would take another BLAS path in the
        # products below and round differently
        rot = [np.asfortranarray(m[:3, :3]) for m in frames]
        yaw = [_yaw2(Ri) for Ri in rot]
        J = [pin.getFrameJacobian(model, data, fid, _LWA) for fid in self._soles]
        if est is not None and est.flat.any() and est.tilt.level > 0.0:
            # the base rate over the period that the flat soles imply (consistent with the encoder-difference
            # velocities, and free of gyro bias), preferred to the gyro as far as the IMU is found to wander
            w_kin = -sum(est.flat_share[i] * (R.T @ (J[i][3:6, _NB:] @ dq)) for i in range(2) if est.flat[i])
            v[3:6] = w_kin + (1.0 - est.tilt.level) * (v[3:6] - w_kin)

        # 4. support weights; capture point relative to the support centre, ṙ = (J_c − J_s) v without the
        # base linear velocity
        # (the 2- and 3-vector arithmetic in plain floats, the array formulas' operations in their order:
        # the same bits at a fraction of numpy's per-call cost; the products with matrices stay numpy's)
        weights = np.array(stance, dtype=np.float64) / sum(stance)
        s = weights @ pos
        w0, w1 = weights.tolist()
        s0, s1, _ = s.tolist()
        c0, c1, c2 = c.tolist()
        r_x, r_y, r_z = c0 - s0, c1 - s1, c2 - s.item(2)
        rdot = (J_c - (weights[0] * J[0][:3] + weights[1] * J[1][:3])) @ v
        h = max(r_z, 0.2)
        omega = math.sqrt(cfg.gravity / h)
        rd_x, rd_y, _ = rdot.tolist()
        xi = np.array((r_x + rd_x / omega, r_y + rd_y / omega))
        if est is not None:
            xi = est.capture_point(xi, omega, weights, pos[:, :2], double=stance[0] and stance[1])
        if cfg.com_target == "reference":
            table_t = table.dcm_in_sole if cfg.preview else table.com_in_sole
            r_t = _soles_mean_xy(w0, w1, pos, rot, table.com_in_sole[f], s0, s1)
            xi_t = _soles_mean_xy(w0, w1, pos, rot, table_t[f], s0, s1)
        else:
            r_t = xi_t = (0.0, 0.0)
        support = self._support_polygon(s, pos, yaw, stance)
        support_list = support.tolist()
        xt_x, xt_y = _project_xy(*xi_t, support_list)
        # the CMP that makes the DCM error decay at k ω: ξ̇ = ω (ξ − cmp)
        gain = cfg.dcm_gain_uncertain + trust * (cfg.dcm_gain - cfg.dcm_gain_uncertain)
        xi_x, xi_y = xi.tolist()
        cmp_x, cmp_y = xt_x + (1.0 + gain) * (xi_x - xt_x), xt_y + (1.0 + gain) * (xi_y - xt_y)

        # 5. inverse dynamics at the measured state; the contact wrench that holds it, then the balance
        acc = np.zeros(model.nv)
        if cfg.reference_acceleration:
            acc[_NB:] = np.where(self._free[stance], table.joint_acc[f], 0.0)
        vel = v if cfg.velocity_terms else np.zeros(model.nv)
        tau_full = pin.rnea(model, data, qp, vel, acc)
        n0, n1, n2, n3, n4, n5 = _net_wrench_list(tau_full[:_NB], R, s)
        fz = max(n2, 1e-6)
        # the CoP of the holding wrench is the CoM's ground projection shifted by the reaction of the
        # swing motion; the balance law moves it by (cmp − r): CoP = CMP + that reaction offset
        cd_x, cd_y = -n4 / fz + (cmp_x - r_x), n3 / fz + (cmp_y - r_y)
        cop_x, cop_y = _project_xy(cd_x, cd_y, support_list)
        ex_x, ex_y = cd_x - cop_x, cd_y - cop_y
        n3, n4 = fz * cop_y, -fz * cop_x
        # inverted-pendulum horizontal force towards the achievable CMP, and beyond it (hip strategy)
        excess = np.array((ex_x, ex_y))
        hip = min(1.0, cfg.hip_excess_max / max(norm3(excess), 1e-9))
        cf_x = cmp_x - ex_x + cfg.hip_strategy * (ex_x * hip)
        cf_y = cmp_y - ex_y + cfg.hip_strategy * (ex_y * hip)
        k_h = cfg.horizontal_force * self._mass * omega**2
        net = np.array((n0 + k_h * (r_x - cf_x), n1 + k_h * (r_y - cf_y), fz, n3, n4, n5))
        cop = np.array((cop_x, cop_y))
        lam = self._distribute(net, s, pos, yaw, stance, cop)
        if est is not None:
            est.command(np.array((cf_x, cf_y)), lam[:, 2], self._cop_inside(lam, yaw) >= cfg.estimator.sole_edge)
        if cfg.whole_body_dynamics:
            tau = yield qp, vel, acc[_NB:], J, stance, lam
        else:
            yield None
            tau = tau_full[_NB:] - (J[0][:, _NB:].T @ lam[0] + J[1][:, _NB:].T @ lam[1])
        tau = np.minimum(np.maximum(tau, self._neg_limit), self._limit)  # np.clip's values, without its overhead

        # 6. joint targets: the reference posture, the stance ankles in torque mode; in double support
        # the posture is shifted along the CoM direction so the PD leaves the CoM to the balance law
        kp, kd = self._gains[stance]
        q_t = ref.joint_pos[f].copy()
        dq_t = ref.joint_vel[f].copy()
        if stance[0] and stance[1] and cfg.double_support_com_release:
            q_t[_LEGS] += self._com_shift(J, J_c, np.array((r_x - r_t[0], r_y - r_t[1])))
        if cfg.ankle_torque_mode:
            ankle = self._ankles[stance]
            if ankle:
                q_t[ankle] = q[ankle]
                dq_t[ankle] = 0.0  # damping only: no (noisy) velocity estimate in the command
        targets = MotorTargets(q=q_t, dq=dq_t, kp=kp.copy(), kd=kd.copy(), tau=tau, enable=True)
        diag = BalanceDiagnostics(stance=stance, weights=weights, capture_point=xi,
                                  capture_target=np.array((xt_x, xt_y)), cop=cop, cop_excess=excess,
                                  wrenches=lam, tau=tau, dcm_gain=gain,
                                  velocity_trust=trust, imu_noise=0.0 if est is None else est.tilt.level)
        return targets, diag

    def _cop_inside(self, lam: Array, yaw: list[Array]) -> Array:
        """(2,) distance (m) of each sole's commanded CoP inside its inset polygon (negative: outside; −∞
        for a sole without load)."""
        out = [-math.inf, -math.inf]
        for i, (_, _, fz, n_x, n_y, _) in enumerate(lam.tolist()):
            if fz > 1e-6:
                (y00, y01), (y10, y11) = yaw[i].tolist()
                # yaw[i].T @ (−n_y, n_x), then / fz: numpy's sums of the same products, in floats
                lx, ly = (y00 * -n_y + y10 * n_x) / fz, (y01 * -n_y + y11 * n_x) / fz
                out[i] = min((lx - px) * nx + (ly - py) * ny for px, py, nx, ny in self._poly_edges)
        return np.array(out)

    def _whole_body_torques(self, qp: Array, vel: Array, acc_des: Array, J: list[Array],
                            stance: tuple[bool, bool], lam: Array) -> Array:
        """Joint torques of the full floating-base dynamics for the commanded contact wrenches.

        The wrenches fix the robot's centroidal momentum rate; the joint accelerations that go with it
        (base rows of ``M a + h = Sᵀ τ + Σ Jᵢᵀ λᵢ`` and the support soles fixed, ``Jᵢ a = 0``) are the
        weighted least-norm deviation from ``acc_des`` (`BalanceCfg.accel_weights`): cheap stance ankles
        make the whole body pivot about them (ankle strategy); a CMP the feet cannot provide is found
        in the next cheapest joints — the stance hip and the waist (hip strategy). Then
        ``τ = (M a + h)_j − Σ J_{i,j}ᵀ λᵢ`` (`_whole_body_batch` of this one env).
        """
        return self._whole_body_batch([(qp, vel, acc_des, J, stance, lam)])[0]

    def _whole_body_batch(self, asks: Sequence[_TorquesAsk]) -> list[Array]:
        """`_whole_body_torques` of several envs at once, bit for bit: pinocchio's mass matrix and bias
        forces per env, then the least-norm solve of all envs with as many support soles in stacked
        products (``np.matmul`` runs the same BLAS kernel per env as the 2-d products) and one batched
        LAPACK solve."""
        model, data = self._model, self._data
        zero = np.zeros(model.nv)
        Ms, hs = [], []
        groups: dict[int, list[int]] = {}
        for k, (qp, vel, _acc, _J, stance, _lam) in enumerate(asks):
            M = pin.crba(model, data, qp) + 0.0  # the upper triangle (pinocchio fills only that), + 0.0 as in
            M[self._lower] = M.T[self._lower]   # triu(M) + triu(M, 1).T, bit for bit
            Ms.append(M)
            hs.append(pin.rnea(model, data, qp, vel, zero))
            groups.setdefault(int(stance[0]) + int(stance[1]), []).append(k)
        out: list[Array] = [zero] * len(asks)
        for n_rows, idx in groups.items():
            m = len(idx)
            rows = [[i for i in range(2) if asks[k][4][i]] for k in idx]
            M = np.array([Ms[k] for k in idx])
            h = np.array([hs[k] for k in idx])
            Js = [np.array([asks[k][3][r[j]] for k, r in zip(idx, rows)]) for j in range(n_rows)]  # (m, 6, nv)
            lams = [np.array([asks[k][5][r[j]] for k, r in zip(idx, rows)])[:, :, None] for j in range(n_rows)]
            wrench_b: Array | int = 0  # sum(...) over the support soles, as the 1-env formula adds them
            for Jj, lj in zip(Js, lams):
                wrench_b = wrench_b + (np.ascontiguousarray(Jj[:, :, :_NB]).transpose(0, 2, 1) @ lj)[:, :, 0]
            E = np.concatenate([M[:, :_NB], *Js], axis=1)
            d = np.zeros((m, E.shape[1]))
            d[:, :_NB] = wrench_b - h[:, :_NB]
            x0 = np.zeros((m, model.nv))
            x0[:, _NB:] = np.array([asks[k][2] for k in idx])
            EH = E * np.array([self._hinv[asks[k][4]] for k in idx])[:, None, :]
            sol = _solve_rows(EH @ E.transpose(0, 2, 1), d - (E @ x0[:, :, None])[:, :, 0])
            x = x0 + (EH.transpose(0, 2, 1) @ sol[:, :, None])[:, :, 0]
            joint: Array | int = 0
            for Jj, lj in zip(Js, lams):
                joint = joint + (np.ascontiguousarray(Jj[:, :, _NB:]).transpose(0, 2, 1) @ lj)[:, :, 0]
            tau = ((M[:, _NB:] @ x[:, :, None])[:, :, 0] + h[:, _NB:]) - joint
            for j, k in enumerate(idx):
                out[k] = tau[j]
        return out

    def _com_shift(self, J: list[Array], J_c: Array, d: Array) -> Array:
        """Leg-joint displacement (12,) that moves the CoM horizontally by ``d`` with both soles fixed
        and the pelvis orientation kept: the least-norm solution of the linearized constraints."""
        cols = self._shift_cols
        A = np.concatenate([J[0][:, cols], J[1][:, cols], J_c[:2, cols], self._base_rot_rows])
        b = np.zeros(A.shape[0])
        b[12:14] = d
        Hinv = self._shift_hinv
        AH = A * Hinv
        x = AH.T @ _solve(AH @ A.T + self._shift_reg, b)
        return np.asarray(x[6:])

    def _stance(self, table: ReferenceTable, f: int, sole_height: Array) -> tuple[bool, bool]:
        """Support feet: the reference's flags (of its `ReferenceTable`), overruled where the measurement
        clearly disagrees."""
        ref_l, ref_r = table.support[f]
        h_l, h_r = sole_height.tolist()
        dh = h_l - h_r  # > 0: left sole higher
        band = self.cfg.support_band
        meas_l, meas_r = (True, True) if abs(dh) <= band else (dh < 0.0, dh > 0.0)
        if ref_l and ref_r:
            if table.landing[f] and meas_l and meas_r and abs(dh) > self.cfg.landing_band:
                return dh < 0.0, dh > 0.0  # the swing foot is coming down but has not landed yet
            return meas_l, meas_r  # a foot still (or already) clearly up is not a support
        if ref_l or ref_r:
            if meas_l and meas_r:
                return ref_l, ref_r  # the swing foot is near the floor: unload it / keep it unloaded
            return meas_l, meas_r  # the measurement says one foot, maybe not the reference's
        return meas_l, meas_r  # no support in the reference (a flight phase): the measurement decides

    def _support_polygon(self, s: Array, pos: Array, yaw: list[Array], stance: tuple[bool, bool]) -> Array:
        """The inset support polygon relative to ``s`` (xy, gravity-aligned axes)."""
        pts = [(pos[i, :2] - s[:2]) + self._poly @ yaw[i].T for i in range(2) if stance[i]]
        if len(pts) == 1:
            return pts[0]
        return np.array(_convex_hull([(x, y) for x, y in np.concatenate(pts).tolist()]))

    def _distribute(self, net: Array, s: Array, pos: Array, yaw: list[Array], stance: tuple[bool, bool],
                    cop: Array) -> Array:
        """Split the net wrench (at ``s``) over the support soles, each sole's CoP in its polygon.

        Double support: the vertical load goes to the soles in proportion to where the CoP lies on the
        segment between them (lever rule); what moment the load split leaves is shared in the same
        proportion, so both soles' CoPs have the same offset across that segment.
        """
        # plain floats (the 2-vector dot products and the products with a yaw's transpose are, in numpy,
        # the same sums of the same products: the same bits); the products with a yaw itself stay numpy's
        (p00, p01, _), (p10, p11, _) = pos.tolist()
        if stance[0] and stance[1]:
            d0, d1 = p00 - p10, p01 - p11
            (cx, cy), (s0, s1) = cop.tolist(), s[0:2].tolist()
            e0, e1 = cx + s0 - p10, cy + s1 - p11
            alpha = (e0 * d0 + e1 * d1) / max(d0 * d0 + d1 * d1, 1e-9)
            alpha = 0.0 if alpha < 0.0 else (1.0 if alpha > 1.0 else alpha)  # np.clip's result, in floats
            w = np.array([alpha, 1.0 - alpha])
        else:
            w = np.array([1.0 if stance[0] else 0.0, 1.0 if stance[1] else 0.0])
        rows = _split_wrench(net, s, pos, w).tolist()
        for i, wi in enumerate(w.tolist()):
            row = rows[i]
            fz = row[2]
            if wi <= 0.0 or fz <= 1e-6:
                row[3] = row[4] = 0.0
                continue
            # the sole's CoP offset d (xy, from its centre): n_x = fz d_y, n_y = −fz d_x
            dx, dy = -row[4] / fz, row[3] / fz
            (y00, y01), (y10, y11) = yaw[i].tolist()
            lx, ly = y00 * dx + y10 * dy, y01 * dx + y11 * dy  # yaw[i].T @ d
            d_w = (yaw[i] @ np.array(_project_xy(lx, ly, self._poly_list))).tolist()
            row[3] = fz * d_w[1]
            row[4] = -fz * d_w[0]
        lam = np.array(rows)
        return lam


_AttitudeAsk = tuple[ProprioEstimator, Array, Array, tuple[bool, bool], Array]
"""What a control law asks of its estimator's attitude step: the estimator and the step's arguments."""
_TorquesAsk = tuple[Array, Array, Array, list[Array], tuple[bool, bool], Array]
"""What a control law asks of the whole-body torques: `BalanceController._whole_body_torques`' arguments."""


def _batched(asks: list[Any], run: Callable[[list[Any]], list[Any]]) -> list[Any]:
    """``run`` on the asks that are not None, at once; its answers in their places (None elsewhere)."""
    todo = [k for k, ask in enumerate(asks) if ask is not None]
    answers: list[Any] = [None] * len(asks)
    if todo:
        for k, answer in zip(todo, run([asks[k] for k in todo])):
            answers[k] = answer
    return answers


def _finish(law: Generator[Any, Any, tuple[MotorTargets, BalanceDiagnostics]],
            answer: Array | None) -> tuple[MotorTargets, BalanceDiagnostics]:
    """Send a control law its last step's answer and run it to its end: its result."""
    try:
        law.send(answer)
    except StopIteration as done:
        return done.value  # type: ignore[no-any-return]
    raise RuntimeError("a balance control law yielded more than twice")


def _free_joints(stance: tuple[bool, bool]) -> npt.NDArray[np.bool_]:
    """(29,) the joints that carry no weight in a support state: all but the stance legs'."""
    free = np.ones(g1.NUM_DOF, dtype=bool)
    for leg, on in zip((g1.LEFT_LEG, g1.RIGHT_LEG), stance):
        if on:
            free[list(leg)] = False
    return free


def _solve_rows(A: Array, b: Array) -> Array:
    """`_solve` of m systems (m, n, n) and vectors (m, n) at once (the gufunc loops over them with the same
    LAPACK call per system); a singular system goes through `_solve` for its error."""
    if _SOLVE1 is None:
        return np.asarray(np.linalg.solve(A, b[:, :, None])[:, :, 0])
    x: Array = _SOLVE1(A, b, signature="dd->d")
    if not np.isfinite(x).all():
        for j in range(len(A)):
            x[j] = _solve(A[j], b[j])
    return x


def _solve(A: Array, b: Array) -> Array:
    """``np.linalg.solve(A, b)`` for one (n, n) system and a vector: its LAPACK gufunc called directly (the
    same bits), without the ≈ 10 µs of the wrapper's checks and error-state context; a singular system
    (non-finite result) goes through `np.linalg.solve` for its error."""
    if _SOLVE1 is None:
        return np.asarray(np.linalg.solve(A, b))
    x: Array = _SOLVE1(A, b, signature="dd->d")
    if not np.isfinite(x).all():
        return np.asarray(np.linalg.solve(A, b))
    return x


def _yaw2(R: Array) -> Array:
    """The 2-D rotation of a frame's heading (its x axis projected onto the horizontal plane)."""
    cx, sx = float(R[0, 0]), float(R[1, 0])
    n = math.hypot(cx, sx)
    if n < 1e-9:
        return np.eye(2)
    cx, sx = cx / n, sx / n
    return np.array(((cx, -sx), (sx, cx)))
