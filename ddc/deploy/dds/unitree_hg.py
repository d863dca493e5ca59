# mypy: ignore-errors
# (cyclonedds member annotations - types.array[T, N], a flavour variable - are runtime objects mypy cannot type)
"""The ``unitree_hg`` messages as CycloneDDS Python types, wire-compatible with the G1.

Module / type names (``unitree_hg::msg::dds_::LowCmd_`` on the wire), member order, member types and
the ``@final @autoid(sequential)`` annotations are those of the robot's IDL (docs/robot.md §4); the same
declarations, as IDL, are in ``unitree_hg.idl`` next to this file (`IDL_PATH`). The classes are plain
cyclonedds ``IdlStruct`` dataclasses; ``ddc.deploy.dds.convert`` maps them to and from the project's
struct-of-arrays `LowCmd` / `LowState`.

Importing this module needs the ``cyclonedds`` package but opens nothing. (No ``from __future__ import
annotations`` here: cyclonedds reads the member types from the evaluated annotations.)
"""


import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

from cyclonedds.idl import IdlStruct, annotations, types

__all__ = [
    "IDL_PATH", "NUM_MOTORS", "TYPE_NAMES", "HgTypes", "IMUState_", "LowCmd_", "LowState_", "MotorCmd_", "MotorState_",
    "hg_types",
]

NUM_MOTORS = 35
"""Motor slots in the unitree_hg messages."""
IDL_PATH = Path(__file__).with_name("unitree_hg.idl")
"""The same types as an IDL file (for idlc-built peers)."""


Uint8As = Literal["byte", "uint8"]


class HgTypes(NamedTuple):
    """The five unitree_hg classes of one flavour."""

    MotorCmd_: Any
    LowCmd_: Any
    IMUState_: Any
    MotorState_: Any
    LowState_: Any


@functools.cache
def hg_types(uint8_as: Uint8As = "byte") -> HgTypes:
    """The unitree_hg classes whose 8-bit members are XTypes ``byte`` or ``uint8``.

    CycloneDDS 0.10.x's idlc (the robot, unitree_sdk2, unitree_sdk2py on cyclonedds 0.10.2) declares the
    IDL ``uint8`` members as ``TK_BYTE``; the cyclonedds ≥ 0.11 Python binding declares ``types.uint8`` as
    ``TK_UINT8``. The type identifiers (hashes) differ, so peers of different flavours do not match, and
    a 0.10.x peer that looks up the ``uint8`` flavour's type object crashes (seen with Debian's libddsc
    0.10.2). ``"byte"`` gives type information byte-identical to idlc 0.10.2's: use it on the robot.
    """
    if uint8_as not in ("byte", "uint8"):
        raise ValueError(f"uint8_as must be 'byte' or 'uint8', got {uint8_as!r}")
    u8 = types.byte if uint8_as == "byte" else types.uint8

    @dataclass
    @annotations.final
    @annotations.autoid("sequential")
    class MotorCmd_(IdlStruct, typename="unitree_hg.msg.dds_.MotorCmd_"):
        """One motor's command."""

        mode: u8 = 0
        """1 enable, 0 disable."""
        q: types.float32 = 0.0
        """Target position, rad."""
        dq: types.float32 = 0.0
        """Target velocity, rad/s."""
        tau: types.float32 = 0.0
        """Feedforward torque, N·m."""
        kp: types.float32 = 0.0
        """Position gain."""
        kd: types.float32 = 0.0
        """Velocity gain."""
        reserve: types.uint32 = 0
        """Unused."""


    def _motor_cmds() -> list[MotorCmd_]:
        return [MotorCmd_() for _ in range(NUM_MOTORS)]


    @dataclass
    @annotations.final
    @annotations.autoid("sequential")
    class LowCmd_(IdlStruct, typename="unitree_hg.msg.dds_.LowCmd_"):
        """The G1 low-level command (topic ``rt/lowcmd``)."""

        mode_pr: u8 = 0
        """0 = PR (serial pitch/roll), 1 = AB (parallel)."""
        mode_machine: u8 = 0
        """Robot type, copied from LowState."""
        motor_cmd: types.array[MotorCmd_, 35] = field(default_factory=_motor_cmds)
        """35 motor slots."""
        reserve: types.array[types.uint32, 4] = field(default_factory=lambda: [0] * 4)
        """Unused."""
        crc: types.uint32 = 0
        """CRC32 of the packed C-struct image."""


    @dataclass
    @annotations.final
    @annotations.autoid("sequential")
    class IMUState_(IdlStruct, typename="unitree_hg.msg.dds_.IMUState_"):
        """The pelvis IMU."""

        quaternion: types.array[types.float32, 4] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])
        """w, x, y, z."""
        gyroscope: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
        """rad/s, pelvis frame."""
        accelerometer: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
        """m/s², pelvis frame."""
        rpy: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
        """Roll, pitch, yaw, rad."""
        temperature: types.int16 = 0
        """°C."""


    @dataclass
    @annotations.final
    @annotations.autoid("sequential")
    class MotorState_(IdlStruct, typename="unitree_hg.msg.dds_.MotorState_"):
        """One motor's state."""

        mode: u8 = 0
        """Motor mode."""
        q: types.float32 = 0.0
        """Position, rad."""
        dq: types.float32 = 0.0
        """Velocity, rad/s."""
        ddq: types.float32 = 0.0
        """Acceleration, rad/s²."""
        tau_est: types.float32 = 0.0
        """Estimated torque, N·m."""
        temperature: types.array[types.int16, 2] = field(default_factory=lambda: [0, 0])
        """Winding, casing, °C."""
        vol: types.float32 = 0.0
        """Supply voltage, V."""
        sensor: types.array[types.uint32, 2] = field(default_factory=lambda: [0, 0])
        """Sensor words."""
        motorstate: types.uint32 = 0
        """Driver status / error bits."""
        reserve: types.array[types.uint32, 4] = field(default_factory=lambda: [0] * 4)
        """Unused."""


    def _motor_states() -> list[MotorState_]:
        return [MotorState_() for _ in range(NUM_MOTORS)]


    @dataclass
    @annotations.final
    @annotations.autoid("sequential")
    class LowState_(IdlStruct, typename="unitree_hg.msg.dds_.LowState_"):
        """The G1 low-level state (topic ``rt/lowstate``)."""

        version: types.array[types.uint32, 2] = field(default_factory=lambda: [0, 0])
        """Firmware version words."""
        mode_pr: u8 = 0
        """0 = PR, 1 = AB."""
        mode_machine: u8 = 0
        """Robot type (5 for the 29-DoF G1)."""
        tick: types.uint32 = 0
        """Robot clock, ms."""
        imu_state: IMUState_ = field(default_factory=IMUState_)
        """Pelvis IMU."""
        motor_state: types.array[MotorState_, 35] = field(default_factory=_motor_states)
        """35 motor slots."""
        wireless_remote: types.array[u8, 40] = field(default_factory=lambda: [0] * 40)
        """Raw wireless remote bytes."""
        reserve: types.array[types.uint32, 4] = field(default_factory=lambda: [0] * 4)
        """Unused."""
        crc: types.uint32 = 0
        """CRC32 of the packed C-struct image."""

    return HgTypes(MotorCmd_, LowCmd_, IMUState_, MotorState_, LowState_)


MotorCmd_, LowCmd_, IMUState_, MotorState_, LowState_ = hg_types("byte")

TYPE_NAMES = {
    "MotorCmd_": "unitree_hg::msg::dds_::MotorCmd_",
    "LowCmd_": "unitree_hg::msg::dds_::LowCmd_",
    "IMUState_": "unitree_hg::msg::dds_::IMUState_",
    "MotorState_": "unitree_hg::msg::dds_::MotorState_",
    "LowState_": "unitree_hg::msg::dds_::LowState_",
}
"""The wire type names."""
