"""Hypothesis strategies that build valid messages of any registered type from its field specs.

Spec-driven on purpose: a message type registered later (rollouts, jobs, results) is covered by the
registry sweeps without writing a strategy for it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ddc.schemas.spec import (
    _MAP_DTYPES,
    ArrayMapSpec,
    ArraySpec,
    BoolSpec,
    BytesSpec,
    FieldSpec,
    FloatSpec,
    IntSpec,
    Message,
    StrSeqSpec,
    StrSpec,
)

MAX_K = 8
"""Largest batch drawn."""
MAX_FREE_DIM = 4
"""Largest size drawn for other symbolic dimensions."""


def _symbolic_dims(cls: type[Message]) -> set[str]:
    names: set[str] = set()
    for _, spec in cls.schema():
        if isinstance(spec, ArraySpec):
            names.update(d for d in spec.shape if isinstance(d, str))
        elif isinstance(spec, StrSeqSpec) and isinstance(spec.length, str):
            names.add(spec.length)
    return names


def _float_elements(dtype: np.dtype[Any], finite: bool) -> st.SearchStrategy[float]:
    width = dtype.itemsize * 8
    return st.floats(width=width, allow_nan=not finite, allow_infinity=not finite)  # type: ignore[arg-type]


def _unit_quats(dtype: np.dtype[Any], shape: tuple[int, ...]) -> st.SearchStrategy[np.ndarray]:
    raw = hnp.arrays(np.float64, shape, elements=st.floats(-1.0, 1.0))

    def normalize(q: np.ndarray) -> np.ndarray:
        norm = np.linalg.norm(q, axis=-1, keepdims=True)
        ident = np.zeros_like(q)
        if q.size:
            ident[..., 0] = 1.0
        return np.where(norm > 0.1, q / np.where(norm > 0.1, norm, 1.0), ident).astype(dtype)

    return raw.map(normalize)


def array_values(spec: ArraySpec, dims: dict[str, int]) -> st.SearchStrategy[np.ndarray]:
    shape = tuple(dims[d] if isinstance(d, str) else d for d in spec.shape)
    if spec.unit_quat:
        return _unit_quats(spec.dtype, shape)
    if spec.dtype.kind == "f":
        return hnp.arrays(spec.dtype, shape, elements=_float_elements(spec.dtype, spec.finite))
    return hnp.arrays(spec.dtype, shape)


def field_values(spec: FieldSpec, dims: dict[str, int]) -> st.SearchStrategy[Any]:
    """Valid values of one field."""
    base: st.SearchStrategy[Any]
    if isinstance(spec, ArraySpec):
        base = array_values(spec, dims)
    elif isinstance(spec, IntSpec):
        lo, hi = spec.bounds
        base = st.integers(lo, hi)
    elif isinstance(spec, FloatSpec):
        base = st.floats(allow_nan=not spec.finite, allow_infinity=not spec.finite)
    elif isinstance(spec, BoolSpec):
        base = st.booleans()
    elif isinstance(spec, StrSpec):
        base = st.sampled_from(spec.choices) if spec.choices else st.text(max_size=12)
    elif isinstance(spec, StrSeqSpec):
        n = dims[spec.length] if isinstance(spec.length, str) else spec.length
        elem = st.sampled_from(spec.choices) if spec.choices else st.text(max_size=8)
        base = st.lists(elem, min_size=n, max_size=n).map(tuple)
    elif isinstance(spec, BytesSpec):
        base = st.binary(max_size=64 if spec.max_len is None else min(64, spec.max_len))
    elif isinstance(spec, ArrayMapSpec):
        dtypes = (
            [np.dtype(spec.dtype)] if spec.dtype is not None else sorted(map(np.dtype, _MAP_DTYPES), key=str)
        )
        one = st.sampled_from(dtypes).flatmap(
            lambda dt: hnp.arrays(
                dt,
                hnp.array_shapes(min_dims=0, max_dims=2, max_side=3),
                elements=_float_elements(dt, spec.finite) if dt.kind == "f" else None,
            )
        )
        base = st.dictionaries(st.text(max_size=6), one, max_size=3)
    else:  # pragma: no cover - a new spec kind needs a strategy here
        raise TypeError(f"no strategy for {type(spec).__name__}")
    return (st.none() | base) if spec.optional else base


@st.composite
def messages(draw: st.DrawFn, cls: type[Message]) -> Message:
    """A valid message of ``cls`` (built through its checked constructor)."""
    dims = {}
    for name in sorted(_symbolic_dims(cls)):
        lo = cls.MIN_DIMS.get(name, 0)
        dims[name] = draw(st.integers(lo, max(lo, MAX_K if name == "K" else MAX_FREE_DIM)))
    values = {name: draw(field_values(spec, dims)) for name, spec in cls.schema()}
    return cls(**values)
