"""Message classes: construction checks, immutability, zeros, batching, the fast path, registration."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from schemas_strategies import messages

from ddc.schemas import (
    MESSAGE_TYPES,
    NUM_DOF,
    NUM_MOTORS,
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
    array_map_spec,
    array_spec,
    bool_spec,
    bytes_spec,
    decode,
    encode,
    float_spec,
    int_spec,
    register_message,
    str_seq_spec,
    str_spec,
)

REPO = Path(__file__).resolve().parents[2]
BATCHES: list[type[MessageBatch[Any]]] = [LowCmdBatch, LowStateBatch, SimTruthBatch]


def _type_id(value: object) -> str:
    return str(getattr(value, "NAME", value))


def _lowcmd(**overrides: Any) -> LowCmd:
    f32 = np.zeros(NUM_MOTORS, np.float32)
    fields: dict[str, Any] = dict(
        mode_machine=5, mode=np.ones(NUM_MOTORS, np.uint8), q=f32, dq=f32, tau=f32, kp=f32, kd=f32
    )
    fields.update(overrides)
    return LowCmd(**fields)


def test_constants() -> None:
    assert (NUM_MOTORS, NUM_DOF) == (35, 29)


def test_defaults_are_zero_and_read_only() -> None:
    cmd = _lowcmd()
    assert cmd.mode_pr == 0 and cmd.crc == 0
    assert cmd.reserve.shape == (4,) and not cmd.reserve.any() and not cmd.reserve.flags.writeable


@pytest.mark.parametrize("slots", [29, 36])
def test_constructor_rejects_wrong_motor_count(slots: int) -> None:
    with pytest.raises(SchemaError) as info:
        _lowcmd(q=np.zeros(slots, np.float32))
    assert info.value.field == "q" and "35" in str(info.value)


def test_constructor_rejects_wrong_dtype_without_converting() -> None:
    with pytest.raises(SchemaError) as info:
        _lowcmd(kp=np.zeros(NUM_MOTORS))  # float64
    assert info.value.field == "kp" and "float32" in str(info.value)
    with pytest.raises(SchemaError) as info:
        _lowcmd(mode=[1] * NUM_MOTORS)
    assert info.value.field == "mode"


@pytest.mark.parametrize(
    ("name", "value"), [("mode_machine", 256), ("mode_machine", -1), ("mode_machine", True), ("crc", 1.5)]
)
def test_constructor_rejects_bad_scalars(name: str, value: Any) -> None:
    with pytest.raises(SchemaError) as info:
        _lowcmd(**{name: value})
    assert info.value.field == name


def test_constructor_rejects_bad_choice_and_accepts_numpy_ints() -> None:
    with pytest.raises(SchemaError) as info:
        Episode(episode_id="e", clip_id="c", seed=0, support_side="both", start_frame=0)  # type: ignore[arg-type]
    assert info.value.field == "support_side"
    numpy_ints: dict[str, Any] = {"seed": np.int64(4), "start_frame": np.uint8(2)}
    ep = Episode(episode_id="e", clip_id="c", support_side="left", **numpy_ints)
    assert type(ep.seed) is int and ep.seed == 4 and ep.start_frame == 2


def test_construction_copies_writeable_input_and_freezes_it() -> None:
    q = np.zeros(NUM_MOTORS, np.float32)
    cmd = _lowcmd(q=q)
    q[0] = 1.0
    assert cmd.q[0] == 0.0
    assert not cmd.q.flags.writeable
    with pytest.raises(ValueError):
        cmd.q[0] = 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        cmd.mode_machine = 6  # type: ignore[misc]


def test_construction_keeps_read_only_input_as_is() -> None:
    q = np.zeros(NUM_MOTORS, np.float32)
    q.flags.writeable = False
    assert _lowcmd(q=q).q is q


def test_construction_checks_structure_not_values() -> None:
    """NaN and zero quaternions may be built (e.g. CRC vectors); the codec refuses to send them."""
    st_ = LowState.raw_zeros()
    assert not st_.imu_quaternion.any()
    nan_q = np.full(NUM_MOTORS, np.nan, np.float32)
    cmd = _lowcmd(q=nan_q)
    with pytest.raises(SchemaError):
        encode(cmd)


def test_equality_is_bit_exact() -> None:
    a = _lowcmd(q=np.full(NUM_MOTORS, np.nan, np.float32))
    assert a == dataclasses.replace(a)
    assert _lowcmd(q=np.zeros(NUM_MOTORS, np.float32)) != _lowcmd(q=np.full(NUM_MOTORS, -0.0, np.float32))
    assert _lowcmd() != LowCmdBatch.from_messages([_lowcmd()])


@pytest.mark.parametrize("cls", sorted(MESSAGE_TYPES.values(), key=_type_id), ids=_type_id)
def test_zeros_are_structurally_valid(cls: type[Message]) -> None:
    msg = cls.zeros(2) if issubclass(cls, MessageBatch) else cls.zeros()
    assert type(msg)(**msg.fields_dict()) == msg  # passes the checked constructor unchanged


def test_zeros_use_identity_quaternions_raw_zeros_do_not() -> None:
    assert LowState.zeros().imu_quaternion.tolist() == [1, 0, 0, 0]
    assert LowState.raw_zeros().imu_quaternion.tolist() == [0, 0, 0, 0]
    truth = SimTruth.zeros()
    assert (truth.body_quat[:, 0] == 1).all() and (truth.foot_quat[:, 0] == 1).all()
    assert LowStateBatch.zeros(3).imu_quaternion.tolist() == [[1, 0, 0, 0]] * 3


@pytest.mark.parametrize("batch_cls", BATCHES, ids=_type_id)
@settings(
    max_examples=15,
    deadline=None,
    # eight LowStates are a lot of random bytes: don't let the generator's budget fail the test
    suppress_health_check=[HealthCheck.data_too_large, HealthCheck.filter_too_much, HealthCheck.too_slow],
)
@given(data=st.data())
def test_from_messages_unbatch_round_trip(batch_cls: type[MessageBatch[Any]], data: st.DataObject) -> None:
    items = data.draw(st.lists(messages(batch_cls.ITEM), min_size=1, max_size=5))
    batch = batch_cls.from_messages(items)
    assert batch.k == len(items)
    assert batch.unbatch() == items
    assert batch_cls.from_messages(batch.unbatch()) == batch
    for _, value in batch.fields_dict().items():
        assert len(value) == len(items)


def test_batch_fields_have_leading_k_axis() -> None:
    batch = LowStateBatch.zeros(4)
    assert batch.q.shape == (4, 35) and batch.motor_reserve.shape == (4, 35, 4)
    assert batch.tick.shape == (4,) and batch.tick.dtype == np.uint32
    assert SimTruthBatch.zeros(2).episode_id == ("", "")


def test_batch_rejects_empty_inconsistent_and_foreign() -> None:
    with pytest.raises(SchemaError):
        LowCmdBatch.from_messages([])
    with pytest.raises(SchemaError):
        LowCmdBatch.from_messages([LowState.zeros()])  # type: ignore[list-item]
    fields = LowCmdBatch.zeros(2).fields_dict()
    fields["kd"] = np.zeros((3, NUM_MOTORS), np.float32)
    with pytest.raises(SchemaError) as info:
        LowCmdBatch(**fields)
    assert info.value.field == "kd" and "K=2" in str(info.value)
    with pytest.raises(SchemaError) as info:
        LowCmdBatch(**LowCmdBatch.zeros(0).fields_dict())
    assert "K" in str(info.value)


def test_make_unchecked_matches_checked_construction() -> None:
    ref = _lowcmd(q=np.arange(NUM_MOTORS, dtype=np.float32))
    fresh = {k: (np.array(v) if isinstance(v, np.ndarray) else v) for k, v in ref.fields_dict().items()}
    fast = LowCmd.make_unchecked(**fresh)
    assert fast == ref and not fast.q.flags.writeable
    minimal = {k: v for k, v in fresh.items() if k not in ("mode_pr", "crc", "reserve", "motor_reserve")}
    assert LowCmd.make_unchecked(**minimal) == ref  # defaults filled in
    with pytest.raises(TypeError):
        LowCmd.make_unchecked(mode_machine=5)
    with pytest.raises(TypeError):
        LowCmd.make_unchecked(**fresh, torque=1)
    swapped = {k: v for k, v in fresh.items() if k != "q"}
    with pytest.raises(TypeError):
        LowCmd.make_unchecked(**swapped, torque=fresh["q"])  # same count, wrong name


def test_replace_unchecked_leaves_the_original() -> None:
    cmd = _lowcmd()
    other = cmd.replace_unchecked(crc=7)
    assert cmd.crc == 0 and other.crc == 7 and other.q is cmd.q


# --------------------------------------------------------------------------------------------------
# Registration, and the spec kinds the robot messages do not use
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, eq=False)
class Probe(Message):
    """A test-only message exercising every field kind and a free symbolic dimension."""

    NAME: ClassVar[str] = "test.Probe"
    VERSION: ClassVar[int] = 3

    obs: NDArray[np.float32] = field(metadata=array_spec("<f4", ("T", 5), finite=True))
    """One row per step."""
    action: NDArray[np.float32] = field(metadata=array_spec("<f4", ("T", 2)))
    """Same T as obs; NaN allowed here."""
    done: NDArray[np.bool_] = field(metadata=array_spec("|b1", ("T",)))
    """Episode ends."""
    version: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """A field called version does not clash with the header."""
    type: str = field(default="x", metadata=str_spec())
    """Nor does one called type."""
    gain: float = field(default=1.0, metadata=float_spec())
    """Finite float."""
    flag: bool = field(default=False, metadata=bool_spec())
    """A bool."""
    tags: tuple[str, ...] = field(default=("a", "b"), metadata=str_seq_spec(2))
    """Fixed-length str tuple."""
    blob: bytes = field(default=b"", metadata=bytes_spec(max_len=64))
    """Opaque bytes."""
    weights: Any = field(default=None, metadata=array_map_spec(finite=True, optional=True))
    """Named tensors, or None."""
    note: str | None = field(default=None, metadata=str_spec(optional=True))
    """Optional text."""


@pytest.fixture
def probe() -> Iterator[type[Probe]]:
    """Register Probe for one test only, so registry sweeps elsewhere never see it."""
    assert "test.Probe" not in MESSAGE_TYPES
    register_message(Probe)
    try:
        yield Probe
    finally:
        del MESSAGE_TYPES["test.Probe"]


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_probe_round_trips(data: st.DataObject) -> None:
    register_message(Probe)
    try:
        msg = data.draw(messages(Probe))
        assert decode(encode(msg), Probe) == msg
    finally:
        MESSAGE_TYPES.pop("test.Probe", None)


def test_probe_rejections(probe: type[Probe]) -> None:
    t = 3
    msg = probe(obs=np.zeros((t, 5), np.float32), action=np.zeros((t, 2), np.float32), done=np.zeros(t, bool))
    assert decode(encode(msg), probe) == msg
    with pytest.raises(SchemaError) as info:
        probe(obs=np.zeros((3, 5), np.float32), action=np.zeros((4, 2), np.float32), done=np.zeros(3, bool))
    assert info.value.field == "action" and "T=3" in str(info.value)
    with pytest.raises(SchemaError) as info:
        dataclasses.replace(msg, tags=("a",))
    assert info.value.field == "tags"
    with pytest.raises(SchemaError) as info:
        dataclasses.replace(msg, blob=b"x" * 65)
    assert info.value.field == "blob"
    with pytest.raises(SchemaError) as info:
        encode(dataclasses.replace(msg, weights={"w": np.array([np.inf])}))
    assert info.value.field == "weights"
    with pytest.raises(SchemaError) as info:
        dataclasses.replace(msg, weights={"w": np.array(["text"])})
    assert info.value.field == "weights"
    nan_action = dataclasses.replace(msg, action=np.full((t, 2), np.nan, np.float32))
    assert decode(encode(nan_action), probe) == nan_action  # not finite-checked: NaN travels bit-exactly


def test_register_message_rules(probe: type[Probe]) -> None:
    assert register_message(probe) is probe  # idempotent

    @dataclass(frozen=True, kw_only=True, eq=False)
    class SameName(Message):
        NAME: ClassVar[str] = "test.Probe"
        VERSION: ClassVar[int] = 1
        x: int = field(metadata=int_spec())

    with pytest.raises(TypeError, match="already registered"):
        register_message(SameName)

    @dataclass(kw_only=True, eq=False)
    class NotFrozen(Message):
        NAME: ClassVar[str] = "test.NotFrozen"
        VERSION: ClassVar[int] = 1
        x: int = field(metadata=int_spec())

    with pytest.raises(TypeError, match="frozen"):
        register_message(NotFrozen)

    @dataclass(frozen=True, kw_only=True, eq=False)
    class NoSpec(Message):
        NAME: ClassVar[str] = "test.NoSpec"
        VERSION: ClassVar[int] = 1
        x: int = 0

    with pytest.raises(TypeError, match="metadata"):
        register_message(NoSpec)

    @dataclass(frozen=True, kw_only=True, eq=False)
    class NoName(Message):
        x: int = field(metadata=int_spec())

    with pytest.raises(TypeError, match="NAME"):
        register_message(NoName)
    assert {"test.NotFrozen", "test.NoSpec"}.isdisjoint(MESSAGE_TYPES)


def test_schema_error_keeps_field_through_pickle() -> None:
    import pickle

    err = pickle.loads(pickle.dumps(SchemaError("LowCmd.q: bad", field="q")))
    assert isinstance(err, SchemaError) and err.field == "q" and str(err) == "LowCmd.q: bad"


def test_import_is_side_effect_free() -> None:
    code = (
        "import sys, threading; import ddc.schemas as s; from ddc.schemas import crc;"
        "assert crc._position_tables.cache_info().currsize == 0, 'CRC tables built at import';"
        "assert threading.active_count() == 1;"
        "heavy = {'zenoh', 'mujoco', 'torch', 'pinocchio', 'rerun', 'onnxruntime'} & set(sys.modules);"
        "assert not heavy, heavy"
    )
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True, timeout=60)
