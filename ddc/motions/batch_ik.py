"""Vectorized kinematics and IK of the G1 standing on one foot: every frame of a clip in one numpy pass.

The per-frame solver (`ik.SupportFootIK`) walks the frames one by one through pinocchio; most of its time
is Python overhead around small calls. Here the same problem — the same residuals, weights, barrier,
Levenberg–Marquardt and final projection onto the hard constraints — is solved for a whole batch of
frames at once, each frame its own independent least-squares problem, with forward kinematics and
Jacobians written as batched numpy over the frames:

- **Kinematics** with the pelvis (root) at the origin: joint rotations and positions by composing each
  joint's fixed placement (from the pinocchio model of the URDF) with its rotation about x, y or z.
  The support foot is then put exactly on its world pose by ``W = T_foot* · T_pelvis→foot⁻¹``, as in
  `SupportFootIK.place_base` (so the base is never a free variable).
- **Jacobians** of the support-foot-fixed tree: a joint on the support leg (between the pelvis and the
  support foot) turns everything *except* the part of the leg below it the other way round (column
  ``−a × (p − o)``); any other joint turns its subtree (``+a × (p − o)``). The CoM's column uses the
  subtree mass moments accumulated from the leaves. These are exactly the constrained Jacobians
  ``J_q − J_b J_s,b⁻¹ J_s,q`` of `ik`.

The generator solves with `jit_ik.JitIK`, the same problem compiled frame by frame (generator v6);
this numpy version is its reference (unit tests check it against pinocchio — placements, CoM, Jacobians
by finite differences, solutions of the per-frame solver — and `jit_ik` against it), and its
kinematics (`forward`, `joint_placements`, `leg_in_pelvis`) are used throughout.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ddc.motions.ik import COUPLED_LIMITS, FrameTargets, IKSettings
from ddc.robot import g1, kinematics
from ddc.robot.feet import SOLE_CENTER_FOOT

Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
N = g1.NUM_DOF
BATCH_STEPS = 30
"""Most Levenberg–Marquardt steps per frame of a batched solve."""
LM_DOWN = 4.0
"""Levenberg–Marquardt damping is divided by this after an accepted step ..."""
LM_UP = 8.0
"""... and multiplied by this after a rejected one (tried: 10/4, 3/2, 10/10 all need more evaluations)."""
BATCH_REL_TOL = 1e-5
"""A frame stops when a step would lower its cost by less than this fraction. The per-frame problems
are flat along the posture term's valleys and Gauss–Newton converges on them only linearly: going from
1e-5 to 1e-7 costs ~1.6× the steps and moves joints by ≲ 0.03 rad — a shift of the frame's optimum
along a smooth valley, far below what the joint-rate bounds or a tracking policy can tell apart."""


@dataclass(frozen=True)
class _Tree:
    parent: npt.NDArray[np.int64]
    """Parent joint of each joint (index 1 = the pelvis / root; 0 = the world)."""
    axis: npt.NDArray[np.int64]
    """Rotation axis (0 x, 1 y, 2 z) of each revolute joint (joints 2..30 = q indices 0..28)."""
    local_R: Array
    local_p: Array
    mass: Array
    lever: Array
    total_mass: float
    leg: tuple[tuple[int, ...], tuple[int, ...]]
    """Joint indices (2..30) of the left and right leg, hip to ankle roll."""
    foot: tuple[int, int]
    """Joint index of each foot's ankle-roll link (its body frame coincides with the joint)."""
    plain: npt.NDArray[np.bool_]
    """Joints whose placement in their parent has no rotation (``local_R`` is exactly the identity)."""


@functools.cache
def _tree() -> _Tree:
    import pinocchio as pin

    model = kinematics.pin_model()
    nj = model.njoints
    axis = np.full(nj, -1, np.int64)
    for j in range(2, nj):
        name = model.joints[j].shortname()
        if name not in ("JointModelRX", "JointModelRY", "JointModelRZ"):  # pragma: no cover - G1 has none
            raise TypeError(f"joint {model.names[j]}: unsupported type {name}")
        axis[j] = "XYZ".index(name[-1])
        if model.joints[j].idx_q != 7 + j - 2:  # pragma: no cover - the URDF's joint order
            raise ValueError("joint order of the model does not match the configuration order")
    local_R = np.stack([np.asarray(model.jointPlacements[j].rotation) for j in range(nj)])
    local_p = np.stack([np.asarray(model.jointPlacements[j].translation) for j in range(nj)])
    mass = np.array([model.inertias[j].mass for j in range(nj)])
    lever = np.stack([np.asarray(model.inertias[j].lever) for j in range(nj)])
    feet_j = []
    for body in g1.FOOT_BODIES:
        f = model.frames[model.getFrameId(body, pin.FrameType.BODY)]
        if np.abs(np.asarray(f.placement.homogeneous) - np.eye(4)).max() > 1e-12:  # pragma: no cover
            raise ValueError(f"{body}: body frame off its joint; not supported")
        feet_j.append(int(f.parentJoint))
    legs = []
    for side in ("left", "right"):
        legs.append(tuple(int(model.getJointId(f"{side}_{n}_joint")) for n in
                          ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")))
    return _Tree(parent=np.array(model.parents, np.int64), axis=axis, local_R=local_R, local_p=local_p, mass=mass,
                 lever=lever, total_mass=float(mass.sum()), leg=(legs[0], legs[1]), foot=(feet_j[0], feet_j[1]),
                 plain=np.array([bool(np.array_equal(r, np.eye(3))) for r in local_R]))


def _turn(M: Array, axis: int, angle: Array) -> Array:
    """``M @ Rot_axis(angle)`` for (B, 3, 3) ``M``: only two columns mix."""
    c, sn = np.cos(angle)[:, None], np.sin(angle)[:, None]
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out = M.copy()
    out[:, :, i] = c * M[:, :, i] + sn * M[:, :, j]
    out[:, :, j] = c * M[:, :, j] - sn * M[:, :, i]
    return out


def _cross(a: Array, b: Array) -> Array:
    """Cross products along the last axis (broadcast), without `np.cross`'s overhead."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _matvec(M: Array, v: Array) -> Array:
    """(B, 3, 3) @ (3,) → (B, 3)."""
    return (M.reshape(-1, 3) @ v).reshape(M.shape[:-1])


def skew(v: Array) -> Array:
    """(B, 3, 3) cross-product matrices of (B, 3) vectors."""
    S = np.zeros((*v.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def log3(R: Array) -> Array:
    """(B, 3) rotation vectors of (B, 3, 3) rotation matrices (robust near 0 and π)."""
    tr = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) * 0.5, -1.0, 1.0)
    theta = np.arccos(tr)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    s = np.sin(theta)
    small = theta < 1e-6
    scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1.0, s)))
    out = w * scale[..., None]
    near_pi = theta > np.pi - 1e-3
    if np.any(near_pi):  # axis from the symmetric part: R + I = 2 a aᵀ at θ = π
        for b in np.flatnonzero(near_pi):
            M = 0.5 * (R[b] + np.eye(3))
            k = int(np.argmax(np.diag(M)))
            a = M[:, k] / np.sqrt(max(M[k, k], 1e-300))
            if a @ w[b] < 0:
                a = -a
            out[b] = a * theta[b]
    return out


def quat_xyzw(R: Array) -> Array:
    """(B, 4) unit quaternions (x, y, z, w; w ≥ 0) of (B, 3, 3) rotation matrices."""
    B = R.shape[0]
    q = np.empty((B, 4))
    tr = np.trace(R, axis1=1, axis2=2)
    for b in range(B):
        m = R[b]
        if tr[b] > 0:
            s = 2.0 * np.sqrt(tr[b] + 1.0)
            q[b] = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
        else:
            i = int(np.argmax(np.diag(m)))
            j, k = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-300))
            v = np.empty(4)
            v[i] = 0.25 * s
            v[j] = (m[j, i] + m[i, j]) / s
            v[k] = (m[k, i] + m[i, k]) / s
            v[3] = (m[k, j] - m[j, k]) / s
            q[b] = v
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q


@dataclass
class Kin:
    """Batched kinematics of B configurations. Joint rotations / origins are in the *pelvis* frame; the
    world placement of the pelvis (``base_R``, ``base_p``) puts the support foot on its pose."""

    R: Array
    """(J, B, 3, 3) joint rotations, pelvis frame."""
    p: Array
    """(J, B, 3) joint origins, pelvis frame."""
    com_local: Array
    """(J, B, 3) body CoMs, pelvis frame."""
    base_R: Array
    base_p: Array
    com: Array
    """(B, 3) whole-body CoM, world."""

    def world_R(self, j: int) -> Array:
        return self.base_R @ self.R[j]

    def world_p(self, j: int) -> Array:
        return np.einsum("bij,bj->bi", self.base_R, self.p[j]) + self.base_p


@dataclass(frozen=True)
class _Group:
    """Joints at the same depth below the pelvis turning about the same axis: placed in one pass."""

    joints: npt.NDArray[np.int64]
    parents: npt.NDArray[np.int64]
    axis: int
    plain: bool
    """No joint of the group has a rotated placement."""
    local_R: Array
    local_p: Array
    """(G, 3, 1) placement translations."""


@functools.cache
def _groups() -> tuple[_Group, ...]:
    t = _tree()
    J = t.parent.shape[0]
    depth = np.zeros(J, np.int64)
    for j in range(2, J):
        depth[j] = depth[t.parent[j]] + 1
    out = []
    for d in range(1, int(depth.max()) + 1):
        for ax in range(3):
            js = np.flatnonzero((depth == d) & (t.axis == ax))
            if js.size:
                out.append(_Group(joints=js, parents=t.parent[js], axis=ax, plain=bool(t.plain[js].all()),
                                  local_R=t.local_R[js], local_p=t.local_p[js][:, :, None]))
    return tuple(out)


_COLUMNS = ((1, 2), (2, 0), (0, 1))
"""The two columns of a rotation matrix that a turn about x, y or z mixes."""


def _pelvis_frame(qj: Array) -> tuple[Array, Array]:
    """Joint rotations (J, B, 3, 3) and origins (J, B, 3) in the pelvis frame of joints ``qj`` (B, 29).

    The joints are placed a group at a time (`_groups`: same depth, same axis — the two legs', the two
    arms' joints together), each as ``R = R_parent · R_placement · Rot_axis(q)`` and
    ``p = p_parent + R_parent · p_placement`` (the same products joint by joint would give)."""
    t = _tree()
    B = qj.shape[0]
    J = t.parent.shape[0]
    R = np.empty((J, B, 3, 3))
    p = np.empty((J, B, 3))
    R[1] = np.eye(3)
    p[1] = 0.0
    cq, sq = np.cos(qj.T), np.sin(qj.T)
    for g in _groups():
        G = g.joints.size
        Rp = R[g.parents]
        # most joint placements do not rotate (R · I is R, bit for bit: skip the product)
        fixed = Rp if g.plain else (Rp.reshape(G, B * 3, 3) @ g.local_R).reshape(G, B, 3, 3)
        c, sn = cq[g.joints - 2][:, :, None], sq[g.joints - 2][:, :, None]
        i, k = _COLUMNS[g.axis]
        out = fixed.copy()
        out[..., i] = c * fixed[..., i] + sn * fixed[..., k]
        out[..., k] = c * fixed[..., k] - sn * fixed[..., i]
        R[g.joints] = out
        p[g.joints] = p[g.parents] + (Rp.reshape(G, B * 3, 3) @ g.local_p).reshape(G, B, 3)
    return R, p


def quat_matrix(quat_xyzw: Array) -> Array:
    """(B, 3, 3) rotation matrices of (B, 4) quaternions (x, y, z, w; normalized here)."""
    q = np.asarray(quat_xyzw, np.float64)
    x, y, z, w = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def joint_placements(q: Array) -> tuple[Array, Array]:
    """World rotations (J, B, 3, 3) and origins (J, B, 3) of every joint (pinocchio's joint indices; 1 =
    the root) of pinocchio configurations ``q`` (B, 36: base xyz, quaternion xyzw, joints) — pinocchio's
    ``data.oMi`` for a whole clip in one pass. Index 0 (the world) is left unset."""
    q = np.asarray(q, np.float64)
    R, p = _pelvis_frame(q[:, 7:])
    base_R = quat_matrix(q[:, 3:7])
    Rw = np.einsum("bij,kbjl->kbil", base_R, R)
    pw = np.einsum("bij,kbj->kbi", base_R, p) + q[None, :, :3]
    return Rw, pw


def forward(qj: Array, support: int, support_R: Array, support_p: Array) -> Kin:
    """Kinematics of the configurations ``qj`` (B, 29) with the support foot's ankle-roll frame at
    (``support_R``, ``support_p``) in the world."""
    t = _tree()
    R, p = _pelvis_frame(qj)
    f = t.foot[support]
    WR = support_R @ np.swapaxes(R[f], 1, 2)
    Wp = support_p - np.einsum("bij,bj->bi", WR, p[f])
    c = p.copy()
    c[1:] += (R[1:] @ t.lever[1:, None, :, None])[..., 0]
    com_pel = np.einsum("k,kbi->bi", t.mass[1:], c[1:]) / t.total_mass
    com = np.einsum("bij,bj->bi", WR, com_pel) + Wp
    return Kin(R=R, p=p, com_local=c, base_R=WR, base_p=Wp, com=com)


def leg_in_pelvis(side: int, leg_q: Array) -> tuple[Array, Array]:
    """Rotation (B, 3, 3) and origin (B, 3) of leg ``side``'s (0 left, 1 right) ankle-roll frame in the
    pelvis frame, for its six joint angles ``leg_q`` (B, 6; hip pitch … ankle roll)."""
    t = _tree()
    B = leg_q.shape[0]
    R = np.broadcast_to(np.eye(3), (B, 3, 3))
    p = np.zeros((B, 3))
    for n, j in enumerate(t.leg[side]):
        fixed = (R.reshape(-1, 3) @ t.local_R[j]).reshape(B, 3, 3)
        p = p + _matvec(R, t.local_p[j])
        R = _turn(fixed, int(t.axis[j]), leg_q[:, n])
    return R, p


@dataclass(frozen=True)
class _JacobianStatic:
    """What `jacobians` needs of the tree for one support side (joints 2..J-1 unless noted)."""

    joints: npt.NDArray[np.int64]
    axis: npt.NDArray[np.int64]
    sup: npt.NDArray[np.bool_]
    """On the support leg (between the pelvis and the support foot)."""
    sign: Array
    """(29, 1, 1): −1 on the support leg, +1 elsewhere."""
    sw: Array
    """(29, 1, 1): moves the swing foot (support or swing leg)."""
    m: Array
    """(29, 1, 1): the mass each joint turns (its subtree, or on the support leg everything else)."""


@functools.cache
def _jacobian_static(support: int) -> _JacobianStatic:
    t = _tree()
    J = t.parent.shape[0]
    sup = np.zeros(J, bool)
    sup[list(t.leg[support])] = True
    on_swing = np.zeros(J, bool)
    on_swing[list(t.leg[1 - support])] = True
    msub = t.mass.copy()
    for j in range(J - 1, 1, -1):
        msub[t.parent[j]] += msub[j]
    joints = np.arange(2, J)
    return _JacobianStatic(
        joints=joints, axis=t.axis[2:].copy(), sup=sup[2:], sign=np.where(sup[2:], -1.0, 1.0)[:, None, None],
        sw=(sup[2:] | on_swing[2:]).astype(np.float64)[:, None, None],
        m=np.where(sup[2:], t.total_mass - msub[2:], msub[2:])[:, None, None])


def jacobians(k: Kin, support: int) -> tuple[Array, Array, Array, Array, Array]:
    """Constrained Jacobians (B, ·, 29), world axes: pelvis (6: linear, angular), swing foot (6), CoM
    (3); and the swing foot's world position and rotation."""
    t = _tree()
    st = _jacobian_static(support)
    f_sw = t.foot[1 - support]
    B = k.R.shape[1]
    axes = k.R[st.joints[:, None], np.arange(B)[None, :], :, st.axis[:, None]]  # (29, B, 3) pelvis frame
    O = k.p[2:]
    sign = st.sign
    # subtree mass moments for the CoM (leaves to root, as a sum over each joint's subtree)
    moment = t.mass[1:, None, None] * k.com_local[1:]
    moment = np.concatenate([np.zeros((1, *moment.shape[1:])), moment])
    for j in range(len(t.parent) - 1, 1, -1):
        moment[t.parent[j]] += moment[j]
    total_moment = moment[1]
    V = np.where(st.sup[:, None, None], total_moment[None] - moment[2:], moment[2:])
    cols_c = sign * _cross(axes, V - st.m * O) / t.total_mass
    pel = st.sup[:, None, None]
    cols_pl = pel * sign * _cross(axes, -O)
    cols_pa = pel * sign * axes
    sw = st.sw
    cols_sl = sw * sign * _cross(axes, k.p[f_sw][None] - O)
    cols_sa = sw * sign * axes
    WR = k.base_R

    def world(cols: Array) -> Array:  # (29, B, 3) pelvis frame → (B, 3, 29) world
        return WR @ np.transpose(cols, (1, 2, 0))

    Jp = np.concatenate([world(cols_pl), world(cols_pa)], axis=1)
    Jsw = np.concatenate([world(cols_sl), world(cols_sa)], axis=1)
    Jc = world(cols_c)
    return Jp, Jsw, Jc, k.world_p(f_sw), k.world_R(f_sw)


@dataclass(kw_only=True)
class BatchTargets:
    """The per-frame IK targets (`ik.FrameTargets`) of B frames, stacked."""

    com_xy: Array
    posture: Array
    posture_weight: Array
    pelvis_z: Array
    pelvis_z_weight: float
    pelvis_rot: Array
    pelvis_rot_weight: Array
    double: BoolArray
    """(B,) the swing foot's pose is a hard constraint (double support)."""
    swing_pose_R: Array
    swing_pose_p: Array
    swing_pos: Array
    swing_pos_rel: Array
    swing_pos_abs: Array
    swing_pos_weight: Array
    swing_rot: Array
    swing_rot_weight: Array


def _bdot(A: Array, v: Array) -> Array:
    return np.einsum("bij,bj->bi", A, v)


class BatchIK:
    """`ik.SupportFootIK`'s problem for a batch of frames at once."""

    def __init__(self, support: int, support_R: Array, support_p: Array, settings: IKSettings | None = None) -> None:
        self.support = support
        self.support_R = np.asarray(support_R, np.float64)
        self.support_p = np.asarray(support_p, np.float64)
        self.settings = settings or IKSettings()
        lo, hi = kinematics.joint_limits()
        self.lo = lo + self.settings.limit_margin
        self.hi = hi - self.settings.limit_margin

    def kin(self, qj: Array) -> Kin:
        return forward(qj, self.support, self.support_R, self.support_p)

    def configurations(self, qj: Array) -> Array:
        """(B, 36) pinocchio configurations (base xyz, quaternion xyzw, joints)."""
        k = self.kin(qj)
        return np.concatenate([k.base_p, quat_xyzw(k.base_R), qj], axis=1)

    def _constraints(self, k: Kin, t: BatchTargets) -> Array:
        """(B, 8) hard-constraint residuals: CoM xy, and (double support) the swing foot's pose."""
        f_sw = _tree().foot[1 - self.support]
        c = np.zeros((k.com.shape[0], 8))
        c[:, :2] = t.com_xy - k.com[:, :2]
        d = t.double
        if d.any():
            c[d, 2:5] = t.swing_pose_p[d] - k.world_p(f_sw)[d]
            c[d, 5:8] = log3(t.swing_pose_R[d] @ np.swapaxes(k.world_R(f_sw)[d], 1, 2))
        return c

    def residual(self, qj: Array, t: BatchTargets, k: Kin | None = None) -> tuple[Array, Array, Kin]:
        """The weighted task residual e (B, m) of `evaluate` (the same numbers) and the hard-constraint
        residual c (B, 8), from forward kinematics only (no Jacobians): what judging a trial step needs."""
        s = self.settings
        k = self.kin(qj) if k is None else k
        f_sw = _tree().foot[1 - self.support]
        B = qj.shape[0]
        c = self._constraints(k, t)
        rows_e = [np.sqrt(s.hard_weight) * c]
        rz = np.sqrt(t.pelvis_z_weight)
        rows_e.append(rz * (t.pelvis_z - k.base_p[:, 2])[:, None])
        r3 = np.sqrt(np.asarray(t.pelvis_rot_weight, np.float64))
        rows_e.append(r3 * log3(t.pelvis_rot @ np.swapaxes(k.base_R, 1, 2)))
        single = ~t.double
        R_sw = k.world_R(f_sw)
        arm = _bdot(R_sw, np.broadcast_to(SOLE_CENTER_FOOT, (B, 3)))
        point = k.world_p(f_sw) + arm
        beta = t.swing_pos_rel[:, None]
        offset = _bdot(k.base_R, t.swing_pos)
        target = (1.0 - beta) * t.swing_pos_abs + beta * (k.base_p + offset)
        r = (np.sqrt(t.swing_pos_weight) * single)[:, None]
        rows_e.append(r * (target - point))
        rr = (np.sqrt(t.swing_rot_weight) * single)[:, None]
        rows_e.append(rr * log3(t.swing_rot @ np.swapaxes(R_sw, 1, 2)))
        Ac, bc = COUPLED_LIMITS
        depth = np.maximum(bc + s.coupled_zone - qj @ Ac.T, 0.0)
        rows_e.append(-np.sqrt(s.limit_weight) * depth**1.5)
        return np.concatenate(rows_e, axis=1), c, k

    def cost(self, qj: Array, t: BatchTargets) -> tuple[Array, Array, Kin]:
        """Per-frame cost (B,) as `_normal` computes it, the hard-constraint residual and the kinematics."""
        e, c, k = self.residual(qj, t)
        ed, _ = self._diag(qj, t)
        return np.einsum("bm,bm->b", e, e) + np.einsum("bm,bm->b", ed, ed), c, k

    def evaluate(self, qj: Array, t: BatchTargets, k: Kin | None = None) -> tuple[Array, Array, Array, Array, Kin]:
        """Weighted task residual e (B, m) and Jacobian (B, m, 29) without the diagonal terms; the
        diagonal (posture + barrier) residual and its Jacobian diagonal come as extra rows below, all as
        in `SupportFootIK._evaluate`. Returns (e, Jrows, c, A, kin)."""
        s = self.settings
        k = self.kin(qj) if k is None else k
        Jp, Jsw, Jc, p_sw, R_sw = jacobians(k, self.support)
        B = qj.shape[0]
        c = self._constraints(k, t)
        A = np.zeros((B, 8, N))
        A[:, :2] = Jc[:, :2]
        d = t.double
        A[d, 2:8] = Jsw[d]
        A[~d, 2:8] = 0.0
        rows_e = [np.sqrt(s.hard_weight) * c]
        rows_J = [np.sqrt(s.hard_weight) * A]
        rz = np.sqrt(t.pelvis_z_weight)
        rows_e.append(rz * (t.pelvis_z - k.base_p[:, 2])[:, None])
        rows_J.append(rz * Jp[:, 2:3])
        r3 = np.sqrt(np.asarray(t.pelvis_rot_weight, np.float64))
        rows_e.append(r3 * log3(t.pelvis_rot @ np.swapaxes(k.base_R, 1, 2)))
        rows_J.append(r3[None, :, None] * Jp[:, 3:6])
        single = ~d
        arm = _bdot(R_sw, np.broadcast_to(SOLE_CENTER_FOOT, (B, 3)))
        point = p_sw + arm
        Jpt = Jsw[:, :3] - skew(arm) @ Jsw[:, 3:6]
        beta = t.swing_pos_rel[:, None]
        offset = _bdot(k.base_R, t.swing_pos)
        target = (1.0 - beta) * t.swing_pos_abs + beta * (k.base_p + offset)
        J_target = beta[:, :, None] * (Jp[:, :3] - skew(offset) @ Jp[:, 3:6])
        r = (np.sqrt(t.swing_pos_weight) * single)[:, None]
        rows_e.append(r * (target - point))
        rows_J.append(r[:, :, None] * (Jpt - J_target))
        rr = (np.sqrt(t.swing_rot_weight) * single)[:, None]
        rows_e.append(rr * log3(t.swing_rot @ np.swapaxes(R_sw, 1, 2)))
        rows_J.append(rr[:, :, None] * Jsw[:, 3:6])
        Ac, bc = COUPLED_LIMITS
        depth = np.maximum(bc + s.coupled_zone - qj @ Ac.T, 0.0)
        rb = np.sqrt(s.limit_weight)
        rows_e.append(-rb * depth**1.5)
        rows_J.append(-rb * 1.5 * np.sqrt(depth)[:, :, None] * Ac[None])
        e = np.concatenate(rows_e, axis=1)
        Jm = np.concatenate(rows_J, axis=1)
        return e, Jm, c, A, k

    def _diag(self, qj: Array, t: BatchTargets) -> tuple[Array, Array]:
        """Posture + barrier as per-joint residuals and Jacobian diagonals: (B, 2·29) each."""
        s = self.settings
        rp = np.sqrt(t.posture_weight)
        d_lo = np.maximum(self.lo + s.limit_zone - qj, 0.0)
        d_hi = np.maximum(qj - (self.hi - s.limit_zone), 0.0)
        dd = d_lo + d_hi
        sign = np.where(d_hi > 0, 1.0, -1.0)
        rb = np.sqrt(s.limit_weight)
        e = np.concatenate([rp * (t.posture - qj), -rb * dd**1.5], axis=1)
        jd = np.concatenate([rp, rb * 1.5 * np.sqrt(dd) * sign], axis=1)
        return e, jd

    def _normal(self, qj: Array, t: BatchTargets, k: Kin | None = None
                ) -> tuple[Array, Array, Array, Array, Array, Kin]:
        e, Jm, c, A, k = self.evaluate(qj, t, k)
        ed, jd = self._diag(qj, t)
        Jt = np.swapaxes(Jm, 1, 2)
        JtJ = Jt @ Jm
        g = (Jt @ e[..., None])[..., 0]
        idx = np.arange(N)
        JtJ[:, idx, idx] += jd[:, :N] ** 2 + jd[:, N:] ** 2
        g += jd[:, :N] * ed[:, :N] + jd[:, N:] * ed[:, N:]
        cost = np.einsum("bm,bm->b", e, e) + np.einsum("bm,bm->b", ed, ed)
        return JtJ, g, cost, c, A, k

    def solve(self, qj0: Array, t: BatchTargets, *, max_steps: int | None = None, rel_tol: float | None = None
              ) -> tuple[Array, Array]:
        """Solve every frame from the warm starts ``qj0`` (B, 29); returns the joints (B, 29) and the
        max-norm hard-constraint residual per frame (B,).

        Each frame runs Levenberg–Marquardt steps (accepted or rejected, each one evaluation) until its
        step or its relative cost decrease is below tolerance, at most ``max_steps``; the final
        projection makes the hard constraints exact either way (defaults: `BATCH_STEPS`, `BATCH_REL_TOL`)."""
        s = self.settings
        max_steps = BATCH_STEPS if max_steps is None else max_steps
        rel_tol = BATCH_REL_TOL if rel_tol is None else rel_tol
        qj = np.clip(np.asarray(qj0, np.float64), self.lo, self.hi)
        B = qj.shape[0]
        JtJ, g, cost, c, A, _ = self._normal(qj, t)
        lam = np.full(B, s.lm_init)
        active = np.ones(B, bool)
        idx = np.arange(N)
        for _step in range(max_steps):
            if not active.any():
                break
            a = np.flatnonzero(active)
            H = JtJ[a].copy()
            H[:, idx, idx] *= 1.0 + lam[a, None]
            H[:, idx, idx] += 1e-9 * lam[a, None]
            dq = np.linalg.solve(H, g[a][..., None])[..., 0]
            predicted = np.einsum("bi,bi->b", dq, g[a])
            done = (np.abs(dq).max(axis=1) < s.tol) | (predicted <= rel_tol * cost[a])
            active[a[done]] = False
            # a finished frame needs no trial; a trial is judged on its cost (forward kinematics
            # only) and only an accepted one pays for its Jacobians
            go = ~done
            tried = a[go]
            if tried.size == 0:
                continue
            trial_q = np.clip(qj[tried] + dq[go], self.lo, self.hi)
            ta = _take(t, tried)
            cost2, c2, kin2 = self.cost(trial_q, ta)
            better = cost2 <= cost[tried] * (1.0 + 1e-12)
            small = better & (cost[tried] - cost2 <= rel_tol * cost[tried])
            acc = tried[better]
            if acc.size:
                sel = np.flatnonzero(better)
                JtJ2, g2, _, _, A2, _ = self._normal(trial_q[sel], _take(ta, sel), _take_kin(kin2, sel))
                qj[acc], JtJ[acc], g[acc], cost[acc] = trial_q[sel], JtJ2, g2, cost2[sel]
                c[acc], A[acc] = c2[sel], A2
                lam[acc] = np.maximum(lam[acc] / LM_DOWN, 1e-9)
            lam[tried[~better]] *= LM_UP
            active[tried[small | (lam[tried] > 1e12)]] = False
        return self._project(qj, t, c, A)

    def _project(self, qj: Array, t: BatchTargets, c: Array, A: Array) -> tuple[Array, Array]:
        """Minimum-norm chord-Newton steps on the hard constraints (as `SupportFootIK._project`)."""
        eye = np.eye(8)
        for _ in range(self.settings.projection_iters):
            if float(np.abs(c).max()) < 1e-12:
                break
            free = (qj > self.lo + 1e-12) & (qj < self.hi - 1e-12)
            Af = A * free[:, None, :]
            M = np.einsum("bmi,bni->bmn", Af, Af) + 1e-14 * eye
            dq = np.einsum("bmi,bm->bi", Af, np.linalg.solve(M, c[..., None])[..., 0])
            qj = np.clip(qj + dq, self.lo, self.hi)
            c = self._constraints(self.kin(qj), t)
        return qj, np.abs(c).max(axis=1)


def _take_kin(k: Kin, idx: npt.NDArray[np.int64]) -> Kin:
    """The kinematics of the configurations ``idx``."""
    return Kin(R=k.R[:, idx], p=k.p[:, idx], com_local=k.com_local[:, idx], base_R=k.base_R[idx],
               base_p=k.base_p[idx], com=k.com[idx])


def _take(t: BatchTargets, idx: npt.NDArray[np.int64]) -> BatchTargets:
    """The targets of the frames ``idx``."""
    vals: dict[str, Any] = {}
    for name, value in vars(t).items():
        per_frame = isinstance(value, np.ndarray) and name != "pelvis_rot_weight"
        vals[name] = value[idx] if per_frame else value
    return BatchTargets(**vals)


def stack_targets(frames: list[FrameTargets]) -> BatchTargets:
    """Stack per-frame `ik.FrameTargets` (the design's own per-frame targets) into `BatchTargets`."""
    if not frames:
        raise ValueError("stack_targets: no frames")
    eye = np.eye(3)
    zeros3 = np.zeros(3)

    def col(name: str, default: Array) -> Array:
        return np.stack([np.asarray(default if getattr(f, name) is None else getattr(f, name), np.float64)
                         for f in frames])

    double = np.array([f.swing_pose is not None for f in frames])
    first = frames[0]
    return BatchTargets(
        com_xy=col("com_xy", zeros3[:2]),
        posture=col("posture", np.zeros(N)),
        posture_weight=col("posture_weight", np.zeros(N)),
        pelvis_z=np.array([0.0 if f.pelvis_z is None else f.pelvis_z for f in frames]),
        pelvis_z_weight=float(first.pelvis_z_weight),
        pelvis_rot=col("pelvis_rot", eye),
        pelvis_rot_weight=np.asarray(first.pelvis_rot_weight, np.float64),
        double=double,
        swing_pose_R=np.stack([eye if f.swing_pose is None else np.asarray(f.swing_pose.rotation) for f in frames]),
        swing_pose_p=np.stack([zeros3 if f.swing_pose is None else np.asarray(f.swing_pose.translation)
                               for f in frames]),
        swing_pos=col("swing_pos", zeros3),
        swing_pos_rel=np.array([f.swing_pos_rel for f in frames], np.float64),
        swing_pos_abs=col("swing_pos_abs", zeros3),
        swing_pos_weight=np.array([f.swing_pos_weight if f.swing_pos is not None else 0.0 for f in frames]),
        swing_rot=col("swing_rot", eye),
        swing_rot_weight=np.array([f.swing_rot_weight if f.swing_rot is not None else 0.0 for f in frames]),
    )
