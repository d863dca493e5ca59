"""The G1 CRC32: test vectors, the packed image layout, and the fast path against a bitwise reference."""

from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from schemas_strategies import messages

from ddc.schemas import (
    LOWCMD_IMAGE_SIZE,
    LOWSTATE_IMAGE_SIZE,
    NUM_DOF,
    NUM_MOTORS,
    LowCmd,
    LowCmdBatch,
    LowState,
    LowStateBatch,
    crc32_words,
    crc32_words_batch,
    crc_ok,
    lowcmd_crc,
    lowstate_crc,
    pack_lowcmd,
    pack_lowstate,
    with_crc,
)

LOWCMD_FMT = "<2B2x" + "B3x5fI" * 35 + "5I"
LOWSTATE_FMT = "<2I2B2xI" + "13fh2x" + "B3x4f2hf7I" * 35 + "40B5I"


def reference_crc(image: bytes) -> int:
    """The word-wise CRC exactly as docs/robot.md §4 states it, one bit at a time (slow, obviously right)."""
    words = struct.unpack(f"<{len(image) // 4}I", image)[:-1]
    crc = 0xFFFFFFFF
    for word in words:
        for bit in range(31, -1, -1):
            top = crc & 0x80000000
            crc = (crc << 1) & 0xFFFFFFFF
            if top:
                crc ^= 0x04C11DB7
            if (word >> bit) & 1:
                crc ^= 0x04C11DB7
    return crc


def example_lowcmd() -> LowCmd:
    """docs/robot.md §4 vector 2: mode_machine 5, motors 0-28 on, q = float32(0.1 i), kp 60 (legs) / 40, kd 1."""
    i = np.arange(NUM_MOTORS)
    used = i < NUM_DOF
    return LowCmd(
        mode_machine=5,
        mode=used.astype(np.uint8),
        q=np.where(used, 0.1 * i, 0.0).astype(np.float32),  # float32(0.1 * i), rounded once from float64
        dq=np.zeros(NUM_MOTORS, np.float32),
        tau=np.zeros(NUM_MOTORS, np.float32),
        kp=np.where(used, np.where(i < 12, 60.0, 40.0), 0.0).astype(np.float32),
        kd=used.astype(np.float32),
    )


def test_vector_zero_lowcmd() -> None:
    assert lowcmd_crc(LowCmd.raw_zeros()) == 0xFE172F9F


def test_vector_example_lowcmd() -> None:
    assert lowcmd_crc(example_lowcmd()) == 0x3A4863A2


def test_vector_zero_lowstate() -> None:
    assert lowstate_crc(LowState.raw_zeros()) == 0xD64BB04A


def test_vectors_match_reference() -> None:
    assert reference_crc(pack_lowcmd(example_lowcmd())) == 0x3A4863A2
    assert reference_crc(pack_lowstate(LowState.raw_zeros())) == 0xD64BB04A


def test_image_sizes() -> None:
    assert LOWCMD_IMAGE_SIZE == struct.calcsize(LOWCMD_FMT) == 1004
    assert LOWSTATE_IMAGE_SIZE == struct.calcsize(LOWSTATE_FMT) == 2092


def _lowcmd_struct(cmd: LowCmd) -> bytes:
    values: list[object] = [cmd.mode_pr, cmd.mode_machine]
    for m in range(NUM_MOTORS):
        values += [cmd.mode[m], cmd.q[m], cmd.dq[m], cmd.tau[m], cmd.kp[m], cmd.kd[m], cmd.motor_reserve[m]]
    values += [*cmd.reserve, cmd.crc]
    return struct.pack(LOWCMD_FMT, *[v.item() if isinstance(v, np.generic) else v for v in values])


def _lowstate_struct(s: LowState) -> bytes:
    values: list[object] = [*s.version, s.mode_pr, s.mode_machine, s.tick]
    values += [*s.imu_quaternion, *s.imu_gyroscope, *s.imu_accelerometer, *s.imu_rpy, s.imu_temperature]
    for m in range(NUM_MOTORS):
        values += [
            s.motor_mode[m],
            s.q[m],
            s.dq[m],
            s.ddq[m],
            s.tau_est[m],
            *s.motor_temperature[m],
            s.vol[m],
        ]
        values += [*s.sensor[m], s.motorstate[m], *s.motor_reserve[m]]
    values += [*s.wireless_remote, *s.reserve, s.crc]
    return struct.pack(LOWSTATE_FMT, *[v.item() if isinstance(v, np.generic) else v for v in values])


@settings(max_examples=15, deadline=None)
@given(messages(LowCmd))
def test_pack_lowcmd_matches_struct_format(cmd: LowCmd) -> None:
    assert pack_lowcmd(cmd) == _lowcmd_struct(cmd)


@settings(max_examples=15, deadline=None)
@given(messages(LowState))
def test_pack_lowstate_matches_struct_format(st_: LowState) -> None:
    assert pack_lowstate(st_) == _lowstate_struct(st_)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 24).flatmap(lambda n: st.binary(min_size=4 * n, max_size=4 * n)))
def test_fast_crc_matches_reference_on_random_images(image: bytes) -> None:
    assert crc32_words(image) == reference_crc(image)


@settings(max_examples=5, deadline=None)
@given(messages(LowState))
def test_fast_crc_matches_reference_on_lowstate(st_: LowState) -> None:
    assert lowstate_crc(st_) == reference_crc(pack_lowstate(st_))


def test_the_zlib_and_table_methods_agree_on_full_size_images() -> None:
    from ddc.schemas.crc import crc32_words_table

    rng = np.random.default_rng(7)
    for size in (LOWCMD_IMAGE_SIZE, LOWSTATE_IMAGE_SIZE, 8):
        images = rng.integers(0, 256, (6, size), dtype=np.uint8)
        want = [crc32_words_table(row) for row in images]
        assert [crc32_words(row) for row in images] == want
        assert crc32_words_batch(images).tolist() == want
    assert crc32_words(images[0]) == reference_crc(images[0].tobytes())


def test_crc_input_forms_agree() -> None:
    image = pack_lowstate(LowState.zeros())
    as_array = np.frombuffer(image, np.uint8)
    expected = crc32_words(image)
    assert (
        crc32_words(bytearray(image)) == crc32_words(memoryview(image)) == crc32_words(as_array) == expected
    )
    assert crc32_words_batch(np.stack([as_array, as_array])).tolist() == [expected, expected]


@pytest.mark.parametrize("bad", [b"", b"abc", b"abcdefg"])
def test_crc_rejects_bad_lengths(bad: bytes) -> None:
    with pytest.raises(ValueError):
        crc32_words(bad)


def test_crc_of_one_word_image_is_init() -> None:
    assert crc32_words(b"\x01\x02\x03\x04") == 0xFFFFFFFF


def _flip_one_bit(value: object, bit: int) -> object:
    if isinstance(value, np.ndarray):
        raw = bytearray(value.tobytes())
        raw[(bit // 8) % len(raw)] ^= 1 << (bit % 8)
        return np.frombuffer(bytes(raw), value.dtype).reshape(value.shape)
    assert isinstance(value, int)
    return value ^ (1 << (bit % 8))


@pytest.mark.parametrize("cls", [LowCmd, LowState])
@settings(max_examples=20, deadline=None)
@given(data=st.data())
def test_with_crc_then_any_one_bit_flip_fails(
    cls: type[LowCmd] | type[LowState], data: st.DataObject
) -> None:
    msg = with_crc(data.draw(messages(cls)))
    assert crc_ok(msg)
    assert not crc_ok(dataclasses.replace(msg, crc=msg.crc ^ 1))
    name = data.draw(st.sampled_from([n for n, _ in cls.schema() if n != "crc"]))
    bit = data.draw(st.integers(0, 8 * 4 * 35 - 1))
    flipped = msg.replace_unchecked(**{name: _flip_one_bit(getattr(msg, name), bit)})
    assert not crc_ok(flipped), name


def test_with_crc_returns_a_copy() -> None:
    msg = LowState.zeros()
    signed = with_crc(msg)
    assert msg.crc == 0 and signed.crc == lowstate_crc(msg) and signed is not msg
    assert crc_ok(signed) and not crc_ok(msg)


@settings(max_examples=10, deadline=None)
@given(data=st.data())
def test_batch_crc_is_per_env(data: st.DataObject) -> None:
    for batch_cls, crc_fn in ((LowStateBatch, lowstate_crc), (LowCmdBatch, lowcmd_crc)):
        batch = data.draw(messages(batch_cls))
        per_env = [crc_fn(m) for m in batch.unbatch()]  # type: ignore[operator]
        assert crc_fn(batch).tolist() == per_env  # type: ignore[operator]
        signed = with_crc(batch)  # type: ignore[call-overload]
        assert crc_ok(signed).all()
        assert all(crc_ok(m) for m in signed.unbatch())
