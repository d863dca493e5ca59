"""What the view draws, as pure functions on arrays: capture point, contacts, foot and support polygons, and
the robot's static meshes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt

from ddc.robot import feet, g1
from ddc.robot.g1 import GRAVITY
from ddc.robot.rotations import quat_wxyz_to_matrix
from ddc.schemas.messages import LowCmd

Array = npt.NDArray[np.float64]

CONTACT_FRACTION = 0.05
"""A foot is in contact when its vertical force exceeds this fraction of the robot's weight (docs/metrics.md §2)."""
FLOOR_Z = 0.0
"""Height of the floor plane (the plant's floor is z = 0)."""
_ON_FLOOR = FLOOR_Z + 0.002
"""Where floor overlays (support polygon, capture point) are drawn: just above the floor, no z-fighting."""


# --------------------------------------------------------------------------------------------------
# Balance geometry (pure functions)
# --------------------------------------------------------------------------------------------------


def capture_point(com_pos: npt.ArrayLike, com_vel: npt.ArrayLike, g: float = GRAVITY) -> Array:
    """Horizontal capture point (extrapolated CoM) ξ = c + ċ/ω₀ with ω₀ = √(g/h), h the CoM height.

    Args:
        com_pos: (3,) CoM position, world frame (floor at z = 0).
        com_vel: (3,) CoM velocity.
        g: gravity.

    Returns:
        (2,) ξ in the floor plane; the CoM's own projection if it is (nearly) on the floor.
    """
    c = np.asarray(com_pos, dtype=np.float64)
    v = np.asarray(com_vel, dtype=np.float64)
    h = float(c[2]) - FLOOR_Z
    if h < 1e-3:
        return c[:2].copy()
    omega0 = math.sqrt(g / h)
    return c[:2] + v[:2] / omega0


def contact_mask(foot_force_z: npt.ArrayLike, mass: float, g: float = GRAVITY) -> npt.NDArray[np.bool_]:
    """(left, right) feet in contact: vertical force above `CONTACT_FRACTION` of the weight ``m g``."""
    return np.asarray(foot_force_z, dtype=np.float64) > CONTACT_FRACTION * mass * g


def foot_polygons(foot_pos: npt.ArrayLike, foot_quat: npt.ArrayLike) -> Array:
    """(2, 4, 3) sole polygons (CCW, world) of the (left, right) feet from their ankle-roll poses."""
    pos = np.asarray(foot_pos, dtype=np.float64)
    quat = np.asarray(foot_quat, dtype=np.float64)
    return np.stack([feet.support_polygon_world(pos[i], quat_wxyz_to_matrix(quat[i])) for i in range(2)])


def support_polygon(polygons: Array, in_contact: npt.ArrayLike) -> Array:
    """The base of support: the convex hull (CCW, xy) of the sole polygons of the feet in contact.

    Args:
        polygons: (2, 4, 3) from `foot_polygons`.
        in_contact: (2,) contact mask.

    Returns:
        (n, 2) hull vertices; (0, 2) when no foot is in contact.
    """
    mask = np.asarray(in_contact, dtype=bool)
    if not mask.any():
        return np.zeros((0, 2))
    return feet.convex_hull_xy(polygons[mask].reshape(-1, 3))


def command_mode(cmd: LowCmd) -> str:
    """What a LowCmd asks of the motors: ``disabled`` (no motor enabled), ``damping`` (kp = 0 on every
    enabled motor, the drivers' safe state) or ``position`` (PD towards q)."""
    enabled = np.asarray(cmd.mode[: g1.NUM_DOF]) == 1
    if not enabled.any():
        return "disabled"
    if not np.any(np.asarray(cmd.kp[: g1.NUM_DOF])[enabled] > 0.0):
        return "damping"
    return "position"


def _closed(xy: Array, z: float = _ON_FLOOR) -> Array:
    """A closed 3-D line strip on the plane ``z`` through the 2-D vertices ``xy``."""
    pts = np.empty((len(xy) + 1, 3))
    pts[:-1, :2] = xy
    pts[-1, :2] = xy[0]
    pts[:, 2] = z
    return pts


# --------------------------------------------------------------------------------------------------
# Static geometry
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BodyMesh:
    """The visual mesh of one body, in the body frame."""

    body: str
    """MuJoCo body name."""
    body_id: int
    """MuJoCo body id."""
    vertices: npt.NDArray[np.float32]
    """(n, 3) vertex positions in the body frame (each geom's local pose applied)."""
    triangles: npt.NDArray[np.uint32]
    """(m, 3) vertex indices."""
    normals: npt.NDArray[np.float32]
    """(n, 3) unit vertex normals (area-weighted face normals)."""
    colors: npt.NDArray[np.uint8]
    """(n, 4) RGBA per vertex (from the geoms' rgba / material)."""


def _vertex_normals(v: Array, f: npt.NDArray[np.int64]) -> Array:
    """Area-weighted vertex normals of a triangle mesh."""
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for axis in range(3):
        w = np.repeat(face_n[:, axis], 3)
        n[:, axis] = np.bincount(f.reshape(-1), weights=w, minlength=len(v))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def body_meshes(model: mujoco.MjModel, group: int = 1) -> list[BodyMesh]:
    """The visual meshes (mesh geoms of ``group``) of every body, merged per body, in the body frame.

    MuJoCo stores each mesh in its own frame and puts the geom at ``geom_pos``/``geom_quat`` in its body,
    so a vertex in the body frame is ``geom_pos + R(geom_quat) v``.
    """
    per_body: dict[int, list[tuple[Array, npt.NDArray[np.int64], npt.NDArray[np.uint8]]]] = {}
    for gid in range(model.ngeom):
        if model.geom_group[gid] != group or model.geom_type[gid] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        mid = int(model.geom_dataid[gid])
        if mid < 0:
            continue
        v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        f0, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        verts = np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=np.float64)
        faces = np.asarray(model.mesh_face[f0 : f0 + nf], dtype=np.int64)
        R = quat_wxyz_to_matrix(model.geom_quat[gid])
        verts = model.geom_pos[gid] + verts @ R.T
        matid = int(model.geom_matid[gid])
        rgba = model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[gid]
        color = np.clip(np.round(np.asarray(rgba) * 255.0), 0, 255).astype(np.uint8)
        per_body.setdefault(int(model.geom_bodyid[gid]), []).append((verts, faces, color))

    out: list[BodyMesh] = []
    for bid in sorted(per_body):
        parts = per_body[bid]
        offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
        verts = np.concatenate([p[0] for p in parts])
        faces = np.concatenate([p[1] + off for p, off in zip(parts, offsets)])
        colors = np.concatenate([np.tile(p[2], (len(p[0]), 1)) for p in parts])
        out.append(BodyMesh(
            body=mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, bid),
            body_id=bid,
            vertices=verts.astype(np.float32),
            triangles=faces.astype(np.uint32),
            normals=_vertex_normals(verts, faces).astype(np.float32),
            colors=colors,
        ))
    return out
