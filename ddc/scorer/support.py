"""Support-polygon geometry of a trial for the metrics: stance sole frames and heading, polygons, signed
distances and per-axis margins (pure numpy)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ddc.robot import feet
from ddc.robot.rotations import quat_wxyz_to_matrix
from ddc.scorer.trial import Trial

Array = npt.NDArray[np.float64]

# --------------------------------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------------------------------


def _stance_rotations(trial: Trial) -> Array:
    return quat_wxyz_to_matrix(trial.foot_quat[:, trial.stance])


def support_polygons_3d(trial: Trial) -> Array:
    """(T, 4, 3) the stance foot's support polygon in the world at every tick, vertices in the order of
    `feet.SUPPORT_POLYGON_FOOT` (heel-left, heel-right, toe-right, toe-left)."""
    R = _stance_rotations(trial)
    p = trial.foot_pos[:, trial.stance]
    # per tick: p + V @ R.T, as in feet.support_polygon_world
    return p[:, None, :] + np.einsum("vj,tij->tvi", feet.SUPPORT_POLYGON_FOOT, R)


def support_polygons_xy(trial: Trial) -> Array:
    """(T, 4, 2) the support boundary: the stance foot's support polygon projected to the floor."""
    return feet.polygon_xy(support_polygons_3d(trial))


def stance_sole_center(trial: Trial) -> Array:
    """(T, 3) world position of the stance foot's sole centre (`feet.SOLE_CENTER_FOOT`), m."""
    R = _stance_rotations(trial)
    return trial.foot_pos[:, trial.stance] + np.einsum("j,tij->ti", feet.SOLE_CENTER_FOOT, R)


def stance_heading(trial: Trial) -> Array:
    """(T,) heading (yaw) of the stance foot: the angle of its forward axis projected to the floor, rad."""
    R = _stance_rotations(trial)
    return np.arctan2(R[:, 1, 0], R[:, 0, 0])


def _to_heading(v: Array, yaw: Array) -> Array:
    """Rotate world xy vectors (T, ..., 2) into the heading frame of yaw (T,)."""
    c = np.cos(yaw).reshape((-1,) + (1,) * (v.ndim - 2))
    s = np.sin(yaw).reshape((-1,) + (1,) * (v.ndim - 2))
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)


def _line_value(a: Array, b: Array, q: Array, along: int) -> Array:
    """Coordinate ``along`` (0 = x, 1 = y) of the line through a and b at the other coordinate = q."""
    other = 1 - along
    span = b[:, other] - a[:, other]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (b[:, along] - a[:, along]) / span
        out = a[:, along] + (q - a[:, other]) * slope
    # an edge perpendicular to the measuring axis (foot turned on its side) has no value there
    return np.where(np.abs(span) > 1e-9, out, np.nan)


def _heading_sides(points_xy: Array, trial: Trial) -> tuple[Array, Array, Array, Array]:
    """Per tick, signed distances along the heading axes from the point to the four sides:
    (to the left edge, to the right edge, to the toe edge, to the heel edge), positive inside."""
    yaw = stance_heading(trial)
    origin = stance_sole_center(trial)[:, None, :2]
    poly = _to_heading(support_polygons_xy(trial) - origin, yaw)  # (T, 4, 2)
    p = _to_heading(points_xy[:, None, :] - origin, yaw)[:, 0]  # (T, 2)
    # SUPPORT_POLYGON_FOOT order: 0 heel-left, 1 heel-right, 2 toe-right, 3 toe-left
    lat_a = _line_value(poly[:, 3], poly[:, 0], p[:, 0], along=1)  # left edge, y at the point's x
    lat_b = _line_value(poly[:, 1], poly[:, 2], p[:, 0], along=1)  # right edge
    fa_a = _line_value(poly[:, 2], poly[:, 3], p[:, 1], along=0)  # toe edge, x at the point's y
    fa_b = _line_value(poly[:, 0], poly[:, 1], p[:, 1], along=0)  # heel edge
    # an extended edge of a foot rolled onto its side is nearly parallel to the axis and meets it far away;
    # bounding each side by the polygon's own extent keeps the margins finite and geometric
    ylo, yhi = poly[..., 1].min(axis=1), poly[..., 1].max(axis=1)
    xlo, xhi = poly[..., 0].min(axis=1), poly[..., 0].max(axis=1)
    lat_a, lat_b = np.clip(lat_a, ylo, yhi), np.clip(lat_b, ylo, yhi)
    fa_a, fa_b = np.clip(fa_a, xlo, xhi), np.clip(fa_b, xlo, xhi)
    # max/min rather than fixed roles keeps the sign right even for a foot rolled upside down
    to_left = np.fmax(lat_a, lat_b) - p[:, 1]
    to_right = p[:, 1] - np.fmin(lat_a, lat_b)
    to_toe = np.fmax(fa_a, fa_b) - p[:, 0]
    to_heel = p[:, 0] - np.fmin(fa_a, fa_b)
    return to_left, to_right, to_toe, to_heel


def axis_margins(points_xy: npt.ArrayLike, trial: Trial) -> Array:
    """(T, 2) per-axis margins (ML, AP) of points (T, 2) to the stance support boundary, m.

    In the stance foot's heading frame: ML = min(distance along y to the left edge, to the right edge);
    AP = min(distance along x to the toe edge, to the heel edge); each edge is extended as a line, so the
    margins are defined for any point. Positive inside on that axis, negative outside.
    """
    pts = np.asarray(points_xy, dtype=np.float64)[..., :2]
    to_left, to_right, to_toe, to_heel = _heading_sides(pts, trial)
    return np.stack([np.fmin(to_left, to_right), np.fmin(to_toe, to_heel)], axis=-1)
