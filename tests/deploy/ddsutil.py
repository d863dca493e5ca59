"""Helpers for the DDS tests: a domain id unlikely to collide, multicast-free loopback configs, and an
independent unitree_hg client (types declared here with the plain cyclonedds API, CRC from docs/robot.md §4
with ``struct``), so a test can drive a process without the project's DDS code. (No ``from __future__
import annotations``: cyclonedds reads the evaluated member types.)"""


import itertools
import os
import struct
import time
from dataclasses import dataclass, field
from typing import Any

from cyclonedds.idl import IdlStruct, annotations, types

_next = itertools.count()


def domain_id() -> int:
    """A DDS domain id derived from the test process's pid (and a counter): parallel runs don't meet."""
    return 1 + (os.getpid() * 7 + next(_next)) % 230


def loopback_args(dom: int) -> list[str]:
    """``ddc sim --dds`` flags for multicast-free loopback on domain ``dom``."""
    return ["--dds-domain", str(dom), "--dds-interface", "lo", "--dds-peers", "127.0.0.1"]


def loopback_xml(dom: int) -> str:
    return ("<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
            "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
            "<MaxAutoParticipantIndex>20</MaxAutoParticipantIndex><Peers><Peer address=\"127.0.0.1\"/></Peers>"
            "</Discovery></Domain></CycloneDDS>")


# -- the unitree_hg types, declared independently of ddc.deploy (byte flavour, as CycloneDDS 0.10 has them)
@dataclass
@annotations.final
@annotations.autoid("sequential")
class MotorCmd_(IdlStruct, typename="unitree_hg.msg.dds_.MotorCmd_"):
    mode: types.byte = 0
    q: types.float32 = 0.0
    dq: types.float32 = 0.0
    tau: types.float32 = 0.0
    kp: types.float32 = 0.0
    kd: types.float32 = 0.0
    reserve: types.uint32 = 0


@dataclass
@annotations.final
@annotations.autoid("sequential")
class LowCmd_(IdlStruct, typename="unitree_hg.msg.dds_.LowCmd_"):
    mode_pr: types.byte = 0
    mode_machine: types.byte = 0
    motor_cmd: types.array[MotorCmd_, 35] = field(default_factory=lambda: [MotorCmd_() for _ in range(35)])
    reserve: types.array[types.uint32, 4] = field(default_factory=lambda: [0] * 4)
    crc: types.uint32 = 0


@dataclass
@annotations.final
@annotations.autoid("sequential")
class IMUState_(IdlStruct, typename="unitree_hg.msg.dds_.IMUState_"):
    quaternion: types.array[types.float32, 4] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])
    gyroscope: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    accelerometer: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    rpy: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    temperature: types.int16 = 0


@dataclass
@annotations.final
@annotations.autoid("sequential")
class MotorState_(IdlStruct, typename="unitree_hg.msg.dds_.MotorState_"):
    mode: types.byte = 0
    q: types.float32 = 0.0
    dq: types.float32 = 0.0
    ddq: types.float32 = 0.0
    tau_est: types.float32 = 0.0
    temperature: types.array[types.int16, 2] = field(default_factory=lambda: [0, 0])
    vol: types.float32 = 0.0
    sensor: types.array[types.uint32, 2] = field(default_factory=lambda: [0, 0])
    motorstate: types.uint32 = 0
    reserve: types.array[types.uint32, 4] = field(default_factory=lambda: [0] * 4)


@dataclass
@annotations.final
@annotations.autoid("sequential")
class LowState_(IdlStruct, typename="unitree_hg.msg.dds_.LowState_"):
    version: types.array[types.uint32, 2] = field(default_factory=lambda: [0, 0])
    mode_pr: types.byte = 0
    mode_machine: types.byte = 0
    tick: types.uint32 = 0
    imu_state: IMUState_ = field(default_factory=IMUState_)
    motor_state: types.array[MotorState_, 35] = field(default_factory=lambda: [MotorState_() for _ in range(35)])
    wireless_remote: types.array[types.byte, 40] = field(default_factory=lambda: [0] * 40)
    reserve: types.array[types.uint32, 4] = field(default_factory=lambda: [0] * 4)
    crc: types.uint32 = 0


def _crc32_words(image: bytes) -> int:
    reg = 0xFFFFFFFF
    for (word,) in struct.iter_unpack("<I", image[:-4]):
        for bit in range(31, -1, -1):
            top = reg >> 31
            reg = (reg << 1) & 0xFFFFFFFF
            if top ^ ((word >> bit) & 1):
                reg ^= 0x04C11DB7
    return reg


def lowcmd_crc(c: LowCmd_) -> int:
    image = struct.pack("<2B2x", c.mode_pr, c.mode_machine)
    for m in c.motor_cmd:
        image += struct.pack("<B3x5fI", m.mode, m.q, m.dq, m.tau, m.kp, m.kd, m.reserve)
    image += struct.pack("<5I", *c.reserve, c.crc)
    return _crc32_words(image)


def lowstate_crc(s: LowState_) -> int:
    i = s.imu_state
    image = struct.pack("<2I2B2xI", *s.version, s.mode_pr, s.mode_machine, s.tick)
    image += struct.pack("<13fh2x", *i.quaternion, *i.gyroscope, *i.accelerometer, *i.rpy, i.temperature)
    for m in s.motor_state:
        image += struct.pack("<B3x4f2hf7I", m.mode, m.q, m.dq, m.ddq, m.tau_est, *m.temperature, m.vol,
                             *m.sensor, m.motorstate, *m.reserve)
    image += struct.pack("<40B5I", *bytes(s.wireless_remote), *s.reserve, s.crc)
    return _crc32_words(image)


class PlainClient:
    """A low-level client as Unitree's SDK examples write one: subscribe rt/lowstate, publish rt/lowcmd."""

    def __init__(self, dom: int) -> None:
        from cyclonedds.core import Policy, Qos
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self._domain = Domain(dom, loopback_xml(dom))
        self.dp = DomainParticipant(dom)
        states = Topic(self.dp, "rt/lowstate", LowState_)
        self.reader = DataReader(self.dp, states, qos=Qos(Policy.History.KeepLast(1000)))
        self.newest = DataReader(self.dp, states, qos=Qos(Policy.History.KeepLast(1)))
        self.writer = DataWriter(self.dp, Topic(self.dp, "rt/lowcmd", LowCmd_))

    def states(self) -> list[Any]:
        return list(self.reader.take(1000))

    def latest(self) -> Any:
        """The newest state not yet seen by this method, or None."""
        got = self.newest.take(1)
        return got[-1] if got else None

    def wait_states(self, n: int, timeout_s: float = 60.0) -> list[Any]:
        got: list[Any] = []
        deadline = time.monotonic() + timeout_s
        while len(got) < n and time.monotonic() < deadline:
            got += self.states()
            time.sleep(0.01)
        return got

    def send(self, cmd: LowCmd_) -> None:
        self.writer.write(cmd)
