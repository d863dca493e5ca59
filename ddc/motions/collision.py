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

Floor clearance uses the convex hull vertices of each mesh (the lowest point of a mesh is a hull
vertex), the spheres and the shoulder cylinders analytically. The feet's visual meshes are not used for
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
        self.infos = tuple(infos)
        self.pairs = tuple(
            (gm.geometryObjects[cp.first].name, gm.geometryObjects[cp.second].name) for cp in gm.collisionPairs
        )
        self.bodies = tuple(info.body for info in infos)

    def update(self, q: Array) -> None:
        """Place every geometry for pinocchio configuration ``q``."""
        pin.updateGeometryPlacements(self.model, self.data, self.geom_model, self.geom_data, q)

    def self_collisions(self, q: Array) -> list[tuple[str, str]]:
        """Pairs of geometries in collision at ``q`` (empty when collision-free)."""
        self.update(q)
        pin.computeCollisions(self.geom_model, self.geom_data, False)
        hits = []
        for k, res in enumerate(self.geom_data.collisionResults):
            if res.isCollision():
                hits.append(self.pairs[k])
        return hits

    def lowest_points(self, q: Array | None = None) -> Array:
        """Lowest world height (m) of each geometry (NaN for those not used for the floor).

        With ``q`` None, uses the placements of the last `update` / `self_collisions` call.
        """
        if q is not None:
            self.update(q)
        out = np.full(len(self.infos), np.nan)
        for i, info in enumerate(self.infos):
            if not info.floor:
                continue
            placement = self.geom_data.oMg[i]
            z0 = placement.translation[2]
            r3 = placement.rotation[2]
            if info.kind == "hull":
                out[i] = z0 + float((info.points @ r3).min())
            elif info.kind == "sphere":
                out[i] = z0 - info.radius
            else:  # cylinder along its local z
                az = abs(float(r3[2]))
                out[i] = z0 - az * info.half_length - info.radius * float(np.sqrt(max(0.0, 1.0 - az * az)))
        return out


def _hull_points(vertices: Array) -> Array:
    """Vertices of the convex hull of a mesh (coal's qhull)."""
    vec = coal.StdVec_Vec3s()
    for v in vertices:
        vec.append(v)
    hull = coal.Convex.convexHull(vec, False, "")
    return np.asarray(hull.points(), dtype=np.float64).copy()


@functools.cache
def body_geometry(security_margin: float = 0.0) -> BodyGeometry:
    """The process's collision geometry (built on first use, ~0.3 s)."""
    return BodyGeometry(security_margin)
