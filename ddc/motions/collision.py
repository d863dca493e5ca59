"""Self-collision and floor clearance of a G1 configuration, on the URDF's real collision geometry.

Why pinocchio + coal and not MuJoCo's ``mj_collision``: MuJoCo collides the *convex hulls* of the
meshes. The pelvis contour mesh is strongly concave — it wraps around the hip joints — so its hull
swallows the hip-roll links and reports contact in ordinary squats (measured here: 1–2 cm "penetration"
at a 0.45 m single-leg squat where the real meshes are centimetres apart). coal tests the actual
triangle meshes (BVH of OBB/RSS), which is the physical question a reference motion must answer.

What is checked:

- every pair of collision geometries on *different* joints, except parent–child joint pairs (their
  meshes meet at the joint by design; the same rule MuJoCo applies) — 600-odd pairs;
- the URDF gives each foot only four 5 mm contact spheres. For self-collision we add the foot's visual
  mesh as a collision body, so a swing foot that brushes the other shank is caught.

Floor clearance uses each mesh's extreme vertices along 600 directions (see `_hull_points`), the
spheres and the shoulder cylinders analytically. The feet's visual meshes are not used for
the floor: flat on the floor they dip 0.4 mm below the contact spheres, which are the contact model.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import coal
import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ddc.robot import assets, g1, kinematics

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class _GeomInfo:
    kind: str
    """'hull' (vertices in the geometry frame), 'sphere', 'cylinder'."""
    points: Array
    radius: float
    half_length: float
    body: str
    floor: bool
    """Counts for floor clearance."""


class BodyGeometry:
    """Collision geometry of the G1 for one process (build once with `body_geometry`)."""

    def __init__(self, security_margin: float = 0.0) -> None:
        model = kinematics.pin_model()
        share = assets.description_dir().parents[2]
        collision = pin.buildGeomFromUrdf(
            model, str(assets.urdf_path()), pin.GeometryType.COLLISION, package_dirs=[str(share)]
        )
        visual = pin.buildGeomFromUrdf(
            model, str(assets.urdf_path()), pin.GeometryType.VISUAL, package_dirs=[str(share)]
        )
        foot_meshes = [go for go in visual.geometryObjects if model.frames[go.parentFrame].name in g1.FOOT_BODIES]
        gm = pin.GeometryModel()
        for go in collision.geometryObjects:
            gm.addGeometryObject(go)
        n_collision = gm.ngeoms
        for go in foot_meshes:
            foot = go.copy()
            foot.name = model.frames[go.parentFrame].name + "_foot_mesh"
            gm.addGeometryObject(foot)

        infos: list[_GeomInfo] = []
        for i, go in enumerate(gm.geometryObjects):
            body = model.frames[go.parentFrame].name
            geom = go.geometry
            floor = i < n_collision
            if isinstance(geom, coal.Sphere):
                infos.append(_GeomInfo("sphere", np.zeros((0, 3)), float(geom.radius), 0.0, body, floor))
            elif isinstance(geom, coal.Cylinder):
                infos.append(
                    _GeomInfo("cylinder", np.zeros((0, 3)), float(geom.radius), float(geom.halfLength), body, floor)
                )
            elif isinstance(geom, coal.BVHModelBase):
                verts = np.asarray(geom.vertices(), dtype=np.float64)
                infos.append(_GeomInfo("hull", _hull_points(verts), 0.0, 0.0, body, floor))
            else:  # pragma: no cover - the G1 URDF has no other shapes
                raise TypeError(f"unsupported collision shape {type(geom).__name__} on {body}")

        joint_of = [go.parentJoint for go in gm.geometryObjects]
        is_foot_mesh = [i >= n_collision for i in range(gm.ngeoms)]
        for a in range(gm.ngeoms):
            for b in range(a + 1, gm.ngeoms):
                ja, jb = joint_of[a], joint_of[b]
                if ja == jb or model.parents[ja] == jb or model.parents[jb] == ja:
                    continue
                # The foot mesh wraps the bottom of its own shank (knee link) by design.
                if is_foot_mesh[a] and model.parents[model.parents[ja]] == jb:
                    continue
                if is_foot_mesh[b] and model.parents[model.parents[jb]] == ja:
                    continue
                gm.addCollisionPair(pin.CollisionPair(a, b))
        self.model = model
        self.data = model.createData()
        self.geom_model = gm
        self.geom_data = pin.GeometryData(gm)
        for req in self.geom_data.collisionRequests:
            req.security_margin = security_margin
            req.enable_contact = False
        self.security_margin = security_margin
        self.infos = tuple(infos)
        self.pairs = tuple(
            (gm.geometryObjects[cp.first].name, gm.geometryObjects[cp.second].name) for cp in gm.collisionPairs
        )
        self.bodies = tuple(info.body for info in infos)
        joints = sorted({go.parentJoint for go in gm.geometryObjects})
        self._joints = tuple(int(j) for j in joints)
        self._joint_slot = np.array([joints.index(go.parentJoint) for go in gm.geometryObjects], dtype=np.int64)
        self._local_rot = np.stack([np.asarray(go.placement.rotation) for go in gm.geometryObjects])
        self._local_pos = np.stack([np.asarray(go.placement.translation) for go in gm.geometryObjects])
        # broadphase: a bounding sphere per geometry (centre in the geometry frame, radius)
        centres = np.zeros((len(infos), 3))
        radii = np.zeros(len(infos))
        for i, info in enumerate(infos):
            if info.kind == "hull":
                lo, hi = info.points.min(axis=0), info.points.max(axis=0)
                centres[i] = 0.5 * (lo + hi)
                radii[i] = float(np.linalg.norm(info.points - centres[i], axis=1).max())
            elif info.kind == "sphere":
                radii[i] = info.radius
            else:
                radii[i] = float(np.hypot(info.radius, info.half_length))
        self._centres, self._radii = centres, radii
        self._pair_a = np.array([cp.first for cp in gm.collisionPairs], dtype=np.int64)
        self._pair_b = np.array([cp.second for cp in gm.collisionPairs], dtype=np.int64)

    def update(self, q: Array) -> None:
        """Place every geometry for pinocchio configuration ``q``."""
        pin.updateGeometryPlacements(self.model, self.data, self.geom_model, self.geom_data, q)

    def placements(self) -> tuple[Array, Array]:
        """World rotations ([G, 3, 3]) and translations ([G, 3]) of the geometries (after `update`),
        from the placements of their ~30 parent joints and the fixed joint → geometry offsets."""
        jr = np.empty((len(self._joints), 3, 3))
        jp = np.empty((len(self._joints), 3))
        for slot, j in enumerate(self._joints):
            m = self.data.oMi[j]
            jr[slot] = m.rotation
            jp[slot] = m.translation
        rot = np.einsum("gij,gjk->gik", jr[self._joint_slot], self._local_rot)
        pos = np.einsum("gij,gj->gi", jr[self._joint_slot], self._local_pos) + jp[self._joint_slot]
        return rot, pos

    def placements_batch(self, q: Array) -> tuple[Array, Array]:
        """`placements` for a whole clip at once: world rotations ([T, G, 3, 3]) and translations ([T, G, 3])
        of the geometries of pinocchio configurations ``q`` [T, 36] (numpy forward kinematics,
        `batch_ik.joint_placements`; no `update` needed)."""
        from ddc.motions.batch_ik import joint_placements

        Rw, pw = joint_placements(q)
        jr = np.swapaxes(Rw[list(self._joints)], 0, 1)[:, self._joint_slot]  # [T, G, 3, 3]
        jp = np.swapaxes(pw[list(self._joints)], 0, 1)[:, self._joint_slot]
        rot = np.einsum("tgij,gjk->tgik", jr, self._local_rot)
        pos = np.einsum("tgij,gj->tgi", jr, self._local_pos) + jp
        return rot, pos

    def sweep(self, q: Array, *, first_only: bool = False) -> list[tuple[int, tuple[str, str]]]:
        """Self-collisions of a whole clip (pinocchio configurations ``q`` [T, 36]): (frame, first
        colliding pair) for every colliding frame, in frame order (with ``first_only``, the first such
        frame only). The same answer as `self_collisions` frame by frame: the bounding-sphere broadphase
        runs for all frames and pairs at once (with `BROADPHASE_SLACK`), and only the frames with a
        candidate pair are placed by pinocchio and sent to coal's exact mesh test."""
        rot, pos = self.placements_batch(q)
        centres = pos + np.einsum("tgij,gj->tgi", rot, self._centres)
        gap = np.linalg.norm(centres[:, self._pair_a] - centres[:, self._pair_b], axis=2)
        reach = self._radii[self._pair_a] + self._radii[self._pair_b] + self.security_margin + BROADPHASE_SLACK
        near = gap <= reach
        out: list[tuple[int, tuple[str, str]]] = []
        for k in np.flatnonzero(near.any(axis=1)):
            self.update(q[k])
            for pair in np.flatnonzero(near[k]):
                if pin.computeCollision(self.geom_model, self.geom_data, int(pair)):
                    out.append((int(k), self.pairs[pair]))
                    break
            if first_only and out:
                break
        return out

    def self_collisions(self, q: Array, *, first_only: bool = False) -> list[tuple[str, str]]:
        """Pairs of geometries in collision at ``q`` (empty when collision-free).

        Pairs whose bounding spheres are apart (more than the security margin) are skipped; the rest
        go to coal's exact mesh test.
        """
        self.update(q)
        rot, pos = self.placements()
        centres = pos + np.einsum("gij,gj->gi", rot, self._centres)
        gap = np.linalg.norm(centres[self._pair_a] - centres[self._pair_b], axis=1)
        near = np.flatnonzero(gap <= self._radii[self._pair_a] + self._radii[self._pair_b] + self.security_margin)
        hits = []
        for k in near:
            if pin.computeCollision(self.geom_model, self.geom_data, int(k)):
                hits.append(self.pairs[k])
                if first_only:
                    break
        return hits

    def lowest_points(self, q: Array | None = None) -> Array:
        """Lowest world height (m) of each geometry (NaN for those not used for the floor).

        With ``q`` None, uses the placements of the last `update` / `self_collisions` call.
        """
        if q is not None:
            self.update(q)
        rot, pos = self.placements()
        return self.lowest_from(rot[None], pos[None])[0]

    def lowest_from(self, rot: Array, pos: Array) -> Array:
        """`lowest_points` for stacked placements ([T, G, 3, 3], [T, G, 3]) → [T, G]."""
        T = rot.shape[0]
        out = np.full((T, len(self.infos)), np.nan)
        row3 = rot[:, :, 2, :]  # third row of each rotation: world z of the geometry-frame axes
        for i, info in enumerate(self.infos):
            if not info.floor:
                continue
            if info.kind == "hull":
                out[:, i] = pos[:, i, 2] + (row3[:, i] @ info.points.T).min(axis=1)
            elif info.kind == "sphere":
                out[:, i] = pos[:, i, 2] - info.radius
            else:  # cylinder along its local z
                az = np.abs(row3[:, i, 2])
                out[:, i] = pos[:, i, 2] - az * info.half_length - info.radius * np.sqrt(np.maximum(0.0, 1.0 - az**2))
        return out


def _hull_points(vertices: Array) -> Array:
    """The mesh's support points for floor clearance: for each of `EXTREME_DIRECTIONS` directions on a
    Fibonacci sphere, the vertex furthest along it.

    The lowest point of a mesh in any orientation is a convex-hull vertex (coal's qhull) extreme along
    the (rotated) down direction; with 600 directions the angular gap is ≤ 0.08 rad, so a reduced set underestimates no
    height by more than ``r (1 − cos 0.08)`` ≈ 0.6 mm for the largest (r ≈ 0.2 m) links — and keeps a few
    hundred points per link instead of thousands (the floor check is then cheap enough for every frame).
    """
    n = EXTREME_DIRECTIONS
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + 5**0.5) * i
    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    vec = coal.StdVec_Vec3s()
    for v in vertices:
        vec.append(v)
    hull = np.asarray(coal.Convex.convexHull(vec, False, "").points(), dtype=np.float64)
    keep = np.unique(np.argmax(hull @ dirs.T, axis=0))
    return hull[keep].copy()


EXTREME_DIRECTIONS = 600
BROADPHASE_SLACK = 1e-9
"""Extra reach (m) of `BodyGeometry.sweep`'s bounding-sphere test: its numpy placements may differ from
pinocchio's in the last bits, and a pair must never be skipped that the per-frame test would check."""


@functools.cache
def body_geometry(security_margin: float = 0.0) -> BodyGeometry:
    """The process's collision geometry (built on first use, ~0.3 s)."""
    return BodyGeometry(security_margin)
