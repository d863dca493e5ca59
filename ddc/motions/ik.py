"""Whole-body inverse kinematics of the G1 standing on one foot.

Choice of method — per-frame weighted least squares solved by Levenberg–Marquardt, warm-started from
the previous frame, followed by an exact projection onto the hard constraints:

- **The support foot is exact by construction.** The 29 joint angles are the only unknowns; the
  floating base is never a free variable but is recomputed from them at every evaluation so that the
  support foot's ankle-roll frame sits exactly at its fixed world pose (``base = T_foot* · T_base→foot⁻¹``).
  Every task Jacobian is therefore the *constrained* one, ``J_q − J_b J_s,b⁻¹ J_s,q`` (the base motion
  that keeps the support foot still). The reference cannot slip: the support foot is fixed to
  floating-point precision.
- **Hard constraints: penalty, then projection.** The horizontal true CoM (`centerOfMass`) and, in
  double support, the other foot's full pose enter the least squares with a large weight; once the
  solve has converged, a few minimum-norm Newton steps on those constraints alone drive them to ~1e-12.
  (An SQP/KKT treatment of the same equalities was tried first and chattered: it ignores the
  constraints' curvature, which matters exactly when the soft tasks pull hard against them — deep
  squats. Penalty + LM always descends; the projection then restores exactness, and because the
  penalty residual is tiny and smooth in time, so is the correction.)
- **Soft tasks carry the motion design** (pelvis height and orientation, swing-foot sole-centre
  position and orientation, joint posture); the posture term makes each frame's problem strictly convex,
  so the converged solution is a smooth function of the smooth (minimum-jerk) task references — which
  is what makes the joint trajectories smooth.
- **Joint limits**: a barrier that is zero outside a band inside each limit and grows as depth^1.5 in
  residual form (w·d³ in cost), so its gradient and curvature are continuous and Gauss–Newton does not
  chatter across the band edge; plus a hard clip at the (slightly shrunk) limits as a backstop. The
  same barrier keeps a flexed hip from adducting into the pelvis shell (`COUPLED_LIMITS`, a linear
  joint-space limit measured on the real meshes).

A QP with CoM inequalities would buy little: the CoM *target* is chosen inside the support polygon with
a margin, so an equality is both simpler and exactly as safe.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ddc.robot import g1, kinematics
from ddc.robot.feet import SOLE_CENTER_FOOT

Array = npt.NDArray[np.float64]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
N = g1.NUM_DOF


@dataclass(frozen=True)
class _Frames:
    pelvis: int
    feet: tuple[int, int]


@functools.cache
def _frames() -> _Frames:
    model = kinematics.pin_model()

    def fid(name: str) -> int:
        return int(model.getFrameId(name, pin.FrameType.BODY))

    return _Frames(pelvis=fid(g1.ROOT_BODY), feet=(fid(g1.FOOT_BODIES[0]), fid(g1.FOOT_BODIES[1])))


@dataclass(kw_only=True)
class FrameTargets:
    """What one frame of the motion asks of the IK (world frame, z up; the support foot is implied)."""

    com_xy: Array
    """Horizontal CoM target (m) — hard."""
    posture: Array
    """Joint-space reference (29, rad) pulled on by ``posture_weight``."""
    posture_weight: Array
    """Per-joint weight of the posture term (29)."""
    pelvis_z: float | None = None
    """Pelvis (root) height target (m)."""
    pelvis_z_weight: float = 0.0
    pelvis_rot: Array | None = None
    """Pelvis orientation target (3 × 3, pelvis → world)."""
    pelvis_rot_weight: Array = field(default_factory=lambda: np.zeros(3))
    """Weight on the world-axis components (x, y, z) of the pelvis orientation error."""
    swing_pose: pin.SE3 | None = None
    """Hard: the other foot's exact world pose (double support)."""
    swing_pos: Array | None = None
    """Soft target of the swing foot's *sole centre* (`feet.SOLE_CENTER_FOOT`): an offset from the pelvis
    origin in the *pelvis frame* (it turns with the pelvis, so a leg pose drawn in joint space stays
    reachable whatever attitude balance gives the pelvis), blended as
    ``(1−β)·swing_pos_abs + β·(p_pelvis + R_pelvis·swing_pos)``. Used when ``swing_pose`` is None."""
    swing_pos_rel: float = 1.0
    """β of the blend above: 0 = the absolute anchor only, 1 = pelvis-relative only."""
    swing_pos_abs: Array | None = None
    """Absolute (world) anchor of the blend above (3)."""
    swing_pos_weight: float = 0.0
    swing_rot: Array | None = None
    """Soft swing-foot orientation target (3 × 3)."""
    swing_rot_weight: float = 0.0


@dataclass(frozen=True, kw_only=True)
class IKSettings:
    """Solver constants."""

    hard_weight: float = 1e4
    """Penalty weight of the hard constraints before the final projection."""
    max_iters: int = 30
    tol: float = 1e-9
    """Converged when the step's max-norm is below this (rad) ..."""
    rel_tol: float = 1e-8
    """... or when a step lowers the cost by less than this fraction."""
    lm_init: float = 1e-6
    """Initial Levenberg–Marquardt damping (relative to the diagonal of JᵀJ)."""
    limit_margin: float = 0.01
    """Joints are kept this far (rad) inside their URDF range."""
    limit_zone: float = 0.12
    """Width (rad) of the band inside each (shrunk) limit where the barrier acts."""
    limit_weight: float = 50.0
    """Weight w of the barrier, w·d³ at depth d into the band."""
    projection_iters: int = 6
    coupled_zone: float = 0.08
    """Band (rad) of the barrier on the coupled joint limits (`COUPLED_LIMITS`)."""


def _coupled_limits() -> tuple[Array, Array]:
    """Linear joint-space limits ``A q ≥ b`` that the URDF's per-joint ranges miss.

    The pelvis shell wraps the hip joints: measured with the real meshes (`collision.BodyGeometry`), a
    hip flexed by f rad collides with it once adducted beyond about −0.15 rad at f = 1.5, −0.05 at 1.8,
    0 up to 2.45. The limit ``roll_out ≥ (f − 1.2)/3 − 0.2`` (one row per leg) keeps 0.05 rad from that
    boundary; ``roll_out`` is hip roll turned outward (+ left, − right), ``f = −hip_pitch``.
    """
    rows = []
    for side, out in (("left", 1.0), ("right", -1.0)):
        a = np.zeros(N)
        a[g1.JOINT_INDEX[f"{side}_hip_roll_joint"]] = out
        a[g1.JOINT_INDEX[f"{side}_hip_pitch_joint"]] = 1.0 / 3.0
        rows.append(a)
    return np.array(rows), np.full(2, -1.2 / 3.0 - 0.2)


COUPLED_LIMITS = _coupled_limits()


@dataclass
class IKResult:
    q: Array
    """pinocchio configuration (36: base xyz, quat xyzw, 29 joints)."""
    converged: bool
    iters: int
    constraint_residual: float
    """Max-norm of the hard-constraint residual at ``q`` (m / rad)."""


def _skew(v: Array) -> Array:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class SupportFootIK:
    """Whole-body IK with one foot fixed exactly at ``support_pose``.

    Args:
        support: 0 = the left foot supports, 1 = the right.
        support_pose: world pose of the support foot's ankle-roll frame.
    """

    def __init__(self, support: int, support_pose: pin.SE3, settings: IKSettings | None = None) -> None:
        self.model = kinematics.pin_model()
        self.data = self.model.createData()
        self.settings = settings or IKSettings()
        fr = _frames()
        self.support = support
        self.f_support = fr.feet[support]
        self.f_swing = fr.feet[1 - support]
        self.f_pelvis = fr.pelvis
        self.support_pose = support_pose
        lo, hi = kinematics.joint_limits()
        self.lo = lo + self.settings.limit_margin
        self.hi = hi - self.settings.limit_margin

    def place_base(self, qj: Array) -> Array:
        """Full configuration whose base puts the support foot exactly at ``support_pose``."""
        model, data = self.model, self.data
        q = np.zeros(model.nq)
        q[6] = 1.0
        q[7:] = qj
        pin.forwardKinematics(model, data, q)
        base_to_foot = pin.updateFramePlacement(model, data, self.f_support)
        world_base = self.support_pose * base_to_foot.inverse()
        q[0:3] = world_base.translation
        quat = pin.Quaternion(world_base.rotation)
        quat.normalize()
        q[3:7] = quat.coeffs()
        return q

    # -- residuals ---------------------------------------------------------------------------------

    def _evaluate(self, qj: Array, t: FrameTargets) -> tuple[Array, Array, Array, Array, Array]:
        """Weighted residual e and Jacobian J (cost ‖e‖², step J dq ≈ e), and the hard constraints'
        raw residual c and Jacobian A (A dq ≈ c), plus the full configuration."""
        s = self.settings
        model, data = self.model, self.data
        q = self.place_base(qj)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        Jcom = pin.jacobianCenterOfMass(model, data, q, False)
        com = data.com[0]
        Js = pin.getFrameJacobian(model, data, self.f_support, _LWA)
        M = -np.linalg.solve(Js[:, :6], Js[:, 6:])

        def eff(J: Array) -> Array:
            return J[:, 6:] + J[:, :6] @ M

        es: list[Array] = []
        Jrows: list[Array] = []
        cs: list[Array] = [t.com_xy - com[:2]]
        As: list[Array] = [eff(Jcom[:2])]
        swing = data.oMf[self.f_swing]
        Jsw = eff(pin.getFrameJacobian(model, data, self.f_swing, _LWA))
        if t.swing_pose is not None:
            cs.append(
                np.concatenate(
                    [
                        t.swing_pose.translation - swing.translation,
                        pin.log3(t.swing_pose.rotation @ swing.rotation.T),
                    ]
                )
            )
            As.append(Jsw)
        c = np.concatenate(cs)
        A = np.vstack(As)
        rh = np.sqrt(s.hard_weight)
        es.append(rh * c)
        Jrows.append(rh * A)

        pelvis = data.oMf[self.f_pelvis]
        Jp = eff(pin.getFrameJacobian(model, data, self.f_pelvis, _LWA))
        if t.pelvis_z is not None and t.pelvis_z_weight > 0:
            r = np.sqrt(t.pelvis_z_weight)
            es.append(r * np.array([t.pelvis_z - pelvis.translation[2]]))
            Jrows.append(r * Jp[2:3])
        if t.pelvis_rot is not None:
            r3 = np.sqrt(np.asarray(t.pelvis_rot_weight, dtype=np.float64))
            es.append(r3 * pin.log3(t.pelvis_rot @ pelvis.rotation.T))
            Jrows.append(r3[:, None] * Jp[3:6])
        if t.swing_pose is None:
            if t.swing_pos is not None and t.swing_pos_weight > 0:
                # the task point is the swing foot's sole centre, not the ankle-roll origin
                arm = swing.rotation @ SOLE_CENTER_FOOT
                point = swing.translation + arm
                Jpt = Jsw[:3] - _skew(arm) @ Jsw[3:6]
                beta = t.swing_pos_rel
                anchor = t.swing_pos_abs if t.swing_pos_abs is not None else np.zeros(3)
                offset = pelvis.rotation @ t.swing_pos
                target = (1.0 - beta) * anchor + beta * (pelvis.translation + offset)
                J_target = beta * (Jp[:3] - _skew(offset) @ Jp[3:6])
                r = np.sqrt(t.swing_pos_weight)
                es.append(r * (target - point))
                Jrows.append(r * (Jpt - J_target))
            if t.swing_rot is not None and t.swing_rot_weight > 0:
                r = np.sqrt(t.swing_rot_weight)
                es.append(r * pin.log3(t.swing_rot @ swing.rotation.T))
                Jrows.append(r * Jsw[3:6])

        rp = np.sqrt(t.posture_weight)
        es.append(rp * (t.posture - qj))
        Jrows.append(np.diag(rp))
        # barrier: residual √w·d^1.5 → cost w·d³, continuous gradient and Gauss–Newton curvature
        d_lo = np.maximum(self.lo + s.limit_zone - qj, 0.0)
        d_hi = np.maximum(qj - (self.hi - s.limit_zone), 0.0)
        active = np.flatnonzero((d_lo > 0) | (d_hi > 0))
        if active.size:
            rb = np.sqrt(s.limit_weight)
            d = d_lo[active] + d_hi[active]
            sign = np.where(d_hi[active] > 0, 1.0, -1.0)
            es.append(-rb * d**1.5)
            Jb = np.zeros((active.size, N))
            Jb[np.arange(active.size), active] = rb * 1.5 * np.sqrt(d) * sign
            Jrows.append(Jb)
        Ac, bc = COUPLED_LIMITS
        depth = bc + s.coupled_zone - Ac @ qj
        hot = depth > 0
        if hot.any():
            rb = np.sqrt(s.limit_weight)
            d = depth[hot]
            es.append(-rb * d**1.5)
            Jrows.append(-rb * 1.5 * np.sqrt(d)[:, None] * Ac[hot])
        return np.concatenate(es), np.vstack(Jrows), c, A, q

    # -- solve -------------------------------------------------------------------------------------

    def solve(self, qj0: Array, t: FrameTargets) -> IKResult:
        """Solve one frame from the warm start ``qj0`` (29 joints)."""
        s = self.settings
        qj = np.clip(np.asarray(qj0, dtype=np.float64), self.lo, self.hi)
        e, J, c, A, q = self._evaluate(qj, t)
        cost = float(e @ e)
        lam = s.lm_init
        converged = False
        it = 0
        for it in range(1, s.max_iters + 1):  # noqa: B007
            JtJ = J.T @ J
            g = J.T @ e
            diag = np.diag(JtJ).copy() + 1e-9
            accepted = False
            small = False
            for _ in range(10):
                dq = np.linalg.solve(JtJ + np.diag(lam * diag), g)
                predicted = float(dq @ g)  # the Gauss–Newton model's cost decrease (≈ twice, for λ → 0)
                if float(np.abs(dq).max()) < s.tol or predicted <= s.rel_tol * cost:
                    break
                trial = np.clip(qj + dq, self.lo, self.hi)
                e2, J2, c2, A2, q2 = self._evaluate(trial, t)
                cost2 = float(e2 @ e2)
                if cost2 <= cost * (1.0 + 1e-12):
                    accepted = True
                    small = cost - cost2 <= s.rel_tol * cost
                    qj, e, J, c, A, q, cost = trial, e2, J2, c2, A2, q2, cost2
                    lam = max(lam / 4.0, 1e-9)
                    break
                lam *= 8.0
            if not accepted or small:
                # the step is below tolerance, or no meaningful descent is left
                converged = True
                break
        qj, c, q = self._project(qj, t, c, A, q)
        return IKResult(q=q, converged=converged, iters=it, constraint_residual=float(np.abs(c).max()))

    def _project(self, qj: Array, t: FrameTargets, c: Array, A: Array, q: Array) -> tuple[Array, Array, Array]:
        """Minimum-norm Newton steps that make the hard constraints exact (joints off their clips)."""
        for _ in range(self.settings.projection_iters):
            if float(np.abs(c).max()) < 1e-12:
                break
            free = (qj > self.lo + 1e-12) & (qj < self.hi - 1e-12)
            Af = A[:, free]
            dq = np.zeros(N)
            dq[free] = Af.T @ np.linalg.solve(Af @ Af.T + 1e-14 * np.eye(Af.shape[0]), c)
            qj = np.clip(qj + dq, self.lo, self.hi)
            # the constraint Jacobian barely changes over these tiny corrections: keep A (a chord
            # Newton step), re-evaluate only the residual (forward kinematics, no Jacobians)
            c, q = self._constraints(qj, t)
        return qj, c, q

    def _constraints(self, qj: Array, t: FrameTargets) -> tuple[Array, Array]:
        """Hard-constraint residual (as in `_evaluate`) and the full configuration."""
        model, data = self.model, self.data
        q = self.place_base(qj)
        com = pin.centerOfMass(model, data, q, False)
        cs = [t.com_xy - com[:2]]
        if t.swing_pose is not None:
            swing = pin.updateFramePlacement(model, data, self.f_swing)
            cs.append(t.swing_pose.translation - swing.translation)
            cs.append(pin.log3(t.swing_pose.rotation @ swing.rotation.T))
        return np.concatenate(cs), q
