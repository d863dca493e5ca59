"""Generate one valid clip of a given class: design → IK over all frames → class check → validity,
with rejection sampling until a clip passes.

Per-clip randomness comes from ``SeedSequence((seed, class index, clip index))`` only, so a clip does not
depend on which worker makes it or in which order.
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ddc.motions import classes
from ddc.motions.batch_ik import _take, forward, quat_xyzw
from ddc.motions.config import GeneratorCfg
from ddc.motions.design import LEG_REST, Design, Plan, draw_leg_keys, leg_indices, leg_signs, sample_design
from ddc.motions.jit_ik import JitIK
from ddc.motions.validity import ClipMeasures, class_axes, first_self_collision, measure, violations
from ddc.robot import g1

Array = npt.NDArray[np.float64]

LEG_DRAWS = 10
"""Leg-key draws per design (after its double support is solved)."""
MAX_DRAWS_PER_ATTEMPT = 200
"""Designs drawn per allowed attempt before a clip is given up."""
PRECHECK_DRAWS = 6
"""Leg-key draws of the pre-check (forward kinematics only, nominal lift-off pose)."""
PRECHECK_STRIDE = 5
"""Frame stride of the pre-check's forward kinematics."""
PRECHECK_HOPELESS = 1.6
"""A first pre-check draw needing a lift beyond this ends the pre-check (the jitter between draws is
too small to close such a gap)."""
PRECHECK_SLACK = 1.08
"""The pre-check passes a design whose lift λ (to reach its swing target) is at most this: the nominal
lift-off pose makes the estimate a little off. (A stricter 0.98 saves ≈ 10 % of P0F2's CPU but cuts the
top of its swing range: 0.480–0.508 m instead of 0.480–0.537 m.)"""
KNOT_STRIDE = 12
"""Frame stride of the sequential warm-start solves before a batched solve (`knot_init`) ..."""
DS_KNOT_STRIDE = 24
"""... and of those of the double support before the window (a slow weight shift; its last knot, the
lift-off frame, is what the leg keys are checked from)."""
KNOT_STEPS = 30
"""Most Levenberg–Marquardt steps of each of those warm-start knots (`jit_ik.JitIK.solve_chain`) ..."""
KNOT_REL_TOL = 1e-4
"""... and their relative cost tolerance: only a starting point for the batched solve, which refines
every frame."""
FIRST_KNOT_STEPS = 300
"""Most steps of the very first knot (frame 0, from the default pose: may be far from its solution)."""
SOLVE_STRIDE = 3
"""Frame stride of the full single-support solves (`solve_range`): the frames in between are cubic
interpolants made exact on the hard constraints, and validity is measured on every frame after all."""
CONSTRAINT_TOL = 1e-9
"""Max hard-constraint residual (m / rad) accepted from the IK at any frame."""


class GenerationError(RuntimeError):
    """No valid clip after the configured number of attempts."""


@dataclass
class Solved:
    """The result of solving a range of frames."""

    ok: bool
    reason: str = ""
    """Why not ok: 'ik' (a hard constraint could not be met), 'joint-velocity', 'joint-acceleration'."""
    failed_frame: int = -1
    iters: float = 0.0


def _check_rates(q: Array, start: int, stop: int, cfg: GeneratorCfg) -> Solved:
    """The joint velocity / acceleration bounds of `validity` (central / second differences) at every
    frame whose stencil touches a frame of ``[start, stop)`` just solved (rows before ``start`` hold the
    earlier frames, rows from ``stop`` on are not yet solved)."""
    dt = 1.0 / cfg.fps
    rows = np.arange(max(start - 1, 1), stop - 1)
    if rows.size == 0:
        return Solved(ok=True)
    prev, mid, nxt = q[rows - 1, 7:], q[rows, 7:], q[rows + 1, 7:]
    vel_bad = np.any(np.abs(nxt - prev) / (2.0 * dt) > cfg.max_joint_vel_fraction * g1.VELOCITY_LIMIT, axis=1)
    acc_bad = np.abs(nxt - 2.0 * mid + prev).max(axis=1) / dt**2 > cfg.max_joint_acc
    bad = vel_bad | acc_bad
    if not bad.any():
        return Solved(ok=True)
    k = int(np.flatnonzero(bad)[0])
    return Solved(ok=False, reason="joint-velocity" if vel_bad[k] else "joint-acceleration", failed_frame=int(rows[k]))


def knot_init(plan: Plan, q: Array, start: int, stop: int, stride: int = KNOT_STRIDE) -> tuple[Solved, Array]:
    """Warm starts (joints, ``[stop - start, 29]``) for frames ``[start, stop)`` of ``plan``: a few
    frames solved in sequence (every ``stride``-th and the last, each warm-started from the previous
    one: `jit_ik.JitIK.solve_chain`; the first from the frame before ``start`` in ``q``, or the default
    pose for frame 0), in between the plan's posture reference plus the knots' offsets from it
    interpolated linearly. The last row is the last frame's own knot solution."""
    d = plan.design
    ik = JitIK(d.support, np.asarray(d.support_pose.rotation), np.asarray(d.support_pose.translation))
    knots = [*range(start, stop, stride)]
    if knots[-1] != stop - 1:
        knots.append(stop - 1)
    prev = q[start - 1, 7:] if start > 0 else g1.DEFAULT_POSE.copy()
    targets = _take(plan.batch_targets(start, stop), np.asarray(knots) - start)
    solved, residual = ik.solve_chain(prev, targets, max_steps=KNOT_STEPS, rel_tol=KNOT_REL_TOL,
                                      first_steps=FIRST_KNOT_STEPS if start == 0 else KNOT_STEPS)
    bad = ~np.isfinite(solved).all(axis=1) | (residual > CONSTRAINT_TOL)
    if bad.any():
        return Solved(ok=False, reason="ik", failed_frame=knots[int(np.flatnonzero(bad)[0])]), np.zeros((0, g1.NUM_DOF))
    # interpolated is the knots' offset from the plan's posture reference (the designed swing-leg path,
    # the arm and waist tracks), which varies far more slowly than the joints themselves
    offset = solved - plan.posture[knots]
    frames = np.arange(start, stop)
    init = plan.posture[start:stop] + np.stack([np.interp(frames, knots, offset[:, i]) for i in range(g1.NUM_DOF)],
                                               axis=1)
    init[-1] = solved[-1]
    return Solved(ok=True), init


def solved_frames(design: Design, start: int, stop: int, stride: int) -> npt.NDArray[np.int64]:
    """The frames of ``[start, stop)`` a strided solve solves: every ``stride``-th, the last two, and
    every frame near a contact change (where the swing foot is within its blend to the floor, β < 1, and
    the frames on either side of touch-down), whose centimetres matter to the floor rules."""
    frames = np.arange(start, stop)
    keep = (frames - start) % stride == 0
    keep[-2:] = True
    in_ss = (frames >= design.ss_start) & (frames < design.ss_end)
    keep |= in_ss & (design.beta[frames] < 1.0)
    keep |= np.abs(frames - design.ss_end) <= 2
    keep |= np.abs(frames - design.ss_start) <= 2
    return frames[keep]


def interpolate_frames(rows: npt.NDArray[np.int64], values: Array, n: int) -> Array:
    """Rows ``0..n-1`` from the known ``values`` at the sorted ``rows`` (which include 0 and n - 1):
    each row in between by the cubic through the four nearest known rows (two on either side where
    there are), exact on cubics; the known rows are kept as they are."""
    out = np.empty((n, values.shape[1]))
    out[rows] = values
    rest = np.setdiff1d(np.arange(n), rows)
    if rest.size == 0:
        return out
    m = rows.size
    i = np.clip(np.searchsorted(rows, rest) - 2, 0, max(m - 4, 0))
    nodes = np.minimum(i[:, None] + np.arange(min(4, m))[None, :], m - 1)  # (R, 4) indices into rows
    x = rows[nodes].astype(np.float64)
    t = rest.astype(np.float64)[:, None]
    w = np.ones_like(x)
    for a in range(x.shape[1]):
        for b in range(x.shape[1]):
            if a != b:
                w[:, a] *= (t[:, 0] - x[:, b]) / (x[:, a] - x[:, b])
    out[rest] = np.einsum("rk,rkj->rj", w, values[nodes])
    return out


def solve_range(
    plan: Plan,
    q: Array,
    start: int,
    stop: int,
    cfg: GeneratorCfg,
    init: Array | None = None,
    *,
    check_rates: bool = True,
    stride: int = 1,
) -> tuple[Solved, Array]:
    """Solve frames ``[start, stop)`` of ``plan`` into ``q`` (`jit_ik.JitIK`: compiled, each frame its
    own problem, the one `batch_ik.BatchIK` and `ik.SupportFootIK` solve), from the warm starts ``init`` (joints,
    ``[stop - start, 29]``; without them, `knot_init`'s). With ``stride`` > 1 only `solved_frames` are
    solved so, the others interpolated between them (`interpolate_frames`) and projected onto the hard
    constraints (the CoM over the sole, the swing foot's pose in double support), which they then meet
    as exactly as a solved frame. Then the joint velocity / acceleration bounds.

    Returns the outcome and the pelvis rotations ([stop - start, 3, 3]) of the solved frames.
    """
    d = plan.design
    frames = list(range(start, stop))
    if init is None:
        knotted, init = knot_init(plan, q, start, stop)
        if not knotted.ok:
            return knotted, np.zeros((0, 3, 3))
    bik = JitIK(d.support, np.asarray(d.support_pose.rotation), np.asarray(d.support_pose.translation))
    targets = plan.batch_targets(start, stop)
    init = np.asarray(init, np.float64)
    solved = solved_frames(d, start, stop, stride)
    if solved.size == len(frames):
        qj, residual = bik.solve(init, targets)
    else:
        # the frames in between: interpolated (cubic) from the solved ones, then made exact on the hard
        # constraints
        rows = solved - start
        qs, res_s = bik.solve(init[rows], _take(targets, rows))
        qj = interpolate_frames(rows, qs, len(frames))
        rest = np.setdiff1d(np.arange(len(frames)), rows)
        qj[rest], res_r = bik.project(qj[rest], _take(targets, rest))
        residual = np.empty(len(frames))
        residual[rows], residual[rest] = res_s, res_r
    bad = ~np.isfinite(qj).all(axis=1) | (residual > CONSTRAINT_TOL)
    if bad.any():
        return Solved(ok=False, reason="ik", failed_frame=start + int(np.flatnonzero(bad)[0])), np.zeros((0, 3, 3))
    kin = forward(qj, d.support, np.asarray(d.support_pose.rotation), np.asarray(d.support_pose.translation))
    q[start:stop] = np.concatenate([kin.base_p, quat_xyzw(kin.base_R), qj], axis=1)
    if check_rates:
        rates = _check_rates(q, start, stop, cfg)
        if not rates.ok:
            return rates, kin.base_R
    return Solved(ok=True), kin.base_R


def pelvis_rotations(design: Design, qj: Array) -> Array:
    """Pelvis orientations ([B, 3, 3]) of joints ``qj`` ([B, 29]) with the design's support foot on its pose."""
    return forward(np.asarray(qj, np.float64), design.support, np.asarray(design.support_pose.rotation),
                   np.asarray(design.support_pose.translation)).base_R


@dataclass
class Outcome:
    """A generated clip and what it took to make it."""

    q: Array
    design: Design
    lift_scale: float
    measures: ClipMeasures
    attempts: int
    """IK solves that were rejected before this one was accepted, plus one."""
    draws: int
    """Designs drawn (including those rejected before any IK because they cannot reach the class)."""
    rejections: Counter[str] = field(default_factory=Counter)
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    """CPU time of this process spent on the clip (less sensitive to other load than ``seconds``)."""


def design_leg_joints(design: Design, q: Array) -> Array:
    """The swing leg's 6 joint angles in configuration ``q`` (joint convention)."""
    return q[7:][leg_indices(design.swing_side)].copy()


def clip_rng(seed: int, class_index: int, clip_index: int) -> np.random.Generator:
    """The random generator of clip ``clip_index`` of class ``class_index`` under ``seed``."""
    return np.random.default_rng(np.random.SeedSequence((seed, class_index, clip_index)))


def precheck(rng: np.random.Generator, design: Design) -> bool:
    """Cheap screen before any IK: can some drawn leg keys reach the design's swing target, estimated
    with a nominal lift-off pose and subsampled forward kinematics? A design hopelessly short on the
    first draw is dropped at once."""
    nominal = LEG_REST * leg_signs(design.swing_side)
    for i in range(PRECHECK_DRAWS):
        lam = draw_leg_keys(rng, design).with_lift_off(nominal, stride=PRECHECK_STRIDE).lift_for(design.swing_target)
        if lam <= PRECHECK_SLACK:
            return True
        if i == 0 and lam > PRECHECK_HOPELESS:
            return False
    return False


def generate_clip(seed: int, cls: str, index: int, cfg: GeneratorCfg | None = None) -> Outcome:
    """Make clip ``index`` of class ``cls``; the support side alternates with the index (even = left).

    One attempt: draw a design (cheap reachability pre-check, nominal lift-off pose) → solve the double
    support's knots (a few frames in sequence, the last the lift-off frame) → draw leg keys whose path
    from that lift-off pose reaches the swing-height target with a lift λ ∈ [0, 1] → only then solve the
    whole double support, and re-choose λ from the leg's actual lift-off pose → a first, coarse pass over
    the rest (its knots, interpolated) shows where balance puts the pelvis → recompute the swing path
    under those pelvis orientations, re-choose λ → solve the rest (batched, every `SOLVE_STRIDE`-th frame
    and every frame near a contact change; the others cubic interpolants projected onto the hard
    constraints) → if an axis mean missed its bin, correct by the observed bias and solve once more →
    check the class bins → check validity on every frame. Any failure rejects the attempt.
    """
    cfg = cfg or GeneratorCfg()
    t0, c0 = time.perf_counter(), time.process_time()
    rng = clip_rng(seed, classes.CLASS_NAMES.index(cls), index)
    support = index % 2
    (p_lo, p_hi), (f_lo, f_hi) = classes.bin_range(cls)
    rejections: Counter[str] = Counter()
    attempts = 0
    draws = 0
    T = cfg.num_frames

    def solve_window(design: Design, lam: float, q: np.ndarray, out_of_reach: str, last: Plan
                     ) -> tuple[tuple[float, float] | None, Plan]:
        """Solve single support and what follows for lift ``lam`` into ``q``, warm-started from the
        frames ``q`` holds (solved for the plan ``last``), shifted by the change of the posture
        reference (the designed swing-leg path); the clip's class axes, or None with the rejection
        counted (``out_of_reach``: λ outside [0, 1]), and the plan solved."""
        if not 0.0 <= lam <= 1.0:
            rejections[out_of_reach] += 1
            return None, last
        plan = design.plan(lam)
        s0 = design.ss_start
        init = q[s0:, 7:] + (plan.posture[s0:] - last.posture[s0:])
        solved, _ = solve_range(plan, q, s0, T, cfg, init=init, stride=SOLVE_STRIDE)
        if not solved.ok:
            rejections[solved.reason] += 1
            return None, plan
        return class_axes(q, support), plan

    while attempts < cfg.max_attempts and draws < MAX_DRAWS_PER_ATTEMPT * cfg.max_attempts:
        draws += 1
        design = sample_design(rng, cls, support, cfg)
        # cheap pre-check before any IK: can some leg keys reach the class with a nominal lift-off pose?
        if not precheck(rng, design):
            rejections["precheck-unreachable"] += 1
            continue
        # double support before the window does not depend on the swing path: its knots (a few frames
        # solved in sequence, the last one the lift-off frame) first, to start the leg's path from its
        # pose at lift-off; the whole double support is solved only for a design whose leg keys can
        # reach the class from there
        q = np.empty((T, 36))
        ds_plan = design.double_support_plan()
        knotted, ds_init = knot_init(ds_plan, q, 0, design.ss_start, DS_KNOT_STRIDE)
        if not knotted.ok:
            rejections["ik-double-support"] += 1
            continue
        leg = ds_init[-1][leg_indices(design.swing_side)]
        lift_off_rot = pelvis_rotations(design, ds_init[-1:])[0]
        keyed_design = None
        for _ in range(LEG_DRAWS):  # leg keys are cheap to redraw (forward kinematics only)
            candidate = draw_leg_keys(rng, design)
            lam = candidate.with_lift_off(leg, lift_off_rot).lift_for(candidate.swing_target)
            if 0.0 <= lam <= 1.0:
                keyed_design = candidate
                break
        if keyed_design is None:
            rejections["leg-keys-unreachable"] += 1
            continue
        solved, _ = solve_range(ds_plan, q, 0, design.ss_start, cfg, init=ds_init, stride=SOLVE_STRIDE)
        if not solved.ok:
            rejections[f"{solved.reason}-double-support"] += 1
            continue
        leg = design_leg_joints(design, q[design.lift_off_frame])
        lift_off_rot = pin.Quaternion(q[design.lift_off_frame, 3:7]).toRotationMatrix()
        found = keyed_design.with_lift_off(leg, lift_off_rot)
        lam = found.lift_for(found.swing_target)
        if not 0.0 <= lam <= 1.0:
            rejections["leg-keys-unreachable"] += 1
            continue
        attempts += 1
        # a first, coarse pass over the rest (its knots, interpolated) shows where balance puts the
        # pelvis; the path is recomputed under that attitude and the whole rest solved from there
        last = found.plan(lam)
        knotted, init = knot_init(last, q, found.ss_start, T)
        if not knotted.ok:
            rejections["ik"] += 1
            continue
        q[found.ss_start :, 7:] = init
        rot = np.concatenate([np.stack([pin.Quaternion(q[k, 3:7]).toRotationMatrix() for k in range(found.ss_start)]),
                              pelvis_rotations(found, init)])
        design = found.with_pelvis_motion(rot)
        lam = design.lift_for(design.swing_target)
        axes, last = solve_window(design, lam, q, "unreachable-after-balance", last)
        if axes is None:
            continue
        pelvis_mean, swing_mean = axes
        if not (f_lo <= swing_mean < f_hi and p_lo <= pelvis_mean < p_hi):
            # the IK tracked the design imperfectly: shift the pelvis height and the lift by the observed
            # biases, once, and re-solve the window and what follows
            swing_bias = swing_mean - float(design.sole_height(lam).mean())
            pelvis_bias = pelvis_mean - float(design.pelvis_z.mean())
            design = design.with_pelvis_shift(-pelvis_bias)
            lam = design.lift_for(design.swing_target - swing_bias)
            axes, last = solve_window(design, lam, q, "swing-bin", last)
            if axes is None:
                continue
            pelvis_mean, swing_mean = axes
        if not (p_lo <= pelvis_mean < p_hi):
            rejections["pelvis-bin"] += 1
            continue
        if not (f_lo <= swing_mean < f_hi):
            rejections["swing-bin"] += 1
            continue
        # cheap checks first; the self-collision sweep (the costly one) only for otherwise valid clips,
        # stopping at the first colliding frame
        m = measure(q, design, cfg, collisions="none")
        bad = violations(m, cfg)
        if not (p_lo <= m.pelvis_height < p_hi and f_lo <= m.swing_height < f_hi):  # pinocchio's own axes
            bad.append("class-bin")
        if not bad:
            hit = first_self_collision(q, cfg.self_collision_margin)
            if hit:
                bad = ["self-collision"]
                m = dataclasses.replace(m, self_collision_frames=1, first_collision=hit)
        if bad:
            rejections.update(bad)
            continue
        return Outcome(
            q=q,
            design=design,
            lift_scale=lam,
            measures=m,
            attempts=attempts,
            draws=draws,
            rejections=rejections,
            seconds=time.perf_counter() - t0,
            cpu_seconds=time.process_time() - c0,
        )
    raise GenerationError(
        f"no valid clip for class {cls} index {index} after {attempts} attempts, {draws} designs "
        f"({dict(rejections)})"
    )
