"""The one msgpack codec for every wire message. Never pickles.

Wire format (msgpack)::

    {"schema": SCHEMA_VERSION, "type": NAME, "version": VERSION, "fields": {name: value, ...}}

Field values: int / float / bool / str / bin / nil as msgpack scalars; a tuple of str as an array of
str; a numpy array as the map ``{"dtype": "<f4", "shape": [35], "data": <bin, C order, little-endian>}``
(``dtype`` is numpy's ``dtype.str``); a mapping of arrays as a map of such maps. Fields live under
``"fields"`` so a field may be called ``type`` or ``version`` (LowState has one).

Decoding is strict: unknown type, unknown version, missing or extra fields, wrong dtype, wrong shape
(the 35 motor slots included), out-of-range ints, NaN / Inf where not allowed and non-unit quaternions
all raise :class:`SchemaError` naming the field. Any input, random bytes included, raises nothing else.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from typing import Any, TypeVar, overload

import msgpack
import numpy as np

from ddc.schemas.messages import SCHEMA_VERSION
from ddc.schemas.spec import (
    _MAP_DTYPES,
    MESSAGE_TYPES,
    ArrayMapSpec,
    ArraySpec,
    BoolSpec,
    BytesSpec,
    FieldSpec,
    FloatSpec,
    IntSpec,
    Message,
    SchemaError,
    StrSeqSpec,
    StrSpec,
    register_message,
    validate,
)

__all__ = ["MESSAGE_TYPES", "SchemaError", "decode", "encode", "register_message"]

M = TypeVar("M", bound=Message)

_HEADER_KEYS = frozenset(("schema", "type", "version", "fields"))
_ARRAY_KEYS = frozenset(("dtype", "shape", "data"))


# --------------------------------------------------------------------------------------------------
# Encoding
# --------------------------------------------------------------------------------------------------


def _array_to_wire(arr: np.ndarray) -> dict[str, Any]:
    return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}


def _encoder(spec: FieldSpec) -> Callable[[Any], Any] | None:
    """Per-field encoder, or None where the stored value is already a msgpack value."""
    if isinstance(spec, ArraySpec):
        if spec.optional:
            return lambda v: None if v is None else _array_to_wire(v)
        return _array_to_wire
    if isinstance(spec, ArrayMapSpec):
        return lambda v: None if v is None else {k: _array_to_wire(a) for k, a in v.items()}
    if isinstance(spec, StrSeqSpec):
        return lambda v: None if v is None else list(v)
    return None


_ENC_PLANS: dict[type, tuple[tuple[str, Callable[[Any], Any] | None], ...]] = {}


def _enc_plan(cls: type[Message]) -> tuple[tuple[str, Callable[[Any], Any] | None], ...]:
    plan = _ENC_PLANS.get(cls)
    if plan is None:
        plan = tuple((name, _encoder(spec)) for name, spec in cls.schema())
        _ENC_PLANS[cls] = plan
    return plan


# --------------------------------------------------------------------------------------------------
# The fixed layout of a fixed-shape message (LowState, LowCmd, ...): a fast path, the same bytes
# --------------------------------------------------------------------------------------------------
#
# A message whose fields are all fixed-shape arrays and ints has, on the wire, the same bytes everywhere
# but in its array data and its ints: the header, the keys, each array's dtype / shape / bin header. The
# layout is that byte sequence cut into constant segments, array data (fixed length) and ints (msgpack's
# variable-length encoding). Encoding joins the pieces (the bytes `msgpack.packb` gives, checked by the
# tests); decoding matches the constant segments in place and takes the arrays as views of the input —
# whatever does not match exactly (another field order, another dtype, a float where an int goes, a
# truncated message) goes through the general path, which then accepts or rejects it with its own error.

_CONST, _ARRAY, _INT = 0, 1, 2


class _Layout:
    """The wire layout of one fixed-shape message type (see above)."""

    def __init__(self, cls: type[Message], ops: list[tuple[Any, ...]]) -> None:
        self.cls = cls
        self.ops = tuple(ops)
        # encoding: the parts to join, constants in place; the slots of the arrays and ints
        self.parts = [op[1] if op[0] == _CONST else b"" for op in ops]
        self.array_slots = tuple((i, op[1], op[2], op[3]) for i, op in enumerate(ops) if op[0] == _ARRAY)
        self.int_slots = tuple((i, op[1]) for i, op in enumerate(ops) if op[0] == _INT)


def _layout_of(cls: type[Message]) -> _Layout | None:
    """The layout of ``cls``, or None where a field is not a fixed-shape array or an int."""
    if cls.MIN_DIMS:
        return None
    ops: list[tuple[Any, ...]] = []
    const = bytearray()
    schema = cls.schema()
    head = msgpack.packb({"schema": SCHEMA_VERSION, "type": cls.NAME, "version": cls.VERSION, "fields": {}},
                         use_bin_type=True)
    # the empty fields map is the header's last byte (fixmap 0x80); the real one holds every field
    const += head[:-1] + msgpack.Packer(use_bin_type=True).pack_map_header(len(schema))
    for name, spec in schema:
        if isinstance(spec, ArraySpec):
            if spec.optional or not all(isinstance(d, int) for d in spec.shape):
                return None
            shape = tuple(int(d) for d in spec.shape)
            nbytes = math.prod(shape) * spec.dtype.itemsize
            entry = msgpack.packb({name: {"dtype": spec.dtype.str, "shape": list(shape), "data": bytes(nbytes)}},
                                  use_bin_type=True)[1:]  # without the 1-entry map header
            const += entry[: len(entry) - nbytes]
            ops.append((_CONST, bytes(const)))
            const = bytearray()
            ops.append((_ARRAY, name, spec.dtype, shape, nbytes, math.prod(shape), len(shape) == 1))
        elif type(spec) is IntSpec and not spec.optional:
            const += msgpack.packb(name, use_bin_type=True)
            ops.append((_CONST, bytes(const)))
            const = bytearray()
            ops.append((_INT, name, spec))
        else:
            return None
    if const:
        ops.append((_CONST, bytes(const)))
    return _Layout(cls, ops)


_LAYOUTS: dict[type, _Layout | None] = {}


def _layout(cls: type[Message]) -> _Layout | None:
    try:
        return _LAYOUTS[cls]
    except KeyError:
        out = _LAYOUTS[cls] = _layout_of(cls)
        return out


_FIXINT = tuple(bytes((i,)) for i in range(0x80))
"""msgpack's positive fixints, 0–127 (`msgpack.packb` for the rest)."""


def _fast_encode(msg: Message, layout: _Layout) -> bytes | None:
    """The wire bytes of ``msg`` by its layout, or None where a value does not fit it (the general path
    then encodes it)."""
    d = msg.__dict__
    parts = layout.parts.copy()
    for i, name, dtype, shape in layout.array_slots:
        arr = d[name]
        if type(arr) is not np.ndarray or (arr.dtype is not dtype and arr.dtype != dtype) or arr.shape != shape:
            return None
        parts[i] = arr.tobytes()
    for i, name in layout.int_slots:
        v = d[name]
        if type(v) is not int:
            return None
        parts[i] = _FIXINT[v] if 0 <= v < 0x80 else msgpack.packb(v)
    return b"".join(parts)


def _read_int(data: bytes, pos: int) -> tuple[int, int] | None:
    """A msgpack int at ``pos``: (value, next position), or None if another type is there."""
    b = data[pos]
    if b < 0x80:
        return b, pos + 1
    if b >= 0xE0:
        return b - 0x100, pos + 1
    size = _INT_SIZES.get(b)
    if size is None or pos + 1 + size > len(data):
        return None
    return int.from_bytes(data[pos + 1:pos + 1 + size], "big", signed=b >= 0xD0), pos + 1 + size


_INT_SIZES = {0xCC: 1, 0xCD: 2, 0xCE: 4, 0xCF: 8, 0xD0: 1, 0xD1: 2, 0xD2: 4, 0xD3: 8}


def _named_layout(data: bytes) -> _Layout | None:
    """The layout of the message type a header names (a fixed-layout type's header only)."""
    if not data.startswith(_TYPE_PREFIX):
        return None
    at = len(_TYPE_PREFIX)
    if at >= len(data) or not 0xA0 <= data[at] <= 0xBF:  # a fixstr: the names are short
        return None
    end = at + 1 + (data[at] - 0xA0)
    try:
        cls = MESSAGE_TYPES.get(data[at + 1:end].decode())
    except UnicodeDecodeError:
        return None
    return None if cls is None else _layout(cls)


# the header's bytes up to the type name: {"schema": SCHEMA_VERSION, "type": ...
_TYPE_PREFIX = msgpack.packb({"schema": SCHEMA_VERSION, "type": ""}, use_bin_type=True)[:-1]
_TYPE_PREFIX = b"\x84" + _TYPE_PREFIX[1:]  # a 4-entry map: schema, type, version, fields


def _fast_decode(data: bytes, layout: _Layout) -> Message | None:
    """The message by its layout (values checked as the general path checks them), or None where the bytes
    do not follow the layout exactly."""
    out: dict[str, Any] = {}
    pos = 0
    n = len(data)
    owner = layout.cls.NAME
    for op in layout.ops:
        kind = op[0]
        if kind == _CONST:
            seg = op[1]
            if not data.startswith(seg, pos):
                return None
            pos += len(seg)
        elif kind == _ARRAY:
            nbytes = op[4]
            if pos + nbytes > n:
                return None
            arr = np.frombuffer(data, dtype=op[2], count=op[5], offset=pos)
            out[op[1]] = arr if op[6] else arr.reshape(op[3])
            pos += nbytes
        else:
            if pos >= n:
                return None
            got = _read_int(data, pos)
            if got is None:
                return None
            try:
                out[op[1]] = op[2].check(got[0], {}, owner, op[1])
            except SchemaError:
                return None  # out of range: the general path says so
            pos = got[1]
    if pos != n:
        return None
    msg = layout.cls._from_checked(out)
    validate(msg)
    return msg


def encode(msg: Message, *, check: bool = True) -> bytes:
    """Encode a registered message to msgpack bytes.

    Args:
        msg: the message.
        check: run :func:`validate` first (finite floats, unit quaternions); a value the receiver would
            reject is refused at the sender. Turn off only for tests that need to craft bad messages.

    Raises:
        SchemaError: the type is not registered, or a value rule fails (``.field`` names it).
    """
    cls = type(msg)
    if MESSAGE_TYPES.get(getattr(cls, "NAME", None)) is not cls:  # type: ignore[arg-type]
        raise SchemaError(f"{cls.__name__} is not a registered message type", field="type")
    if check:
        validate(msg)
    layout = _layout(cls)
    if layout is not None:
        fast = _fast_encode(msg, layout)
        if fast is not None:
            return fast
    d = msg.__dict__
    fields = {}
    for name, enc in _enc_plan(cls):
        v = d[name]
        fields[name] = v if enc is None else enc(v)
    return msgpack.packb(
        {"schema": SCHEMA_VERSION, "type": cls.NAME, "version": cls.VERSION, "fields": fields},
        use_bin_type=True,
    )


# --------------------------------------------------------------------------------------------------
# Decoding
# --------------------------------------------------------------------------------------------------

# A decoder takes (wire value, dims, owner, field) and returns the value to store, or raises SchemaError.
_Decoder = Callable[[Any, dict[str, int], str, str], Any]


def _err(owner: str, field: str, detail: str) -> SchemaError:
    return SchemaError(f"{owner}.{field}: {detail}", field=field)


def _array_decoder(spec: ArraySpec) -> _Decoder:
    want_dtype = spec.dtype.str
    dtype = spec.dtype
    itemsize = dtype.itemsize
    fixed = all(isinstance(d, int) for d in spec.shape)
    want_shape = list(spec.shape) if fixed else None
    nbytes_fixed = math.prod(int(d) for d in spec.shape) * itemsize if fixed else 0
    shape_t = tuple(int(d) for d in spec.shape) if fixed else ()

    def dec(v: Any, dims: dict[str, int], owner: str, name: str) -> Any:
        if v is None and spec.optional:
            return None
        if type(v) is not dict or v.keys() != _ARRAY_KEYS:
            raise _err(owner, name, "expected an array map with keys dtype, shape, data")
        if v["dtype"] != want_dtype:
            raise _err(owner, name, f"expected dtype {want_dtype}, got {v['dtype']!r}")
        shape = v["shape"]
        data = v["data"]
        if type(data) is not bytes:
            raise _err(owner, name, "array data must be msgpack bin")
        if fixed:
            if shape != want_shape:
                raise _err(owner, name, spec.shape_error(_wire_shape(shape, owner, name), dims))
            nbytes = nbytes_fixed
            concrete = shape_t
        else:
            got = _wire_shape(shape, owner, name)
            concrete_or_none = _resolve(spec.shape, got, dims)
            if concrete_or_none != got:
                raise _err(owner, name, spec.shape_error(got, dims))
            concrete = got
            nbytes = math.prod(got) * itemsize
        if len(data) != nbytes:
            raise _err(
                owner, name, f"array data has {len(data)} bytes, shape {list(concrete)} needs {nbytes}"
            )
        return np.frombuffer(data, dtype=dtype).reshape(concrete)  # read-only: backed by bytes

    return dec


def _wire_shape(shape: Any, owner: str, name: str) -> tuple[int, ...]:
    if type(shape) is not list or not all(type(s) is int and s >= 0 for s in shape):
        raise _err(owner, name, f"array shape must be a list of non-negative ints, got {shape!r}")
    return tuple(shape)


def _resolve(
    shape: tuple[int | str, ...], got: tuple[int, ...], dims: dict[str, int]
) -> tuple[int, ...] | None:
    if len(shape) != len(got):
        return None
    return tuple(dims.setdefault(w, g) if isinstance(w, str) else w for w, g in zip(shape, got))


def _free_array(v: Any, owner: str, name: str) -> np.ndarray:
    if type(v) is not dict or v.keys() != _ARRAY_KEYS:
        raise _err(owner, name, "expected an array map with keys dtype, shape, data")
    dtype_s, data = v["dtype"], v["data"]
    if type(dtype_s) is not str or dtype_s not in _MAP_DTYPES:
        raise _err(owner, name, f"dtype {dtype_s!r} is not an allowed wire dtype")
    if type(data) is not bytes:
        raise _err(owner, name, "array data must be msgpack bin")
    shape = _wire_shape(v["shape"], owner, name)
    dtype = np.dtype(dtype_s)
    if len(data) != math.prod(shape) * dtype.itemsize:
        raise _err(
            owner,
            name,
            f"array data has {len(data)} bytes, shape {list(shape)} needs "
            f"{math.prod(shape) * dtype.itemsize}",
        )
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _decoder(spec: FieldSpec) -> _Decoder:
    if isinstance(spec, ArraySpec):
        return _array_decoder(spec)
    if isinstance(spec, IntSpec | FloatSpec | BoolSpec | StrSpec | BytesSpec):
        # The wire carries the stored Python value itself; the spec's structural check applies.
        # Bools are not ints here, nor ints floats beyond FloatSpec's exact conversion.
        def dec_scalar(v: Any, dims: dict[str, int], owner: str, name: str) -> Any:
            return spec.check(v, dims, owner, name)

        return dec_scalar
    if isinstance(spec, StrSeqSpec):

        def dec_seq(v: Any, dims: dict[str, int], owner: str, name: str) -> Any:
            if v is None and spec.optional:
                return None
            if type(v) is not list:
                raise _err(owner, name, "expected an array of str")
            return spec.check(v, dims, owner, name)

        return dec_seq
    if isinstance(spec, ArrayMapSpec):

        def dec_map(v: Any, dims: dict[str, int], owner: str, name: str) -> Any:
            if v is None and spec.optional:
                return None
            if type(v) is not dict:
                raise _err(owner, name, "expected a map of arrays")
            out = {}
            for key, item in v.items():
                arr = _free_array(item, owner, name)
                if spec.dtype is not None and arr.dtype != spec.dtype:
                    raise _err(
                        owner, name, f"[{key!r}]: expected dtype {spec.dtype.str}, got {arr.dtype.str}"
                    )
                out[key] = arr
            return types.MappingProxyType(out)

        return dec_map
    raise TypeError(f"no wire decoder for {type(spec).__name__}")


_DEC_PLANS: dict[type, tuple[tuple[str, _Decoder], ...]] = {}


def _dec_plan(cls: type[Message]) -> tuple[tuple[str, _Decoder], ...]:
    plan = _DEC_PLANS.get(cls)
    if plan is None:
        plan = tuple((name, _decoder(spec)) for name, spec in cls.schema())
        _DEC_PLANS[cls] = plan
    return plan


@overload
def decode(data: bytes | bytearray | memoryview, expect: type[M]) -> M: ...
@overload
def decode(data: bytes | bytearray | memoryview, expect: None = None) -> Message: ...
def decode(data: bytes | bytearray | memoryview, expect: type[Message] | None = None) -> Message:
    """Decode msgpack bytes into the registered message they name, checking everything.

    Args:
        data: the encoded message.
        expect: if given, the message must be of exactly this type.

    Returns:
        The message; its arrays are read-only views of ``data``'s decoded buffers.

    Raises:
        SchemaError: for any malformed, unknown, mistyped or out-of-spec input; ``.field`` names the
            offending field (``"type"``, ``"version"`` or ``"schema"`` for the header, ``None`` when the
            bytes are not a message at all).
    """
    if type(data) is bytes:
        layout = _layout(expect) if expect is not None else _named_layout(data)
        if layout is not None:
            fast = _fast_decode(data, layout)
            if fast is not None:
                return fast
    if not isinstance(data, bytes | bytearray | memoryview):
        raise SchemaError(f"expected bytes, got {type(data).__name__}", field=None)
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # msgpack raises several unrelated types on bad input
        raise SchemaError(f"not a msgpack message: {type(exc).__name__}: {exc}", field=None) from None
    if type(obj) is not dict:
        raise SchemaError(f"expected a msgpack map, got {type(obj).__name__}", field=None)
    keys = obj.keys()
    if keys != _HEADER_KEYS:
        missing = sorted(_HEADER_KEYS - keys)
        if missing:
            raise SchemaError(f"{missing[0]}: missing from the message header", field=missing[0])
        extra = sorted(str(k) for k in keys - _HEADER_KEYS)
        raise SchemaError(f"{extra[0]}: unknown key in the message header", field=extra[0])
    schema_v = obj["schema"]
    if type(schema_v) is not int or schema_v != SCHEMA_VERSION:
        raise SchemaError(
            f"schema: unknown wire schema {schema_v!r} (this build reads {SCHEMA_VERSION})", field="schema"
        )
    name = obj["type"]
    cls = MESSAGE_TYPES.get(name) if type(name) is str else None
    if cls is None:
        raise SchemaError(f"type: unknown message type {name!r}", field="type")
    if expect is not None and cls is not expect:
        want = getattr(expect, "NAME", getattr(expect, "__name__", repr(expect)))
        raise SchemaError(f"type: expected a {want} message, got {name}", field="type")
    version = obj["version"]
    if type(version) is not int or version != cls.VERSION:
        raise SchemaError(
            f"{name}.version: unknown version {version!r} (this build reads {cls.VERSION})", field="version"
        )
    wire = obj["fields"]
    if type(wire) is not dict:
        raise SchemaError(f"{name}.fields: must be a map", field="fields")
    plan = _dec_plan(cls)
    if len(wire) != len(plan) or any(n not in wire for n, _ in plan):
        _field_set_error(cls, wire)
    out: dict[str, Any] = {}
    dims: dict[str, int] = {}
    current = "fields"
    try:
        for current, dec in plan:
            out[current] = dec(wire[current], dims, name, current)
        current = "fields"
        if cls.MIN_DIMS:
            cls._check_dims(dims)
        msg = cls._from_checked(out)
        validate(msg)
    except SchemaError:
        raise
    except Exception as exc:  # a safety net: malformed input must never escape as another error type
        raise SchemaError(
            f"{name}.{current}: malformed value ({type(exc).__name__}: {exc})", field=current
        ) from None
    return msg


def _field_set_error(cls: type[Message], wire: dict[Any, Any]) -> None:
    names = [n for n, _ in cls.schema()]
    for n in names:
        if n not in wire:
            raise SchemaError(f"{cls.NAME}.{n}: missing field", field=n)
    extra = sorted(str(k) for k in wire if k not in set(names))
    raise SchemaError(f"{cls.NAME}.{extra[0]}: unknown field", field=extra[0])
