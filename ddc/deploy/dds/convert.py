"""Between the project's `LowCmd` / `LowState` and the cyclonedds ``unitree_hg`` IdlStruct objects.

This is the slow, object-by-object path (35 motor objects per message): for peers written against the
binding's classes (tests, tools) and for XCDR2 payloads the fast `ddc.deploy.dds.wire` path does not read.
Every field is carried over, the CRC field included, unchanged.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ddc.deploy.dds.unitree_hg import NUM_MOTORS, HgTypes, hg_types
from ddc.schemas.messages import LowCmd, LowState

__all__ = ["from_idl_lowcmd", "from_idl_lowstate", "to_idl_lowcmd", "to_idl_lowstate"]


def _ro(values: object, dtype: str) -> np.ndarray:
    # the byte flavour reads an array of bytes as a bytes object
    if isinstance(values, bytes | bytearray):
        a = np.frombuffer(values, np.uint8).copy()
    else:
        a = np.array(values, dtype=dtype)
    a.flags.writeable = False
    return a


def to_idl_lowcmd(cmd: LowCmd, hg: HgTypes | None = None) -> Any:
    """``LowCmd_`` (of flavour ``hg``, default ``byte``) with every field of ``cmd`` (CRC as is)."""
    hg = hg or hg_types()
    motors = [
        hg.MotorCmd_(mode=int(cmd.mode[i]), q=float(cmd.q[i]), dq=float(cmd.dq[i]), tau=float(cmd.tau[i]),
                  kp=float(cmd.kp[i]), kd=float(cmd.kd[i]), reserve=int(cmd.motor_reserve[i]))
        for i in range(NUM_MOTORS)
    ]
    return hg.LowCmd_(mode_pr=int(cmd.mode_pr), mode_machine=int(cmd.mode_machine), motor_cmd=motors,
                   reserve=[int(v) for v in cmd.reserve], crc=int(cmd.crc))


def from_idl_lowcmd(msg: Any) -> LowCmd:
    """The `LowCmd` carried by ``msg`` (CRC as received; structure checked)."""
    m = msg.motor_cmd
    if len(m) != NUM_MOTORS:
        raise ValueError(f"LowCmd_ with {len(m)} motors, expected {NUM_MOTORS}")
    return LowCmd(
        mode_pr=msg.mode_pr, mode_machine=msg.mode_machine, mode=_ro([x.mode for x in m], "|u1"),
        q=_ro([x.q for x in m], "<f4"), dq=_ro([x.dq for x in m], "<f4"), tau=_ro([x.tau for x in m], "<f4"),
        kp=_ro([x.kp for x in m], "<f4"), kd=_ro([x.kd for x in m], "<f4"),
        motor_reserve=_ro([x.reserve for x in m], "<u4"), reserve=_ro(msg.reserve, "<u4"), crc=msg.crc,
    )


def to_idl_lowstate(st: LowState, hg: HgTypes | None = None) -> Any:
    """``LowState_`` (of flavour ``hg``, default ``byte``) with every field of ``st`` (CRC as is)."""
    hg = hg or hg_types()
    imu = hg.IMUState_(quaternion=[float(v) for v in st.imu_quaternion], gyroscope=[float(v) for v in st.imu_gyroscope],
                    accelerometer=[float(v) for v in st.imu_accelerometer], rpy=[float(v) for v in st.imu_rpy],
                    temperature=int(st.imu_temperature))
    motors = [
        hg.MotorState_(mode=int(st.motor_mode[i]), q=float(st.q[i]), dq=float(st.dq[i]), ddq=float(st.ddq[i]),
                    tau_est=float(st.tau_est[i]), temperature=[int(v) for v in st.motor_temperature[i]],
                    vol=float(st.vol[i]), sensor=[int(v) for v in st.sensor[i]], motorstate=int(st.motorstate[i]),
                    reserve=[int(v) for v in st.motor_reserve[i]])
        for i in range(NUM_MOTORS)
    ]
    return hg.LowState_(version=[int(v) for v in st.version], mode_pr=int(st.mode_pr),
                        mode_machine=int(st.mode_machine), tick=int(st.tick), imu_state=imu, motor_state=motors,
                     wireless_remote=[int(v) for v in st.wireless_remote], reserve=[int(v) for v in st.reserve],
                     crc=int(st.crc))


def from_idl_lowstate(msg: Any) -> LowState:
    """The `LowState` carried by ``msg`` (CRC as received; structure checked)."""
    m = msg.motor_state
    if len(m) != NUM_MOTORS:
        raise ValueError(f"LowState_ with {len(m)} motors, expected {NUM_MOTORS}")
    imu = msg.imu_state
    return LowState(
        version=_ro(msg.version, "<u4"), mode_pr=msg.mode_pr, mode_machine=msg.mode_machine, tick=msg.tick,
        imu_quaternion=_ro(imu.quaternion, "<f4"), imu_gyroscope=_ro(imu.gyroscope, "<f4"),
        imu_accelerometer=_ro(imu.accelerometer, "<f4"), imu_rpy=_ro(imu.rpy, "<f4"),
        imu_temperature=imu.temperature, motor_mode=_ro([x.mode for x in m], "|u1"),
        q=_ro([x.q for x in m], "<f4"), dq=_ro([x.dq for x in m], "<f4"), ddq=_ro([x.ddq for x in m], "<f4"),
        tau_est=_ro([x.tau_est for x in m], "<f4"), motor_temperature=_ro([x.temperature for x in m], "<i2"),
        vol=_ro([x.vol for x in m], "<f4"), sensor=_ro([x.sensor for x in m], "<u4"),
        motorstate=_ro([x.motorstate for x in m], "<u4"), motor_reserve=_ro([x.reserve for x in m], "<u4"),
        wireless_remote=_ro(msg.wireless_remote, "|u1"), reserve=_ro(msg.reserve, "<u4"), crc=msg.crc,
    )


def decode_lowstate_any(data: bytes, hg: HgTypes | None = None) -> tuple[LowState, bool]:
    """A serialized ``LowState_`` of any encoding (fast path for little-endian XCDR1, the binding's
    deserializer for big-endian or XCDR2) and whether its CRC is right.

    Raises:
        ValueError: not a LowState_ (``wire.WireError`` or the binding's error).
    """
    from ddc.deploy.dds import wire
    from ddc.schemas import crc

    try:
        return wire.decode_lowstate(data)
    except wire.WireError:
        pass
    try:
        st = from_idl_lowstate((hg or hg_types()).LowState_.deserialize(data))
    except Exception as exc:
        raise ValueError(f"undecodable LowState_ sample: {exc}") from exc
    return st, bool(crc.crc_ok(st))


def decode_lowcmd_any(data: bytes, hg: HgTypes | None = None) -> tuple[LowCmd, bool]:
    """`decode_lowstate_any` for ``LowCmd_``."""
    from ddc.deploy.dds import wire
    from ddc.schemas import crc

    try:
        return wire.decode_lowcmd(data)
    except wire.WireError:
        pass
    try:
        cmd = from_idl_lowcmd((hg or hg_types()).LowCmd_.deserialize(data))
    except Exception as exc:
        raise ValueError(f"undecodable LowCmd_ sample: {exc}") from exc
    return cmd, bool(crc.crc_ok(cmd))
