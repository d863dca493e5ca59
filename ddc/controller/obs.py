"""The observation builder: actor 463 / critic 593 (docs/robot.md §7, paper Appendix "Observation Design").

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
_FUTURE = np.array(FUTURE_OFFSETS, dtype=np.int64)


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
ACTOR_DIM = ACTOR_LAYOUT.dim
CRITIC_DIM = CRITIC_LAYOUT.dim

OBS_VARIANTS: dict[str, tuple[tuple[str, slice], ...]] = {
    "full": (),
    "no_future": (("future_command", slice(None)), ("future_support", slice(None))),
    "static_com": (("dyn_com", slice(2, 4)),),
    "no_com": (("dyn_com", slice(None)),),
}
"""Actor-observation variants of the paper's ablations: which (term, part of the term) are zeroed. The
layout (and so the ONNX contract) stays the same; ``static_com`` keeps the CoM offset rᴮ and drops its
velocity ṙᴮ, ``no_com`` drops the whole dynamic-CoM block, ``no_future`` the future window."""


def actor_mask(variant: str = "full") -> npt.NDArray[np.float32]:
    """(463,) 1 where the variant keeps an actor-observation dimension, 0 where it zeroes it.

    Train and deploy apply the same mask (``obs * mask``): the trainer's environment after its noise, the
    exporter in front of the graph's normalizer, so the controller needs nothing new.
    """
    if variant not in OBS_VARIANTS:
        raise ValueError(f"unknown observation variant {variant!r}; variants are {sorted(OBS_VARIANTS)}")
    mask = np.ones(ACTOR_LAYOUT.dim, np.float32)
    slices = ACTOR_LAYOUT.slices()
    for term, part in OBS_VARIANTS[variant]:
        whole = slices[term]
        mask[whole][part] = 0.0
    return mask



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


def privileged_obs(
    *,
    base_pos: npt.ArrayLike,
    base_quat: npt.ArrayLike,
    base_lin_vel: npt.ArrayLike,
    com_pos: npt.ArrayLike,
    com_vel: npt.ArrayLike,
    body_pos: npt.ArrayLike,
    body_quat: npt.ArrayLike | None,
    support_center: npt.ArrayLike,
    ref_root_pos: npt.ArrayLike,
    base_rot: npt.ArrayLike | None = None,
    body_rot: npt.ArrayLike | None = None,
) -> npt.NDArray[np.float64]:
    """(K, 134) the critic's privileged terms for K envs at once, in `CRITIC_LAYOUT` order after the shared
    terms: support-relative capture point (heading-frame xy), base linear velocity, body positions and 6-d
    orientations, reference root position — all in the base frame.

    Arguments are batched `Privileged` fields (world frame) plus ``ref_root_pos`` (K, 3), the reference root
    position in the world (`ObservationBuilder.ref_root_position`). A simulator that has the rotation matrices
    of the quaternions at hand passes them as ``base_rot`` (K, 3, 3) / ``body_rot`` (K, 14, 3, 3) instead of
    having them converted.
    """
    pb = np.asarray(base_pos, dtype=np.float64)
    R = quat_wxyz_to_matrix(base_quat) if base_rot is None else np.asarray(base_rot, dtype=np.float64)
    Rt = R.swapaxes(-1, -2)
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    com = np.asarray(com_pos, dtype=np.float64)
    sc = np.asarray(support_center, dtype=np.float64)
    omega0 = np.sqrt(g1.GRAVITY / np.maximum(com[:, 2] - sc[:, 2], 0.05))
    d = com + np.asarray(com_vel, dtype=np.float64) / omega0[:, None] - sc
    xcom_rel = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=-1)  # R_yawᵀ d, xy
    lin = np.einsum("kij,kj->ki", Rt, np.asarray(base_lin_vel, dtype=np.float64))
    bpos = (np.asarray(body_pos, dtype=np.float64) - pb[:, None]) @ R  # Rᵀ (p − p_base) per body
    if body_rot is None:
        if body_quat is None:
            raise ValueError("privileged_obs needs body_quat or body_rot")
        body_rot = quat_wxyz_to_matrix(body_quat)
    brot = Rt[:, None] @ np.asarray(body_rot, dtype=np.float64)
    ref = np.einsum("kij,kj->ki", Rt, np.asarray(ref_root_pos, dtype=np.float64) - pb)
    k = pb.shape[0]
    return np.concatenate([xcom_rel, lin, bpos.reshape(k, -1), rotation_6d(brot).reshape(k, -1), ref], axis=1)


PRIVILEGED_DIM = CRITIC_LAYOUT.dim - (ACTOR_LAYOUT.dim - 4)
"""Dims of the critic's privileged block (after the 459 shared terms)."""


@dataclass(eq=False)
class _ReferenceTables:
    """Per-frame tables of one reference under one yaw anchor (built once per episode)."""

    reference: Reference
    yaw_offset: float
    rotation: npt.NDArray[np.float64]
    """(T, 3, 3) ``rot_z(yaw_offset) R_ref``: the reference root orientation re-anchored to the robot."""
    command: npt.NDArray[np.float64]
    """(T, 58) reference joint positions relative to the default pose, then joint velocities."""
    root_pos: npt.NDArray[np.float64]
    """(T, 3) ``rot_z(yaw_offset)`` applied to the reference root position."""
    ahead: npt.NDArray[np.float64]
    """(T, 302) per frame f ≥ 0: the support phase at f, then the future window's commands and support
    phases (the terms after ``ref_orientation``, which depend on the frame alone)."""

    @classmethod
    def of(cls, reference: Reference, yaw_offset: float) -> _ReferenceTables:
        Rz = rot_z(yaw_offset)
        rotation = np.einsum("ij,tjk->tik", Rz, quat_wxyz_to_matrix(reference.root_quat))
        command = np.concatenate([reference.joint_pos - g1.DEFAULT_POSE, reference.joint_vel], axis=1)
        T = reference.num_frames
        future = np.minimum(np.arange(T)[:, None] + _FUTURE, T - 1)  # (T, 5)
        ahead = np.concatenate([reference.support, command[future].reshape(T, -1),
                                reference.support[future].reshape(T, -1)], axis=1)
        return cls(reference=reference, yaw_offset=yaw_offset, rotation=rotation, command=command,
                   root_pos=reference.root_pos @ Rz.T, ahead=ahead)


@dataclass
class ObservationBuilder:
    """Builds actor (and critic) observations for one env, frame by frame.

    Holds the only state an observation needs across ticks: the previous action and the yaw anchor of
    the reference (plus per-frame tables of the reference, rebuilt whenever the reference or the anchor
    changes). `reset` at each episode start.
    """

    reference: Reference
    dyncom: object = field(default=None)
    """A `DynamicCom` (created on first use)."""
    prev_action: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(g1.NUM_DOF))
    yaw_offset: float = 0.0
    """Robot heading minus reference heading at the episode start (rad)."""
    _tables: _ReferenceTables | None = field(default=None, init=False, repr=False)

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

    def _ref_tables(self) -> _ReferenceTables:
        t = self._tables
        if t is None or t.reference is not self.reference or t.yaw_offset != self.yaw_offset:
            t = self._tables = _ReferenceTables.of(self.reference, self.yaw_offset)
        return t

    def ref_root_position(self, frame: int) -> npt.NDArray[np.float64]:
        """(3,) the reference root position at ``frame`` (clamped), re-anchored by the yaw offset."""
        return self._ref_tables().root_pos[self.reference.clamp(frame)]

    def _fill_shared(self, out: npt.NDArray[np.float64], proprio: Proprio, frame: int) -> None:
        """Write the 459 shared terms (`_SHARED` order) into ``out``."""
        ref, tables = self.reference, self._ref_tables()
        f = ref.clamp(frame)
        R = quat_wxyz_to_matrix(proprio.quat)
        n = g1.NUM_DOF
        out[0:3] = proprio.gyro
        out[3:3 + n] = proprio.q - g1.DEFAULT_POSE
        out[3 + n:3 + 2 * n] = proprio.dq
        out[3 + 2 * n:3 + 3 * n] = self.prev_action
        i = 3 + 3 * n
        out[i:i + 3] = -R[2, :]  # projected gravity Rᵀ (0, 0, −1)
        i += 3
        out[i:i + 2 * n] = tables.command[f]
        i += 2 * n
        out[i:i + 6] = (R.T @ tables.rotation[f])[:, :2].T.reshape(6)  # rotation_6d
        i += 6
        if frame >= 0:
            out[i:] = tables.ahead[f]  # frames past the end hold the last frame: its row is the clamped one's
            return
        future = np.clip(frame + _FUTURE, 0, ref.num_frames - 1)
        out[i:i + 2] = ref.support[f]
        i += 2
        out[i:i + NUM_FUTURE * 2 * n] = tables.command[future].reshape(-1)
        i += NUM_FUTURE * 2 * n
        out[i:i + 2 * NUM_FUTURE] = ref.support[future].reshape(-1)

    def actor(self, proprio: Proprio, frame: int) -> npt.NDArray[np.float32]:
        """The 463-d actor observation at reference ``frame``."""
        out = np.empty(ACTOR_DIM)
        dyn = self.dyncom.compute(proprio.q, proprio.dq, proprio.gyro, proprio.quat)  # type: ignore[attr-defined]
        out[0:4] = dyn.obs
        self._fill_shared(out[4:], proprio, frame)
        return out.astype(np.float32)

    def critic(self, proprio: Proprio, frame: int, priv: Privileged) -> npt.NDArray[np.float32]:
        """The 593-d critic observation at reference ``frame`` (needs the sim's privileged state)."""
        out = np.empty(CRITIC_DIM)
        shared = ACTOR_DIM - 4
        self._fill_shared(out[:shared], proprio, frame)
        out[shared:] = privileged_obs(
            base_pos=priv.base_pos[None], base_quat=priv.base_quat[None], base_lin_vel=priv.base_lin_vel[None],
            com_pos=priv.com_pos[None], com_vel=priv.com_vel[None], body_pos=priv.body_pos[None],
            body_quat=priv.body_quat[None], support_center=priv.support_center[None],
            ref_root_pos=self.ref_root_position(frame)[None])[0]
        return out.astype(np.float32)


def critic_from_actor(actor_obs: npt.ArrayLike, privileged: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """(K, 593) critic observations from clean actor observations (K, 463) — whose last 459 dims are the
    shared terms — and `privileged_obs` (K, 134): what `ObservationBuilder.critic` builds, for a batch."""
    a = np.asarray(actor_obs, dtype=np.float32)
    return np.concatenate([a[:, 4:], np.asarray(privileged, dtype=np.float64).astype(np.float32)], axis=1)
