"""Support-boundary geometry: hull edges, signed distances, ray exits and the capture point on known shapes."""

from __future__ import annotations

import numpy as np
import pytest

from ddc.robot import feet
from ddc.robot.support import (
    capture_point,
    hull_edges,
    ray_exit_distance,
    signed_distance_2d,
    signed_distance_hull,
    sole_centres,
    support_points,
)

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def test_square_hull_signed_distance_inside_and_outside() -> None:
    rows = np.stack([SQUARE, SQUARE[::-1], np.concatenate([SQUARE[:2], SQUARE[2:]])])  # either winding
    edges = hull_edges(rows)
    assert edges.valid.sum(axis=1).tolist() == [4, 4, 4]  # the two diagonals are not edges
    pts = np.array([[0.5, 0.5], [0.9, 0.5], [1.5, 0.5]])
    np.testing.assert_allclose(signed_distance_hull(pts, edges), [0.5, 0.1, -0.5], atol=1e-12)
    corner = signed_distance_hull(np.array([[2.0, 2.0], [0.5, 0.5], [0.5, 0.5]]), edges)
    assert corner[0] == pytest.approx(-np.sqrt(2.0))  # outside a corner: distance to the vertex, not a line


def test_hull_of_points_with_interior_and_duplicate_points() -> None:
    pts = np.array([[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [1.0, 1.0], [1.0, 1.0], [0.0, 0.0], [1.9, 0.1]]])
    d = signed_distance_hull(np.array([[1.0, 0.5]]), hull_edges(pts))
    assert d[0] == pytest.approx(0.5)  # the interior points change nothing


def test_hull_distance_matches_the_polygon_distance_of_the_scorer() -> None:
    rng = np.random.default_rng(3)
    angles = np.sort(rng.uniform(0, 2 * np.pi, (50, 6)), axis=1)
    radius = rng.uniform(0.5, 1.5, (50, 1))
    polys = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=-1)  # convex, CCW
    pts = rng.uniform(-2, 2, (50, 2))
    np.testing.assert_allclose(signed_distance_hull(pts, hull_edges(polys)), signed_distance_2d(pts, polys),
                               atol=1e-12)


def test_ray_exit_distance() -> None:
    edges = hull_edges(np.stack([SQUARE] * 4))
    p = np.array([[0.5, 0.5], [0.5, 0.5], [0.25, 0.5], [1.5, 0.5]])
    u = np.array([[1.0, 0.0], [np.sqrt(0.5), np.sqrt(0.5)], [0.0, 0.0], [1.0, 0.0]])
    out = ray_exit_distance(p, u, edges)
    np.testing.assert_allclose(out[:2], [0.5, np.sqrt(0.5)], atol=1e-12)
    assert out[2] == np.inf  # not moving: never leaves
    assert out[3] == 0.0  # already outside


def test_foot_support_points_and_sole_centre_at_a_pose() -> None:
    yaw = np.pi / 2
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    p = np.array([1.0, 2.0, feet.SOLE_HEIGHT])
    pts = support_points(p, R)
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-12)  # a flat foot's polygon lies on the floor
    np.testing.assert_allclose(pts, feet.support_polygon_world(p, R), atol=1e-12)
    np.testing.assert_allclose(sole_centres(p, R), pts.mean(axis=0), atol=1e-12)


def test_capture_point() -> None:
    c = np.array([[0.1, 0.0, 0.9810], [0.0, 0.0, 0.05]])
    v = np.array([[0.5, -1.0, 0.0], [1.0, 0.0, 0.0]])
    xi = capture_point(c, v, np.zeros(2), gravity=9.81, min_height=0.1)
    np.testing.assert_allclose(xi[0], [0.1 + 0.5 / np.sqrt(10.0), -1.0 / np.sqrt(10.0)], atol=1e-12)
    np.testing.assert_allclose(xi[1], [1.0 / np.sqrt(9.81 / 0.1), 0.0], atol=1e-12)  # h floored at 0.1 m
