"""What makes a clip valid, measured on the clip's own arrays (so the same checks run on generated
clips, on clips loaded back from disk and on AMS clips).

Rules (thresholds in `GeneratorCfg`):

- a foot flagged in contact is flat on the floor (its four support-polygon vertices at height 0) and
  fixed (its pose equal to its pose at the start of the contact interval), within ``contact_tol``;
- nothing penetrates the floor; every link other than the two feet stays ``min_body_clearance`` above it;
  the swing foot is strictly above the floor throughout single support;
- no self-collision of the real meshes (`collision.BodyGeometry`);
- joint positions within the URDF limits; |joint velocity| and |joint acceleration| bounded;
- the true whole-body CoM (pinocchio `centerOfMass`) projects inside the support polygon with
  ``com_margin_ss`` in single support, and inside the two-foot convex hull with ``com_margin_ds`` in
  double support (quasi-static feasibility);
- the support flags read double → single → double support with the single-support window stored in
  the clip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ddc.motions.batch_ik import log3
from ddc.motions.collision import body_geometry
from ddc.motions.config import GeneratorCfg
from ddc.robot import feet, g1, kinematics

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ClipMeasures:
    """Per-clip figures: the two class axes and every validity measure."""

    pelvis_height: float
    """Mean pelvis (root) height over the clip (m)."""
    swing_height: float
    """Mean height of the swing foot's sole centre over the clip (m)."""
    min_com_margin_ss: float
    """Min signed distance of the CoM projection inside the support polygon, single support (m)."""
    min_com_margin_ds: float
    """Min signed distance of the CoM projection inside the two-foot hull, double support (m)."""
    min_body_clearance: float
    """Min height above the floor of any link but the feet (m)."""
    min_floor_height: float
    """Min height of any collision geometry (≥ 0: no penetration) (m)."""
    min_swing_clearance: float
    """Min height of the swing foot's contact spheres in single support (m)."""
    max_contact_slip: float
    """Max drift of a foot in contact from its pose at the start of the contact (m, or rad)."""
    max_contact_tilt: float
    """Max height of a support-polygon vertex of a foot in contact (m): 0 = flat on the floor."""
    self_collision_frames: int
    """Frames with any pair of meshes in collision."""
    first_collision: str
    """The first colliding pair, for diagnostics ('' when none)."""
    max_limit_violation: float
    """Max excursion beyond a joint limit (rad); ≤ 0 means within limits."""
    max_joint_vel: float
    """Max |joint velocity| (rad/s)."""
    max_joint_vel_fraction: float
    """Max over joints of |joint velocity| / the motor's velocity limit."""
    max_joint_acc: float
    """Max |joint acceleration| (rad/s²)."""
    phases_ok: bool
    """Flags read double → single (the stored window) → double support."""
    worst: str = ""
    """Diagnostics: where the floor, velocity and acceleration extremes occur (body/joint @ frame)."""


def violations(m: ClipMeasures, cfg: GeneratorCfg) -> list[str]:
    """Names of the rules ``m`` breaks (empty when valid)."""
    bad = []
    if not m.phases_ok:
        bad.append("phases")
    if m.min_com_margin_ss < cfg.com_margin_ss:
        bad.append("com-margin-ss")
    if m.min_com_margin_ds < cfg.com_margin_ds:
        bad.append("com-margin-ds")
    if m.min_body_clearance < cfg.min_body_clearance:
        bad.append("body-clearance")
    if m.min_floor_height < -cfg.contact_tol:
        bad.append("floor-penetration")
    if m.min_swing_clearance <= 0.0:
        bad.append("swing-touches-floor")
    if m.max_contact_slip > cfg.contact_tol:
        bad.append("support-slip")
    if m.max_contact_tilt > cfg.contact_tol:
        bad.append("support-not-flat")
    if m.self_collision_frames > 0:
        bad.append("self-collision")
    if m.max_limit_violation > 0.0:
        bad.append("joint-limits")
    if m.max_joint_vel_fraction > cfg.max_joint_vel_fraction:
        bad.append("joint-velocity")
    if m.max_joint_acc > cfg.max_joint_acc:
        bad.append("joint-acceleration")
    return bad


def contact_intervals(flags: npt.ArrayLike) -> list[tuple[int, int]]:
    """Runs ``[start, end)`` of True in a boolean sequence."""
    f = np.asarray(flags, dtype=bool)
    edges = np.diff(np.concatenate([[0], f.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return list(zip(starts.tolist(), ends.tolist()))


def measure_arrays(
    root_pos: Array,
    root_quat_wxyz: Array,
    joint_pos: Array,
    support: npt.NDArray[np.bool_],
    ss_window: tuple[int, int],
    support_side: int,
    fps: float,
    cfg: GeneratorCfg | None = None,
    *,
    collisions: str = "all",
) -> ClipMeasures:
    """Measure a clip given as arrays (root position, root quaternion w x y z, joints, support flags
    [T, 2] (left, right), single-support window, support side 0 = left / 1 = right, fps).

    ``collisions``: "all" counts the self-colliding frames; "none" skips the check (the two collision
    fields then read 0 / ""), for a cheap first look; see `first_self_collision`.
    """
    cfg = cfg or GeneratorCfg()
    T = joint_pos.shape[0]
    q = np.concatenate([root_pos, root_quat_wxyz[:, 1:4], root_quat_wxyz[:, 0:1], joint_pos], axis=1)
    geo = body_geometry(cfg.self_collision_margin)
    model, data = geo.model, geo.data
    foot_ids = [model.getFrameId(b, pin.FrameType.BODY) for b in g1.FOOT_BODIES]
    swing = 1 - support_side
    foot_geoms = [i for i, b in enumerate(geo.bodies) if b in g1.FOOT_BODIES]
    swing_geoms = [i for i, b in enumerate(geo.bodies) if b == g1.FOOT_BODIES[swing]]
    body_geoms = [i for i, b in enumerate(geo.bodies) if b not in g1.FOOT_BODIES]
    ss0, ss1 = ss_window

    if collisions not in ("all", "none"):
        raise ValueError(f"collisions must be 'all' or 'none', got {collisions!r}")
    com = np.empty((T, 3))
    foot_pos = np.empty((T, 2, 3))
    foot_rot = np.empty((T, 2, 3, 3))
    for k in range(T):  # the CoM and the feet from pinocchio (independent of the generator's kinematics)
        pin.forwardKinematics(model, data, q[k])
        com[k] = pin.centerOfMass(model, data, pin.KinematicLevel.POSITION, False)
        for j, fid in enumerate(foot_ids):
            placement = pin.updateFramePlacement(model, data, fid)
            foot_pos[k, j] = placement.translation
            foot_rot[k, j] = placement.rotation
    lowest = geo.lowest_from(*geo.placements_batch(q))
    collision_frames, first = 0, ""
    if collisions == "all":
        hits = geo.sweep(q)
        collision_frames = len(hits)
        if hits:
            frame, (ga, gb) = hits[0]
            first = f"{ga}|{gb}@{frame}"

    sole_swing = foot_pos[:, swing] + np.einsum("tij,j->ti", foot_rot[:, swing], feet.SOLE_CENTER_FOOT)
    # every foot's support polygon in every frame: [T, 2, 4, 3]
    polys = foot_pos[:, :, None, :] + np.einsum("vj,tfij->tfvi", feet.SUPPORT_POLYGON_FOOT, foot_rot)
    margins_ds: list[float] = []
    slip = 0.0
    tilt = 0.0
    for j in range(2):
        for a, b in contact_intervals(support[:, j]):
            ref_p, ref_r = foot_pos[a, j], foot_rot[a, j]
            turn = log3(foot_rot[a:b, j] @ ref_r.T)
            slip = max(slip, float(np.abs(foot_pos[a:b, j] - ref_p).max()), float(np.abs(turn).max()))
            tilt = max(tilt, float(np.abs(polys[a:b, j, :, 2]).max()))
    n_contact = np.asarray(support, dtype=bool).sum(axis=1)
    both = np.flatnonzero(n_contact == 2)
    if both.size:
        margins_ds = _hull_signed_distances(com[both, :2], polys[both].reshape(both.size, -1, 3)[..., :2]).tolist()
    single = np.flatnonzero(n_contact == 1)
    foot_of = np.argmax(np.asarray(support, dtype=bool)[single], axis=1)
    margins_ss = _signed_distances(com[single, :2], polys[single, foot_of, :, :2]).tolist()

    expected = np.ones((T, 2), dtype=bool)
    expected[ss0:ss1, swing] = False
    phases_ok = bool(0 < ss0 < ss1 < T and np.array_equal(np.asarray(support, dtype=bool), expected))

    lo, hi = kinematics.joint_limits()
    dt = 1.0 / fps
    vel = np.gradient(joint_pos, dt, axis=0)
    acc = np.diff(joint_pos, 2, axis=0) / dt**2
    body_low = lowest[:, body_geoms]
    swing_low = lowest[ss0:ss1][:, swing_geoms]
    floor_cols = [*body_geoms, *foot_geoms]
    floor_low = np.nanmin(lowest[:, floor_cols])
    kf, gf = np.unravel_index(np.nanargmin(lowest[:, floor_cols]), (T, len(floor_cols)))
    kv, jv = np.unravel_index(np.argmax(np.abs(vel) / g1.VELOCITY_LIMIT), vel.shape)
    worst = f"floor {geo.bodies[floor_cols[gf]]}@{kf}; vel {g1.JOINT_NAMES[jv]}@{kv}"
    if T > 2:
        ka, ja = np.unravel_index(np.argmax(np.abs(acc)), acc.shape)
        worst += f"; acc {g1.JOINT_NAMES[ja]}@{ka + 1}"
    return ClipMeasures(
        pelvis_height=float(root_pos[:, 2].mean()),
        swing_height=float(sole_swing[:, 2].mean()),
        min_com_margin_ss=float(min(margins_ss)) if margins_ss else float("nan"),
        min_com_margin_ds=float(min(margins_ds)) if margins_ds else float("nan"),
        min_body_clearance=float(np.nanmin(body_low)),
        min_floor_height=float(floor_low),
        min_swing_clearance=float(np.nanmin(swing_low)) if swing_low.size else float("nan"),
        max_contact_slip=slip,
        max_contact_tilt=tilt,
        self_collision_frames=collision_frames,
        first_collision=first,
        max_limit_violation=float(max((lo - joint_pos).max(), (joint_pos - hi).max())),
        max_joint_vel=float(np.abs(vel).max()),
        max_joint_vel_fraction=float((np.abs(vel) / g1.VELOCITY_LIMIT).max()),
        max_joint_acc=float(np.abs(acc).max()) if T > 2 else 0.0,
        phases_ok=phases_ok,
        worst=worst,
    )


def _signed_distances(points: Array, polygons: Array) -> Array:
    """`feet.signed_distance_to_polygon` for n points (n, 2) and n convex CCW polygons (n, V, 2) at once."""
    a = polygons
    edge = np.roll(polygons, -1, axis=1) - a
    length = np.linalg.norm(edge, axis=2)
    normal = np.stack([-edge[..., 1], edge[..., 0]], axis=2) / length[..., None]
    rel = points[:, None, :] - a
    inside = (rel * normal).sum(axis=2)
    t = np.clip((rel * edge).sum(axis=2) / length**2, 0.0, 1.0)
    outside = -np.linalg.norm(a + t[..., None] * edge - points[:, None, :], axis=2).min(axis=1)
    return np.where(np.all(inside >= 0, axis=1), inside.min(axis=1), outside)


def _hull_signed_distances(points: Array, clouds: Array) -> Array:
    """`feet.signed_distance_to_polygon` of n points (n, 2) to the convex hulls (`feet.convex_hull_xy`) of
    n point clouds (n, V, 2) at once. The hull's edges are the ordered pairs (i, j) with every point on
    or left of the line i → j (collinear sub- and super-segments of an edge lie on the same line and in
    the same boundary, so they change neither distance)."""
    P = clouds
    e = P[:, None, :, :] - P[:, :, None, :]  # (n, i, j, 2): from point i to point j (and to every point k)
    cross = e[:, :, :, None, 0] * e[:, :, None, :, 1] - e[:, :, :, None, 1] * e[:, :, None, :, 0]
    length = np.linalg.norm(e, axis=3)
    edge = (length > 1e-12) & np.all(cross >= -1e-12 * length[..., None], axis=3)  # (n, i, j)
    safe = np.where(length > 1e-12, length, 1.0)
    normal = np.stack([-e[..., 1], e[..., 0]], axis=3) / safe[..., None]
    d = points[:, None, None, :] - P[:, :, None, :]  # (n, i, 1, 2): the point from edge start i
    line = np.where(edge, (d * normal).sum(axis=3), np.inf)
    inside = line.min(axis=(1, 2))
    t = np.clip((d * e).sum(axis=3) / safe**2, 0.0, 1.0)
    gap = np.linalg.norm(P[:, :, None, :] + t[..., None] * e - points[:, None, None, :], axis=3)
    outside = -np.where(edge, gap, np.inf).min(axis=(1, 2))
    return np.where(inside >= 0, inside, outside)


def first_self_collision(q: Array, margin: float = 0.0) -> str:
    """The first self-colliding frame of pinocchio configurations ``q`` [T, 36], as
    ``"<geometry>|<geometry>@<frame>"``, or "" when there is none (stops at the first)."""
    hits = body_geometry(margin).sweep(q, first_only=True)
    if not hits:
        return ""
    k, (a, b) = hits[0]
    return f"{a}|{b}@{k}"


def class_axes(q: Array, support_side: int) -> tuple[float, float]:
    """(mean pelvis height, mean swing sole-centre height) of pinocchio configurations ``q`` [T, 36]
    (batched forward kinematics, `batch_ik.joint_placements`)."""
    from ddc.motions.batch_ik import _tree, joint_placements

    R, p = joint_placements(q)
    foot = _tree().foot[1 - support_side]
    z = p[foot, :, 2] + R[foot, :, 2, :] @ feet.SOLE_CENTER_FOOT
    return float(q[:, 2].mean()), float(z.mean())


def measure(q: Array, design: object, cfg: GeneratorCfg | None = None, *, collisions: str = "all") -> ClipMeasures:
    """Measure solved pinocchio configurations ``q`` [T, 36] of a `design.Design`."""
    from ddc.motions.design import Design

    assert isinstance(design, Design)
    cfg = cfg or GeneratorCfg()
    T = q.shape[0]
    support = np.ones((T, 2), dtype=bool)
    support[design.ss_start : design.ss_end, 1 - design.support] = False
    quat = np.concatenate([q[:, 6:7], q[:, 3:6]], axis=1)
    return measure_arrays(
        q[:, :3], quat, q[:, 7:], support, (design.ss_start, design.ss_end), design.support, cfg.fps, cfg,
        collisions=collisions,
    )
