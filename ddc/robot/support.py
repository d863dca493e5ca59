"""Support-boundary geometry on batched arrays: support polygons, signed distances, capture point.

Pure numpy (no MuJoCo, no pinocchio), shared by the benchmark's metrics (`ddc.scorer.metrics`) and the
trainer's reward terms (`ddc.trainer.rewards`), so both measure the capture point against the same
boundary in the same way.

- A foot's support polygon is `feet.SUPPORT_POLYGON_FOOT` placed by the ankle-roll pose and projected
  to the floor; in double support the boundary is the convex hull of both feet's polygons.
- `hull_edges` finds the edges of the convex hull of a fixed number of points per row, vectorized over
  rows: a pair of points is a hull edge when every other point lies on one side of the line through
  them. With 8 points (two feet) that is 28 candidate pairs, cheap in numpy and free of per-row Python
  loops; duplicated points (one foot given twice) and collinear points are harmless.
- Signed distances are positive inside, negative outside (the distance to the boundary).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
import numpy.typing as npt

from ddc.robot import feet

Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = [
    "HullEdges",
    "capture_point",
    "hull_edges",
    "ray_exit_distance",
    "signed_distance_2d",
    "signed_distance_hull",
    "sole_centres",
    "support_points",
]


def signed_distance_2d(points_xy: npt.ArrayLike, polygons_xy: npt.ArrayLike) -> Array:
    """(N,) signed distance (m) of points (N, 2) to convex polygons (N, V, 2), positive inside.

    The vectorized form of `feet.signed_distance_to_polygon`, for polygons in either winding (the floor
    projection of a foot turned upside down is clockwise); a degenerate polygon (zero area) gives −inf.
    """
    p = np.asarray(points_xy, dtype=np.float64)[:, None, :2]
    a = np.asarray(polygons_xy, dtype=np.float64)[..., :2]
    b = np.roll(a, -1, axis=1)
    edge = b - a
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    winding = np.sign(cross.sum(axis=1))[:, None]  # +1 CCW, −1 CW (sign of the signed area)
    length = np.linalg.norm(edge, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        normal = winding[..., None] * np.stack([-edge[..., 1], edge[..., 0]], axis=-1) / length[..., None]
        inside = np.nan_to_num(((p - a) * normal).sum(axis=-1), nan=np.inf)  # zero-length edge: no limit
        t = np.nan_to_num(np.clip(((p - a) * edge).sum(axis=-1) / length**2, 0.0, 1.0), nan=0.0)
    gap = np.linalg.norm(a + t[..., None] * edge - p, axis=-1).min(axis=1)
    out = np.where(np.all(inside >= 0, axis=1), inside.min(axis=1), -gap)
    return np.where(winding[:, 0] == 0, -np.inf, out)


def support_points(foot_pos: npt.ArrayLike, foot_rot: npt.ArrayLike) -> Array:
    """World support-polygon vertices of feet: (..., 4, 3) from ankle-roll positions (..., 3) and rotation
    matrices (..., 3, 3) (foot → world), in the order of `feet.SUPPORT_POLYGON_FOOT`."""
    p = np.asarray(foot_pos, dtype=np.float64)
    R = np.asarray(foot_rot, dtype=np.float64)
    return p[..., None, :] + np.einsum("vj,...ij->...vi", feet.SUPPORT_POLYGON_FOOT, R)


def sole_centres(foot_pos: npt.ArrayLike, foot_rot: npt.ArrayLike) -> Array:
    """World positions (..., 3) of the sole centres (`feet.SOLE_CENTER_FOOT`) of feet at ankle-roll poses
    (..., 3) / (..., 3, 3)."""
    p = np.asarray(foot_pos, dtype=np.float64)
    R = np.asarray(foot_rot, dtype=np.float64)
    return p + np.einsum("j,...ij->...i", feet.SOLE_CENTER_FOOT, R)


@dataclass(frozen=True)
class HullEdges:
    """Candidate edges of a convex hull per row (rows × P candidate pairs); only ``valid`` ones are edges.

    Invalid pairs carry a zero normal and an offset of −inf, so every point is infinitely deep inside their
    "line" and they never bind a minimum."""

    start: Array
    """(N, P, 2) first point of each pair."""
    edge: Array
    """(N, P, 2) second point minus first."""
    normal: Array
    """(N, P, 2) unit inward normal of the edge's line (zero where not valid)."""
    offset: Array
    """(N, P) ``normal · start`` (−inf where not valid): a point p is ``normal · p − offset`` inside the line."""
    valid: BoolArray
    """(N, P) the pair is an edge of the hull (all points on its inner side, non-zero length)."""

    @property
    def end(self) -> Array:
        """(N, P, 2) second point of each pair."""
        return self.start + self.edge


_PAIRS: dict[int, tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]] = {}


def _pairs(n: int) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    if n not in _PAIRS:
        i, j = np.array(list(combinations(range(n), 2)), dtype=np.int64).T
        _PAIRS[n] = (i, j)
    return _PAIRS[n]


def hull_edges(points_xy: npt.ArrayLike, tol: float = 1e-9) -> HullEdges:
    """The edges of the convex hull of each row's points (N, M, 2), vectorized over rows.

    Args:
        points_xy: (N, M, 2) points (M ≥ 3 per row; repeated points allowed).
        tol: how far (m) a point may lie on the outer side of a line and still count as on it.

    Returns:
        `HullEdges` over the M(M−1)/2 point pairs of each row.
    """
    pts = np.asarray(points_xy, dtype=np.float64)[..., :2]
    i, j = _pairs(pts.shape[1])
    a = pts[:, i]  # (N, P, 2)
    e = pts[:, j] - a
    length = np.hypot(e[..., 0], e[..., 1])
    ok = length > 1e-9
    inv = 1.0 / np.where(ok, length, 1.0)
    nx, ny = -e[..., 1] * inv, e[..., 0] * inv
    c = nx * a[..., 0] + ny * a[..., 1]
    px, py = pts[..., 0].T[:, :, None], pts[..., 1].T[:, :, None]  # (M, N, 1): reductions over a leading axis
    side = nx * px + ny * py - c  # (M, N, P): how far each point lies on the left of each pair's line
    left = ok & (side.min(0) >= -tol)
    right = ok & (side.max(0) <= tol) & ~left
    valid = left | right
    sign = np.where(left, 1.0, np.where(right, -1.0, 0.0))
    normal = np.stack([nx * sign, ny * sign], axis=-1)
    offset = np.where(valid, c * sign, -np.inf)
    return HullEdges(start=a, edge=e, normal=normal, offset=offset, valid=valid)


def _depth(points_xy: Array, edges: HullEdges) -> Array:
    """(N, P) how far inside each candidate edge's line the points are (+inf for invalid pairs)."""
    n = edges.normal
    return np.asarray(n[..., 0] * points_xy[:, None, 0] + n[..., 1] * points_xy[:, None, 1] - edges.offset)


def signed_distance_hull(points_xy: npt.ArrayLike, edges: HullEdges) -> Array:
    """(N,) signed distance of points (N, 2) to the convex hulls of `hull_edges`: inside, the distance to
    the nearest edge line; outside, minus the distance to the nearest edge segment. A row with no valid
    edge (all points coincide) gives −inf."""
    p = np.asarray(points_xy, dtype=np.float64)[:, :2]
    depth = _depth(p, edges)
    inside = depth.min(axis=1)
    out = inside.copy()
    outside = inside < 0.0
    if outside.any():
        rel = p[outside, None] - edges.start[outside]
        e = edges.edge[outside]
        len2 = np.where(edges.valid[outside], (e * e).sum(-1), 1.0)
        t = np.clip((rel * e).sum(-1) / len2, 0.0, 1.0)
        d = rel - t[..., None] * e
        gap = np.where(edges.valid[outside], np.hypot(d[..., 0], d[..., 1]), np.inf)
        out[outside] = -gap.min(axis=1)
    return np.where(edges.valid.any(axis=1), out, -np.inf)


def ray_exit_distance(points_xy: npt.ArrayLike, directions_xy: npt.ArrayLike, edges: HullEdges) -> Array:
    """(N,) distance along unit directions (N, 2) from points (N, 2) to the hull boundary.

    0 for a point already outside (or on the boundary), +inf for a zero direction (a ray from inside a
    bounded hull with a non-zero direction always leaves it).
    """
    p = np.asarray(points_xy, dtype=np.float64)[:, :2]
    u = np.asarray(directions_xy, dtype=np.float64)[:, :2]
    depth = _depth(p, edges)  # ≥ 0 inside
    n = edges.normal
    closing = -(n[..., 0] * u[:, None, 0] + n[..., 1] * u[:, None, 1])  # > 0: moving toward that edge
    with np.errstate(divide="ignore", invalid="ignore"):
        dist = np.where(closing > 1e-12, depth / np.where(closing > 1e-12, closing, 1.0), np.inf)
    return np.where(depth.min(axis=1) <= 0.0, 0.0, dist.min(axis=1))


def capture_point(com_pos: npt.ArrayLike, com_vel: npt.ArrayLike, ground_z: npt.ArrayLike, *,
                  gravity: float = 9.81, min_height: float = 0.1) -> Array:
    """(..., 2) extrapolated CoM (Hof 2005) on the floor: ``ξ = c + ċ/ω₀``, ``ω₀ = √(g/h)``.

    Args:
        com_pos: (..., 3) CoM position (m).
        com_vel: (..., 3) CoM velocity (m/s).
        ground_z: (...,) height of the support (sole centre) the pendulum stands on (m).
        gravity: g (m/s²).
        min_height: floor on the pendulum length h = c_z − ground_z (m); binds only for a collapsed robot.
    """
    c = np.asarray(com_pos, dtype=np.float64)
    v = np.asarray(com_vel, dtype=np.float64)
    h = np.maximum(c[..., 2] - np.asarray(ground_z, dtype=np.float64), min_height)
    omega0 = np.sqrt(gravity / h)
    return np.asarray(c[..., :2] + v[..., :2] / omega0[..., None])
