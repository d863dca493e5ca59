"""The per-frame IK of `batch_ik` compiled (numba): the same problem, solved frame by frame in machine code.

`batch_ik.BatchIK` solves a batch of frames with numpy, and most of its time is the fixed cost of the
numpy calls of each Levenberg–Marquardt step (≈ 1.3 ms per step for ≈ 20 frames still active), not
arithmetic. Here the same residuals, Jacobians, barrier, damping schedule and final projection are
written as loops over one frame's 29 joints, compiled once (``cache=True``: later processes load the
machine code from ``__pycache__``), and every frame of a batch runs its own Levenberg–Marquardt to its
own stopping point. An evaluation costs tens of microseconds instead of a millisecond, so the
sequential warm-start knots (`generator.knot_init`) run through it too.

The arithmetic is that of `batch_ik` term by term (unit tests compare kinematics, Jacobians, cost and
solutions against it and against pinocchio); the two differ only in rounding. `JitIK` has
`BatchIK.solve`'s call signature; `JitIK.project` makes given joints exact on the hard constraints.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba as nb
import numpy as np
import numpy.typing as npt

from ddc.motions.batch_ik import BATCH_REL_TOL, BATCH_STEPS, LM_DOWN, LM_UP, BatchTargets, _jacobian_static, _tree
from ddc.motions.ik import COUPLED_LIMITS, IKSettings
from ddc.robot import g1, kinematics
from ddc.robot.feet import SOLE_CENTER_FOOT

Array = npt.NDArray[np.float64]
N = g1.NUM_DOF

# column layout of the packed per-frame targets (`pack_targets`)
_COM, _POST, _PW, _PZ, _PR, _DBL, _SPR, _SPP, _SWP, _REL, _ABS, _SWW, _SWR, _SRW = (
    0, 2, 31, 60, 61, 70, 71, 80, 83, 86, 87, 90, 91, 100)
TARGET_WIDTH = 101
"""Values per frame of the packed targets."""
M_ROWS = 20
"""Rows of the dense residual (8 hard, pelvis height, pelvis rotation 3, swing position 3, swing rotation
3, coupled limits 2); the posture and joint-barrier rows are diagonal and kept apart."""


def pack_targets(t: BatchTargets) -> Array:
    """The per-frame fields of ``t`` as one (B, `TARGET_WIDTH`) array (the layout the kernels read)."""
    B = t.com_xy.shape[0]
    out = np.empty((B, TARGET_WIDTH))
    out[:, _COM:_COM + 2] = t.com_xy
    out[:, _POST:_POST + N] = t.posture
    out[:, _PW:_PW + N] = t.posture_weight
    out[:, _PZ] = t.pelvis_z
    out[:, _PR:_PR + 9] = np.asarray(t.pelvis_rot).reshape(B, 9)
    out[:, _DBL] = np.asarray(t.double, np.float64)
    out[:, _SPR:_SPR + 9] = np.asarray(t.swing_pose_R).reshape(B, 9)
    out[:, _SPP:_SPP + 3] = t.swing_pose_p
    out[:, _SWP:_SWP + 3] = t.swing_pos
    out[:, _REL] = t.swing_pos_rel
    out[:, _ABS:_ABS + 3] = t.swing_pos_abs
    out[:, _SWW] = t.swing_pos_weight
    out[:, _SWR:_SWR + 9] = np.asarray(t.swing_rot).reshape(B, 9)
    out[:, _SRW] = t.swing_rot_weight
    return out


@dataclass(frozen=True)
class _Model:
    """The kinematic tree and solver constants as the kernels take them (one support side)."""

    ints: npt.NDArray[np.int64]
    """parent (J), axis (J), support-leg flag (J), moves-the-swing-foot flag (J), plain flag (J)."""
    local_R: Array
    local_p: Array
    mass: Array
    lever: Array
    msub: Array
    """(J,) the mass each joint turns (its subtree, or on the support leg everything else)."""
    consts: Array
    """total mass, support foot joint, swing foot joint, hard weight, tol, lm_init, limit zone, limit
    weight, projection iterations, coupled zone, sole centre (3), damping ÷ after an accepted step
    (`batch_ik.LM_DOWN`), × after a rejected one (`batch_ik.LM_UP`)."""
    lo: Array
    hi: Array
    Ac: Array
    bc: Array


@functools.cache
def _model(support: int, settings: IKSettings) -> _Model:
    t = _tree()
    st = _jacobian_static(support)
    J = t.parent.shape[0]
    sup = np.zeros(J, np.int64)
    sw = np.zeros(J, np.int64)
    msub = np.zeros(J)
    sup[2:] = st.sup
    sw[2:] = st.sw[:, 0, 0] > 0
    msub[2:] = st.m[:, 0, 0]
    ints = np.stack([t.parent, t.axis, sup, sw, t.plain.astype(np.int64)])
    lo, hi = kinematics.joint_limits()
    s = settings
    consts = np.array([t.total_mass, t.foot[support], t.foot[1 - support], s.hard_weight, s.tol, s.lm_init,
                       s.limit_zone, s.limit_weight, s.projection_iters, s.coupled_zone, *SOLE_CENTER_FOOT, LM_DOWN,
                       LM_UP])
    Ac, bc = COUPLED_LIMITS
    return _Model(ints=np.ascontiguousarray(ints), local_R=np.ascontiguousarray(t.local_R),
                  local_p=np.ascontiguousarray(t.local_p), mass=t.mass.copy(), lever=np.ascontiguousarray(t.lever),
                  msub=msub, consts=consts, lo=lo + s.limit_margin, hi=hi - s.limit_margin,
                  Ac=np.ascontiguousarray(Ac), bc=bc.copy())


# --- kernels ------------------------------------------------------------------------------------------

_jit = nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")
"""Compiled once per machine and cached in ``__pycache__`` (later processes load the machine code)."""


@_jit
def _log3(R: Array, out: Array) -> None:  # pragma: no cover - compiled
    """Rotation vector of a 3 × 3 rotation (as `batch_ik.log3`, robust near 0 and π) into ``out``."""
    tr = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) * 0.5
    tr = min(max(tr, -1.0), 1.0)
    theta = np.arccos(tr)
    w0 = R[2, 1] - R[1, 2]
    w1 = R[0, 2] - R[2, 0]
    w2 = R[1, 0] - R[0, 1]
    if theta < 1e-6:
        scale = 0.5 + theta * theta / 12.0
    else:
        scale = theta / (2.0 * np.sin(theta))
    out[0], out[1], out[2] = w0 * scale, w1 * scale, w2 * scale
    if theta > np.pi - 1e-3:  # axis from the symmetric part: (R + Rᵀ)/2 = cos θ I + (1 − cos θ) a aᵀ
        ct = np.cos(theta)
        k = 0
        best = -1e300
        for i in range(3):
            if R[i, i] > best:
                best, k = R[i, i], i
        col = np.empty(3)
        for i in range(3):
            col[i] = (0.5 * (R[i, k] + R[k, i]) - (ct if i == k else 0.0)) / (1.0 - ct)
        d = np.sqrt(max(col[k], 1e-300))
        a0, a1, a2 = col[0] / d, col[1] / d, col[2] / d
        if a0 * w0 + a1 * w1 + a2 * w2 < 0:
            a0, a1, a2 = -a0, -a1, -a2
        out[0], out[1], out[2] = a0 * theta, a1 * theta, a2 * theta


@_jit
def _fk(q: Array, ints: npt.NDArray[np.int64], local_R: Array, local_p: Array, mass: Array, lever: Array,
        consts: Array, sR: Array, sp: Array, R: Array, p: Array, cl: Array, WR: Array, Wp: Array,
        com: Array) -> None:  # pragma: no cover - compiled
    """Joint rotations / origins (pelvis frame), body CoMs (pelvis frame), the base placement that puts
    the support foot on (``sR``, ``sp``), and the world CoM, of joints ``q``."""
    J = ints.shape[1]
    for a in range(3):
        for b in range(3):
            R[1, a, b] = 1.0 if a == b else 0.0
        p[1, a] = 0.0
    for j in range(2, J):
        par = ints[0, j]
        for a in range(3):
            p[j, a] = p[par, a] + R[par, a, 0] * local_p[j, 0] + R[par, a, 1] * local_p[j, 1] \
                + R[par, a, 2] * local_p[j, 2]
        if ints[4, j]:
            for a in range(3):
                for b in range(3):
                    R[j, a, b] = R[par, a, b]
        else:
            for a in range(3):
                for b in range(3):
                    R[j, a, b] = R[par, a, 0] * local_R[j, 0, b] + R[par, a, 1] * local_R[j, 1, b] \
                        + R[par, a, 2] * local_R[j, 2, b]
        ax = ints[1, j]
        i = (ax + 1) % 3
        k = (ax + 2) % 3
        c = np.cos(q[j - 2])
        s = np.sin(q[j - 2])
        for a in range(3):
            fi = R[j, a, i]
            fk = R[j, a, k]
            R[j, a, i] = c * fi + s * fk
            R[j, a, k] = c * fk - s * fi
    f = int(consts[1])
    for a in range(3):
        for b in range(3):
            WR[a, b] = sR[a, 0] * R[f, b, 0] + sR[a, 1] * R[f, b, 1] + sR[a, 2] * R[f, b, 2]
    for a in range(3):
        Wp[a] = sp[a] - (WR[a, 0] * p[f, 0] + WR[a, 1] * p[f, 1] + WR[a, 2] * p[f, 2])
    cp0 = 0.0
    cp1 = 0.0
    cp2 = 0.0
    for j in range(1, J):
        for a in range(3):
            cl[j, a] = p[j, a] + R[j, a, 0] * lever[j, 0] + R[j, a, 1] * lever[j, 1] + R[j, a, 2] * lever[j, 2]
        cp0 += mass[j] * cl[j, 0]
        cp1 += mass[j] * cl[j, 1]
        cp2 += mass[j] * cl[j, 2]
    tm = consts[0]
    cp0 /= tm
    cp1 /= tm
    cp2 /= tm
    for a in range(3):
        com[a] = WR[a, 0] * cp0 + WR[a, 1] * cp1 + WR[a, 2] * cp2 + Wp[a]


@_jit
def _swing_world(R: Array, p: Array, WR: Array, Wp: Array, fsw: int, Rsw: Array, psw: Array
                 ) -> None:  # pragma: no cover - compiled
    for a in range(3):
        psw[a] = WR[a, 0] * p[fsw, 0] + WR[a, 1] * p[fsw, 1] + WR[a, 2] * p[fsw, 2] + Wp[a]
        for b in range(3):
            Rsw[a, b] = WR[a, 0] * R[fsw, 0, b] + WR[a, 1] * R[fsw, 1, b] + WR[a, 2] * R[fsw, 2, b]


@_jit
def _constraints(tv: Array, com: Array, Rsw: Array, psw: Array, c: Array, tmp: Array, v3: Array
                 ) -> None:  # pragma: no cover - compiled
    """The 8 hard-constraint residuals: CoM xy and (double support) the swing foot's pose."""
    c[0] = tv[_COM] - com[0]
    c[1] = tv[_COM + 1] - com[1]
    if tv[_DBL] > 0.5:
        for a in range(3):
            c[2 + a] = tv[_SPP + a] - psw[a]
        for a in range(3):
            for b in range(3):
                tmp[a, b] = tv[_SPR + 3 * a] * Rsw[b, 0] + tv[_SPR + 3 * a + 1] * Rsw[b, 1] \
                    + tv[_SPR + 3 * a + 2] * Rsw[b, 2]
        _log3(tmp, v3)
        c[5], c[6], c[7] = v3[0], v3[1], v3[2]
    else:
        for a in range(2, 8):
            c[a] = 0.0


@_jit
def _rot_err(Rt_flat: Array, off: int, Ra: Array, tmp: Array, out: Array) -> None:  # pragma: no cover
    """log3(target · Raᵀ) with the target read from ``Rt_flat[off:off + 9]``."""
    for a in range(3):
        for b in range(3):
            tmp[a, b] = Rt_flat[off + 3 * a] * Ra[b, 0] + Rt_flat[off + 3 * a + 1] * Ra[b, 1] \
                + Rt_flat[off + 3 * a + 2] * Ra[b, 2]
    _log3(tmp, out)


@_jit
def _residual(q: Array, tv: Array, pzw: float, prw: Array, consts: Array, Ac: Array, bc: Array, lo: Array,
              hi: Array, R: Array, p: Array, WR: Array, Wp: Array, com: Array, Rsw: Array, psw: Array,
              c: Array, e: Array, tmp: Array, v3: Array) -> float:  # pragma: no cover - compiled
    """Dense residual rows ``e`` (`M_ROWS`) and hard residual ``c`` (8) from the kinematics in
    R, p, WR, Wp, com; returns the whole cost (dense rows plus the posture and barrier diagonal)."""
    fsw = int(consts[2])
    _swing_world(R, p, WR, Wp, fsw, Rsw, psw)
    _constraints(tv, com, Rsw, psw, c, tmp, v3)
    rh = np.sqrt(consts[3])
    for a in range(8):
        e[a] = rh * c[a]
    e[8] = np.sqrt(pzw) * (tv[_PZ] - Wp[2])
    _rot_err(tv, _PR, WR, tmp, v3)
    for a in range(3):
        e[9 + a] = np.sqrt(prw[a]) * v3[a]
    single = 0.0 if tv[_DBL] > 0.5 else 1.0
    beta = tv[_REL]
    r = np.sqrt(tv[_SWW]) * single
    for a in range(3):
        arm = Rsw[a, 0] * consts[10] + Rsw[a, 1] * consts[11] + Rsw[a, 2] * consts[12]
        off = WR[a, 0] * tv[_SWP] + WR[a, 1] * tv[_SWP + 1] + WR[a, 2] * tv[_SWP + 2]
        target = (1.0 - beta) * tv[_ABS + a] + beta * (Wp[a] + off)
        e[12 + a] = r * (target - (psw[a] + arm))
    rr = np.sqrt(tv[_SRW]) * single
    _rot_err(tv, _SWR, Rsw, tmp, v3)
    for a in range(3):
        e[15 + a] = rr * v3[a]
    zone = consts[9]
    rb = np.sqrt(consts[7])
    for r_ in range(2):
        dot = 0.0
        for i in range(q.shape[0]):
            dot += Ac[r_, i] * q[i]
        d = max(bc[r_] + zone - dot, 0.0)
        e[18 + r_] = -rb * d**1.5
    cost = 0.0
    for a in range(M_ROWS):
        cost += e[a] * e[a]
    lz = consts[6]
    for i in range(q.shape[0]):
        ep = np.sqrt(tv[_PW + i]) * (tv[_POST + i] - q[i])
        dd = max(lo[i] + lz - q[i], 0.0) + max(q[i] - (hi[i] - lz), 0.0)
        eb = -rb * dd**1.5
        cost += ep * ep + eb * eb
    return cost


@_jit
def _cross_into(ax0: float, ax1: float, ax2: float, v0: float, v1: float, v2: float, out: Array, col: int,
                scale: float) -> None:  # pragma: no cover - compiled
    out[0, col] = scale * (ax1 * v2 - ax2 * v1)
    out[1, col] = scale * (ax2 * v0 - ax0 * v2)
    out[2, col] = scale * (ax0 * v1 - ax1 * v0)


@_jit
def _jacobians(ints: npt.NDArray[np.int64], mass: Array, msub: Array, consts: Array, R: Array, p: Array,
               cl: Array, WR: Array, moment: Array, loc: Array, Jp: Array, Jsw: Array, Jc: Array
               ) -> None:  # pragma: no cover - compiled
    """Constrained Jacobians (world axes) of the pelvis (6), the swing foot (6) and the CoM (3), as
    `batch_ik.jacobians`; ``loc`` (15, 29) is scratch for the pelvis-frame columns."""
    J = ints.shape[1]
    tm = consts[0]
    fsw = int(consts[2])
    for j in range(1, J):
        for a in range(3):
            moment[j, a] = mass[j] * cl[j, a]
    for j in range(J - 1, 1, -1):
        par = ints[0, j]
        for a in range(3):
            moment[par, a] += moment[j, a]
    for j in range(2, J):
        n = j - 2
        ax = ints[1, j]
        a0, a1, a2 = R[j, 0, ax], R[j, 1, ax], R[j, 2, ax]
        o0, o1, o2 = p[j, 0], p[j, 1], p[j, 2]
        on_sup = ints[2, j] != 0
        sign = -1.0 if on_sup else 1.0
        mj = msub[j]
        if on_sup:
            v0 = moment[1, 0] - moment[j, 0] - mj * o0
            v1 = moment[1, 1] - moment[j, 1] - mj * o1
            v2 = moment[1, 2] - moment[j, 2] - mj * o2
        else:
            v0 = moment[j, 0] - mj * o0
            v1 = moment[j, 1] - mj * o1
            v2 = moment[j, 2] - mj * o2
        _cross_into(a0, a1, a2, v0, v1, v2, loc[12:15], n, sign / tm)
        if on_sup:
            _cross_into(a0, a1, a2, -o0, -o1, -o2, loc[0:3], n, sign)
            loc[3, n], loc[4, n], loc[5, n] = sign * a0, sign * a1, sign * a2
        else:
            for a in range(6):
                loc[a, n] = 0.0
        if ints[3, j]:
            _cross_into(a0, a1, a2, p[fsw, 0] - o0, p[fsw, 1] - o1, p[fsw, 2] - o2, loc[6:9], n, sign)
            loc[9, n], loc[10, n], loc[11, n] = sign * a0, sign * a1, sign * a2
        else:
            for a in range(6, 12):
                loc[a, n] = 0.0
    nq = J - 2
    for blk in range(5):
        for a in range(3):
            for n in range(nq):
                v = WR[a, 0] * loc[3 * blk, n] + WR[a, 1] * loc[3 * blk + 1, n] + WR[a, 2] * loc[3 * blk + 2, n]
                if blk < 2:
                    Jp[3 * blk + a, n] = v
                elif blk < 4:
                    Jsw[3 * (blk - 2) + a, n] = v
                else:
                    Jc[a, n] = v


@_jit
def _dense_jacobian(q: Array, tv: Array, pzw: float, prw: Array, consts: Array, Ac: Array, bc: Array,
                    Rsw: Array, WR: Array, Jp: Array, Jsw: Array, Jc: Array, A: Array, Jm: Array
                    ) -> None:  # pragma: no cover - compiled
    """The Jacobian rows of `_residual`'s dense rows (``Jm``, `M_ROWS` × 29) and the hard constraints' (``A``)."""
    nq = q.shape[0]
    dbl = tv[_DBL] > 0.5
    for n in range(nq):
        A[0, n] = Jc[0, n]
        A[1, n] = Jc[1, n]
        for a in range(6):
            A[2 + a, n] = Jsw[a, n] if dbl else 0.0
    rh = np.sqrt(consts[3])
    for a in range(8):
        for n in range(nq):
            Jm[a, n] = rh * A[a, n]
    rz = np.sqrt(pzw)
    for n in range(nq):
        Jm[8, n] = rz * Jp[2, n]
    for a in range(3):
        r3 = np.sqrt(prw[a])
        for n in range(nq):
            Jm[9 + a, n] = r3 * Jp[3 + a, n]
    single = 0.0 if dbl else 1.0
    beta = tv[_REL]
    r = np.sqrt(tv[_SWW]) * single
    arm0 = Rsw[0, 0] * consts[10] + Rsw[0, 1] * consts[11] + Rsw[0, 2] * consts[12]
    arm1 = Rsw[1, 0] * consts[10] + Rsw[1, 1] * consts[11] + Rsw[1, 2] * consts[12]
    arm2 = Rsw[2, 0] * consts[10] + Rsw[2, 1] * consts[11] + Rsw[2, 2] * consts[12]
    off0 = WR[0, 0] * tv[_SWP] + WR[0, 1] * tv[_SWP + 1] + WR[0, 2] * tv[_SWP + 2]
    off1 = WR[1, 0] * tv[_SWP] + WR[1, 1] * tv[_SWP + 1] + WR[1, 2] * tv[_SWP + 2]
    off2 = WR[2, 0] * tv[_SWP] + WR[2, 1] * tv[_SWP + 1] + WR[2, 2] * tv[_SWP + 2]
    for n in range(nq):
        w0, w1, w2 = Jsw[3, n], Jsw[4, n], Jsw[5, n]
        u0, u1, u2 = Jp[3, n], Jp[4, n], Jp[5, n]
        # Jpt = Jsw[:3] − skew(arm) Jsw[3:6];  J_target = β (Jp[:3] − skew(off) Jp[3:6])
        pt0 = Jsw[0, n] - (arm1 * w2 - arm2 * w1)
        pt1 = Jsw[1, n] - (arm2 * w0 - arm0 * w2)
        pt2 = Jsw[2, n] - (arm0 * w1 - arm1 * w0)
        tg0 = beta * (Jp[0, n] - (off1 * u2 - off2 * u1))
        tg1 = beta * (Jp[1, n] - (off2 * u0 - off0 * u2))
        tg2 = beta * (Jp[2, n] - (off0 * u1 - off1 * u0))
        Jm[12, n] = r * (pt0 - tg0)
        Jm[13, n] = r * (pt1 - tg1)
        Jm[14, n] = r * (pt2 - tg2)
    rr = np.sqrt(tv[_SRW]) * single
    for a in range(3):
        for n in range(nq):
            Jm[15 + a, n] = rr * Jsw[3 + a, n]
    zone = consts[9]
    rb = np.sqrt(consts[7])
    for r_ in range(2):
        dot = 0.0
        for i in range(nq):
            dot += Ac[r_, i] * q[i]
        d = max(bc[r_] + zone - dot, 0.0)
        f = -rb * 1.5 * np.sqrt(d)
        for n in range(nq):
            Jm[18 + r_, n] = f * Ac[r_, n]


@_jit
def _normal(q: Array, tv: Array, e: Array, Jm: Array, consts: Array, lo: Array, hi: Array, H: Array, g: Array
            ) -> None:  # pragma: no cover - compiled
    """Gauss–Newton normal equations JᵀJ (``H``) and Jᵀe (``g``) of the dense rows plus the diagonal
    posture and barrier terms."""
    nq = q.shape[0]
    for i in range(nq):
        for k in range(i, nq):
            s = 0.0
            for a in range(M_ROWS):
                s += Jm[a, i] * Jm[a, k]
            H[i, k] = s
            H[k, i] = s
        s = 0.0
        for a in range(M_ROWS):
            s += Jm[a, i] * e[a]
        g[i] = s
    rb = np.sqrt(consts[7])
    lz = consts[6]
    for i in range(nq):
        rp = np.sqrt(tv[_PW + i])
        ep = rp * (tv[_POST + i] - q[i])
        d_lo = max(lo[i] + lz - q[i], 0.0)
        d_hi = max(q[i] - (hi[i] - lz), 0.0)
        dd = d_lo + d_hi
        sign = 1.0 if d_hi > 0 else -1.0
        eb = -rb * dd**1.5
        jb = rb * 1.5 * np.sqrt(dd) * sign
        H[i, i] += rp * rp + jb * jb
        g[i] += rp * ep + jb * eb


@_jit
def _lu_solve(M: Array, b: Array, x: Array, n: int) -> None:  # pragma: no cover - compiled
    """x = M⁻¹ b for the leading n × n block (Gaussian elimination with partial pivoting; M is overwritten)."""
    for i in range(n):
        x[i] = b[i]
    for col in range(n):
        piv = col
        best = abs(M[col, col])
        for r in range(col + 1, n):
            v = abs(M[r, col])
            if v > best:
                best, piv = v, r
        if piv != col:
            for k in range(n):
                M[col, k], M[piv, k] = M[piv, k], M[col, k]
            x[col], x[piv] = x[piv], x[col]
        d = M[col, col]
        for r in range(col + 1, n):
            f = M[r, col] / d
            if f != 0.0:
                for k in range(col + 1, n):
                    M[r, k] -= f * M[col, k]
                x[r] -= f * x[col]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= M[i, k] * x[k]
        x[i] = s / M[i, i]


@_jit
def _project(q: Array, tv: Array, A: Array, c: Array, ints: npt.NDArray[np.int64], local_R: Array,
             local_p: Array, mass: Array, lever: Array, consts: Array, lo: Array, hi: Array, sR: Array,
             sp: Array, R: Array, p: Array, cl: Array, WR: Array, Wp: Array, com: Array, Rsw: Array,
             psw: Array, tmp: Array, v3: Array) -> float:  # pragma: no cover - compiled
    """Minimum-norm chord-Newton steps on the hard constraints (as `BatchIK._project`); ``c`` holds the
    residual at ``q`` and ``A`` its Jacobian. Returns the final max-norm residual."""
    nq = q.shape[0]
    fsw = int(consts[2])
    Af = np.empty((8, nq))
    M = np.empty((8, 8))
    y = np.empty(8)
    for _ in range(int(consts[8])):
        worst = 0.0
        for a in range(8):
            worst = max(worst, abs(c[a]))
        if worst < 1e-12:
            break
        for a in range(8):
            for n in range(nq):
                free = q[n] > lo[n] + 1e-12 and q[n] < hi[n] - 1e-12
                Af[a, n] = A[a, n] if free else 0.0
        for a in range(8):
            for b in range(8):
                s = 0.0
                for n in range(nq):
                    s += Af[a, n] * Af[b, n]
                M[a, b] = s + (1e-14 if a == b else 0.0)
        _lu_solve(M, c, y, 8)
        for n in range(nq):
            s = 0.0
            for a in range(8):
                s += Af[a, n] * y[a]
            q[n] = min(max(q[n] + s, lo[n]), hi[n])
        _fk(q, ints, local_R, local_p, mass, lever, consts, sR, sp, R, p, cl, WR, Wp, com)
        _swing_world(R, p, WR, Wp, fsw, Rsw, psw)
        _constraints(tv, com, Rsw, psw, c, tmp, v3)
    worst = 0.0
    for a in range(8):
        worst = max(worst, abs(c[a]))
    return worst


@_jit
def _solve_batch(Q: Array, TV: Array, pzw: float, prw: Array, ints: npt.NDArray[np.int64], local_R: Array,
                 local_p: Array, mass: Array, lever: Array, msub: Array, consts: Array, lo: Array, hi: Array,
                 Ac: Array, bc: Array, sR: Array, sp: Array, max_steps: int, first_steps: int, rel_tol: float,
                 solve: bool, chain: bool, out_res: Array, out_steps: npt.NDArray[np.int64]
                 ) -> None:  # pragma: no cover - compiled
    """Each row of ``Q`` (joints, solved in place) its own Levenberg–Marquardt (as `BatchIK.solve`: a
    trial step judged on its cost, accepted steps pay for their Jacobians, damping ÷ `LM_DOWN` / × `LM_UP`; at most
    ``first_steps`` for row 0 and ``max_steps`` for the others) and the final projection; with ``solve``
    False only the projection. With ``chain`` each row after the first starts from the row before's
    solution (sequential warm starts). ``out_res``: max-norm hard residual per row."""
    B = Q.shape[0]
    nq = Q.shape[1]
    J = ints.shape[1]
    R = np.empty((J, 3, 3))
    p = np.empty((J, 3))
    cl = np.empty((J, 3))
    moment = np.zeros((J, 3))
    WR = np.empty((3, 3))
    Wp = np.empty(3)
    com = np.empty(3)
    Rsw = np.empty((3, 3))
    psw = np.empty(3)
    tmp = np.empty((3, 3))
    v3 = np.empty(3)
    c = np.empty(8)
    c2 = np.empty(8)
    e = np.empty(M_ROWS)
    A = np.empty((8, nq))
    Jm = np.empty((M_ROWS, nq))
    Jp = np.empty((6, nq))
    Jsw = np.empty((6, nq))
    Jc = np.empty((3, nq))
    loc = np.empty((15, nq))
    H = np.empty((nq, nq))
    Hd = np.empty((nq, nq))
    g = np.empty(nq)
    dq = np.empty(nq)
    trial = np.empty(nq)
    tol = consts[4]
    for b in range(B):
        q = Q[b]
        tv = TV[b]
        if chain and b > 0:
            for n in range(nq):
                q[n] = Q[b - 1, n]
        for n in range(nq):
            q[n] = min(max(q[n], lo[n]), hi[n])
        _fk(q, ints, local_R, local_p, mass, lever, consts, sR, sp, R, p, cl, WR, Wp, com)
        cost = _residual(q, tv, pzw, prw, consts, Ac, bc, lo, hi, R, p, WR, Wp, com, Rsw, psw, c, e, tmp, v3)
        _jacobians(ints, mass, msub, consts, R, p, cl, WR, moment, loc, Jp, Jsw, Jc)
        _dense_jacobian(q, tv, pzw, prw, consts, Ac, bc, Rsw, WR, Jp, Jsw, Jc, A, Jm)
        steps = 0
        if solve:
            _normal(q, tv, e, Jm, consts, lo, hi, H, g)
            lam = consts[5]
            for _step in range(first_steps if b == 0 else max_steps):
                steps += 1
                for i in range(nq):
                    for k in range(nq):
                        Hd[i, k] = H[i, k]
                    Hd[i, i] = H[i, i] * (1.0 + lam) + 1e-9 * lam
                _lu_solve(Hd, g, dq, nq)
                predicted = 0.0
                big = 0.0
                for i in range(nq):
                    predicted += dq[i] * g[i]
                    big = max(big, abs(dq[i]))
                if big < tol or predicted <= rel_tol * cost:
                    break
                for i in range(nq):
                    trial[i] = min(max(q[i] + dq[i], lo[i]), hi[i])
                _fk(trial, ints, local_R, local_p, mass, lever, consts, sR, sp, R, p, cl, WR, Wp, com)
                cost2 = _residual(trial, tv, pzw, prw, consts, Ac, bc, lo, hi, R, p, WR, Wp, com, Rsw, psw, c2,
                                  e, tmp, v3)
                if cost2 <= cost * (1.0 + 1e-12):
                    small = cost - cost2 <= rel_tol * cost
                    for i in range(nq):
                        q[i] = trial[i]
                    for a in range(8):
                        c[a] = c2[a]
                    cost = cost2
                    _jacobians(ints, mass, msub, consts, R, p, cl, WR, moment, loc, Jp, Jsw, Jc)
                    _dense_jacobian(q, tv, pzw, prw, consts, Ac, bc, Rsw, WR, Jp, Jsw, Jc, A, Jm)
                    _normal(q, tv, e, Jm, consts, lo, hi, H, g)
                    lam = max(lam / consts[13], 1e-9)
                    if small:
                        break
                else:
                    lam *= consts[14]
                    if lam > 1e12:
                        break
        out_steps[b] = steps
        out_res[b] = _project(q, tv, A, c, ints, local_R, local_p, mass, lever, consts, lo, hi, sR, sp, R, p, cl,
                              WR, Wp, com, Rsw, psw, tmp, v3)


@_jit
def _cost_batch(Q: Array, TV: Array, pzw: float, prw: Array, ints: npt.NDArray[np.int64], local_R: Array,
                local_p: Array, mass: Array, lever: Array, consts: Array, lo: Array, hi: Array, Ac: Array,
                bc: Array, sR: Array, sp: Array, out_cost: Array, out_c: Array) -> None:  # pragma: no cover
    """Per-row cost and hard residuals (for tests and diagnostics)."""
    J = ints.shape[1]
    R = np.empty((J, 3, 3))
    p = np.empty((J, 3))
    cl = np.empty((J, 3))
    WR = np.empty((3, 3))
    Wp = np.empty(3)
    com = np.empty(3)
    Rsw = np.empty((3, 3))
    psw = np.empty(3)
    tmp = np.empty((3, 3))
    v3 = np.empty(3)
    e = np.empty(M_ROWS)
    for b in range(Q.shape[0]):
        _fk(Q[b], ints, local_R, local_p, mass, lever, consts, sR, sp, R, p, cl, WR, Wp, com)
        out_cost[b] = _residual(Q[b], TV[b], pzw, prw, consts, Ac, bc, lo, hi, R, p, WR, Wp, com, Rsw, psw,
                                out_c[b], e, tmp, v3)


@_jit
def _jacobian_batch(Q: Array, ints: npt.NDArray[np.int64], local_R: Array, local_p: Array, mass: Array,
                    lever: Array, msub: Array, consts: Array, sR: Array, sp: Array, out_Jp: Array, out_Jsw: Array,
                    out_Jc: Array, out_com: Array) -> None:  # pragma: no cover - compiled
    """Per-row constrained Jacobians and CoM (for tests)."""
    J = ints.shape[1]
    nq = Q.shape[1]
    R = np.empty((J, 3, 3))
    p = np.empty((J, 3))
    cl = np.empty((J, 3))
    moment = np.zeros((J, 3))
    WR = np.empty((3, 3))
    Wp = np.empty(3)
    loc = np.empty((15, nq))
    for b in range(Q.shape[0]):
        _fk(Q[b], ints, local_R, local_p, mass, lever, consts, sR, sp, R, p, cl, WR, Wp, out_com[b])
        _jacobians(ints, mass, msub, consts, R, p, cl, WR, moment, loc, out_Jp[b], out_Jsw[b], out_Jc[b])


# --- the solver -----------------------------------------------------------------------------------------


class JitIK:
    """`batch_ik.BatchIK`'s problem solved frame by frame in compiled code (same signature as its
    `solve`; `project` alone makes joints exact on the hard constraints)."""

    def __init__(self, support: int, support_R: Array, support_p: Array, settings: IKSettings | None = None) -> None:
        self.support = support
        self.settings = settings or IKSettings()
        self.m = _model(support, self.settings)
        self.sR = np.ascontiguousarray(support_R, np.float64)
        self.sp = np.ascontiguousarray(support_p, np.float64)
        self.last_steps: npt.NDArray[np.int64] = np.zeros(0, np.int64)
        """Levenberg–Marquardt trial steps of each frame in the last call (diagnostics)."""

    def _run(self, qj0: Array, t: BatchTargets, *, solve: bool, max_steps: int, rel_tol: float,
             first_steps: int | None = None, chain: bool = False) -> tuple[Array, Array]:
        m = self.m
        Q = np.array(qj0, np.float64, order="C", copy=True)
        if Q.ndim != 2 or Q.shape[1] != N:
            raise ValueError(f"JitIK: joints must be (B, {N}), got {Q.shape}")
        TV = pack_targets(t)
        if TV.shape[0] != Q.shape[0]:
            raise ValueError(f"JitIK: {Q.shape[0]} joint rows but {TV.shape[0]} target rows")
        res = np.empty(Q.shape[0])
        steps = np.zeros(Q.shape[0], np.int64)
        _solve_batch(Q, TV, float(t.pelvis_z_weight), np.asarray(t.pelvis_rot_weight, np.float64), m.ints, m.local_R,
                     m.local_p, m.mass, m.lever, m.msub, m.consts, m.lo, m.hi, m.Ac, m.bc, self.sR, self.sp,
                     int(max_steps), int(max_steps if first_steps is None else first_steps), float(rel_tol), solve,
                     chain, res, steps)
        self.last_steps = steps
        return Q, res

    def solve(self, qj0: Array, t: BatchTargets, *, max_steps: int | None = None, rel_tol: float | None = None
              ) -> tuple[Array, Array]:
        """Solve every frame from its warm start ``qj0`` (B, 29); returns the joints (B, 29) and the
        max-norm hard-constraint residual per frame (B,). Defaults: `BATCH_STEPS`, `BATCH_REL_TOL`."""
        return self._run(qj0, t, solve=True, max_steps=BATCH_STEPS if max_steps is None else max_steps,
                         rel_tol=BATCH_REL_TOL if rel_tol is None else rel_tol)

    def solve_chain(self, qj0: Array, t: BatchTargets, *, max_steps: int, rel_tol: float,
                    first_steps: int | None = None) -> tuple[Array, Array]:
        """Solve the frames of ``t`` in sequence, the first from ``qj0`` (29,) in at most ``first_steps``
        steps, each later one warm-started from the one before's solution; returns the joints (B, 29)
        and the max-norm hard-constraint residual per frame (B,)."""
        B = t.com_xy.shape[0]
        init = np.tile(np.asarray(qj0, np.float64), (B, 1))
        return self._run(init, t, solve=True, max_steps=max_steps, rel_tol=rel_tol, first_steps=first_steps,
                         chain=True)

    def project(self, qj: Array, t: BatchTargets) -> tuple[Array, Array]:
        """Only the final projection: ``qj`` (B, 29) made exact on the hard constraints."""
        return self._run(qj, t, solve=False, max_steps=0, rel_tol=0.0)

    def cost(self, qj: Array, t: BatchTargets) -> tuple[Array, Array]:
        """Per-frame cost (B,) and hard residuals (B, 8), as `BatchIK.cost` computes them."""
        m = self.m
        Q = np.ascontiguousarray(qj, np.float64)
        out = np.empty(Q.shape[0])
        c = np.empty((Q.shape[0], 8))
        _cost_batch(Q, pack_targets(t), float(t.pelvis_z_weight), np.asarray(t.pelvis_rot_weight, np.float64),
                    m.ints, m.local_R, m.local_p, m.mass, m.lever, m.consts, m.lo, m.hi, m.Ac, m.bc, self.sR,
                    self.sp, out, c)
        return out, c

    def jacobians(self, qj: Array) -> tuple[Array, Array, Array, Array]:
        """Constrained Jacobians (B, 6, 29) pelvis, (B, 6, 29) swing foot, (B, 3, 29) CoM, and the CoM (B, 3)."""
        m = self.m
        Q = np.ascontiguousarray(qj, np.float64)
        B = Q.shape[0]
        Jp, Jsw, Jc, com = np.empty((B, 6, N)), np.empty((B, 6, N)), np.empty((B, 3, N)), np.empty((B, 3))
        _jacobian_batch(Q, m.ints, m.local_R, m.local_p, m.mass, m.lever, m.msub, m.consts, self.sR, self.sp, Jp,
                        Jsw, Jc, com)
        return Jp, Jsw, Jc, com


def warm_up() -> None:
    """Compile (or load from the cache) the kernels the generator calls (`JitIK.solve`, `solve_chain`,
    `project`: one entry point), e.g. before worker processes start; `JitIK.cost` and
    `JitIK.jacobians` (tests, diagnostics) compile on first use."""
    from ddc.motions.batch_ik import stack_targets
    from ddc.motions.ik import FrameTargets

    t = stack_targets([FrameTargets(com_xy=np.zeros(2), posture=np.asarray(g1.DEFAULT_POSE, np.float64),
                                    posture_weight=np.full(N, 1e-3))])
    ik = JitIK(0, np.eye(3), np.zeros(3))
    q = np.asarray(g1.DEFAULT_POSE, np.float64)[None]
    ik.solve(q, t, max_steps=1)
