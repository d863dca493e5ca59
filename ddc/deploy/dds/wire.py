"""The unitree_hg messages on the DDS wire, as numpy, without per-field Python objects.

CycloneDDS writes a ``@final`` struct as plain XCDR1: a 4-byte encapsulation header, then every member
in declaration order, each aligned to its own size relative to the payload start, with no padding at
the end of nested structs. For these types that payload is the packed C-struct image of docs/robot.md §4
(which the CRC covers) with a few padding bytes taken out, so both directions are one byte gather on
top of ``ddc.schemas.crc``'s image code:

    LowCmd  -> C image (1004 B, crc.lowcmd_image)   -> CDR payload (1000 B) -> header + payload
    payload -> C image -> CRC check + field view     -> LowState

The byte maps are computed once from a description of the types (`LOWCMD_LAYOUT`, `LOWSTATE_LAYOUT`)
by two layout walkers (C and CDR alignment rules), so nothing here is a hand-counted offset. The result
is byte-identical to what the cyclonedds Python serializer produces from the ``unitree_hg`` IdlStruct
classes (the tests compare them on random messages) but some 100x faster, which matters at 500 Hz.
XCDR2 payloads (which add DHEADERs in front of struct arrays) and big-endian ones are not decoded here:
``ddc.deploy.dds.convert.decode_*_any`` falls back to the binding's own deserializer for those.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Union

import numpy as np
import numpy.typing as npt

from ddc.schemas import crc
from ddc.schemas.messages import NUM_MOTORS, LowCmd, LowState

__all__ = [
    "CDR1_LE_HEADER",
    "LOWCMD_LAYOUT",
    "LOWSTATE_LAYOUT",
    "WireError",
    "decode_lowcmd",
    "decode_lowstate",
    "encode_lowcmd",
    "encode_lowstate",
    "image_to_lowcmd",
    "image_to_lowstate",
]

CDR1_LE_HEADER = b"\x00\x01\x00\x00"
"""Encapsulation header of little-endian plain CDR (XCDR1), what CycloneDDS writes for final types."""
_CDR1_BE = b"\x00\x00"


class WireError(ValueError):
    """A DDS payload that is not a unitree_hg message this module can read (size, encoding)."""


# A type is a list of members (name, element, count); an element is a primitive dtype string or a type.
Member = tuple[str, Union[str, "Layout"], int]
Layout = Sequence[Member]

MOTOR_CMD_LAYOUT: Layout = (
    ("mode", "u1", 1), ("q", "f4", 1), ("dq", "f4", 1), ("tau", "f4", 1), ("kp", "f4", 1), ("kd", "f4", 1),
    ("reserve", "u4", 1),
)
LOWCMD_LAYOUT: Layout = (
    ("mode_pr", "u1", 1), ("mode_machine", "u1", 1), ("motor_cmd", MOTOR_CMD_LAYOUT, NUM_MOTORS),
    ("reserve", "u4", 4), ("crc", "u4", 1),
)
"""``unitree_hg::msg::dds_::LowCmd_`` member by member (docs/robot.md §4)."""
IMU_LAYOUT: Layout = (
    ("quaternion", "f4", 4), ("gyroscope", "f4", 3), ("accelerometer", "f4", 3), ("rpy", "f4", 3),
    ("temperature", "i2", 1),
)
MOTOR_STATE_LAYOUT: Layout = (
    ("mode", "u1", 1), ("q", "f4", 1), ("dq", "f4", 1), ("ddq", "f4", 1), ("tau_est", "f4", 1),
    ("temperature", "i2", 2), ("vol", "f4", 1), ("sensor", "u4", 2), ("motorstate", "u4", 1),
    ("reserve", "u4", 4),
)
LOWSTATE_LAYOUT: Layout = (
    ("version", "u4", 2), ("mode_pr", "u1", 1), ("mode_machine", "u1", 1), ("tick", "u4", 1),
    ("imu_state", IMU_LAYOUT, 1), ("motor_state", MOTOR_STATE_LAYOUT, NUM_MOTORS),
    ("wireless_remote", "u1", 40), ("reserve", "u4", 4), ("crc", "u4", 1),
)
"""``unitree_hg::msg::dds_::LowState_`` member by member (docs/robot.md §4)."""


def _align(pos: int, a: int) -> int:
    return (pos + a - 1) // a * a


def _c_alignment(elem: str | Layout) -> int:
    if isinstance(elem, str):
        return np.dtype(elem).itemsize
    return max(_c_alignment(e) for _, e, _ in elem)


def _walk(layout: Layout, pos: int, c_rules: bool, out: list[tuple[int, int]]) -> int:
    """Append (offset, size) of every primitive in ``layout`` from ``pos``; return the end position."""
    for _, elem, count in layout:
        for _ in range(count):
            if isinstance(elem, str):
                size = np.dtype(elem).itemsize
                pos = _align(pos, min(size, 8))
                out.append((pos, size))
                pos += size
            else:
                if c_rules:
                    pos = _align(pos, _c_alignment(elem))
                pos = _walk(elem, pos, c_rules, out)
                if c_rules:  # a C struct's size is a multiple of its alignment
                    pos = _align(pos, _c_alignment(elem))
    return pos


@dataclass(frozen=True)
class _ByteMap:
    c_size: int
    cdr_size: int
    c_pos: npt.NDArray[np.intp]
    """Image byte of each payload data byte."""
    cdr_pos: npt.NDArray[np.intp]
    """Payload byte of each image data byte (same order as ``c_pos``)."""


@functools.cache
def _byte_map(which: str) -> _ByteMap:
    layout = LOWCMD_LAYOUT if which == "lowcmd" else LOWSTATE_LAYOUT
    c: list[tuple[int, int]] = []
    cdr: list[tuple[int, int]] = []
    c_end = _align(_walk(layout, 0, True, c), _c_alignment(layout))
    cdr_end = _walk(layout, 0, False, cdr)
    c_pos = np.concatenate([np.arange(o, o + s) for o, s in c])
    cdr_pos = np.concatenate([np.arange(o, o + s) for o, s in cdr])
    return _ByteMap(c_end, cdr_end, c_pos, cdr_pos)


def _image_to_payload(image: npt.NDArray[np.uint8], which: str) -> bytes:
    m = _byte_map(which)
    out = np.zeros(4 + m.cdr_size, np.uint8)
    out[:4] = np.frombuffer(CDR1_LE_HEADER, np.uint8)
    out[4 + m.cdr_pos] = image[m.c_pos]
    return out.tobytes()


def _payload_to_image(data: bytes | bytearray | memoryview, which: str) -> npt.NDArray[np.uint8]:
    m = _byte_map(which)
    raw = np.frombuffer(data, np.uint8)
    if raw.size < 4:
        raise WireError(f"{which}: {raw.size}-byte payload has no encapsulation header")
    head = bytes(raw[:2])
    if head != CDR1_LE_HEADER[:2]:
        kind = "big-endian CDR" if head == _CDR1_BE else f"encapsulation {head.hex()}"
        raise WireError(f"{which}: {kind} is not decoded by the fast path (little-endian XCDR1 only)")
    body = raw[4:]
    # a writer may pad the serialized sample to a multiple of 4 bytes
    if not m.cdr_size <= body.size <= _align(m.cdr_size, 4):
        raise WireError(f"{which}: payload of {body.size} bytes, expected {m.cdr_size}")
    image = np.zeros(m.c_size, np.uint8)
    image[m.c_pos] = body[m.cdr_pos]
    return image


def _set_crc(image: npt.NDArray[np.uint8]) -> int:
    value = crc.crc32_words(image)
    image[-4:] = np.frombuffer(np.uint32(value).astype("<u4").tobytes(), np.uint8)
    return value


def encode_lowcmd(cmd: LowCmd, *, set_crc: bool = False) -> bytes:
    """The serialized ``LowCmd_`` sample (header + XCDR1 payload) for ``cmd``: its ``crc`` field as is, or,
    with ``set_crc``, the CRC computed on the same packed image (one packing for both)."""
    image = crc.lowcmd_image(cmd)
    if set_crc:
        _set_crc(image)
    return _image_to_payload(image, "lowcmd")


def encode_lowstate(st: LowState, *, set_crc: bool = False) -> bytes:
    """The serialized ``LowState_`` sample for ``st``; ``set_crc`` as in `encode_lowcmd`."""
    image = crc.lowstate_image(st)
    if set_crc:
        _set_crc(image)
    return _image_to_payload(image, "lowstate")


def image_to_lowcmd(image: npt.NDArray[np.uint8]) -> LowCmd:
    """The `LowCmd` held in a packed 1004-byte C image (structure only; values are not checked)."""
    v = image.view(crc.LOWCMD_IMAGE_DTYPE)[0]
    m = v["motor_cmd"]
    return LowCmd.make_unchecked(
        mode_pr=int(v["mode_pr"]), mode_machine=int(v["mode_machine"]), mode=_own(m["mode"], np.uint8),
        q=_own(m["q"], np.float32), dq=_own(m["dq"], np.float32), tau=_own(m["tau"], np.float32),
        kp=_own(m["kp"], np.float32), kd=_own(m["kd"], np.float32), motor_reserve=_own(m["reserve"], np.uint32),
        reserve=_own(v["reserve"], np.uint32), crc=int(v["crc"]),
    )


def image_to_lowstate(image: npt.NDArray[np.uint8]) -> LowState:
    """The `LowState` held in a packed 2092-byte C image (structure only; values are not checked)."""
    v = image.view(crc.LOWSTATE_IMAGE_DTYPE)[0]
    imu = v["imu_state"]
    m = v["motor_state"]
    return LowState.make_unchecked(
        version=_own(v["version"], np.uint32), mode_pr=int(v["mode_pr"]), mode_machine=int(v["mode_machine"]),
        tick=int(v["tick"]), imu_quaternion=_own(imu["quaternion"], np.float32),
        imu_gyroscope=_own(imu["gyroscope"], np.float32), imu_accelerometer=_own(imu["accelerometer"], np.float32),
        imu_rpy=_own(imu["rpy"], np.float32), imu_temperature=int(imu["temperature"]),
        motor_mode=_own(m["mode"], np.uint8), q=_own(m["q"], np.float32), dq=_own(m["dq"], np.float32),
        ddq=_own(m["ddq"], np.float32), tau_est=_own(m["tau_est"], np.float32),
        motor_temperature=_own(m["temperature"], np.int16), vol=_own(m["vol"], np.float32),
        sensor=_own(m["sensor"], np.uint32), motorstate=_own(m["motorstate"], np.uint32),
        motor_reserve=_own(m["reserve"], np.uint32), wireless_remote=_own(v["wireless_remote"], np.uint8),
        reserve=_own(v["reserve"], np.uint32), crc=int(v["crc"]),
    )


def _own(a: Any, dtype: type) -> npt.NDArray[Any]:
    """A read-only, contiguous copy (the image's fields are strided views into it)."""
    out: npt.NDArray[Any] = np.array(a, dtype=dtype)
    out.flags.writeable = False
    return out


def decode_lowcmd(data: bytes | bytearray | memoryview) -> tuple[LowCmd, bool]:
    """A serialized ``LowCmd_`` sample as a `LowCmd`, and whether its CRC is right.

    Raises:
        WireError: not a little-endian XCDR1 ``LowCmd_`` of the right size.
    """
    image = _payload_to_image(data, "lowcmd")
    good = crc.crc32_words(image) == int(image[-4:].view("<u4")[0])
    return image_to_lowcmd(image), good


def decode_lowstate(data: bytes | bytearray | memoryview) -> tuple[LowState, bool]:
    """A serialized ``LowState_`` sample as a `LowState`, and whether its CRC is right.

    Raises:
        WireError: not a little-endian XCDR1 ``LowState_`` of the right size.
    """
    image = _payload_to_image(data, "lowstate")
    good = crc.crc32_words(image) == int(image[-4:].view("<u4")[0])
    return image_to_lowstate(image), good
