"""The pinocchio model of the same URDF the MuJoCo plant is built from, and the conversions between the
two engines' state conventions.

Conventions (checked by tests/robot):

- MuJoCo ``qpos`` = [base position (world), base quaternion **w x y z**, 29 joints];
  ``qvel`` = [base linear velocity (**world** frame), base angular velocity (**body** frame), 29 joints].
- pinocchio ``q`` = [base position, base quaternion **x y z w**, 29 joints];
  ``v`` = [base linear velocity (**body** frame), base angular velocity (body frame), 29 joints].
- Both order the joints as `g1.JOINT_NAMES` (the Unitree motor index).
"""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ddc.robot import assets, feet, g1
from ddc.robot.rotations import quat_wxyz_to_matrix


@functools.cache
def pin_model() -> pin.Model:
    """The free-flyer pinocchio model of the G1 URDF (nq 36, nv 35). Cached; do not mutate."""
    model = pin.buildModelFromUrdf(str(assets.urdf_path()), pin.JointModelFreeFlyer())
    names = tuple(model.names)[2:]
    if names != g1.JOINT_NAMES:
        raise RuntimeError(f"pinocchio joint order {names} differs from the Unitree motor order")
    return model


SOLE_FRAMES = ("left_sole_center", "right_sole_center")
"""Names of the operational frames `add_sole_frames` adds at the sole centres (left, right)."""


def add_sole_frames(model: pin.Model) -> tuple[int, int]:
    """Add an operational frame at each sole centre (`feet.SOLE_CENTER_FOOT` in the ankle-roll link) to
    ``model`` (a copy of `pin_model`, changed in place); their frame ids (left, right)."""
    sole = pin.SE3(np.eye(3), np.array(feet.SOLE_CENTER_FOOT, dtype=np.float64))
    ids = []
    for body, name in zip(g1.FOOT_BODIES, SOLE_FRAMES):
        parent = model.getFrameId(body, pin.FrameType.BODY)
        frame = model.frames[parent]
        ids.append(int(model.addFrame(pin.Frame(name, frame.parentJoint, parent, frame.placement * sole,
                                                pin.FrameType.OP_FRAME))))
    return ids[0], ids[1]


@functools.cache
def link_frames() -> tuple[str, ...]:
    """Names of the URDF links (pinocchio BODY frames), in pinocchio frame order."""
    model = pin_model()
    return tuple(f.name for f in model.frames if f.type == pin.FrameType.BODY)


@functools.cache
def link_masses() -> npt.NDArray[np.float64]:
    """URDF mass of each link in `link_frames` (kg); massless links (sensor frames) are 0."""
    from xml.etree import ElementTree

    root = ElementTree.fromstring(assets.urdf_text())
    masses: dict[str, float] = {}
    for link in root.iter("link"):
        node = link.find("inertial/mass")
        masses[link.attrib["name"]] = float(node.attrib["value"]) if node is not None else 0.0
    out = np.array([masses[n] for n in link_frames()])
    out.flags.writeable = False
    return out


def total_mass() -> float:
    """Whole-body mass (kg)."""
    return float(link_masses().sum())


def mj_to_pin_q(qpos: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """MuJoCo qpos (wxyz) → pinocchio q (xyzw)."""
    qpos = np.asarray(qpos, dtype=np.float64)
    q = qpos.copy()
    q[..., 3:6] = qpos[..., 4:7]
    q[..., 6] = qpos[..., 3]
    return q


def pin_to_mj_q(q: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """pinocchio q (xyzw) → MuJoCo qpos (wxyz)."""
    q = np.asarray(q, dtype=np.float64)
    qpos = q.copy()
    qpos[..., 3] = q[..., 6]
    qpos[..., 4:7] = q[..., 3:6]
    return qpos


def mj_to_pin_v(qpos: npt.ArrayLike, qvel: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """MuJoCo qvel (base linear velocity in world) → pinocchio v (base linear velocity in body)."""
    qvel = np.asarray(qvel, dtype=np.float64)
    R = quat_wxyz_to_matrix(np.asarray(qpos)[3:7], normalize=False)
    v = qvel.copy()
    v[0:3] = R.T @ qvel[0:3]
    return v


def pin_to_mj_v(q: npt.ArrayLike, v: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """pinocchio v → MuJoCo qvel."""
    v = np.asarray(v, dtype=np.float64)
    qpos = pin_to_mj_q(q)
    R = quat_wxyz_to_matrix(qpos[3:7], normalize=False)
    qvel = v.copy()
    qvel[0:3] = R @ v[0:3]
    return qvel


def random_configuration(rng: np.random.Generator, *, base_height: float = 0.8) -> npt.NDArray[np.float64]:
    """A random pinocchio q within joint limits, random base orientation, base at ``base_height``."""
    model = pin_model()
    lo = model.lowerPositionLimit[7:]
    hi = model.upperPositionLimit[7:]
    q = np.zeros(model.nq)
    q[0:2] = rng.uniform(-0.5, 0.5, 2)
    q[2] = base_height
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(lo, hi)
    return q


@functools.cache
def joint_limits() -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Position limits (lower, upper) of the 29 joints, read from the URDF (rad)."""
    model = pin_model()
    lo, hi = model.lowerPositionLimit[7:].copy(), model.upperPositionLimit[7:].copy()
    lo.flags.writeable = hi.flags.writeable = False
    return lo, hi
