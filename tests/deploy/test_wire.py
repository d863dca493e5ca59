"""The unitree_hg wire codec against the cyclonedds binding's own serializer, and against the C-image CRC."""

from __future__ import annotations

import numpy as np
import pytest

from ddc.deploy.dds import convert, wire
from ddc.deploy.dds.unitree_hg import LowCmd_, LowState_, hg_types
from ddc.schemas import crc
from ddc.schemas.build import lowcmd_from_targets
from ddc.schemas.messages import LowCmd, LowState


def _random_state(rng: np.random.Generator) -> LowState:
    q = rng.normal(size=4)
    f = lambda *s: rng.normal(size=s).astype(np.float32)  # noqa: E731
    u = lambda *s: rng.integers(0, 2**32, size=s, dtype=np.uint64).astype(np.uint32)  # noqa: E731
    st = LowState(
        version=u(2), mode_pr=int(rng.integers(0, 2)), mode_machine=int(rng.integers(0, 256)),
        tick=int(rng.integers(0, 2**32)), imu_quaternion=(q / np.linalg.norm(q)).astype(np.float32),
        imu_gyroscope=f(3), imu_accelerometer=f(3), imu_rpy=f(3), imu_temperature=int(rng.integers(-300, 300)),
        motor_mode=rng.integers(0, 256, 35).astype(np.uint8), q=f(35), dq=f(35), ddq=f(35), tau_est=f(35),
        motor_temperature=rng.integers(-3000, 3000, (35, 2)).astype(np.int16), vol=f(35), sensor=u(35, 2),
        motorstate=u(35), motor_reserve=u(35, 4), wireless_remote=rng.integers(0, 256, 40).astype(np.uint8),
        reserve=u(4), crc=0,
    )
    return crc.with_crc(st)


def _random_cmd(rng: np.random.Generator) -> LowCmd:
    v = [rng.normal(size=29) for _ in range(5)]
    cmd = lowcmd_from_targets(*v, mode_machine=int(rng.integers(0, 256)),
                              reserve=rng.integers(0, 2**32, 4, dtype=np.uint64).astype(np.uint32))
    return crc.with_crc(cmd.replace_unchecked(mode_pr=1))


def _same(a: object, b: object) -> bool:
    return all(np.array_equal(getattr(a, n), getattr(b, n)) for n, _ in type(a).schema())  # type: ignore[attr-defined]


@pytest.mark.parametrize("seed", range(5))
def test_lowstate_bytes_equal_the_binding_serializer_and_round_trip(seed: int) -> None:
    st = _random_state(np.random.default_rng(seed))
    ours = wire.encode_lowstate(st)
    theirs = convert.to_idl_lowstate(st).serialize()
    assert len(ours) == 4 + 2088 and ours == theirs
    back, good = wire.decode_lowstate(theirs)
    assert good and _same(back, st)
    assert _same(convert.from_idl_lowstate(LowState_.deserialize(ours)), st)


@pytest.mark.parametrize("seed", range(5))
def test_lowcmd_bytes_equal_the_binding_serializer_and_round_trip(seed: int) -> None:
    cmd = _random_cmd(np.random.default_rng(seed))
    ours = wire.encode_lowcmd(cmd)
    assert len(ours) == 4 + 1000 and ours == convert.to_idl_lowcmd(cmd).serialize()
    back, good = wire.decode_lowcmd(ours)
    assert good and _same(back, cmd)
    assert _same(convert.from_idl_lowcmd(LowCmd_.deserialize(ours)), cmd)


def test_crc_is_checked_on_decode_and_computed_on_encode() -> None:
    cmd = _random_cmd(np.random.default_rng(7))
    bad = cmd.replace_unchecked(crc=cmd.crc ^ 0x10)
    assert wire.decode_lowcmd(wire.encode_lowcmd(bad))[1] is False
    fixed, good = wire.decode_lowcmd(wire.encode_lowcmd(bad, set_crc=True))
    assert good and fixed.crc == cmd.crc
    # docs/robot.md §4 vector: the all-zero LowState
    img = np.zeros(crc.LOWSTATE_IMAGE_SIZE, np.uint8)
    st0 = wire.image_to_lowstate(img)
    _, good0 = wire.decode_lowstate(wire.encode_lowstate(st0, set_crc=True))
    assert good0 and crc.lowstate_crc(st0) == 0xD64BB04A


def test_a_flipped_payload_bit_fails_the_crc() -> None:
    st = _random_state(np.random.default_rng(3))
    data = bytearray(wire.encode_lowstate(st))
    data[4 + 500] ^= 0x01
    assert wire.decode_lowstate(bytes(data))[1] is False


def test_bad_payloads_are_refused_with_a_clear_error() -> None:
    st = _random_state(np.random.default_rng(4))
    good = wire.encode_lowstate(st)
    with pytest.raises(wire.WireError, match="expected 2088"):
        wire.decode_lowstate(good[:-8])
    with pytest.raises(wire.WireError, match="little-endian XCDR1"):
        wire.decode_lowstate(b"\x00\x00\x00\x00" + good[4:])
    with pytest.raises(wire.WireError, match="no encapsulation header"):
        wire.decode_lowcmd(b"\x00")
    xcdr2 = convert.to_idl_lowstate(st).serialize(use_version_2=True)
    with pytest.raises(wire.WireError):
        wire.decode_lowstate(xcdr2)


def test_type_names_and_flavours() -> None:
    byte, u8 = hg_types("byte"), hg_types("uint8")
    assert LowCmd_.__idl_typename__ == "unitree_hg.msg.dds_.LowCmd_"
    assert byte.LowState_ is LowState_ and u8.LowState_ is not LowState_
    assert u8.LowState_.__idl_typename__ == LowState_.__idl_typename__
    # same bytes on the wire, different XTypes identifiers
    st = _random_state(np.random.default_rng(5))
    assert convert.to_idl_lowstate(st, u8).serialize() == wire.encode_lowstate(st)
    assert u8.LowState_.__idl__.get_type_id() != LowState_.__idl__.get_type_id()
    with pytest.raises(ValueError, match="uint8_as"):
        hg_types("int8")  # type: ignore[arg-type]
