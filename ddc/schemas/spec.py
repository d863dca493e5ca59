"""Field specs, the :class:`Message` base class and the message registry.

Every wire message is a frozen, keyword-only dataclass deriving from :class:`Message`. Each field is
declared as ``dataclasses.field(metadata=<one of the *_spec helpers below>)``, which attaches a *field
spec* (dtype, shape, value rules) to the dataclass field. The spec serves three purposes at once:

- construction-time structural checks (``__post_init__``): type, dtype, shape, integer range, choices;
- value checks (:func:`validate`): finiteness and unit quaternions, run by the codec on every encode and
  decode (see "Two levels of checking" below);
- the codec's wire plan: which field is an array, of which dtype and shape.

Shapes may contain symbolic dimensions (strings such as ``"K"`` or ``"T"``): every field using the same
name must agree on its size within one message, and ``Message.MIN_DIMS`` can put a floor under it
(batched messages require ``K >= 1``).

Two levels of checking
    ``__post_init__`` checks *structure* only. Value rules (no NaN/Inf, unit quaternions) are checked by
    :func:`validate`, which :func:`ddc.schemas.codec.encode` and :func:`ddc.schemas.codec.decode` always
    run. This keeps construction cheap and lets the all-bytes-zero C-struct image (``raw_zeros()``, whose
    IMU quaternion is 0) exist for CRC test vectors, while such a message can never travel.

Registering a new message type (e.g. in ``trainer/``)::

    from dataclasses import dataclass, field

    @register_message
    @dataclass(frozen=True, kw_only=True, eq=False)
    class RolloutChunk(Message):
        NAME: ClassVar[str] = "ddc.RolloutChunk"
        VERSION: ClassVar[int] = 1
        obs: NDArray[np.float32] = field(metadata=array_spec("<f4", ("T", 463), finite=True))
        \"\"\"Actor observations, one row per env step.\"\"\"
        policy_version: int = field(default=0, metadata=int_spec("<i8", lo=0))
        \"\"\"Version of the policy that acted.\"\"\"

``eq=False`` keeps the bit-exact ``__eq__`` of :class:`Message`; ``frozen=True, kw_only=True`` are required.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import struct
import types
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar, Generic, Self, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MESSAGE_TYPES",
    "QUAT_NORM_TOL",
    "ArrayMapSpec",
    "ArraySpec",
    "BoolSpec",
    "BytesSpec",
    "FieldSpec",
    "FloatSpec",
    "IntSpec",
    "Message",
    "MessageBatch",
    "SchemaError",
    "StrSeqSpec",
    "StrSpec",
    "array_map_spec",
    "array_spec",
    "bool_spec",
    "bytes_spec",
    "float_spec",
    "frozen_zeros",
    "int_spec",
    "register_message",
    "str_seq_spec",
    "str_spec",
    "validate",
]

QUAT_NORM_TOL = 1e-3
"""A quaternion field is rejected when ``abs(norm(q) - 1)`` exceeds this."""
_NORM2_LO = (1.0 - QUAT_NORM_TOL) ** 2
_NORM2_HI = (1.0 + QUAT_NORM_TOL) ** 2

_SPEC_KEY = "ddc.schemas.spec"

# Dtypes an ``array_map_spec`` field may carry on the wire (numeric only: never objects).
_MAP_DTYPES: frozenset[str] = frozenset(
    np.dtype(d).str
    for d in ("|b1", "|i1", "<i2", "<i4", "<i8", "|u1", "<u2", "<u4", "<u8", "<f2", "<f4", "<f8")
)


class SchemaError(ValueError):
    """The one error a malformed, mistyped or out-of-spec message raises.

    Attributes:
        field: name of the offending field (``"type"``, ``"version"``, ``"schema"`` for header problems;
            ``None`` when the bytes are not a message at all).
    """

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field

    def __reduce__(self) -> tuple[Any, ...]:
        return (_make_schema_error, (str(self), self.field))


def _make_schema_error(message: str, field: str | None) -> SchemaError:
    return SchemaError(message, field=field)


def _err(owner: str, field: str, detail: str) -> SchemaError:
    return SchemaError(f"{owner}.{field}: {detail}", field=field)


# --------------------------------------------------------------------------------------------------
# Field specs
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FieldSpec:
    """Base of all field specs."""

    optional: bool = False
    """``None`` is an allowed value."""

    def check(self, value: Any, dims: dict[str, int], owner: str, name: str) -> Any:
        """Structural check at construction; returns the value to store (never a changed value)."""
        raise NotImplementedError

    def zero(self, dims: Mapping[str, int], identity: bool) -> Any:
        """The zero value of this field (used by ``zeros()`` / ``raw_zeros()``)."""
        raise NotImplementedError

    def batched(self) -> FieldSpec:
        """The spec of the same field with a leading batch axis ``K``."""
        raise TypeError(f"{type(self).__name__} fields cannot be batched")

    @property
    def has_value_rules(self) -> bool:
        """Whether :func:`validate` has anything to check on this field."""
        return False

    def check_values(self, value: Any, owner: str, name: str) -> None:
        """Value check (finiteness, unit quaternions); raises :class:`SchemaError`."""


def _resolve_shape(
    shape: tuple[int | str, ...], actual: tuple[int, ...], dims: dict[str, int]
) -> tuple[int, ...] | None:
    """Expected concrete shape given ``actual`` (binding new symbolic dims), or None if ndim differs."""
    if len(shape) != len(actual):
        return None
    out = []
    for want, got in zip(shape, actual):
        if isinstance(want, str):
            out.append(dims.setdefault(want, got))
        else:
            out.append(want)
    return tuple(out)


def _shape_text(shape: tuple[int | str, ...]) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


@dataclasses.dataclass(frozen=True)
class ArraySpec(FieldSpec):
    """A numpy array of one fixed dtype and shape (entries may be symbolic dimension names)."""

    dtype: np.dtype[Any] = dataclasses.field(default_factory=lambda: np.dtype("<f8"))
    """Declared dtype, little-endian (the wire byte order)."""
    shape: tuple[int | str, ...] = ()
    """Declared shape; a string entry is a symbolic dimension shared by fields of one message."""
    finite: bool = False
    """Reject NaN / Inf (float dtypes only)."""
    unit_quat: bool = False
    """The last axis (size 4) is a quaternion whose norm must be 1 within ``QUAT_NORM_TOL``."""

    def shape_error(self, got: tuple[int, ...], dims: Mapping[str, int]) -> str:
        want = _shape_text(self.shape)
        bound = {d: dims[d] for d in self.shape if isinstance(d, str) and d in dims}
        if bound:
            want += " with " + ", ".join(f"{k}={v}" for k, v in bound.items())
        text = f"expected shape {want}, got {_shape_text(got)}"
        for want_d, got_d in zip(self.shape, got):
            if isinstance(want_d, int) and want_d != got_d and want_d == 35:
                text += " (expected 35 motor slots: the 29 DoF use slots 0-28, slots 29-34 are unused)"
                break
        return text

    def check(self, value: Any, dims: dict[str, int], owner: str, name: str) -> Any:
        if value is None and self.optional:
            return None
        if not isinstance(value, np.ndarray):
            raise _err(
                owner,
                name,
                f"expected a numpy array of dtype {self.dtype} and shape {_shape_text(self.shape)}, "
                f"got {type(value).__name__}",
            )
        if value.dtype != self.dtype:
            raise _err(
                owner,
                name,
                f"expected dtype {self.dtype} ({self.dtype.str}), got {value.dtype} ({value.dtype.str}); "
                f"convert explicitly, e.g. np.asarray(x, dtype=np.{self.dtype.name})",
            )
        if _resolve_shape(self.shape, value.shape, dims) != value.shape:
            raise _err(owner, name, self.shape_error(value.shape, dims))
        if type(value) is not np.ndarray:
            value = value.view(np.ndarray)
        if value.flags.writeable:
            value = value.copy()
            value.flags.writeable = False
        return value

    def zero(self, dims: Mapping[str, int], identity: bool) -> Any:
        if self.optional:
            return None
        shape = tuple(dims.get(d, 0) if isinstance(d, str) else d for d in self.shape)
        arr = np.zeros(shape, self.dtype)
        if identity and self.unit_quat:
            arr[..., 0] = 1
        arr.flags.writeable = False
        return arr

    def batched(self) -> ArraySpec:
        if self.optional:
            raise TypeError("optional fields cannot be batched")
        return dataclasses.replace(self, shape=("K", *self.shape))

    @property
    def has_value_rules(self) -> bool:
        return (self.finite or self.unit_quat) and self.dtype.kind == "f"

    def check_values(self, value: Any, owner: str, name: str) -> None:
        if value is None:
            return
        if self.finite:
            self.check_finite(value, owner, name)
        if self.unit_quat:
            self.check_unit_quat(value, owner, name)

    def check_finite(self, value: NDArray[Any], owner: str, name: str) -> None:
        """Raise unless every element is finite."""
        if not np.isfinite(value).all():
            bad = np.argwhere(~np.isfinite(value))
            where = tuple(int(i) for i in bad[0]) if bad.size else ()
            raise _err(owner, name, f"non-finite value (NaN/Inf) at index {where}")

    def check_unit_quat(self, value: NDArray[Any], owner: str, name: str) -> None:
        """Raise unless every quaternion (last axis) has norm within ``QUAT_NORM_TOL`` of 1."""
        if not value.size:
            return
        if value.ndim == 1:  # one quaternion (a LowState's): a dot product, without einsum's overhead
            v = value.astype(np.float64, copy=False)
            n2 = float(v @ v)
            if _NORM2_LO <= n2 <= _NORM2_HI:
                return
        norm2 = np.einsum("...i,...i->...", value, value, dtype=np.float64)
        if ((norm2 < _NORM2_LO) | (norm2 > _NORM2_HI)).any():
            off = np.abs(np.sqrt(norm2) - 1.0)
            worst = float(np.sqrt(norm2.flat[int(np.argmax(off))]))
            raise _err(
                owner, name, f"quaternion (w, x, y, z) norm {worst:.6g} is not 1 (tolerance {QUAT_NORM_TOL})"
            )


@dataclasses.dataclass(frozen=True)
class IntSpec(FieldSpec):
    """A Python ``int`` within ``[lo, hi]`` (by default the range of ``dtype``)."""

    dtype: np.dtype[Any] = dataclasses.field(default_factory=lambda: np.dtype("<i8"))
    """The integer dtype the value fits (and its batched array uses)."""
    lo: int | None = None
    """Lower bound (default: dtype minimum)."""
    hi: int | None = None
    """Upper bound (default: dtype maximum)."""

    @functools.cached_property
    def bounds(self) -> tuple[int, int]:
        """Inclusive ``(lo, hi)``."""
        info = np.iinfo(self.dtype)
        return (int(info.min) if self.lo is None else self.lo, int(info.max) if self.hi is None else self.hi)

    def check(self, value: Any, dims: dict[str, int], owner: str, name: str) -> Any:
        if value is None and self.optional:
            return None
        if type(value) is not int:
            if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
                raise _err(owner, name, f"expected an int, got {type(value).__name__}")
            value = int(value)  # same value, plain Python int (what msgpack carries)
        lo, hi = self.bounds
        if not lo <= value <= hi:
            raise _err(owner, name, f"value {value} outside [{lo}, {hi}] ({self.dtype.name})")
        return value

    def zero(self, dims: Mapping[str, int], identity: bool) -> Any:
        return None if self.optional else max(0, self.bounds[0])

    def batched(self) -> ArraySpec:
        if self.optional:
            raise TypeError("optional fields cannot be batched")
        return ArraySpec(dtype=self.dtype, shape=("K",))


@dataclasses.dataclass(frozen=True)
class FloatSpec(FieldSpec):
    """A Python ``float`` (ints and numpy floats are accepted and stored as the same float value)."""

    finite: bool = True
    """Reject NaN / Inf."""

    def check(self, value: Any, dims: dict[str, int], owner: str, name: str) -> Any:
        if value is None and self.optional:
            return None
        if type(value) is not float:
            if isinstance(value, bool | np.bool_) or not isinstance(
                value, float | int | np.floating | np.integer
            ):
                raise _err(owner, name, f"expected a float, got {type(value).__name__}")
            value = float(value)
        return value

    def zero(self, dims: Mapping[str, int], identity: bool) -> Any:
        return None if self.optional else 0.0

    def batched(self) -> ArraySpec:
        if self.optional:
            raise TypeError("optional fields cannot be batched")
        return ArraySpec(dtype=np.dtype("<f8"), shape=("K",), finite=self.finite)

    @property
    def has_value_rules(self) -> bool:
        return self.finite

    def check_values(self, value: Any, owner: str, name: str) -> None:
        if value is not None and self.finite and not math.isfinite(value):
            raise _err(owner, name, f"non-finite value {value}")


@dataclasses.dataclass(frozen=True)
class BoolSpec(FieldSpec):
    """A Python ``bool``."""

    def check(self, value: Any, dims: dict[str, int], owner: str, name: str) -> Any:
        if value is None and self.optional:
            return None
        if type(value) is not bool:
            if not isinstance(value, np.bool_):
                raise _err(owner, name, f"expected a bool, got {type(value).__name__}")
            value = bool(value)
        return value

    def zero(self, dims: Mapping[str, int], identity: bool) -> Any:
        return None if self.optional else False

    def batched(self) -> ArraySpec:
        if self.optional:
            raise TypeError("optional fields cannot be batched")
        return ArraySpec(dtype=np.dtype("|b1"), shape=("K",))


@dataclasses.dataclass(frozen=True)
class StrSpec(FieldSpec):
    """A Python ``str``, optionally one of ``choices``."""

    choices: tuple[str, ...] | None = None
    """Allowed values (a ``Literal``), or None for any string."""

    def check(self, value: Any, dims: dict[str, int], owner: str, name: str) -> Any:
        if value is None and self.optional:
            return None
        if not isinstance(value, str):
            raise _err(owner, name, f"expected a str, got {type(value).__name__}")
        if self.choices is not None and value not in self.choices:
            raise _err(owner, name, f"expected one of {list(self.choices)}, got {value!r}")
        return value

    def zero(self, dims: Mapping[str, int], identity: bool) -> Any:
        if self.optional:
            return None
        return self.choices[0] if self.choices else ""

    def batched(self) -> StrSeqSpec:
        if self.optional:
            raise TypeError("optional fields cannot be batched")
        return StrSeqSpec(length="K", choices=self.choices)


@dataclasses.dataclass(frozen=True)
class StrSeqSpec(FieldSpec):
    """A tuple of ``str`` whose length is a fixed or symbolic dimension (stored as a tuple)."""

    length: int | str = "K"
    """Fixed length or symbolic dimension name."""
    choices: tuple[str, ...] | None = None
    """Allowed values of each element, or None for any string."""

    def check(self, value: Any, dims: dict[str, int], owner: str, name: str) -> Any:
        if value is None and self.optional:
            return None
        if not isinstance(value, tuple | list) or not all(isinstance(v, str) for v in value):
            raise _err(owner, name, f"expected a tuple of str, got {type(value).__name__}")
        want = _resolve_shape((self.length,), (len(value),), dims)
        if want != (len(value),):
            raise _err(owner, name, f"expected length {want[0] if want else self.length}, got {len(value)}")
        if self.choices is not None:
            for v in value:
                if v not in self.choices:
                    raise _err(owner, name, f"expected elements in {list(self.choices)}, got {v!r}")
        return tuple(value)

    def zero(self, dims: Mapping[str, int], identity: bool) -> Any:
        if self.optional:
            return None
        n = dims.get(self.length, 0) if isinstance(self.length, str) else self.length
        return ((self.choices[0] if self.choices else ""),) * n


@dataclasses.dataclass(frozen=True)
class BytesSpec(FieldSpec):
    """Opaque ``bytes`` (e.g. a serialized ONNX file). Never unpickled by this package."""

    max_len: int | None = None
    """Upper bound on the length, or None."""

    def check(self, value: Any, dims: dict[str, int], owner: str, name: str) -> Any:
        if value is None and self.optional:
            return None
        if not isinstance(value, bytes | bytearray | memoryview):
            raise _err(owner, name, f"expected bytes, got {type(value).__name__}")
        value = bytes(value)
        if self.max_len is not None and len(value) > self.max_len:
            raise _err(owner, name, f"length {len(value)} exceeds {self.max_len}")
        return value

    def zero(self, dims: Mapping[str, int], identity: bool) -> Any:
        return None if self.optional else b""


@dataclasses.dataclass(frozen=True)
class ArrayMapSpec(FieldSpec):
    """A mapping ``str -> numpy array`` of numeric dtypes and free shapes (e.g. named weight tensors).

    Stored as a read-only mapping of read-only arrays.
    """

    dtype: np.dtype[Any] | None = None
    """If set, every array must have this dtype."""
    finite: bool = False
    """Reject NaN / Inf in float arrays."""

    def check(self, value: Any, dims: dict[str, int], owner: str, name: str) -> Any:
        if value is None and self.optional:
            return None
        if not isinstance(value, Mapping):
            raise _err(owner, name, f"expected a mapping of str to numpy arrays, got {type(value).__name__}")
        out: dict[str, NDArray[Any]] = {}
        for key, arr in value.items():
            if not isinstance(key, str):
                raise _err(owner, name, f"keys must be str, got {type(key).__name__}")
            if not isinstance(arr, np.ndarray):
                raise _err(owner, name, f"[{key!r}]: expected a numpy array, got {type(arr).__name__}")
            if arr.dtype.str not in _MAP_DTYPES:
                raise _err(owner, name, f"[{key!r}]: dtype {arr.dtype.str} is not an allowed wire dtype")
            if self.dtype is not None and arr.dtype != self.dtype:
                raise _err(owner, name, f"[{key!r}]: expected dtype {self.dtype}, got {arr.dtype}")
            if type(arr) is not np.ndarray:
                arr = arr.view(np.ndarray)
            if arr.flags.writeable:
                arr = arr.copy()
                arr.flags.writeable = False
            out[key] = arr
        return types.MappingProxyType(out)

    def zero(self, dims: Mapping[str, int], identity: bool) -> Any:
        return None if self.optional else types.MappingProxyType({})

    @property
    def has_value_rules(self) -> bool:
        return self.finite

    def check_values(self, value: Any, owner: str, name: str) -> None:
        if value is None or not self.finite:
            return
        for key, arr in value.items():
            if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                raise _err(owner, name, f"[{key!r}]: non-finite value (NaN/Inf)")


# --------------------------------------------------------------------------------------------------
# Field helpers (what message classes use to declare fields)
# --------------------------------------------------------------------------------------------------


def _meta(spec: FieldSpec) -> Mapping[str, FieldSpec]:
    return {_SPEC_KEY: spec}


def _le(dtype: str | type | np.dtype[Any]) -> np.dtype[Any]:
    dt = np.dtype(dtype)
    if dt.byteorder == ">":
        raise TypeError(f"declare little-endian dtypes (the wire byte order), got {dt.str}")
    return dt.newbyteorder("<") if dt.byteorder == "=" else dt


def array_spec(
    dtype: str | type | np.dtype[Any],
    shape: Sequence[int | str],
    *,
    finite: bool = False,
    unit_quat: bool = False,
    optional: bool = False,
) -> Mapping[str, FieldSpec]:
    """Field metadata for a numpy array: ``x: NDArray[np.float32] = field(metadata=array_spec(...))``.

    Args:
        dtype: declared dtype; stored and sent little-endian.
        shape: declared shape; strings are symbolic dimensions shared within one message.
        finite: reject NaN / Inf (see :func:`validate`).
        unit_quat: last axis is a (w, x, y, z) quaternion that must have unit norm.
        optional: ``None`` allowed (give the field ``default=None``).
    """
    spec = ArraySpec(
        dtype=_le(dtype), shape=tuple(shape), finite=finite, unit_quat=unit_quat, optional=optional
    )
    if unit_quat and (not spec.shape or spec.shape[-1] != 4):
        raise TypeError("unit_quat fields need a last axis of size 4")
    return _meta(spec)


def frozen_zeros(dtype: str | type | np.dtype[Any], shape: Sequence[int]) -> Callable[[], NDArray[Any]]:
    """A ``default_factory`` returning one shared read-only zero array (safe to share: immutable)."""
    dt = _le(dtype)
    cache: list[NDArray[Any]] = []

    def factory() -> NDArray[Any]:
        if not cache:
            arr = np.zeros(tuple(shape), dt)
            arr.flags.writeable = False
            cache.append(arr)
        return cache[0]

    return factory


def int_spec(
    dtype: str | type | np.dtype[Any] = "<i8",
    *,
    lo: int | None = None,
    hi: int | None = None,
    optional: bool = False,
) -> Mapping[str, FieldSpec]:
    """Field metadata for a Python int that must fit ``dtype`` (and ``[lo, hi]`` if given)."""
    return _meta(IntSpec(dtype=_le(dtype), lo=lo, hi=hi, optional=optional))


def float_spec(*, finite: bool = True, optional: bool = False) -> Mapping[str, FieldSpec]:
    """Field metadata for a Python float (finite by default)."""
    return _meta(FloatSpec(finite=finite, optional=optional))


def bool_spec(*, optional: bool = False) -> Mapping[str, FieldSpec]:
    """Field metadata for a Python bool."""
    return _meta(BoolSpec(optional=optional))


def str_spec(*, choices: Sequence[str] | None = None, optional: bool = False) -> Mapping[str, FieldSpec]:
    """Field metadata for a str, optionally one of ``choices`` (mirror a ``Literal`` annotation)."""
    return _meta(StrSpec(choices=None if choices is None else tuple(choices), optional=optional))


def str_seq_spec(
    length: int | str, *, choices: Sequence[str] | None = None, optional: bool = False
) -> Mapping[str, FieldSpec]:
    """Field metadata for a tuple of str of fixed or symbolic length."""
    return _meta(
        StrSeqSpec(length=length, choices=None if choices is None else tuple(choices), optional=optional)
    )


def bytes_spec(*, max_len: int | None = None, optional: bool = False) -> Mapping[str, FieldSpec]:
    """Field metadata for opaque bytes."""
    return _meta(BytesSpec(max_len=max_len, optional=optional))


def array_map_spec(
    *, dtype: str | type | np.dtype[Any] | None = None, finite: bool = False, optional: bool = False
) -> Mapping[str, FieldSpec]:
    """Field metadata for a ``str -> numpy array`` mapping (free shapes; numeric dtypes only)."""
    return _meta(ArrayMapSpec(dtype=None if dtype is None else _le(dtype), finite=finite, optional=optional))


# --------------------------------------------------------------------------------------------------
# Message base classes
# --------------------------------------------------------------------------------------------------

ItemT = TypeVar("ItemT", bound="Message")


def _bits_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and a.tobytes() == b.tobytes()
        )
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(_bits_equal(a[k], b[k]) for k in a)
    return type(a) is type(b) and bool(a == b)


class Message:
    """Base of every wire message: a frozen, keyword-only dataclass with a ``NAME`` and ``VERSION``.

    Equality is bit-exact (arrays compared by dtype, shape and bytes; NaNs equal when their bits are).
    Messages are immutable, hence unhashable-by-value: they define ``__eq__`` and no ``__hash__``.
    """

    NAME: ClassVar[str]
    """Wire type name, unique in :data:`MESSAGE_TYPES`."""
    VERSION: ClassVar[int]
    """Wire version of this message type; decoding any other version is refused."""
    MIN_DIMS: ClassVar[Mapping[str, int]] = {}
    """Lower bounds on symbolic dimensions (e.g. ``{"K": 1}``)."""

    # Built lazily per class by ``schema()``; never inherited (looked up in the class's own __dict__).
    _SCHEMA: ClassVar[tuple[tuple[str, FieldSpec], ...]]
    _VALUE_RULES: ClassVar[tuple[tuple[str, FieldSpec], ...]]
    _FINITE_GROUPS: ClassVar[tuple[tuple[tuple[str, ArraySpec], ...], ...]]
    _DEFAULTS: ClassVar[dict[str, Callable[[], Any]]]
    _NAMES: ClassVar[frozenset[str]]

    @classmethod
    def schema(cls) -> tuple[tuple[str, FieldSpec], ...]:
        """The ``(field name, spec)`` pairs of this message, in declaration order."""
        own = cls.__dict__.get("_SCHEMA")
        if own is None:
            own = cls._build_schema()
            cls._SCHEMA = own
            cls._NAMES = frozenset(n for n, _ in own)
            cls._VALUE_RULES, cls._FINITE_GROUPS = _value_plan(own)
            defaults: dict[str, Callable[[], Any]] = {}
            for f in dataclasses.fields(cls):  # type: ignore[arg-type]
                if f.default is not dataclasses.MISSING:
                    defaults[f.name] = (lambda v: lambda: v)(f.default)
                elif f.default_factory is not dataclasses.MISSING:
                    defaults[f.name] = f.default_factory
            cls._DEFAULTS = defaults
        return own

    @classmethod
    def _build_schema(cls) -> tuple[tuple[str, FieldSpec], ...]:
        if not dataclasses.is_dataclass(cls):
            raise TypeError(f"{cls.__name__} must be a dataclass (frozen=True, kw_only=True, eq=False)")
        out = []
        for f in dataclasses.fields(cls):
            spec = f.metadata.get(_SPEC_KEY)
            if not isinstance(spec, FieldSpec):
                raise TypeError(
                    f"{cls.__name__}.{f.name}: declare it as field(metadata=<a ddc.schemas *_spec helper>)"
                )
            out.append((f.name, spec))
        return tuple(out)

    def __post_init__(self) -> None:
        cls = type(self)
        schema = cls.__dict__.get("_SCHEMA") or cls.schema()
        d = self.__dict__
        dims: dict[str, int] = {}
        owner = cls.NAME
        for name, spec in schema:
            d[name] = spec.check(d[name], dims, owner, name)  # frozen: write through __dict__
        if cls.MIN_DIMS:
            cls._check_dims(dims)

    @classmethod
    def _check_dims(cls, dims: Mapping[str, int]) -> None:
        for dim, lo in cls.MIN_DIMS.items():
            if dim in dims and dims[dim] < lo:
                fld = next(
                    (
                        n
                        for n, s in cls.schema()
                        if isinstance(s, ArraySpec | StrSeqSpec) and _uses_dim(s, dim)
                    ),
                    None,
                )
                raise SchemaError(
                    f"{cls.NAME}.{fld}: dimension {dim} = {dims[dim]} must be >= {lo}", field=fld
                )

    @classmethod
    def make_unchecked(cls, **fields: Any) -> Self:
        """Build a message skipping every check: the fast path for hot loops (500 Hz publishers).

        The caller guarantees dtype, shape and ranges (what ``__post_init__`` would check). Arrays are
        *not copied*: they are marked read-only in place and ownership passes to the message, so hand
        over fresh arrays (not a buffer you will write again). Fields with defaults may be omitted.
        Value rules (finite, unit quaternions) are still enforced by the codec.

        Raises:
            TypeError: a required field is missing or an unknown field is given.
        """
        if "_SCHEMA" not in cls.__dict__:
            cls.schema()
        names = cls._NAMES
        if fields.keys() != names:
            for name, factory in cls._DEFAULTS.items():
                if name not in fields:
                    fields[name] = factory()
            if fields.keys() != names:
                missing = sorted(names - fields.keys())
                extra = sorted(fields.keys() - names)
                raise TypeError(f"{cls.NAME}.make_unchecked: missing {missing}, unknown {extra}")
        for value in fields.values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
        obj = object.__new__(cls)
        obj.__dict__.update(fields)
        return obj

    @classmethod
    def _from_checked(cls, fields: dict[str, Any]) -> Self:
        """Adopt already-checked values (the codec's path): no copies, no checks."""
        obj = object.__new__(cls)
        obj.__dict__.update(fields)
        return obj

    def replace_unchecked(self, **changes: Any) -> Self:
        """A copy with ``changes`` applied, skipping checks (same contract as :meth:`make_unchecked`)."""
        for value in changes.values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
        obj = object.__new__(type(self))
        obj.__dict__.update(self.__dict__)
        obj.__dict__.update(changes)
        return obj

    @classmethod
    def _zeros(cls, dims: Mapping[str, int], identity: bool) -> Self:
        return cls._from_checked({n: s.zero(dims, identity) for n, s in cls.schema()})

    @classmethod
    def zeros(cls) -> Self:
        """A message with every field zero / empty, except quaternion fields set to identity (1, 0, 0, 0).

        Optional fields are None, choice strings take their first choice, symbolic dims are 0 (or
        their ``MIN_DIMS``). Such a message passes :func:`validate` and can be encoded.
        """
        return cls._zeros(dict(cls.MIN_DIMS), identity=True)

    @classmethod
    def raw_zeros(cls) -> Self:
        """Every field zero, quaternions included (the all-bytes-zero C-struct image for CRC vectors).

        Structurally valid, but a zero quaternion fails :func:`validate`, so the codec refuses it.
        """
        return cls._zeros(dict(cls.MIN_DIMS), identity=False)

    def fields_dict(self) -> dict[str, Any]:
        """The field values by name (shallow; arrays are the message's read-only arrays)."""
        return {n: self.__dict__[n] for n, _ in type(self).schema()}

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_bits_equal(self.__dict__[n], other.__dict__[n]) for n, _ in type(self).schema())

    __hash__ = None  # type: ignore[assignment]


def _uses_dim(spec: ArraySpec | StrSeqSpec, dim: str) -> bool:
    if isinstance(spec, ArraySpec):
        return dim in spec.shape
    return spec.length == dim


class MessageBatch(Message, Generic[ItemT]):
    """K messages of type ``ITEM`` as one message: every field gets a leading axis of size K >= 1.

    Scalar int / float / bool fields of the item become arrays of shape (K,) (float64 for floats, the
    item's int dtype for ints); str fields become a K-tuple of str. The batch class declares the same
    field names, in the same order, as its item (checked at registration).
    """

    ITEM: ClassVar[type[Message]]
    """The per-env message type."""
    MIN_DIMS: ClassVar[Mapping[str, int]] = {"K": 1}

    @classmethod
    def _build_schema(cls) -> tuple[tuple[str, FieldSpec], ...]:
        if not dataclasses.is_dataclass(cls):
            raise TypeError(f"{cls.__name__} must be a dataclass (frozen=True, kw_only=True, eq=False)")
        item_schema = cls.ITEM.schema()
        names = [f.name for f in dataclasses.fields(cls)]
        item_names = [n for n, _ in item_schema]
        if names != item_names:
            raise TypeError(
                f"{cls.__name__} fields {names} must equal {cls.ITEM.__name__} fields {item_names}"
            )
        return tuple((n, s.batched()) for n, s in item_schema)

    @property
    def k(self) -> int:
        """Number of envs in the batch."""
        first = type(self).schema()[0][0]
        return len(self.__dict__[first])

    @classmethod
    def zeros(cls, k: int = 1) -> Self:
        """K zero messages (quaternions identity); see :meth:`Message.zeros`."""
        return cls._zeros({"K": k}, identity=True)

    @classmethod
    def raw_zeros(cls, k: int = 1) -> Self:
        """K all-bytes-zero messages; see :meth:`Message.raw_zeros`."""
        return cls._zeros({"K": k}, identity=False)

    @classmethod
    def from_messages(cls, messages: Sequence[ItemT]) -> Self:
        """Stack K >= 1 messages of type ``ITEM`` into one batch (copies into fresh arrays)."""
        item = cls.ITEM
        if len(messages) < 1:
            raise SchemaError(f"{cls.NAME}: need at least one message to batch", field=None)
        for m in messages:
            if type(m) is not item:
                raise SchemaError(
                    f"{cls.NAME}: expected {item.__name__} messages, got {type(m).__name__}", field=None
                )
        out: dict[str, Any] = {}
        for (name, item_spec), (_, spec) in zip(item.schema(), cls.schema()):
            values = [m.__dict__[name] for m in messages]
            if isinstance(spec, StrSeqSpec):
                out[name] = tuple(values)
                continue
            assert isinstance(spec, ArraySpec)
            if isinstance(item_spec, ArraySpec):
                arr = np.stack(values)
            else:
                arr = np.array(values, dtype=spec.dtype)
            arr.flags.writeable = False
            out[name] = arr
        return cls._from_checked(out)

    def unbatch(self) -> list[ItemT]:
        """The K per-env messages (arrays are read-only views into this batch)."""
        item = type(self).ITEM
        k = self.k
        schema = item.schema()
        rows: list[dict[str, Any]] = [{} for _ in range(k)]
        for name, item_spec in schema:
            value = self.__dict__[name]
            if isinstance(item_spec, ArraySpec | StrSpec):
                for i in range(k):
                    rows[i][name] = value[i]
            else:
                py = value.tolist()  # exact: numpy scalars -> the same Python int / float / bool
                for i in range(k):
                    rows[i][name] = py[i]
        return [item._from_checked(r) for r in rows]  # type: ignore[misc]


def _value_plan(
    schema: tuple[tuple[str, FieldSpec], ...],
) -> tuple[tuple[tuple[str, FieldSpec], ...], tuple[tuple[tuple[str, ArraySpec], ...], ...]]:
    """Split the value rules into finiteness groups (required float arrays, by dtype) and the rest.

    Checking a group costs one ``concatenate`` + ``isfinite`` instead of one per field; per-field
    checks run only to name the offender.
    """
    groups: dict[np.dtype[Any], list[tuple[str, ArraySpec]]] = {}
    rest: list[tuple[str, FieldSpec]] = []
    for name, spec in schema:
        if not spec.has_value_rules:
            continue
        if isinstance(spec, ArraySpec) and not spec.optional:
            if spec.finite:
                groups.setdefault(spec.dtype, []).append((name, spec))
            if spec.unit_quat:
                rest.append((name, dataclasses.replace(spec, finite=False)))
        else:
            rest.append((name, spec))
    return tuple(rest), tuple(tuple(g) for g in groups.values())


def validate(msg: Message) -> None:
    """Check the value rules of ``msg``: no NaN / Inf where finite, unit quaternions.

    Raises:
        SchemaError: naming the first offending field.
    """
    cls = type(msg)
    if "_SCHEMA" not in cls.__dict__:
        cls.schema()
    owner = cls.NAME
    d = msg.__dict__
    for group in cls._FINITE_GROUPS:
        if not np.isfinite(np.concatenate([d[n] for n, _ in group], axis=None)).all():
            for name, arr_spec in group:
                arr_spec.check_finite(d[name], owner, name)
    for name, spec in cls._VALUE_RULES:
        spec.check_values(d[name], owner, name)


# --------------------------------------------------------------------------------------------------
# Registry
# --------------------------------------------------------------------------------------------------

MESSAGE_TYPES: dict[str, type[Message]] = {}
"""Every message type the codec knows, by wire ``NAME``. Add to it with :func:`register_message`."""

T = TypeVar("T", bound=type[Message])


def register_message(cls: T) -> T:
    """Class decorator: make a :class:`Message` dataclass known to the codec (apply above ``@dataclass``).

    Checks the class is a frozen, keyword-only dataclass with a ``NAME``, an int ``VERSION`` and every
    field declared with ``field(metadata=<*_spec>)``. Registering the same class twice is a no-op; a different
    class under a taken ``NAME`` is refused.

    Raises:
        TypeError: the class does not meet the rules above, or its NAME is taken.
    """
    if not (isinstance(cls, type) and issubclass(cls, Message)):
        raise TypeError(f"{cls!r} is not a Message subclass")
    name = cls.__dict__.get("NAME")
    version = cls.__dict__.get("VERSION")
    if not isinstance(name, str) or not name:
        raise TypeError(f"{cls.__name__} needs its own NAME: ClassVar[str]")
    if not isinstance(version, int) or isinstance(version, bool) or version < 0:
        raise TypeError(f"{cls.__name__} needs its own VERSION: ClassVar[int] >= 0")
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or params.eq:
        raise TypeError(f"{cls.__name__} must be @dataclass(frozen=True, kw_only=True, eq=False)")
    if any(not f.kw_only for f in dataclasses.fields(cls)):  # type: ignore[arg-type]
        raise TypeError(f"{cls.__name__} must be @dataclass(frozen=True, kw_only=True, eq=False)")
    cls.schema()
    taken = MESSAGE_TYPES.get(name)
    if taken is not None and taken is not cls:
        raise TypeError(
            f"message NAME {name!r} is already registered by {taken.__module__}.{taken.__qualname__}"
        )
    MESSAGE_TYPES[name] = cls
    return cls
