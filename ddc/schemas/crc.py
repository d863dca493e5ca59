"""The CRC32 the Unitree G1 checks on ``LowCmd`` / ``LowState`` (docs/robot.md §4).

The message is packed into its little-endian, 4-byte-aligned C-struct image (not the DDS wire bytes),
read as u32 words; the CRC covers every word but the last (the ``crc`` field itself). Algorithm: init
0xFFFFFFFF, polynomial 0x04C11DB7, each word fed MSB first, no reflection, no final XOR - i.e.
CRC-32/MPEG-2 over each word's bytes in the order b3 b2 b1 b0.

Speed: the CRC register update is linear over GF(2), so for a fixed image length n,
``crc(image) = Z^n(0xFFFFFFFF) XOR (XOR over bytes i of C[i, image[i]])`` where ``C[i, v]`` is the
register contribution of byte value ``v`` at image position ``i`` followed by zeros to the end. ``C`` is
a (n, 256) uint32 table built lazily once per length (about 2 MB and a few ms for LowState), after which
one CRC is a numpy gather plus an XOR reduction, and K images (a batch) cost one gather of K rows.

Faster still, and what `crc32_words` uses: this CRC (MSB first, no reflection) of a byte stream equals the
bit-reversed zlib CRC-32 (reflected, same polynomial, final XOR undone) of the stream with every byte's
bits reversed, so one C pass does it — the words' bytes reordered b3 b2 b1 b0 and bit-reversed by one
`bytes.translate`, then `zlib.crc32`. The table method stays as the reference the tests compare with.
"""

from __future__ import annotations

import functools
import zlib
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

from ddc.schemas.messages import NUM_MOTORS, LowCmd, LowCmdBatch, LowState, LowStateBatch

__all__ = [
    "LOWCMD_IMAGE_DTYPE",
    "LOWCMD_IMAGE_SIZE",
    "LOWSTATE_IMAGE_DTYPE",
    "LOWSTATE_IMAGE_SIZE",
    "crc32_words",
    "crc32_words_batch",
    "crc_ok",
    "lowcmd_crc",
    "lowcmd_image",
    "lowstate_crc",
    "lowstate_image",
    "pack_lowcmd",
    "pack_lowstate",
    "with_crc",
]

_POLY = 0x04C11DB7
_INIT = 0xFFFFFFFF
_MASK = 0xFFFFFFFF


def _struct_dtype(fields: list[tuple[str, Any, int]], itemsize: int) -> np.dtype[Any]:
    names, formats, offsets = zip(*fields)
    return np.dtype(
        {"names": list(names), "formats": list(formats), "offsets": list(offsets), "itemsize": itemsize}
    )


# C-struct images, byte for byte the formats of docs/robot.md §4:
#   MotorCmd_   'B3x5fI'                 28 bytes
#   LowCmd_     '<2B2x' + 35 MotorCmd_ + '5I'       1004 bytes
#   MotorState_ 'B3x4f2hf7I'             56 bytes (7I = sensor[2], motorstate, reserve[4])
#   LowState_   '<2I2B2xI' + '13fh2x' + 35 MotorState_ + '40B5I'   2092 bytes
_MOTOR_CMD_DTYPE = _struct_dtype(
    [
        ("mode", "|u1", 0),
        ("q", "<f4", 4),
        ("dq", "<f4", 8),
        ("tau", "<f4", 12),
        ("kp", "<f4", 16),
        ("kd", "<f4", 20),
        ("reserve", "<u4", 24),
    ],
    28,
)
LOWCMD_IMAGE_DTYPE = _struct_dtype(
    [
        ("mode_pr", "|u1", 0),
        ("mode_machine", "|u1", 1),
        ("motor_cmd", (_MOTOR_CMD_DTYPE, (NUM_MOTORS,)), 4),
        ("reserve", ("<u4", (4,)), 4 + 28 * NUM_MOTORS),
        ("crc", "<u4", 20 + 28 * NUM_MOTORS),
    ],
    24 + 28 * NUM_MOTORS,
)
"""numpy structured dtype of the packed ``LowCmd_`` C-struct image."""
LOWCMD_IMAGE_SIZE = LOWCMD_IMAGE_DTYPE.itemsize
"""1004 bytes."""

_MOTOR_STATE_DTYPE = _struct_dtype(
    [
        ("mode", "|u1", 0),
        ("q", "<f4", 4),
        ("dq", "<f4", 8),
        ("ddq", "<f4", 12),
        ("tau_est", "<f4", 16),
        ("temperature", ("<i2", (2,)), 20),
        ("vol", "<f4", 24),
        ("sensor", ("<u4", (2,)), 28),
        ("motorstate", "<u4", 36),
        ("reserve", ("<u4", (4,)), 40),
    ],
    56,
)
_IMU_DTYPE = _struct_dtype(
    [
        ("quaternion", ("<f4", (4,)), 0),
        ("gyroscope", ("<f4", (3,)), 16),
        ("accelerometer", ("<f4", (3,)), 28),
        ("rpy", ("<f4", (3,)), 40),
        ("temperature", "<i2", 52),
    ],
    56,
)
_MOTORS_END = 72 + 56 * NUM_MOTORS
LOWSTATE_IMAGE_DTYPE = _struct_dtype(
    [
        ("version", ("<u4", (2,)), 0),
        ("mode_pr", "|u1", 8),
        ("mode_machine", "|u1", 9),
        ("tick", "<u4", 12),
        ("imu_state", _IMU_DTYPE, 16),
        ("motor_state", (_MOTOR_STATE_DTYPE, (NUM_MOTORS,)), 72),
        ("wireless_remote", ("|u1", (40,)), _MOTORS_END),
        ("reserve", ("<u4", (4,)), _MOTORS_END + 40),
        ("crc", "<u4", _MOTORS_END + 56),
    ],
    _MOTORS_END + 60,
)
"""numpy structured dtype of the packed ``LowState_`` C-struct image."""
LOWSTATE_IMAGE_SIZE = LOWSTATE_IMAGE_DTYPE.itemsize
"""2092 bytes."""


# --------------------------------------------------------------------------------------------------
# Packing
# --------------------------------------------------------------------------------------------------


def lowcmd_image(cmd: LowCmd | LowCmdBatch) -> NDArray[np.uint8]:
    """The packed C-struct image(s): uint8 array of shape (1004,) or (K, 1004) for a batch."""
    k = cmd.q.shape[:-1]
    img = np.zeros(k, LOWCMD_IMAGE_DTYPE)
    img["mode_pr"] = cmd.mode_pr
    img["mode_machine"] = cmd.mode_machine
    motors = img["motor_cmd"]
    motors["mode"] = cmd.mode
    motors["q"] = cmd.q
    motors["dq"] = cmd.dq
    motors["tau"] = cmd.tau
    motors["kp"] = cmd.kp
    motors["kd"] = cmd.kd
    motors["reserve"] = cmd.motor_reserve
    img["reserve"] = cmd.reserve
    img["crc"] = cmd.crc
    return img.reshape(-1).view(np.uint8).reshape((*k, LOWCMD_IMAGE_SIZE))


def lowstate_image(st: LowState | LowStateBatch) -> NDArray[np.uint8]:
    """The packed C-struct image(s): uint8 array of shape (2092,) or (K, 2092) for a batch."""
    k = st.q.shape[:-1]
    img = np.zeros(k, LOWSTATE_IMAGE_DTYPE)
    img["version"] = st.version
    img["mode_pr"] = st.mode_pr
    img["mode_machine"] = st.mode_machine
    img["tick"] = st.tick
    imu = img["imu_state"]
    imu["quaternion"] = st.imu_quaternion
    imu["gyroscope"] = st.imu_gyroscope
    imu["accelerometer"] = st.imu_accelerometer
    imu["rpy"] = st.imu_rpy
    imu["temperature"] = st.imu_temperature
    motors = img["motor_state"]
    motors["mode"] = st.motor_mode
    motors["q"] = st.q
    motors["dq"] = st.dq
    motors["ddq"] = st.ddq
    motors["tau_est"] = st.tau_est
    motors["temperature"] = st.motor_temperature
    motors["vol"] = st.vol
    motors["sensor"] = st.sensor
    motors["motorstate"] = st.motorstate
    motors["reserve"] = st.motor_reserve
    img["wireless_remote"] = st.wireless_remote
    img["reserve"] = st.reserve
    img["crc"] = st.crc
    return img.reshape(-1).view(np.uint8).reshape((*k, LOWSTATE_IMAGE_SIZE))


def pack_lowcmd(cmd: LowCmd) -> bytes:
    """The 1004-byte little-endian C-struct image of ``cmd`` (``'<2B2x' + 'B3x5fI'*35 + '5I'``)."""
    return lowcmd_image(cmd).tobytes()


def pack_lowstate(st: LowState) -> bytes:
    """The 2092-byte C-struct image of ``st`` (``'<2I2B2xI' + '13fh2x' + 'B3x4f2hf7I'*35 + '40B5I'``)."""
    return lowstate_image(st).tobytes()


# --------------------------------------------------------------------------------------------------
# CRC
# --------------------------------------------------------------------------------------------------


@functools.cache
def _byte_table() -> NDArray[np.uint32]:
    """MSB-first CRC-32 table: register after feeding byte v into a zero register."""
    reg = np.arange(256, dtype=np.uint32) << np.uint32(24)
    for _ in range(8):
        top = (reg >> np.uint32(31)).astype(bool)
        reg = (reg << np.uint32(1)) ^ np.where(top, np.uint32(_POLY), np.uint32(0))
    return reg


@functools.lru_cache(maxsize=8)
def _position_tables(n_bytes: int) -> tuple[NDArray[np.uint32], NDArray[np.intp], int]:
    """For images whose CRC covers ``n_bytes``: flat contribution table, row offsets and the init term."""
    table = _byte_table()
    contrib = np.empty((n_bytes, 256), np.uint32)
    row = table.copy()  # stream position n-1: the byte is followed by nothing
    contrib[n_bytes - 1] = row
    for pos in range(n_bytes - 2, -1, -1):
        row = (row << np.uint32(8)) ^ table[row >> np.uint32(24)]  # one more zero byte after it
        contrib[pos] = row
    # The stream feeds each little-endian word as b3 b2 b1 b0: image byte i sits at stream position
    # 4 * (i // 4) + 3 - i % 4 (the map is its own inverse).
    i = np.arange(n_bytes)
    stream_pos = 4 * (i // 4) + 3 - i % 4
    flat = np.ascontiguousarray(contrib[stream_pos]).reshape(-1)
    flat.flags.writeable = False
    offsets = np.arange(n_bytes, dtype=np.intp) * 256
    offsets.flags.writeable = False
    reg = _INIT
    tab = [int(v) for v in table]
    for _ in range(n_bytes):  # the init value pushed through n zero bytes
        reg = ((reg << 8) & _MASK) ^ tab[reg >> 24]
    return flat, offsets, reg


def _as_u8(image: bytes | bytearray | memoryview | NDArray[np.uint8]) -> NDArray[np.uint8]:
    if isinstance(image, np.ndarray):
        if image.dtype != np.uint8:
            raise ValueError(f"expected a uint8 image, got dtype {image.dtype}")
        return image
    return np.frombuffer(image, dtype=np.uint8)


_BIT_REVERSED = bytes(int(f"{v:08b}"[::-1], 2) for v in range(256))
"""``bytes.translate`` table: each byte with its bits in reverse order."""


def _reverse32(v: int) -> int:
    """The 32 bits of ``v`` in reverse order (each byte's bits reversed, the bytes in reverse order)."""
    return int.from_bytes(v.to_bytes(4, "little").translate(_BIT_REVERSED), "big")


def _stream(words: NDArray[np.uint8]) -> bytes:
    """The bytes zlib sees for ``words`` (whole little-endian u32 words, any leading shape): b3 b2 b1 b0 per
    word, each byte's bits reversed."""
    return words.view("<u4").astype(">u4").tobytes().translate(_BIT_REVERSED)


def _crc_stream(words: NDArray[np.uint8]) -> int:
    """The CRC of ``words`` (a contiguous uint8 array of whole little-endian u32 words, CRC word excluded)."""
    return _reverse32(zlib.crc32(_stream(words)) ^ _MASK)


def crc32_words_table(image: bytes | bytearray | memoryview | NDArray[np.uint8]) -> int:
    """`crc32_words` by the position-table method (the reference implementation; slower)."""
    data = _as_u8(image)
    if data.ndim != 1 or data.size % 4 or data.size < 4:
        raise ValueError(f"image must be a 1-d multiple of 4 bytes, got shape {data.shape}")
    n = data.size - 4
    if n == 0:
        return _INIT
    flat, offsets, init_term = _position_tables(n)
    return int(np.bitwise_xor.reduce(flat[offsets + data[:n]])) ^ init_term


def crc32_words(image: bytes | bytearray | memoryview | NDArray[np.uint8]) -> int:
    """CRC32 of a packed image: all u32 words but the last (which holds the CRC itself).

    Args:
        image: the little-endian C-struct image; its length must be a positive multiple of 4.

    Returns:
        The CRC as an int in [0, 2**32).
    """
    data = _as_u8(image)
    if data.ndim != 1 or data.size % 4 or data.size < 4:
        raise ValueError(f"image must be a 1-d multiple of 4 bytes, got shape {data.shape}")
    if data.size == 4:
        return _INIT
    return _crc_stream(np.ascontiguousarray(data[:-4]))


def crc32_words_batch(images: NDArray[np.uint8]) -> NDArray[np.uint32]:
    """:func:`crc32_words` of each row of a (K, n) uint8 array; returns (K,) uint32."""
    data = _as_u8(images)
    if data.ndim != 2 or data.shape[1] % 4 or data.shape[1] < 4:
        raise ValueError(f"images must be (K, multiple of 4 bytes), got shape {data.shape}")
    if data.shape[1] == 4:
        return np.full(data.shape[0], _INIT, np.uint32)
    body = np.ascontiguousarray(data[:, :-4])
    n = body.shape[1]
    stream = memoryview(_stream(body))  # every row's stream at once; each row's CRC over its slice
    return np.fromiter((_reverse32(zlib.crc32(stream[i : i + n]) ^ _MASK) for i in range(0, len(stream), n)),
                       np.uint32, count=data.shape[0])


@overload
def lowcmd_crc(cmd: LowCmd) -> int: ...
@overload
def lowcmd_crc(cmd: LowCmdBatch) -> NDArray[np.uint32]: ...
def lowcmd_crc(cmd: LowCmd | LowCmdBatch) -> int | NDArray[np.uint32]:
    """The CRC the G1 expects in ``cmd.crc`` (per env, as (K,) uint32, for a batch)."""
    img = lowcmd_image(cmd)
    return crc32_words(img) if img.ndim == 1 else crc32_words_batch(img)


@overload
def lowstate_crc(st: LowState) -> int: ...
@overload
def lowstate_crc(st: LowStateBatch) -> NDArray[np.uint32]: ...
def lowstate_crc(st: LowState | LowStateBatch) -> int | NDArray[np.uint32]:
    """The CRC the robot sends in ``st.crc`` (per env, as (K,) uint32, for a batch)."""
    img = lowstate_image(st)
    return crc32_words(img) if img.ndim == 1 else crc32_words_batch(img)


def _crc_of(msg: LowCmd | LowState | LowCmdBatch | LowStateBatch) -> int | NDArray[np.uint32]:
    if isinstance(msg, LowCmd | LowCmdBatch):
        return lowcmd_crc(msg)
    if isinstance(msg, LowState | LowStateBatch):
        return lowstate_crc(msg)
    raise TypeError(f"no CRC is defined for {type(msg).__name__}")


@overload
def with_crc(msg: LowCmd) -> LowCmd: ...
@overload
def with_crc(msg: LowState) -> LowState: ...
@overload
def with_crc(msg: LowCmdBatch) -> LowCmdBatch: ...
@overload
def with_crc(msg: LowStateBatch) -> LowStateBatch: ...
def with_crc(
    msg: LowCmd | LowState | LowCmdBatch | LowStateBatch,
) -> LowCmd | LowState | LowCmdBatch | LowStateBatch:
    """A copy of ``msg`` with its ``crc`` field set to the correct CRC (per env for a batch)."""
    return msg.replace_unchecked(crc=_crc_of(msg))


@overload
def crc_ok(msg: LowCmd | LowState) -> bool: ...
@overload
def crc_ok(msg: LowCmdBatch | LowStateBatch) -> NDArray[np.bool_]: ...
def crc_ok(msg: LowCmd | LowState | LowCmdBatch | LowStateBatch) -> bool | NDArray[np.bool_]:
    """Whether ``msg.crc`` matches its content (a (K,) bool array for a batch)."""
    crc = _crc_of(msg)
    if isinstance(crc, np.ndarray):
        return np.asarray(crc == msg.crc)
    return crc == msg.crc
