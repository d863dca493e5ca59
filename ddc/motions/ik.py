"""Whole-body inverse kinematics of the G1 standing on one foot.

Choice of method — equality-constrained, weighted damped least squares (a QP-free, KKT-solved
Gauss–Newton), per frame, warm-started from the previous frame:

- **The support foot is exact by construction.** The 29 joint angles are the only unknowns; the
  floating base is never a free variable but is recomputed from them after every step so that the
  support foot frame sits exactly at its fixed world pose (`base = T_foot* · T_base→foot⁻¹`). Every task
  Jacobian is therefore the *constrained* one, ``J_q − J_b J_s,b⁻¹ J_s,q`` (the base motion that keeps
  the support foot still). No slip is possible in the reference, to floating-point precision.
- **Hard constraints are equalities, not big weights.** The horizontal CoM (true CoM, `centerOfMass`)
  and, in double support, the other foot's full pose are rows of ``A dq = b`` solved through the KKT
  system of ``min Σ wᵢ‖Jᵢ dq − eᵢ‖² + λ‖dq‖² s.t. A dq = b``. At convergence they hold to ~1e-10, so the
  CoM margin and "both feet flat" are guaranteed rather than traded off against posture.
- **Soft tasks carry the motion design** (pelvis height and orientation, torso orientation, swing-foot
  position/orientation, joint posture); their weights are smooth functions of time, and the posture term
  makes every frame's problem strictly convex, so the converged solution is a smooth function of the
  smooth (min-jerk) task references — which is what makes the joint trajectories smooth.
- **Joint limits** by an active set: a joint whose step would leave its (slightly shrunk) range is
  pinned at the bound by an extra equality row and the step is re-solved.

A full QP (e.g. with inequality CoM constraints) would buy little here: the CoM *target* is chosen inside
the support polygon with a margin, so an equality is both simpler and exactly as safe; and a hierarchical
null-space scheme would need care at rank changes that the KKT form handles with one small damping term.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ddc.robot import g1, kinematics

Array = npt.NDArray[np.float64]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class _Frames:
    pelvis: int
    torso: int
    feet: tuple[int, int]


@functools.cache
def _frames() -> _Frames:
    model = kinematics.pin_model()

    def fid(name: str) -> int:
        return int(model.getFrameId(name, pin.FrameType.BODY))

    return _Frames(
        pelvis=fid(g1.ROOT_BODY),
        torso=fid("torso_link"),
        feet=(fid(g1.FOOT_BODIES[0]), fid(g1.FOOT_BODIES[1])),
    )


@dataclass(kw_only=True)
class FrameTargets:
    """What one frame of the motion asks of the IK (world frame, z up; the support foot is implied)."""

    com_xy: Array
    """Horizontal CoM target (m) — a hard constraint."""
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
    """Weight on the world-axis components (roll x, pitch y, yaw z) of the pelvis orientation error."""
    torso_rot: Array | None = None
    """Torso orientation target (3 × 3)."""
    torso_rot_weight: float = 0.0
    swing_pose: pin.SE3 | None = None
    """Hard: the other foot's exact world pose (double support)."""
    swing_pos: Array | None = None
    """Soft swing-foot (ankle-roll origin) position target, world (3). Used when ``swing_pose`` is None."""
    swing_pos_rel: float = 0.0
    """0: ``swing_pos`` is absolute; 1: ``swing_pos`` is an offset from the pelvis origin (world axes);
    in between, the blend ``(1−β)·absolute + β·(pelvis + offset)`` with ``swing_pos_abs``."""
    swing_pos_abs: Array | None = None
    """Absolute anchor for the blend above (world, 3)."""
    swing_pos_weight: float = 0.0
    swing_rot: Array | None = None
    """Soft swing-foot orientation target (3 × 3)."""
    swing_rot_weight: float = 0.0


@dataclass(frozen=True, kw_only=True)
class IKSettings:
    """Solver constants."""

    damping: float = 1e-6
    """λ of the ‖dq‖² term (on top of the posture term)."""
    max_iters: int = 40
    tol: float = 1e-10
    """Converged when the step's max-norm is below this (rad)."""
    limit_margin: float = 0.01
    """Joints are kept this far (rad) inside their URDF range."""
    max_step: float = 0.3
    """Step clamp (rad, max-norm) for robustness far from the solution."""


@dataclass
class IKResult:
    q: Array
    """pinocchio configuration (36: base xyz, quat xyzw, 29 joints)."""
    converged: bool
    iters: int
    constraint_residual: float
    """Max-norm of the hard-constraint residual at the solution."""


class SupportFootIK:
    """Whole-body IK with one foot fixed exactly at ``support_pose``.

    Args:
        support: 0 = left foot supports, 1 = right.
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
        self.f_torso = fr.torso
        self.support_pose = support_pose
        lo, hi = kinematics.joint_limits()
        self.lo = lo + self.settings.limit_margin
        self.hi = hi - self.settings.limit_margin

    # -- kinematics --------------------------------------------------------------------------------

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

    def _jac(self, frame: int) -> Array:
        return pin.getFrameJacobian(self.model, self.data, frame, _LWA)

    # -- solve -------------------------------------------------------------------------------------

    def solve(self, qj0: Array, t: FrameTargets) -> IKResult:
        """Solve one frame from the warm start ``qj0`` (29 joints)."""
        s = self.settings
        model, data = self.model, self.data
        qj = np.clip(np.asarray(qj0, dtype=np.float64), self.lo, self.hi)
        converged = False
        it = 0
        resid = np.inf
        for it in range(1, s.max_iters + 1):  # noqa: B007
            q = self.place_base(qj)
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            com = pin.centerOfMass(model, data, q, False)
            Jcom = pin.jacobianCenterOfMass(model, data, q, False)
            Js = self._jac(self.f_support)
            # base velocity that keeps the support foot still: v_b = M q̇
            M = -np.linalg.solve(Js[:, :6], Js[:, 6:])

            def eff(J: Array, M: Array = M) -> Array:
                return J[:, 6:] + J[:, :6] @ M

            A_rows: list[Array] = []
            b_rows: list[Array] = []
            A_rows.append(eff(Jcom[:2]))
            b_rows.append(t.com_xy - com[:2])
            swing = data.oMf[self.f_swing]
            Jsw = None
            if t.swing_pose is not None:
                Jsw = eff(self._jac(self.f_swing))
                err = np.concatenate(
                    [
                        t.swing_pose.translation - swing.translation,
                        pin.log3(t.swing_pose.rotation @ swing.rotation.T),
                    ]
                )
                A_rows.append(Jsw)
                b_rows.append(err)

            H = np.zeros((29, 29))
            g = np.zeros(29)

            def add(J: Array, e: Array, w: float | Array, H: Array = H, g: Array = g) -> None:
                w = np.asarray(w, dtype=np.float64)
                if w.ndim == 0:
                    H += float(w) * (J.T @ J)
                    g += float(w) * (J.T @ e)
                else:
                    WJ = J * w[:, None]
                    H += J.T @ WJ
                    g += WJ.T @ e

            # posture (also makes the problem strictly convex)
            H[np.diag_indices(29)] += t.posture_weight + s.damping
            g += t.posture_weight * (t.posture - qj)

            pelvis = data.oMf[self.f_pelvis]
            if t.pelvis_z is not None or t.pelvis_rot is not None or t.swing_pos_rel > 0:
                Jp = eff(self._jac(self.f_pelvis))
            if t.pelvis_z is not None and t.pelvis_z_weight > 0:
                add(Jp[2:3], np.array([t.pelvis_z - pelvis.translation[2]]), t.pelvis_z_weight)
            if t.pelvis_rot is not None:
                add(Jp[3:6], pin.log3(t.pelvis_rot @ pelvis.rotation.T), t.pelvis_rot_weight)
            if t.torso_rot is not None and t.torso_rot_weight > 0:
                torso = data.oMf[self.f_torso]
                Jt = eff(self._jac(self.f_torso))
                add(Jt[3:6], pin.log3(t.torso_rot @ torso.rotation.T), t.torso_rot_weight)
            if t.swing_pose is None and (t.swing_pos_weight > 0 or t.swing_rot_weight > 0):
                Jsw = eff(self._jac(self.f_swing))
                if t.swing_pos is not None and t.swing_pos_weight > 0:
                    beta = t.swing_pos_rel
                    anchor = t.swing_pos_abs if t.swing_pos_abs is not None else np.zeros(3)
                    if beta >= 1.0:
                        target = pelvis.translation + t.swing_pos
                    elif beta <= 0.0:
                        target = t.swing_pos
                    else:
                        target = (1 - beta) * anchor + beta * (pelvis.translation + t.swing_pos)
                    J = Jsw[:3] - beta * Jp[:3] if beta > 0 else Jsw[:3]
                    add(J, target - swing.translation, t.swing_pos_weight)
                if t.swing_rot is not None and t.swing_rot_weight > 0:
                    add(Jsw[3:6], pin.log3(t.swing_rot @ swing.rotation.T), t.swing_rot_weight)

            A = np.vstack(A_rows)
            b = np.concatenate(b_rows)
            resid = float(np.abs(b).max())
            dq = self._kkt(H, g, A, b, qj)
            step = float(np.abs(dq).max())
            if step > s.max_step:
                dq *= s.max_step / step
            qj = np.clip(qj + dq, self.lo, self.hi)
            if step < s.tol:
                converged = True
                break
        q = self.place_base(qj)
        # final residual at the returned configuration
        pin.framesForwardKinematics(model, data, q)
        com = pin.centerOfMass(model, data, q, False)
        resid = float(np.abs(t.com_xy - com[:2]).max())
        if t.swing_pose is not None:
            sw = data.oMf[self.f_swing]
            resid = max(
                resid,
                float(np.abs(t.swing_pose.translation - sw.translation).max()),
                float(np.abs(pin.log3(t.swing_pose.rotation @ sw.rotation.T)).max()),
            )
        return IKResult(q=q, converged=converged, iters=it, constraint_residual=resid)

    def _kkt(self, H: Array, g: Array, A: Array, b: Array, qj: Array) -> Array:
        """Solve the equality-constrained step, pinning joints that would cross their limits."""
        n = H.shape[0]
        pinned = np.zeros(n, dtype=bool)
        bound = np.zeros(n)
        dq = np.zeros(n)
        for _ in range(4):
            idx = np.flatnonzero(pinned)
            P = np.zeros((len(idx), n))
            P[np.arange(len(idx)), idx] = 1.0
            Aall = np.vstack([A, P])
            ball = np.concatenate([b, bound[idx] - qj[idx]])
            m = Aall.shape[0]
            K = np.zeros((n + m, n + m))
            K[:n, :n] = H
            K[:n, n:] = Aall.T
            K[n:, :n] = Aall
            K[n:, n:] = -1e-9 * np.eye(m)
            dq = np.linalg.solve(K, np.concatenate([g, ball]))[:n]
            above = (qj + dq > self.hi + 1e-12) & ~pinned
            below = (qj + dq < self.lo - 1e-12) & ~pinned
            if not (above.any() or below.any()):
                break
            bound[above] = self.hi[above]
            bound[below] = self.lo[below]
            pinned |= above | below
        return dq


def replace(t: FrameTargets, **changes: object) -> FrameTargets:
    """A copy of ``t`` with fields changed."""
    return dataclasses.replace(t, **changes)  # type: ignore[arg-type]
