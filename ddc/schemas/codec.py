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
