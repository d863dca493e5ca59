"""The msgpack codec: bit-exact round trips of every registered type, and strict, typed rejection."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemas_strategies import messages

from ddc.schemas import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Episode,
    LowCmd,
    LowCmdBatch,
    LowState,
    LowStateBatch,
    Message,
    MessageBatch,
    SchemaError,
    SimTruth,
    SimTruthBatch,
    decode,
    encode,
)
from ddc.schemas.spec import ArraySpec, FloatSpec


def _type_id(value: object) -> str:
    return str(getattr(value, "NAME", value))


ALL_TYPES = sorted(MESSAGE_TYPES.values(), key=_type_id)
ROBOT_TYPES: list[type[Message]] = [LowCmd, LowState, SimTruth, LowCmdBatch, LowStateBatch, SimTruthBatch]


def _zeros(cls: type[Message]) -> Message:
    return cls.zeros(3) if issubclass(cls, MessageBatch) else cls.zeros()


def _wire(msg: Message) -> dict[str, Any]:
    return msgpack.unpackb(encode(msg), raw=False)


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _rejects(data: bytes, field: str | None, *, expect: type[Message] | None = None) -> SchemaError:
    with pytest.raises(SchemaError) as info:
        decode(data, expect)
    assert info.value.field == field, str(info.value)
    if field is not None:
        assert field in str(info.value)
    return info.value


def _mutated(msg: Message, edit: Callable[[dict[str, Any]], None]) -> bytes:
    wire = _wire(msg)
    edit(wire)
    return _pack(wire)


# --------------------------------------------------------------------------------------------------
# Round trips
# --------------------------------------------------------------------------------------------------


def test_registry_holds_the_robot_messages() -> None:
    expected: list[type[Message]] = [*ROBOT_TYPES, Episode]
    for cls in expected:
        assert MESSAGE_TYPES[cls.NAME] is cls


@pytest.mark.parametrize("cls", ALL_TYPES, ids=_type_id)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_every_registered_type_round_trips_bit_exactly(cls: type[Message], data: st.DataObject) -> None:
    msg = data.draw(messages(cls))
    encoded = encode(msg)
    back = decode(encoded, expect=cls)
    assert type(back) is cls
    assert back == msg
    assert encode(back) == encoded  # canonical: same message, same bytes


@pytest.mark.parametrize("cls", ALL_TYPES, ids=_type_id)
def test_zeros_round_trip(cls: type[Message]) -> None:
    msg = _zeros(cls)
    assert decode(encode(msg)) == msg


def test_decoded_arrays_are_read_only() -> None:
    back = decode(encode(LowState.zeros()), LowState)
    assert not back.q.flags.writeable
    with pytest.raises(ValueError):
        back.q[0] = 1.0


def test_episode_optional_state_round_trips() -> None:
    base = Episode(episode_id="e1", clip_id="c7", seed=3, support_side="right", start_frame=10)
    assert decode(encode(base), Episode) == base and base.init_qpos is None and base.env == 0
    qpos = np.zeros(36)
    qpos[2], qpos[3] = 0.76, 1.0
    full = Episode(
        episode_id="e2", clip_id="c7", seed=0, support_side="left", start_frame=0, init_qpos=qpos, env=5
    )
    assert decode(encode(full), Episode) == full


# --------------------------------------------------------------------------------------------------
# Garbage in: only SchemaError out
# --------------------------------------------------------------------------------------------------


def _decode_or_schema_error(data: bytes) -> None:
    with contextlib.suppress(SchemaError):  # anything else escaping fails the test
        decode(data)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=256))
def test_random_bytes_raise_only_schema_error(data: bytes) -> None:
    _decode_or_schema_error(data)


_msgpack_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=8)
    | st.binary(max_size=16),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


@settings(max_examples=200, deadline=None)
@given(_msgpack_values)
def test_random_msgpack_values_raise_only_schema_error(obj: Any) -> None:
    _decode_or_schema_error(_pack(obj))


@pytest.mark.parametrize("cls", ROBOT_TYPES, ids=_type_id)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_junk_in_any_field_raises_schema_error_naming_it(cls: type[Message], data: st.DataObject) -> None:
    msg = _zeros(cls)
    name = data.draw(st.sampled_from([n for n, _ in cls.schema()]))
    junk = data.draw(_msgpack_values)
    wire = _wire(msg)
    wire["fields"][name] = junk
    try:
        back = decode(_pack(wire))
    except SchemaError as exc:
        assert exc.field == name, str(exc)
    else:  # the junk happened to be a valid value of that field
        assert type(back) is cls


@pytest.mark.parametrize("cls", [LowCmd, LowState, SimTruth, Episode, LowStateBatch], ids=_type_id)
def test_every_truncation_raises_schema_error(cls: type[Message]) -> None:
    data = encode(_zeros(cls))
    for n in range(len(data)):
        with pytest.raises(SchemaError):
            decode(data[:n])


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_corrupted_bytes_raise_only_schema_error(data: st.DataObject) -> None:
    raw = bytearray(encode(LowState.zeros()))
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    _decode_or_schema_error(bytes(raw))


@pytest.mark.parametrize("thing", [None, 3, "text", [1, 2]])
def test_non_bytes_input_raises_schema_error(thing: Any) -> None:
    with pytest.raises(SchemaError):
        decode(thing)


# --------------------------------------------------------------------------------------------------
# Each rejection, with the field named
# --------------------------------------------------------------------------------------------------


def test_rejects_unknown_type() -> None:
    _rejects(_mutated(LowCmd.zeros(), lambda w: w.update(type="ddc.NoSuchThing")), "type")


def test_rejects_unknown_version() -> None:
    err = _rejects(_mutated(LowCmd.zeros(), lambda w: w.update(version=2)), "version")
    assert "2" in str(err)


def test_rejects_unknown_wire_schema() -> None:
    _rejects(_mutated(LowCmd.zeros(), lambda w: w.update(schema=SCHEMA_VERSION + 1)), "schema")


def test_rejects_header_key_problems() -> None:
    _rejects(_mutated(LowCmd.zeros(), lambda w: w.pop("version")), "version")
    _rejects(_mutated(LowCmd.zeros(), lambda w: w.update(extra=1)), "extra")
    _rejects(_mutated(LowCmd.zeros(), lambda w: w.update(fields=[])), "fields")
    _rejects(_pack([1, 2, 3]), None)


def test_rejects_wrong_expected_type() -> None:
    _rejects(encode(LowCmd.zeros()), "type", expect=LowState)
    _rejects(encode(LowStateBatch.zeros(2)), "type", expect=LowState)


def test_rejects_missing_field() -> None:
    _rejects(_mutated(LowState.zeros(), lambda w: w["fields"].pop("tau_est")), "tau_est")


def test_rejects_extra_field() -> None:
    _rejects(_mutated(LowState.zeros(), lambda w: w["fields"].update(torque=1)), "torque")


def _set_array(name: str, dtype: str, shape: list[int]) -> Callable[[dict[str, Any]], None]:
    def edit(w: dict[str, Any]) -> None:
        w["fields"][name] = {"dtype": dtype, "shape": shape, "data": np.zeros(shape, dtype).tobytes()}

    return edit


def test_rejects_wrong_dtype() -> None:
    err = _rejects(_mutated(LowCmd.zeros(), _set_array("q", "<f8", [35])), "q")
    assert "<f4" in str(err)
    _rejects(_mutated(LowState.zeros(), _set_array("motor_temperature", "<i4", [35, 2])), "motor_temperature")


@pytest.mark.parametrize("slots", [29, 36, 0])
@pytest.mark.parametrize("name", ["q", "kp", "mode"])
def test_rejects_wrong_motor_count(name: str, slots: int) -> None:
    dtype = LowCmd.zeros().fields_dict()[name].dtype.str
    err = _rejects(_mutated(LowCmd.zeros(), _set_array(name, dtype, [slots])), name)
    assert "35" in str(err)


def test_rejects_wrong_shape_of_2d_and_batched_fields() -> None:
    _rejects(_mutated(LowState.zeros(), _set_array("motor_temperature", "<i2", [35, 3])), "motor_temperature")
    _rejects(_mutated(LowState.zeros(), _set_array("motor_temperature", "<i2", [70])), "motor_temperature")
    err = _rejects(_mutated(LowStateBatch.zeros(2), _set_array("q", "<f4", [2, 29])), "q")
    assert "35" in str(err)
    err = _rejects(_mutated(LowStateBatch.zeros(2), _set_array("dq", "<f4", [3, 35])), "dq")
    assert "K=2" in str(err)


def test_rejects_batch_of_zero_envs() -> None:
    def empty(w: dict[str, Any]) -> None:
        for name, value in w["fields"].items():
            if isinstance(value, dict):
                shape = [0, *value["shape"][1:]]
                w["fields"][name] = {"dtype": value["dtype"], "shape": shape, "data": b""}
            else:
                w["fields"][name] = []

    with pytest.raises(SchemaError) as info:
        decode(_mutated(SimTruthBatch.zeros(1), empty))
    assert info.value.field is not None and "K" in str(info.value)


def test_rejects_array_payload_problems() -> None:
    def short_data(w: dict[str, Any]) -> None:
        w["fields"]["q"]["data"] = w["fields"]["q"]["data"][:-1]

    _rejects(_mutated(LowCmd.zeros(), short_data), "q")
    _rejects(_mutated(LowCmd.zeros(), lambda w: w["fields"]["q"].update(data="text")), "q")
    _rejects(_mutated(LowCmd.zeros(), lambda w: w["fields"]["q"].update(shape="35")), "q")
    _rejects(_mutated(LowCmd.zeros(), lambda w: w["fields"]["q"].update(order="C")), "q")
    _rejects(_mutated(LowCmd.zeros(), lambda w: w["fields"].update(q=[0.0] * 35)), "q")


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("mode_machine", 256),
        ("mode_machine", -1),
        ("crc", 2**32),
        ("mode_pr", True),
        ("crc", 1.0),
        ("crc", "0"),
    ],
)
def test_rejects_bad_scalars(name: str, value: Any) -> None:
    _rejects(_mutated(LowCmd.zeros(), lambda w: w["fields"].update({name: value})), name)


def test_rejects_bad_scalar_kinds_elsewhere() -> None:
    ep = Episode(episode_id="e", clip_id="c", seed=1, support_side="left", start_frame=0)
    _rejects(_mutated(ep, lambda w: w["fields"].update(support_side="both")), "support_side")
    _rejects(_mutated(ep, lambda w: w["fields"].update(seed=-1)), "seed")
    _rejects(_mutated(ep, lambda w: w["fields"].update(clip_id=b"c")), "clip_id")
    _rejects(_mutated(SimTruth.zeros(), lambda w: w["fields"].update(sim_time="0")), "sim_time")
    _rejects(_mutated(SimTruthBatch.zeros(2), lambda w: w["fields"].update(episode_id=["a"])), "episode_id")


def _finite_fields(cls: type[Message]) -> list[str]:
    return [
        n for n, s in cls.schema() if isinstance(s, ArraySpec | FloatSpec) and getattr(s, "finite", False)
    ]


NON_FINITE_CASES = [
    (cls, name, bad) for cls in ROBOT_TYPES for name in _finite_fields(cls) for bad in (np.nan, np.inf)
]


@pytest.mark.parametrize(("cls", "name", "bad"), NON_FINITE_CASES, ids=_type_id)
def test_rejects_non_finite_in_every_float_field(cls: type[Message], name: str, bad: float) -> None:
    msg = _zeros(cls)
    value = msg.fields_dict()[name]
    if isinstance(value, float):
        broken = msg.replace_unchecked(**{name: bad})
    else:
        arr = np.array(value)
        arr.flat[arr.size // 2] = bad
        broken = msg.replace_unchecked(**{name: arr})
    with pytest.raises(SchemaError) as info:
        encode(broken)
    assert info.value.field == name
    _rejects(encode(broken, check=False), name)


QUAT_CASES = [
    (LowState, "imu_quaternion"),
    (SimTruth, "base_quat"),
    (SimTruth, "body_quat"),
    (SimTruth, "foot_quat"),
    (LowStateBatch, "imu_quaternion"),
    (SimTruthBatch, "body_quat"),
]


@pytest.mark.parametrize(("cls", "name"), QUAT_CASES)
@pytest.mark.parametrize("scale", [0.0, 0.5, 1.0 + 2e-3, 2.0])
def test_rejects_non_unit_quaternion(cls: type[Message], name: str, scale: float) -> None:
    msg = _zeros(cls)
    arr = np.array(msg.fields_dict()[name])
    arr.reshape(-1, 4)[-1] *= scale
    broken = msg.replace_unchecked(**{name: arr})
    with pytest.raises(SchemaError) as info:
        encode(broken)
    assert info.value.field == name and "norm" in str(info.value)
    _rejects(encode(broken, check=False), name)


def test_accepts_quaternion_within_tolerance() -> None:
    q = np.array([1.0 + 5e-4, 0.0, 0.0, 0.0], np.float32)
    msg = LowState.zeros().replace_unchecked(imu_quaternion=q)
    assert decode(encode(msg), LowState) == msg


def test_raw_zero_lowstate_cannot_travel() -> None:
    with pytest.raises(SchemaError) as info:
        encode(LowState.raw_zeros())
    assert info.value.field == "imu_quaternion"


def test_encode_refuses_unregistered_types() -> None:
    class NotRegistered(LowCmd):
        pass

    with pytest.raises(SchemaError) as info:
        encode(NotRegistered.zeros())
    assert info.value.field == "type"


# --------------------------------------------------------------------------------------------------
# the fixed-layout fast path (LowState, LowCmd) is the general path, byte for byte and verdict for verdict


@contextlib.contextmanager
def _general_path_only() -> Any:
    """The codec with its fixed-layout fast path switched off."""
    from ddc.schemas import codec

    saved = dict(codec._LAYOUTS)
    for cls in MESSAGE_TYPES.values():
        codec._LAYOUTS[cls] = None
    try:
        yield
    finally:
        codec._LAYOUTS.clear()
        codec._LAYOUTS.update(saved)


def _verdict(data: bytes, expect: type[Message] | None) -> tuple[str, Any]:
    try:
        return "ok", decode(data, expect)
    except SchemaError as exc:
        return "error", (str(exc), exc.field)


def test_fixed_layout_types_are_the_robot_messages() -> None:
    from ddc.schemas import codec

    assert {cls for cls in MESSAGE_TYPES.values() if codec._layout(cls) is not None} >= {LowState, LowCmd}


@pytest.mark.parametrize("cls", [LowState, LowCmd], ids=_type_id)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fast_path_gives_the_general_paths_bytes_and_messages(cls: type[Message], data: st.DataObject) -> None:
    """Random messages (ints across msgpack's 1-, 2-, 3-, 5- and 9-byte forms): the same bytes out, the same
    message back, with or without the expected type."""
    msg = data.draw(messages(cls))
    fast = encode(msg)
    with _general_path_only():
        general = encode(msg)
        back_general = decode(general, cls)
    assert fast == general
    for expect in (cls, None):
        back = decode(fast, expect)
        assert type(back) is cls and back == back_general
        assert all(not v.flags.writeable for v in back.__dict__.values() if isinstance(v, np.ndarray))


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_fast_path_gives_the_general_paths_verdict_on_corrupted_bytes(data: st.DataObject) -> None:
    """A valid LowState or LowCmd with a few bytes changed, cut or extended: the fast path accepts exactly
    what the general path accepts (the same message) and leaves every rejection to it (the same error)."""
    cls = data.draw(st.sampled_from([LowState, LowCmd]))
    raw = bytearray(encode(data.draw(messages(cls))))
    for _ in range(data.draw(st.integers(1, 3))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.sampled_from(["none", "short", "long"]))
    blob = bytes(raw[:-1]) if cut == "short" else bytes(raw) + b"\x00" if cut == "long" else bytes(raw)
    expect = data.draw(st.sampled_from([cls, None]))
    fast = _verdict(blob, expect)
    with _general_path_only():
        general = _verdict(blob, expect)
    assert fast == general
