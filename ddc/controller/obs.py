"""The observation builder: actor 463 / critic 593 (DESIGN §4, paper Appendix "Observation Design").

The layout is a named, versioned spec — term → slice — that export writes into the ONNX metadata and the
controller checks on load. The trainer, the scorer and the controller all build observations with this
one module, so train-time and deploy-time observations cannot drift apart.

Conventions:

- joint positions are relative to the default pose (``q − g1.DEFAULT_POSE``); the reference joint
  positions likewise; velocities are absolute (rad/s); Unitree joint order.
- base angular velocity is the gyro (pelvis frame); projected gravity is ``Rᵀ (0, 0, −1)``, R from the
  IMU quaternion.
- the motion reference orientation is the 6-d rotation (first two columns, column-major) of
  ``R_baseᵀ R_ref`` — the reference root orientation seen from the robot's base — with the reference's
  yaw re-anchored to the robot's heading at the start of the episode (``yaw_offset``), so an IMU whose
  yaw drifts or starts at any heading sees the same observation as in training.
- the future window samples `reference.FUTURE_OFFSETS` ticks ahead; each future step contributes its
  command (29 positions + 29 velocities) to ``future_command`` and its support phase to
  ``future_support``.
- the critic's privileged terms (base-frame): support-relative capture point (xCoM − support centre,
  heading-frame xy, true CoM), base linear velocity, 14 body positions relative to the base and their
  6-d orientations, and the reference root position relative to the base.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from ddc.motions.reference import FUTURE_OFFSETS, Reference
from ddc.robot import g1
from ddc.robot.rotations import quat_wxyz_to_matrix

NUM_FUTURE = len(FUTURE_OFFSETS)


@dataclass(frozen=True)
class ObsLayout:
    """A named, versioned observation layout: an ordered list of (term, size)."""

    name: str
    version: int
    terms: tuple[tuple[str, int], ...]

    @property
    def dim(self) -> int:
        return sum(n for _, n in self.terms)

    def slices(self) -> dict[str, slice]:
        out: dict[str, slice] = {}
        start = 0
        for term, n in self.terms:
            out[term] = slice(start, start + n)
            start += n
        return out

    def to_json(self) -> str:
        return json.dumps({"name": self.name, "version": self.version, "terms": [list(t) for t in self.terms]})

    @classmethod
    def from_json(cls, text: str) -> ObsLayout:
        data = json.loads(text)
        return cls(name=data["name"], version=int(data["version"]),
                   terms=tuple((str(t), int(n)) for t, n in data["terms"]))


_SHARED: tuple[tuple[str, int], ...] = (
    ("base_ang_vel", 3),
    ("joint_pos", g1.NUM_DOF),
    ("joint_vel", g1.NUM_DOF),
    ("prev_action", g1.NUM_DOF),
    ("projected_gravity", 3),
    ("ref_joint_pos", g1.NUM_DOF),
    ("ref_joint_vel", g1.NUM_DOF),
    ("ref_orientation", 6),
    ("ref_support", 2),
    ("future_command", NUM_FUTURE * 2 * g1.NUM_DOF),
    ("future_support", NUM_FUTURE * 2),
)

ACTOR_LAYOUT = ObsLayout(name="ddc-actor", version=1, terms=(("dyn_com", 4), *_SHARED))
"""Actor: o_bal (4) + o_prop (93) + o_cmd (66) + o_fut (300) = 463."""
CRITIC_LAYOUT = ObsLayout(
    name="ddc-critic",
    version=1,
    terms=(
        *_SHARED,
        ("xcom_rel_support", 2),
        ("base_lin_vel", 3),
        ("body_pos", 3 * len(g1.CRITIC_BODIES)),
        ("body_ori", 6 * len(g1.CRITIC_BODIES)),
        ("ref_root_pos", 3),
    ),
)
"""Critic: the 459 shared terms + privileged state (134) = 593."""
assert ACTOR_LAYOUT.dim == 463 and CRITIC_LAYOUT.dim == 593


def yaw_of(R: npt.NDArray[np.float64]) -> float:
    """Heading (yaw) of a rotation matrix: the angle of its x axis projected on the floor."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def rot_z(angle: float) -> npt.NDArray[np.float64]:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_6d(R: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The continuous 6-d representation: first two columns of R, column-major."""
    return np.asarray(R, dtype=np.float64)[..., :, :2].swapaxes(-1, -2).reshape(*R.shape[:-2], 6)


def projected_gravity(R: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Gravity direction in the base frame, ``Rᵀ (0, 0, −1)``."""
    return -R[2, :].copy()


@dataclass(frozen=True)
class Proprio:
    """What the robot's encoders and IMU give (one `LowState`), in float64."""

    q: npt.NDArray[np.float64]
    """(29,) joint positions (rad)."""
    dq: npt.NDArray[np.float64]
    """(29,) joint velocities (rad/s)."""
    gyro: npt.NDArray[np.float64]
    """(3,) base angular velocity, pelvis frame (rad/s)."""
    quat: npt.NDArray[np.float64]
    """(4,) pelvis IMU orientation, w x y z."""


@dataclass(frozen=True)
class Privileged:
    """Sim-only state for the critic, read from `SimTruth`."""

    base_pos: npt.NDArray[np.float64]
    base_quat: npt.NDArray[np.float64]
    base_lin_vel: npt.NDArray[np.float64]
    """(3,) world frame."""
    com_pos: npt.NDArray[np.float64]
    com_vel: npt.NDArray[np.float64]
    body_pos: npt.NDArray[np.float64]
    """(14, 3) world positions of `g1.CRITIC_BODIES`."""
    body_quat: npt.NDArray[np.float64]
    """(14, 4) world orientations, w x y z."""
    support_center: npt.NDArray[np.float64]
    """(3,) world support centre (contact-weighted sole centres)."""


@dataclass
class ObservationBuilder:
    """Builds actor (and critic) observations for one env, frame by frame.

    Holds the only state an observation needs across ticks: the previous action and the yaw anchor of
    the reference. `reset` at each episode start.
    """

    reference: Reference
    dyncom: object = field(default=None)
    """A `DynamicCom` (created on first use)."""
    prev_action: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(g1.NUM_DOF))
    yaw_offset: float = 0.0
    """Robot heading minus reference heading at the episode start (rad)."""

    def __post_init__(self) -> None:
        if self.dyncom is None:
            from ddc.controller.dyncom import DynamicCom

            self.dyncom = DynamicCom()

    def reset(self, reference: Reference | None, proprio: Proprio, frame: int = 0) -> None:
        """Start an episode: clear the previous action and anchor the reference heading to the robot's."""
        if reference is not None:
            self.reference = reference
        self.prev_action = np.zeros(g1.NUM_DOF)
        robot_yaw = yaw_of(quat_wxyz_to_matrix(proprio.quat))
        ref_yaw = yaw_of(quat_wxyz_to_matrix(self.reference.root_quat[self.reference.clamp(frame)]))
        self.yaw_offset = robot_yaw - ref_yaw

    def record_action(self, action: npt.ArrayLike) -> None:
        self.prev_action = np.asarray(action, dtype=np.float64).copy()

    def _shared(self, proprio: Proprio, frame: int, R: npt.NDArray[np.float64]) -> list[npt.NDArray[np.float64]]:
        ref = self.reference
        f = ref.clamp(frame)
        R_ref = rot_z(self.yaw_offset) @ quat_wxyz_to_matrix(ref.root_quat[f])
        future = [ref.clamp(frame + k) for k in FUTURE_OFFSETS]
        fut_cmd = np.concatenate(
            [np.concatenate([ref.joint_pos[k] - g1.DEFAULT_POSE, ref.joint_vel[k]]) for k in future]
        )
        return [
            proprio.gyro,
            proprio.q - g1.DEFAULT_POSE,
            proprio.dq,
            self.prev_action,
            projected_gravity(R),
            ref.joint_pos[f] - g1.DEFAULT_POSE,
            ref.joint_vel[f],
            rotation_6d(R.T @ R_ref),
            ref.support[f],
            fut_cmd,
            ref.support[future].reshape(-1),
        ]

    def actor(self, proprio: Proprio, frame: int) -> npt.NDArray[np.float32]:
        """The 463-d actor observation at reference ``frame``."""
        R = quat_wxyz_to_matrix(proprio.quat)
        dyn = self.dyncom.compute(proprio.q, proprio.dq, proprio.gyro, proprio.quat)  # type: ignore[attr-defined]
        parts = [np.asarray(dyn.obs, dtype=np.float64), *self._shared(proprio, frame, R)]
        out = np.concatenate(parts).astype(np.float32)
        assert out.shape == (ACTOR_LAYOUT.dim,)
        return out

    def critic(self, proprio: Proprio, frame: int, priv: Privileged) -> npt.NDArray[np.float32]:
        """The 593-d critic observation at reference ``frame`` (needs the sim's privileged state)."""
        R = quat_wxyz_to_matrix(priv.base_quat)
        Rh = rot_z(yaw_of(R))
        omega0 = np.sqrt(g1.GRAVITY / max(float(priv.com_pos[2] - priv.support_center[2]), 0.05))
        xcom = priv.com_pos + priv.com_vel / omega0
        xcom_rel = (Rh.T @ (xcom - priv.support_center))[:2]
        body_pos_b = (priv.body_pos - priv.base_pos) @ R
        body_R = np.stack([R.T @ quat_wxyz_to_matrix(qb) for qb in priv.body_quat])
        f = self.reference.clamp(frame)
        R_ref_world = rot_z(self.yaw_offset)
        ref_pos = R_ref_world @ self.reference.root_pos[f]
        ref_pos_b = R.T @ (ref_pos - priv.base_pos)
        parts = [
            *self._shared(proprio, frame, quat_wxyz_to_matrix(proprio.quat)),
            xcom_rel,
            R.T @ priv.base_lin_vel,
            body_pos_b.reshape(-1),
            rotation_6d(body_R).reshape(-1),
            ref_pos_b,
        ]
        out = np.concatenate(parts).astype(np.float32)
        assert out.shape == (CRITIC_LAYOUT.dim,)
        return out
