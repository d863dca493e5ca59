"""Reading an ``.rrd`` recording back (what tests and checks look for in a recording)."""

from __future__ import annotations

import pathlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr

from ddc.scorer.viewer.geometry import Array

TIMELINE_TICK = "tick"
"""Sequence timeline: the control tick (50 Hz)."""
TIMELINE_SIM = "sim_time"
"""Duration timeline: simulation (or robot-clock) time, s."""

# --------------------------------------------------------------------------------------------------
# Reading a recording back
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RrdContents:
    """One recording of an ``.rrd`` file, one pyarrow table per entity (paths without the leading /)."""

    temporal: dict[str, Any]
    """Entity → ``pyarrow.Table`` of its rows on the timelines (columns ``tick``, ``sim_time``,
    ``log_time`` where present, and ``<Archetype>:<field>`` list columns), sorted by ``tick``."""
    static: dict[str, Any]
    """Entity → ``pyarrow.Table`` of its static rows."""

    def entities(self) -> set[str]:
        return set(self.temporal) | set(self.static)


def _iter_chunks(path: str | pathlib.Path) -> Iterator[Any]:
    reader = rr.chunk.RrdReader(path)
    yield from reader.stream().to_chunks()


def read_rrd(path: str | pathlib.Path) -> RrdContents:
    """Load the first recording of an ``.rrd`` into per-entity tables.

    Uses ``rerun.chunk.RrdReader(path).stream().to_chunks()`` and each chunk's ``to_record_batch()``
    (rerun-sdk 0.41; the reading API changes between releases).
    """
    import pyarrow as pa

    temporal: dict[str, list[Any]] = {}
    static: dict[str, list[Any]] = {}
    for chunk in _iter_chunks(path):
        entity = chunk.entity_path.lstrip("/")
        if entity.startswith("__"):  # recording properties
            continue
        table = pa.Table.from_batches([chunk.to_record_batch()])
        (static if chunk.is_static else temporal).setdefault(entity, []).append(table)

    def merge(parts: list[Any], sort: bool) -> Any:
        table = pa.concat_tables(parts, promote_options="permissive")
        if sort and TIMELINE_TICK in table.column_names:
            table = table.sort_by([(TIMELINE_TICK, "ascending")])
        return table

    return RrdContents(
        temporal={e: merge(p, True) for e, p in temporal.items()},
        static={e: merge(p, False) for e, p in static.items()},
    )


def _rows(table: Any, column: str) -> list[Any]:
    return [row for row in table.column(column).to_pylist() if row is not None]


def scalar_values(table: Any, column: str = "Scalars:scalars") -> Array:
    """(rows,) the single value per row of a list column (e.g. a ``Scalars`` series)."""
    return np.array([row[0] for row in _rows(table, column)], dtype=np.float64)


def vec3_values(table: Any, column: str) -> Array:
    """(rows, 3) the first 3-vector per row of a list column (``Points3D:positions``,
    ``Transform3D:translation``, ...)."""
    return np.array([row[0] for row in _rows(table, column)], dtype=np.float64).reshape(-1, 3)


def time_values(table: Any, timeline: str = TIMELINE_SIM) -> Array:
    """(rows,) a timeline column as numbers: seconds for a duration or timestamp timeline (``log_time``: s
    since the epoch), the value for a sequence."""
    import pyarrow as pa

    column = table.column(timeline)
    if pa.types.is_duration(column.type) or pa.types.is_timestamp(column.type):
        return column.cast(pa.int64()).to_numpy().astype(np.float64) * 1e-9
    return column.to_numpy().astype(np.float64)
