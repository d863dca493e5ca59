"""The robot-facing wire messages: ``LowCmd``, ``LowState`` (mirroring ``unitree_hg``), ``SimTruth``,
``Episode``, and the batched variants for K envs.

``LowCmd`` / ``LowState`` mirror ``unitree_hg.msg.dds_.LowCmd_`` / ``LowState_`` field for field
(docs/robot.md §4), but as *struct of arrays*: the 35 ``MotorCmd_`` / ``MotorState_`` entries become one
array per motor field, indexed by Unitree motor slot (0-28 used, in the joint order of ``ddc.robot``;
29-34 unused). That is what the sim and the controller compute with and it is much faster to build,
encode and CRC than 35 small objects. ``ddc.schemas.crc`` packs them back into the C-struct image the
G1 checks.

Checks: constructing a message checks structure (dtype, shape, ranges) and makes read-only copies of
writeable arrays; the codec additionally enforces value rules (finite floats, unit quaternions). See
``ddc.schemas.spec`` for the full contract and for ``make_unchecked`` (the hot-loop constructor).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from ddc.schemas.spec import (
    Message,
    MessageBatch,
    array_spec,
    bool_spec,
    float_spec,
    frozen_zeros,
    int_spec,
    register_message,
    str_spec,
)

__all__ = [
    "NQ",
    "NUM_CRITIC_BODIES",
    "NUM_DOF",
    "NUM_KEYPOINTS",
    "NUM_MOTORS",
    "NV",
    "OPERATOR_ACTIONS",
    "SCHEMA_VERSION",
    "ControlStatus",
    "Episode",
    "LowCmd",
    "LowCmdBatch",
    "LowState",
    "LowStateBatch",
    "Operator",
    "SimStatus",
    "SimTruth",
    "SimTruthBatch",
]

SCHEMA_VERSION = 1
"""Version of the wire envelope (header layout and array encoding); each message also has a VERSION."""
NUM_MOTORS = 35
"""Motor slots in ``LowCmd`` / ``LowState`` (unitree_hg)."""
NUM_DOF = 29
"""Actuated joints of the 29-DoF G1: motor slots 0-28; slots 29-34 are unused."""
NQ = 36
"""MuJoCo qpos size: base position xyz, base quaternion wxyz, 29 joints."""
NV = 35
"""MuJoCo qvel size: base linear velocity, base angular velocity, 29 joints."""
NUM_CRITIC_BODIES = 14
"""Rigid bodies in the critic observation (names and order defined in ``ddc.robot``)."""
NUM_KEYPOINTS = 12
"""Tracking keypoints of the benchmark (names and order defined in ``ddc.robot``)."""

_M = NUM_MOTORS


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class LowCmd(Message):
    """Joint command to the G1 (``unitree_hg`` ``LowCmd_``), motor fields as arrays over 35 slots.

    Per motor: ``tau = tau_ff + kp (q* - q) + kd (dq* - dq)`` with ``q* = q``, ``dq* = dq``,
    ``tau_ff = tau``; ``mode`` 1 enables the motor, 0 disables it.
    """

    NAME: ClassVar[str] = "ddc.LowCmd"
    VERSION: ClassVar[int] = 1

    mode_pr: int = field(default=0, metadata=int_spec("|u1"))
    """Ankle / waist joint convention: 0 = PR (serial pitch/roll), 1 = AB (parallel)."""
    mode_machine: int = field(metadata=int_spec("|u1"))
    """Robot type; copy it from LowState (5 for the 29-DoF G1). A wrong value is silently ignored."""
    mode: NDArray[np.uint8] = field(metadata=array_spec("|u1", (_M,)))
    """Per motor slot: 1 enable, 0 disable (MotorCmd_.mode)."""
    q: NDArray[np.float32] = field(metadata=array_spec("<f4", (_M,), finite=True))
    """Per motor slot: target position, rad."""
    dq: NDArray[np.float32] = field(metadata=array_spec("<f4", (_M,), finite=True))
    """Per motor slot: target velocity, rad/s."""
    tau: NDArray[np.float32] = field(metadata=array_spec("<f4", (_M,), finite=True))
    """Per motor slot: feedforward torque, N·m."""
    kp: NDArray[np.float32] = field(metadata=array_spec("<f4", (_M,), finite=True))
    """Per motor slot: position gain, N·m/rad."""
    kd: NDArray[np.float32] = field(metadata=array_spec("<f4", (_M,), finite=True))
    """Per motor slot: velocity gain, N·m·s/rad."""
    motor_reserve: NDArray[np.uint32] = field(
        default_factory=frozen_zeros("<u4", (_M,)), metadata=array_spec("<u4", (_M,))
    )
    """Per motor slot: MotorCmd_.reserve (unused, zero)."""
    reserve: NDArray[np.uint32] = field(
        default_factory=frozen_zeros("<u4", (4,)), metadata=array_spec("<u4", (4,))
    )
    """LowCmd_.reserve (unused, zero)."""
    crc: int = field(default=0, metadata=int_spec("<u4"))
    """CRC32 of the packed C-struct image (``ddc.schemas.crc.with_crc`` sets it)."""


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class LowState(Message):
    """Robot state from the G1 (``unitree_hg`` ``LowState_``), motor fields as arrays over 35 slots.

    The IMU is the pelvis IMU (the torso IMU travels separately on the real robot).
    """

    NAME: ClassVar[str] = "ddc.LowState"
    VERSION: ClassVar[int] = 1

    version: NDArray[np.uint32] = field(
        default_factory=frozen_zeros("<u4", (2,)), metadata=array_spec("<u4", (2,))
    )
    """Firmware version words (LowState_.version)."""
    mode_pr: int = field(default=0, metadata=int_spec("|u1"))
    """Ankle / waist joint convention: 0 = PR (serial pitch/roll), 1 = AB (parallel)."""
    mode_machine: int = field(metadata=int_spec("|u1"))
    """Robot type (5 for the 29-DoF G1); LowCmd must echo it."""
    tick: int = field(metadata=int_spec("<u4"))
    """Robot clock, ms (wraps at 2**32)."""
    imu_quaternion: NDArray[np.float32] = field(metadata=array_spec("<f4", (4,), finite=True, unit_quat=True))
    """Pelvis IMU orientation, world from pelvis, (w, x, y, z); unit norm required on the wire."""
    imu_gyroscope: NDArray[np.float32] = field(metadata=array_spec("<f4", (3,), finite=True))
    """Pelvis angular velocity in the pelvis frame, rad/s."""
    imu_accelerometer: NDArray[np.float32] = field(metadata=array_spec("<f4", (3,), finite=True))
    """Pelvis specific force in the pelvis frame, m/s² (reads +g up at rest)."""
    imu_rpy: NDArray[np.float32] = field(metadata=array_spec("<f4", (3,), finite=True))
    """Pelvis roll, pitch, yaw, rad."""
    imu_temperature: int = field(metadata=int_spec("<i2"))
    """IMU temperature, °C."""
    motor_mode: NDArray[np.uint8] = field(metadata=array_spec("|u1", (_M,)))
    """Per motor slot: MotorState_.mode."""
    q: NDArray[np.float32] = field(metadata=array_spec("<f4", (_M,), finite=True))
    """Per motor slot: measured position, rad."""
    dq: NDArray[np.float32] = field(metadata=array_spec("<f4", (_M,), finite=True))
    """Per motor slot: measured velocity, rad/s."""
    ddq: NDArray[np.float32] = field(metadata=array_spec("<f4", (_M,), finite=True))
    """Per motor slot: measured acceleration, rad/s²."""
    tau_est: NDArray[np.float32] = field(metadata=array_spec("<f4", (_M,), finite=True))
    """Per motor slot: estimated joint torque, N·m."""
    motor_temperature: NDArray[np.int16] = field(metadata=array_spec("<i2", (_M, 2)))
    """Per motor slot: (winding, casing) temperature, °C."""
    vol: NDArray[np.float32] = field(metadata=array_spec("<f4", (_M,), finite=True))
    """Per motor slot: supply voltage, V."""
    sensor: NDArray[np.uint32] = field(
        default_factory=frozen_zeros("<u4", (_M, 2)), metadata=array_spec("<u4", (_M, 2))
    )
    """Per motor slot: MotorState_.sensor words."""
    motorstate: NDArray[np.uint32] = field(
        default_factory=frozen_zeros("<u4", (_M,)), metadata=array_spec("<u4", (_M,))
    )
    """Per motor slot: driver status / error bits."""
    motor_reserve: NDArray[np.uint32] = field(
        default_factory=frozen_zeros("<u4", (_M, 4)), metadata=array_spec("<u4", (_M, 4))
    )
    """Per motor slot: MotorState_.reserve."""
    wireless_remote: NDArray[np.uint8] = field(
        default_factory=frozen_zeros("|u1", (40,)), metadata=array_spec("|u1", (40,))
    )
    """Raw wireless remote bytes."""
    reserve: NDArray[np.uint32] = field(
        default_factory=frozen_zeros("<u4", (4,)), metadata=array_spec("<u4", (4,))
    )
    """LowState_.reserve."""
    crc: int = field(default=0, metadata=int_spec("<u4"))
    """CRC32 of the packed C-struct image; a receiver drops a message whose CRC fails."""


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class SimTruth(Message):
    """Privileged ground truth from the simulator (never available on the robot), float64, world frame.

    Body / keypoint order is defined in ``ddc.robot``. ``qpos`` / ``qvel`` carry the full MuJoCo state
    so a scorer or trainer can recompute anything else.
    """

    NAME: ClassVar[str] = "ddc.SimTruth"
    VERSION: ClassVar[int] = 1

    sim_time: float = field(metadata=float_spec())
    """Simulation time, s."""
    tick: int = field(metadata=int_spec("<i8", lo=0))
    """Control tick index within the episode."""
    com_pos: NDArray[np.float64] = field(metadata=array_spec("<f8", (3,), finite=True))
    """True whole-body CoM position (mass-weighted link CoMs), m."""
    com_vel: NDArray[np.float64] = field(metadata=array_spec("<f8", (3,), finite=True))
    """True whole-body CoM velocity, m/s."""
    base_pos: NDArray[np.float64] = field(metadata=array_spec("<f8", (3,), finite=True))
    """Pelvis position, m."""
    base_quat: NDArray[np.float64] = field(metadata=array_spec("<f8", (4,), finite=True, unit_quat=True))
    """Pelvis orientation (w, x, y, z)."""
    base_lin_vel: NDArray[np.float64] = field(metadata=array_spec("<f8", (3,), finite=True))
    """Pelvis linear velocity, world frame, m/s."""
    base_ang_vel: NDArray[np.float64] = field(metadata=array_spec("<f8", (3,), finite=True))
    """Pelvis angular velocity, world frame, rad/s."""
    body_pos: NDArray[np.float64] = field(metadata=array_spec("<f8", (NUM_CRITIC_BODIES, 3), finite=True))
    """Positions of the 14 critic bodies, m."""
    body_quat: NDArray[np.float64] = field(
        metadata=array_spec("<f8", (NUM_CRITIC_BODIES, 4), finite=True, unit_quat=True)
    )
    """Orientations of the 14 critic bodies (w, x, y, z)."""
    keypoint_pos: NDArray[np.float64] = field(metadata=array_spec("<f8", (NUM_KEYPOINTS, 3), finite=True))
    """Positions of the 12 tracking keypoints, m."""
    foot_force_z: NDArray[np.float64] = field(metadata=array_spec("<f8", (2,), finite=True))
    """Vertical ground-reaction force on the (left, right) foot, N."""
    foot_pos: NDArray[np.float64] = field(metadata=array_spec("<f8", (2, 3), finite=True))
    """Positions of the (left, right) ankle-roll links, m."""
    foot_quat: NDArray[np.float64] = field(metadata=array_spec("<f8", (2, 4), finite=True, unit_quat=True))
    """Orientations of the (left, right) ankle-roll links (w, x, y, z)."""
    qpos: NDArray[np.float64] = field(metadata=array_spec("<f8", (NQ,), finite=True))
    """MuJoCo qpos: base position xyz, base quaternion wxyz, 29 joints (motor order)."""
    qvel: NDArray[np.float64] = field(metadata=array_spec("<f8", (NV,), finite=True))
    """MuJoCo qvel: base linear velocity (world), base angular velocity (body), 29 joints."""
    episode_id: str = field(metadata=str_spec())
    """Episode this sample belongs to (``Episode.episode_id``)."""


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class Episode(Message):
    """Start / reset of one episode: which clip, which seed, which support side, from which state."""

    NAME: ClassVar[str] = "ddc.Episode"
    VERSION: ClassVar[int] = 1

    episode_id: str = field(metadata=str_spec())
    """Unique id of this episode (SimTruth and results carry it)."""
    clip_id: str = field(metadata=str_spec())
    """Motion clip id (``ddc.motions``)."""
    seed: int = field(metadata=int_spec("<i8", lo=0))
    """Seed of every random draw in the episode (noise, randomization, pushes)."""
    support_side: Literal["left", "right"] = field(metadata=str_spec(choices=("left", "right")))
    """Stance leg of the clip's single-support phase."""
    start_frame: int = field(metadata=int_spec("<i8", lo=0))
    """Clip frame (50 Hz) at which the episode starts."""
    init_qpos: NDArray[np.float64] | None = field(
        default=None, metadata=array_spec("<f8", (NQ,), finite=True, optional=True)
    )
    """Initial MuJoCo qpos (pos xyz, quat wxyz, 29 joints), or None for the default stand."""
    init_qvel: NDArray[np.float64] | None = field(
        default=None, metadata=array_spec("<f8", (NV,), finite=True, optional=True)
    )
    """Initial MuJoCo qvel, or None for zero."""
    env: int = field(default=0, metadata=int_spec("<u4"))
    """Which env of a batched worker this episode is for."""


OPERATOR_ACTIONS = ("start", "stop", "damp", "estop", "band_on", "band_off", "reset", "shutdown")


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class Operator(Message):
    """An operator's command to a running role: start/stop the policy, damp (motors to damping, the
    controller waits for a new start), estop (damping latched: the bridge sends only damping until it is
    restarted), switch the sim's elastic band, reset the sim to the default stand, or shut the role down."""

    NAME: ClassVar[str] = "ddc.Operator"
    VERSION: ClassVar[int] = 1

    action: Literal["start", "stop", "damp", "estop", "band_on", "band_off", "reset", "shutdown"] = field(
        metadata=str_spec(choices=OPERATOR_ACTIONS)
    )
    """What to do."""
    source: str = field(default="", metadata=str_spec())
    """Who asked (for the log)."""


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class ControlStatus(Message):
    """The controller's state, published every policy period (50 Hz) for viewers, tests and operators."""

    NAME: ClassVar[str] = "ddc.ControlStatus"
    VERSION: ClassVar[int] = 2
    """2: ``superseded``, ``repeated``, ``stalls``, ``episodes_rejected``, ``rejected``."""

    time: float = field(metadata=float_spec())
    """Controller clock (s since start)."""
    mode: str = field(metadata=str_spec(choices=("wait", "ramp", "hold", "policy", "damping")))
    """Safety state machine mode."""
    fault: str = field(metadata=str_spec())
    """Active fault (``stale_state``, ``tilt``, ``bad_action``, operator ``damp`` / ``estop``), ``start_refused``
    (mode ``wait``: the deploy start check refuses to ramp) or empty."""
    fault_time: float = field(metadata=float_spec())
    """Controller clock when the active fault fired (−1 if none)."""
    last_state_time: float = field(metadata=float_spec())
    """Controller clock of the last valid LowState (−1 if none yet)."""
    fault_counts: NDArray[np.int64] = field(metadata=array_spec("<i8", (3,)))
    """How often each fault fired: (stale_state, tilt, bad_action)."""
    state_drops: NDArray[np.int64] = field(metadata=array_spec("<i8", (4,)))
    """LowStates refused: (undecodable, crc, non_finite, bad_quaternion)."""
    states_received: int = field(metadata=int_spec("<i8", lo=0))
    """Valid and invalid LowStates taken so far."""
    commands_sent: int = field(metadata=int_spec("<i8", lo=0))
    """LowCmds published so far."""
    policy_steps: int = field(metadata=int_spec("<i8", lo=0))
    """Policy evaluations so far."""
    frame: int = field(metadata=int_spec("<i8"))
    """Reference frame the policy tracks now."""
    episode_id: str = field(metadata=str_spec())
    """Current episode."""
    superseded: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """LowStates never looked at because newer ones had arrived: older than the newest valid one, or than
    the newest 64 of one wake-up (realtime; a state is answered, refused — ``state_drops``, ``repeated`` —
    or superseded)."""
    repeated: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """LowStates refused as replays: byte for byte one seen moments before (realtime)."""
    stalls: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """Short stalls so far: no valid LowState for 3 control periods, last targets held (realtime)."""
    episodes_rejected: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """Episodes refused: unknown clip, no motion set, env or start frame out of range."""
    rejected: str = field(default="", metadata=str_spec())
    """The last refused episode and why (empty if none)."""


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class SimStatus(Message):
    """A sim worker's state, published about once a second."""

    NAME: ClassVar[str] = "ddc.SimStatus"
    VERSION: ClassVar[int] = 2
    """2: ``drops`` has an undecodable and a non_finite count (was: malformed), ``superseded``."""

    sim_time: float = field(metadata=float_spec())
    """Simulated seconds."""
    wall_time: float = field(metadata=float_spec())
    """Wall-clock seconds since start."""
    real_time_factor: float = field(metadata=float_spec())
    """sim_time / wall_time over the last report interval."""
    commands_applied: int = field(metadata=int_spec("<i8", lo=0))
    """LowCmds applied."""
    drops: NDArray[np.int64] = field(metadata=array_spec("<i8", (4,)))
    """LowCmds ignored, by reason: (crc, mode_machine, undecodable, non_finite). undecodable: payloads
    the codec refused on the command key (garbage, NaN/Inf, wrong shape); non_finite: a non-finite
    command handed over in-process, past the codec."""
    superseded: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """Valid LowCmds replaced by a newer valid one before a physics step applied them."""
    damping: bool = field(metadata=bool_spec())
    """The motors are in the drivers' damping mode (no valid command lately)."""
    band: bool = field(metadata=bool_spec())
    """The elastic band holds the torso."""


# --------------------------------------------------------------------------------------------------
# Batched variants: every field with a leading axis K >= 1 (scalars become (K,) arrays).
# --------------------------------------------------------------------------------------------------


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class LowCmdBatch(MessageBatch[LowCmd]):
    """``LowCmd`` for K envs: each field of ``LowCmd`` with a leading K axis."""

    NAME: ClassVar[str] = "ddc.LowCmdBatch"
    VERSION: ClassVar[int] = 1
    ITEM: ClassVar[type[Message]] = LowCmd

    mode_pr: NDArray[np.uint8]
    """(K,) LowCmd.mode_pr."""
    mode_machine: NDArray[np.uint8]
    """(K,) LowCmd.mode_machine."""
    mode: NDArray[np.uint8]
    """(K, 35) LowCmd.mode."""
    q: NDArray[np.float32]
    """(K, 35) LowCmd.q, rad."""
    dq: NDArray[np.float32]
    """(K, 35) LowCmd.dq, rad/s."""
    tau: NDArray[np.float32]
    """(K, 35) LowCmd.tau, N·m."""
    kp: NDArray[np.float32]
    """(K, 35) LowCmd.kp."""
    kd: NDArray[np.float32]
    """(K, 35) LowCmd.kd."""
    motor_reserve: NDArray[np.uint32]
    """(K, 35) LowCmd.motor_reserve."""
    reserve: NDArray[np.uint32]
    """(K, 4) LowCmd.reserve."""
    crc: NDArray[np.uint32]
    """(K,) LowCmd.crc, one per env."""


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class LowStateBatch(MessageBatch[LowState]):
    """``LowState`` for K envs: each field of ``LowState`` with a leading K axis."""

    NAME: ClassVar[str] = "ddc.LowStateBatch"
    VERSION: ClassVar[int] = 1
    ITEM: ClassVar[type[Message]] = LowState

    version: NDArray[np.uint32]
    """(K, 2) LowState.version."""
    mode_pr: NDArray[np.uint8]
    """(K,) LowState.mode_pr."""
    mode_machine: NDArray[np.uint8]
    """(K,) LowState.mode_machine."""
    tick: NDArray[np.uint32]
    """(K,) LowState.tick, ms."""
    imu_quaternion: NDArray[np.float32]
    """(K, 4) LowState.imu_quaternion (w, x, y, z)."""
    imu_gyroscope: NDArray[np.float32]
    """(K, 3) LowState.imu_gyroscope, rad/s."""
    imu_accelerometer: NDArray[np.float32]
    """(K, 3) LowState.imu_accelerometer, m/s²."""
    imu_rpy: NDArray[np.float32]
    """(K, 3) LowState.imu_rpy, rad."""
    imu_temperature: NDArray[np.int16]
    """(K,) LowState.imu_temperature, °C."""
    motor_mode: NDArray[np.uint8]
    """(K, 35) LowState.motor_mode."""
    q: NDArray[np.float32]
    """(K, 35) LowState.q, rad."""
    dq: NDArray[np.float32]
    """(K, 35) LowState.dq, rad/s."""
    ddq: NDArray[np.float32]
    """(K, 35) LowState.ddq, rad/s²."""
    tau_est: NDArray[np.float32]
    """(K, 35) LowState.tau_est, N·m."""
    motor_temperature: NDArray[np.int16]
    """(K, 35, 2) LowState.motor_temperature, °C."""
    vol: NDArray[np.float32]
    """(K, 35) LowState.vol, V."""
    sensor: NDArray[np.uint32]
    """(K, 35, 2) LowState.sensor."""
    motorstate: NDArray[np.uint32]
    """(K, 35) LowState.motorstate."""
    motor_reserve: NDArray[np.uint32]
    """(K, 35, 4) LowState.motor_reserve."""
    wireless_remote: NDArray[np.uint8]
    """(K, 40) LowState.wireless_remote."""
    reserve: NDArray[np.uint32]
    """(K, 4) LowState.reserve."""
    crc: NDArray[np.uint32]
    """(K,) LowState.crc, one per env."""


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class SimTruthBatch(MessageBatch[SimTruth]):
    """``SimTruth`` for K envs: each field of ``SimTruth`` with a leading K axis."""

    NAME: ClassVar[str] = "ddc.SimTruthBatch"
    VERSION: ClassVar[int] = 1
    ITEM: ClassVar[type[Message]] = SimTruth

    sim_time: NDArray[np.float64]
    """(K,) SimTruth.sim_time, s."""
    tick: NDArray[np.int64]
    """(K,) SimTruth.tick."""
    com_pos: NDArray[np.float64]
    """(K, 3) SimTruth.com_pos, m."""
    com_vel: NDArray[np.float64]
    """(K, 3) SimTruth.com_vel, m/s."""
    base_pos: NDArray[np.float64]
    """(K, 3) SimTruth.base_pos, m."""
    base_quat: NDArray[np.float64]
    """(K, 4) SimTruth.base_quat (w, x, y, z)."""
    base_lin_vel: NDArray[np.float64]
    """(K, 3) SimTruth.base_lin_vel, world, m/s."""
    base_ang_vel: NDArray[np.float64]
    """(K, 3) SimTruth.base_ang_vel, world, rad/s."""
    body_pos: NDArray[np.float64]
    """(K, 14, 3) SimTruth.body_pos, m."""
    body_quat: NDArray[np.float64]
    """(K, 14, 4) SimTruth.body_quat (w, x, y, z)."""
    keypoint_pos: NDArray[np.float64]
    """(K, 12, 3) SimTruth.keypoint_pos, m."""
    foot_force_z: NDArray[np.float64]
    """(K, 2) SimTruth.foot_force_z, N."""
    foot_pos: NDArray[np.float64]
    """(K, 2, 3) SimTruth.foot_pos, m."""
    foot_quat: NDArray[np.float64]
    """(K, 2, 4) SimTruth.foot_quat (w, x, y, z)."""
    qpos: NDArray[np.float64]
    """(K, 36) SimTruth.qpos."""
    qvel: NDArray[np.float64]
    """(K, 35) SimTruth.qvel."""
    episode_id: tuple[str, ...]
    """K SimTruth.episode_id strings."""
