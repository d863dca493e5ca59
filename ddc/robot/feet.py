"""Foot geometry: the contact spheres and the support polygon of each foot.

The URDF gives each ``*_ankle_roll_link`` four collision spheres of radius 5 mm at
(−0.05, ±0.025, −0.03) and (0.12, ±0.03, −0.03) (docs/robot.md §3). The support polygon of a flat foot is
the convex quadrilateral of their ground contact points: 0.17 m long, 5 cm wide at the heel and 6 cm at
the toe.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

SPHERE_RADIUS = 0.005
FOOT_SPHERES: npt.NDArray[np.float64] = np.array(
    [
        [-0.05, 0.025, -0.03],
        [-0.05, -0.025, -0.03],
        [0.12, -0.03, -0.03],
        [0.12, 0.03, -0.03],
    ]
)
"""Contact-sphere centres in the ankle-roll frame, counter-clockwise seen from above."""
FOOT_SPHERES.flags.writeable = False

SOLE_HEIGHT = float(-FOOT_SPHERES[0, 2] + SPHERE_RADIUS)
"""Height of the ankle-roll origin above the floor when the foot is flat (m)."""

SUPPORT_POLYGON_FOOT: npt.NDArray[np.float64] = FOOT_SPHERES.copy()
SUPPORT_POLYGON_FOOT[:, 2] -= SPHERE_RADIUS
SUPPORT_POLYGON_FOOT.flags.writeable = False
"""Support polygon vertices in the foot (ankle-roll) frame: the spheres' lowest points, CCW."""

SOLE_CENTER_FOOT: npt.NDArray[np.float64] = SUPPORT_POLYGON_FOOT.mean(axis=0)
SOLE_CENTER_FOOT.flags.writeable = False
"""Centre of the support polygon in the foot frame — the point whose position is the foot's
"support centre" in the dynamic-CoM observation."""


def support_polygon_world(foot_pos: npt.ArrayLike, foot_rot: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Support polygon (4 × 3, CCW) of a foot in the world, given the foot frame's position and
    rotation matrix (3 × 3, foot → world)."""
    p = np.asarray(foot_pos, dtype=np.float64)
    R = np.asarray(foot_rot, dtype=np.float64).reshape(3, 3)
    return p + SUPPORT_POLYGON_FOOT @ R.T


def polygon_xy(vertices: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The horizontal (x, y) projection of polygon vertices."""
    return np.asarray(vertices, dtype=np.float64)[..., :2]


def convex_hull_xy(points: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Convex hull of 2-D points (Andrew's monotone chain), CCW, no repeated endpoint."""
    pts = np.unique(np.asarray(points, dtype=np.float64)[:, :2], axis=0)
    if len(pts) <= 2:
        return pts

    def cross(o: npt.NDArray[np.float64], a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[npt.NDArray[np.float64]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[npt.NDArray[np.float64]] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def signed_distance_to_polygon(point: npt.ArrayLike, polygon: npt.ArrayLike) -> float:
    """Signed distance (m) from a 2-D point to the boundary of a convex CCW polygon; positive inside."""
    p = np.asarray(point, dtype=np.float64)[:2]
    poly = np.asarray(polygon, dtype=np.float64)[:, :2]
    a = poly
    b = np.roll(poly, -1, axis=0)
    edge = b - a
    length = np.linalg.norm(edge, axis=1)
    # inward normal of a CCW polygon is the edge rotated +90°
    normal = np.stack([-edge[:, 1], edge[:, 0]], axis=1) / length[:, None]
    inside_dist = ((p - a) * normal).sum(axis=1)
    if np.all(inside_dist >= 0):
        return float(inside_dist.min())
    t = np.clip(((p - a) * edge).sum(axis=1) / length**2, 0.0, 1.0)
    closest = a + t[:, None] * edge
    return -float(np.linalg.norm(closest - p, axis=1).min())
