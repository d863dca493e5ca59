"""The benchmark report: the paper's tables and figures for any set of policies (DESIGN §7, "Reports").

Pure: reads scored trials (`TrialRecord`, one `TrialMetrics` plus where it came from), writes files.
No Zenoh, no MuJoCo. A report folder holds

- ``results.json`` — schema name + version, the run's meta (protocol, split, config hash, code version,
  date, command line), per policy its `aggregate` row and per-class rows, and every trial;
- ``results.csv`` — one row per trial: the ids, then every `TrialMetrics` field;
- ``report.md`` — the main table (paper Table 1), the full-metrics table and each policy's 3 × 3
  per-class Perfect table, in the paper's layout;
- ``failure_heatmap.png`` — per-class Failure rate over the 3 × 3 pose grid, a panel per policy;
- ``outcome_tiers.png`` — the outcome tiers of every policy as stacked bars.

`load_records` reads the trials of a ``results.json`` back exactly (floats are written with ``repr``;
NaN and ±inf, which strict JSON cannot hold, are written as the strings ``"NaN"``, ``"Infinity"``,
``"-Infinity"`` and turned back into floats on load).

Conventions:

- The 3 × 3 grid is shown as in the paper's per-class table: rows pelvis height high → low (bin 2, 1,
  0), columns swing-foot height low → high (bin 0, 1, 2). `class_grid` builds it; the Markdown table
  and the heatmap both use it.
- Policies appear in the order of their first trial in ``records``.
- "Best in bold" compares the values *as printed* (so equal printed values are all bold), skips NaN,
  and is only applied with two or more policies. Columns whose better direction is not defined
  (Marginal and its sub-modes: better than Failure, worse than Perfect) are never bold.
"""

from __future__ import annotations

import csv
import json
import math
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from ddc.motions.classes import FOOT_EDGES, PELVIS_EDGES, class_name
from ddc.scorer.metrics import AGGREGATE_KEYS, Tier, TrialMetrics, aggregate

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "BIN_LABELS",
    "CSV_COLUMNS",
    "RESULTS_SCHEMA",
    "RESULTS_VERSION",
    "Protocol",
    "ReportFiles",
    "TrialRecord",
    "class_grid",
    "load_records",
    "load_results",
    "render_markdown",
    "write_report",
]

Protocol = Literal["clean", "noisy"]
"""Evaluation protocol: clean (K = 1, deterministic) or noisy (K = 10 seeds, observation noise)."""

RESULTS_SCHEMA = "ddc.scorer.results"
"""Schema name written into ``results.json``."""
RESULTS_VERSION = 1
"""Schema version of ``results.json``; `load_results` rejects any other."""

BIN_LABELS: tuple[str, str, str] = ("low", "mid", "high")
"""Names of bins 0 / 1 / 2 on both axes (pelvis: low = deep squat; swing foot: low = barely lifted)."""

_GRID_ROWS = (2, 1, 0)
"""Pelvis bins top to bottom (the paper's per-class table: high, mid, low)."""
_GRID_COLS = (0, 1, 2)
"""Swing-foot bins left to right (low, mid, high)."""

_PROTOCOLS = ("clean", "noisy")

# Metric fields that the record holds as its ids (read through the record's properties).
_ID_METRIC_FIELDS = ("policy", "clip_id", "seed", "support_side")

_RECORD_ID_KEYS = (
    "policy",
    "policy_hash",
    "clip_id",
    "class",
    "pelvis_bin",
    "foot_bin",
    "support_side",
    "seed",
    "protocol",
    "split",
    "config_hash",
    "code_version",
)
_METRIC_VALUE_KEYS = tuple(f.name for f in fields(TrialMetrics) if f.name not in _ID_METRIC_FIELDS)

CSV_COLUMNS: tuple[str, ...] = _RECORD_ID_KEYS + _METRIC_VALUE_KEYS
"""Columns of ``results.csv`` (and keys of `TrialRecord.to_dict`), in order: ids, then metrics."""


# --------------------------------------------------------------------------------------------------
# JSON encoding of floats (strict JSON has no NaN / inf)
# --------------------------------------------------------------------------------------------------

_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _encode_float(value: float) -> float | str:
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "Infinity" if value > 0 else "-Infinity"
    return value


def _decode_float(value: Any, where: str) -> float:
    if isinstance(value, str):
        if value not in _NONFINITE:
            raise ValueError(f"{where}: expected a number or one of {sorted(_NONFINITE)}, got {value!r}")
        return _NONFINITE[value]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: expected a number, got {value!r}")
    return float(value)


def json_safe(obj: Any) -> Any:
    """A copy of ``obj`` that strict JSON can hold: non-finite floats as strings, numpy scalars as
    Python ones, tuples as lists."""
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    if isinstance(obj, float):
        return _encode_float(obj)
    return obj


# --------------------------------------------------------------------------------------------------
# One scored trial with its provenance
# --------------------------------------------------------------------------------------------------

_METRIC_HINTS = typing.get_type_hints(TrialMetrics)


def _decode_metric(name: str, value: Any) -> Any:
    """One `TrialMetrics` field from its JSON value, by the field's declared type."""
    hint = _METRIC_HINTS[name]
    where = f"TrialMetrics.{name}"
    if hint is Tier:
        return Tier(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true/false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {value!r}")
        return value
    if hint is float:
        return _decode_float(value, where)
    if hint == float | None:
        return None if value is None else _decode_float(value, where)
    raise TypeError(f"{where}: no JSON decoding for type {hint}")  # a new field type: extend here


@dataclass(frozen=True, kw_only=True)
class TrialRecord:
    """One scored trial and where it came from: the row unit of results.json / results.csv.

    The policy name, clip id, seed and support side live once, in ``metrics`` (`score_trial` fills
    them from the `Trial`); the record exposes them as properties so they can never disagree.
    """

    metrics: TrialMetrics
    """Every metric of the trial (`ddc.scorer.metrics.score_trial`)."""
    policy_hash: str
    """Hash of the policy artifact (checkpoint / ONNX file) that produced the trial."""
    pelvis_bin: int
    """Clip class, pelvis-height bin: 0 low (deep squat), 1 mid, 2 high (`ddc.motions.classes`)."""
    foot_bin: int
    """Clip class, swing-foot-height bin: 0 low, 1 mid, 2 high."""
    protocol: Protocol
    """'clean' (K = 1, deterministic) or 'noisy' (K = 10 seeds, observation noise)."""
    split: str
    """Motion split the clip belongs to, e.g. 'val' or 'test'."""
    config_hash: str
    """Hash of the scoring configuration that produced the trial."""
    code_version: str
    """Version of the code that produced the trial (package version + git revision)."""

    def __post_init__(self) -> None:
        if not isinstance(self.metrics, TrialMetrics):
            raise TypeError(
                f"TrialRecord.metrics: expected a TrialMetrics, got {type(self.metrics).__name__} "
                "(build one from a dict with TrialRecord.from_dict)"
            )
        for name in ("pelvis_bin", "foot_bin"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value <= 2:
                raise ValueError(f"TrialRecord.{name}: expected a bin 0, 1 or 2, got {value!r}")
        if self.protocol not in _PROTOCOLS:
            raise ValueError(f"TrialRecord.protocol: expected 'clean' or 'noisy', got {self.protocol!r}")
        for name in ("policy_hash", "split", "config_hash", "code_version"):
            if not isinstance(getattr(self, name), str):
                raise TypeError(f"TrialRecord.{name}: expected a string, got {getattr(self, name)!r}")
        if not self.split:
            raise ValueError("TrialRecord.split: must not be empty")
        if not self.metrics.policy:
            raise ValueError("TrialRecord.metrics.policy: the trial carries no policy name")

    # ---------------------------------------------------------------------------------------- ids

    @property
    def policy(self) -> str:
        """Policy name."""
        return self.metrics.policy

    @property
    def clip_id(self) -> str:
        """Motion clip id."""
        return self.metrics.clip_id

    @property
    def seed(self) -> int:
        """Episode seed."""
        return self.metrics.seed

    @property
    def support_side(self) -> str:
        """Stance leg, 'left' or 'right'."""
        return self.metrics.support_side

    @property
    def class_name(self) -> str:
        """Clip class ``P{pelvis_bin}F{foot_bin}`` (`ddc.motions.classes.class_name`)."""
        return class_name(int(self.pelvis_bin), int(self.foot_bin))

    # ------------------------------------------------------------------------------------ codec

    def to_dict(self) -> dict[str, Any]:
        """Flat dict, keys `CSV_COLUMNS` in order: the ids, then every metric (tier as its string;
        floats as floats, NaN / inf included — see `to_json` for strict JSON)."""
        m = self.metrics.to_dict()
        ids: dict[str, Any] = {
            "policy": self.policy,
            "policy_hash": self.policy_hash,
            "clip_id": self.clip_id,
            "class": self.class_name,
            "pelvis_bin": int(self.pelvis_bin),
            "foot_bin": int(self.foot_bin),
            "support_side": self.support_side,
            "seed": self.seed,
            "protocol": self.protocol,
            "split": self.split,
            "config_hash": self.config_hash,
            "code_version": self.code_version,
        }
        return {**ids, **{k: m[k] for k in _METRIC_VALUE_KEYS}}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrialRecord:
        """Inverse of `to_dict` (also accepts the strict-JSON form of `to_json`).

        Raises:
            ValueError: a missing or unknown key, a value of the wrong type, or a ``class`` that does not
                match the bins.
        """
        missing = [k for k in CSV_COLUMNS if k not in data]
        unknown = [k for k in data if k not in CSV_COLUMNS]
        if missing or unknown:
            raise ValueError(f"TrialRecord.from_dict: missing keys {missing}, unknown keys {unknown}")
        metric_values = {k: _decode_metric(k, data[k]) for k in (*_ID_METRIC_FIELDS, *_METRIC_VALUE_KEYS)}
        for name in ("pelvis_bin", "foot_bin"):
            if isinstance(data[name], bool) or not isinstance(data[name], int):
                raise ValueError(f"TrialRecord.{name}: expected an integer bin, got {data[name]!r}")
        record = cls(
            metrics=TrialMetrics(**metric_values),
            policy_hash=data["policy_hash"],
            pelvis_bin=data["pelvis_bin"],
            foot_bin=data["foot_bin"],
            protocol=data["protocol"],
            split=data["split"],
            config_hash=data["config_hash"],
            code_version=data["code_version"],
        )
        if data["class"] != record.class_name:
            raise ValueError(
                f"TrialRecord.from_dict: class {data['class']!r} does not match bins "
                f"(pelvis {record.pelvis_bin}, foot {record.foot_bin}) = {record.class_name}"
            )
        return record

    def to_json(self) -> str:
        """The record as one strict-JSON object (NaN / ±inf as the strings "NaN" / "Infinity" /
        "-Infinity")."""
        return json.dumps(json_safe(self.to_dict()), allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> TrialRecord:
        """Inverse of `to_json`; exact (floats survive ``repr``)."""
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError(f"TrialRecord.from_json: expected a JSON object, got {type(data).__name__}")
        return cls.from_dict(data)


# --------------------------------------------------------------------------------------------------
# Grouping and aggregation
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _PolicySummary:
    name: str
    policy_hash: str
    records: tuple[TrialRecord, ...]
    aggregate: dict[str, float | int]
    per_class: dict[str, dict[str, float | int]]
    """Class name → aggregate row, only classes with trials, in `CLASS_NAMES` order."""

    @property
    def seeds(self) -> list[int]:
        return sorted({r.seed for r in self.records})

    @property
    def config_hashes(self) -> list[str]:
        return sorted({r.config_hash for r in self.records})

    @property
    def code_versions(self) -> list[str]:
        return sorted({r.code_version for r in self.records})

    def as_json(self) -> dict[str, Any]:
        return {
            "policy_hash": self.policy_hash,
            "n_trials": len(self.records),
            "n_clips": len({r.clip_id for r in self.records}),
            "seeds": self.seeds,
            "config_hashes": self.config_hashes,
            "code_versions": self.code_versions,
            "aggregate": self.aggregate,
            "per_class": self.per_class,
        }


def _validate(records: Sequence[TrialRecord]) -> None:
    """Reject record sets whose table would be meaningless or double-counted."""
    if not records:
        raise ValueError("write_report: no trial records")
    for name in ("protocol", "split"):
        values = sorted({getattr(r, name) for r in records})
        if len(values) > 1:
            raise ValueError(f"write_report: records mix {name}s {values}; write one report per {name}")
    hashes: dict[str, set[str]] = {}
    clip_class: dict[str, tuple[str, str]] = {}
    seen: set[tuple[str, str, int]] = set()
    for r in records:
        hashes.setdefault(r.policy, set()).add(r.policy_hash)
        key = (r.policy, r.clip_id, r.seed)
        if key in seen:
            raise ValueError(f"write_report: duplicate trial policy={r.policy!r} clip={r.clip_id!r} seed={r.seed}")
        seen.add(key)
        ident = (r.class_name, r.support_side)
        if clip_class.setdefault(r.clip_id, ident) != ident:
            raise ValueError(
                f"write_report: clip {r.clip_id!r} appears as {clip_class[r.clip_id]} and as {ident} "
                "(class, support side); a clip has one class and one stance leg"
            )
    for policy, hs in hashes.items():
        if len(hs) > 1:
            raise ValueError(
                f"write_report: policy {policy!r} has several policy hashes {sorted(hs)}; "
                "give each checkpoint its own policy name"
            )


def _summaries(records: Sequence[TrialRecord]) -> list[_PolicySummary]:
    by_policy: dict[str, list[TrialRecord]] = {}
    for r in records:
        by_policy.setdefault(r.policy, []).append(r)
    out = []
    for name, recs in by_policy.items():
        by_class: dict[str, list[TrialMetrics]] = {}
        for r in sorted(recs, key=lambda r: (r.pelvis_bin, r.foot_bin)):
            by_class.setdefault(r.class_name, []).append(r.metrics)
        out.append(
            _PolicySummary(
                name=name,
                policy_hash=recs[0].policy_hash,
                records=tuple(recs),
                aggregate=aggregate([r.metrics for r in recs]),
                per_class={c: aggregate(ms) for c, ms in by_class.items()},
            )
        )
    return out


def class_grid(per_class: Mapping[str, Mapping[str, float | int]], key: str) -> npt.NDArray[np.float64]:
    """(3, 3) values of ``key`` over the pose grid in the paper's orientation.

    Rows are pelvis height high, mid, low (bins 2, 1, 0); columns swing-foot height low, mid, high
    (bins 0, 1, 2). A class without trials is NaN.

    Args:
        per_class: class name (``P{i}F{j}``) → an `aggregate` row.
        key: one of `AGGREGATE_KEYS`, e.g. ``"perfect"``.
    """
    if key not in AGGREGATE_KEYS:
        raise ValueError(f"class_grid: unknown key {key!r}; expected one of {AGGREGATE_KEYS}")
    grid = np.full((3, 3), np.nan)
    for i, p in enumerate(_GRID_ROWS):
        for j, f in enumerate(_GRID_COLS):
            row = per_class.get(class_name(p, f))
            if row is not None:
                grid[i, j] = float(row[key])
    return grid


# --------------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Col:
    key: str
    """`aggregate` key."""
    header: str
    fmt: str
    """Format spec of one value."""
    better: Literal["high", "low"] | None
    """Which direction is better (bold); None: never bold."""

    def text(self, value: float | int) -> str:
        return "–" if isinstance(value, float) and math.isnan(value) else format(value, self.fmt)


_MAIN_COLS = (
    _Col("perfect", "Perfect % ↑", ".1f", "high"),
    _Col("marginal", "Marginal %", ".1f", None),
    _Col("hop_rate", "↳ hop %", ".1f", None),
    _Col("touchdown_rate", "↳ touchdown %", ".1f", None),
    _Col("failure", "Failure % ↓", ".1f", "low"),
    _Col("mos_ml", "MoS_ml ↑", "+.3f", "high"),
    _Col("mos_ap", "MoS_ap ↑", "+.3f", "high"),
    _Col("xcom_out_s", "xCoM-out ↓", ".2f", "low"),
)

_FULL_COLS = (
    _Col("mos_ml", "MoS_ml ↑", "+.3f", "high"),
    _Col("mos_ap", "MoS_ap ↑", "+.3f", "high"),
    _Col("mc_ml", "m_c,ml ↑", "+.3f", "high"),
    _Col("mc_ap", "m_c,ap ↑", "+.3f", "high"),
    _Col("xcom_out_s", "xCoM-out ↓", ".2f", "low"),
    _Col("e_pos_mm", "E_pos ↓", ".0f", "low"),
    _Col("e_vel", "E_vel ↓", ".1f", "low"),
    _Col("e_acc", "E_acc ↓", ".2f", "low"),
    _Col("slip_mm_s", "Slip ↓", ".1f", "low"),
    _Col("track_fail", "TrackFail ↓", ".1f", "low"),
    _Col("jerk", "jerk ↓", ".2f", "low"),
    _Col("hop_count", "hop ↓", ".2f", "low"),
    _Col("ttf_episode_s", "TTF ↑", ".2f", "high"),
)

_BOLD_NOTE = " Best per column in **bold** (as printed; a column where all policies tie is not marked)."

_MAIN_CAPTION = (
    "Table 1. Outcome tiers are mutually exclusive and add to 100 %. Marginal sub-modes: hop = the stance foot "
    "leaves and returns, touchdown = the swing foot lands; they can occur together, and a clean stance "
    "outside the 0.5 m keypoint gate is Marginal by drift alone, so hop + touchdown need not equal "
    "Marginal. MoS: capture-point margin to the support boundary on the true CoM, m, mediolateral / "
    "fore–aft, per-clip minimum over the single-support window, mean over clips (less negative is "
    "better). xCoM-out: seconds the capture point spends outside the support polygon. Rates and means "
    "average each clip's seeds first, then the clips."
)

_FULL_CAPTION = (
    "Table 2. Units: MoS, m_c in m (capture-point / actual-CoM margin, ML / AP, per-clip window minimum, less "
    "negative better); xCoM-out in s; E_pos in mm, E_vel in mm/frame, E_acc in mm/frame² (12-keypoint "
    "tracking error); Slip: support-foot slip, mm/s; TrackFail: % of trials with mean keypoint error "
    "> 0.5 m; jerk: RMS second difference of the joint velocities, rad/s per frame² (not divided by dt); "
    "hop: mean stance-foot hop count per trial; TTF: mean time to fall from the episode start, s, a "
    "trial that does not fall counting as the episode length. ↑ higher is better, ↓ lower is better."
)


def _best_texts(col: _Col, values: Sequence[float | int]) -> set[str]:
    """The printed values that are best in the column (ties as printed all win)."""
    if col.better is None or len(values) < 2:
        return set()
    printed = [(col.text(v), v) for v in values if not (isinstance(v, float) and math.isnan(v))]
    if not printed:
        return set()
    as_shown = [float(t) for t, _ in printed]
    if len(set(as_shown)) < 2:
        return set()  # every policy prints the same: a bold would say nothing
    best = max(as_shown) if col.better == "high" else min(as_shown)
    return {t for t, shown in zip((t for t, _ in printed), as_shown) if shown == best}


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]], align: Sequence[str]) -> list[str]:
    """A Markdown pipe table with cells padded to column width (readable as plain text too)."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    widths = [max(w, 3) for w in widths]

    def line(cells: Sequence[str]) -> str:
        parts = [c.ljust(w) if a == "l" else c.rjust(w) for c, w, a in zip(cells, widths, align)]
        return "| " + " | ".join(parts) + " |"

    rule = ["-" * (w - 1) + ":" if a == "r" else "-" * w for w, a in zip(widths, align)]
    return [line(header), "| " + " | ".join(rule) + " |", *(line(r) for r in rows)]


def _metric_table(summaries: Sequence[_PolicySummary], cols: Sequence[_Col], extra: bool) -> list[str]:
    best = [_best_texts(c, [s.aggregate[c.key] for s in summaries]) for c in cols]
    header = ["Policy", *(c.header for c in cols)] + (["n trials / clips"] if extra else [])
    rows = []
    for s in summaries:
        cells = [s.name]
        for c, wins in zip(cols, best):
            t = c.text(s.aggregate[c.key])
            cells.append(f"**{t}**" if t in wins else t)
        if extra:
            cells.append(f"{s.aggregate['n_trials']} / {s.aggregate['n_clips']}")
        rows.append(cells)
    return _md_table(header, rows, ["l"] + ["r"] * (len(header) - 1))


def _int_ranges(values: Iterable[int]) -> str:
    """``[0, 1, 2, 3, 7]`` → ``"0–3, 7"``."""
    vals = sorted(set(values))
    parts: list[str] = []
    i = 0
    while i < len(vals):
        j = i
        while j + 1 < len(vals) and vals[j + 1] == vals[j] + 1:
            j += 1
        parts.append(str(vals[i]) if i == j else f"{vals[i]}–{vals[j]}")
        i = j + 1
    return ", ".join(parts)


def _bin_range(edges: Sequence[float], b: int) -> str:
    return f"{edges[b]:.2f}–{edges[b + 1]:.2f} m"


def _per_class_table(s: _PolicySummary) -> list[str]:
    perfect = class_grid(s.per_class, "perfect")
    clips = class_grid(s.per_class, "n_clips")
    header = ["pelvis height \\ swing-foot height"] + [
        f"{BIN_LABELS[f]} ({_bin_range(FOOT_EDGES, f)})" for f in _GRID_COLS
    ]
    rows = []
    for i, p in enumerate(_GRID_ROWS):
        cells = [f"{BIN_LABELS[p]} ({_bin_range(PELVIS_EDGES, p)})"]
        cells += ["–" if math.isnan(v) else f"{v:.1f}" for v in perfect[i]]
        rows.append(cells)
    n_clips = clips[~np.isnan(clips)].astype(int)
    spread = f"{n_clips.min()}" if n_clips.min() == n_clips.max() else f"{n_clips.min()}–{n_clips.max()}"
    n_perfect = sum(r.metrics.tier is Tier.PERFECT for r in s.records)
    lines = [
        f"### {s.name}",
        "",
        f"{len(s.records)} trials over {s.aggregate['n_clips']} clips, seeds {_int_ranges(s.seeds)}; "
        f"policy hash `{s.policy_hash or '–'}`; overall Perfect {s.aggregate['perfect']:.1f} % "
        f"({n_perfect}/{len(s.records)} trials).",
        "",
        *_md_table(header, rows, ["l", "r", "r", "r"]),
        "",
        f"Perfect-success rate (%) per class; {spread} clips per class with trials; "
        f"{int(np.isnan(perfect).sum())} of 9 classes without trials (–).",
    ]
    return lines


_META_KEYS = ("protocol", "split", "config_hash", "code_version", "date", "command")


def _meta_value(value: Any) -> str:
    if isinstance(value, list | tuple):
        return ", ".join(f"`{v}`" for v in value) if value else "–"
    return f"`{value}`"


def render_markdown(records: Sequence[TrialRecord], meta: Mapping[str, Any]) -> str:
    """The ``report.md`` text of ``records`` under a full meta dict (e.g. ``load_results(...)["meta"]``,
    ``title`` included), without writing anything."""
    _validate(records)
    return _render_markdown(meta, _summaries(records))


def _render_markdown(meta: Mapping[str, Any], summaries: Sequence[_PolicySummary]) -> str:
    lines = [f"# {meta.get('title', 'Single-leg balance benchmark')}", ""]
    for key in _META_KEYS:
        if meta.get(key) not in (None, "", []):
            lines.append(f"- **{key.replace('_', ' ')}**: {_meta_value(meta[key])}")
    lines += [f"- **{k}**: {_meta_value(v)}" for k, v in meta.items() if k not in ("title", *_META_KEYS)]
    lines += [
        "",
        "## Main results",
        "",
        *_metric_table(summaries, _MAIN_COLS, extra=True),
        "",
        f"{_MAIN_CAPTION}{_BOLD_NOTE if len(summaries) > 1 else ''}",
        "",
        "## Full metrics",
        "",
        *_metric_table(summaries, _FULL_COLS, extra=False),
        "",
        f"{_FULL_CAPTION}{_BOLD_NOTE if len(summaries) > 1 else ''}",
        "",
        "## Per-class Perfect success",
        "",
        "Rows: pelvis height (support-leg squat depth), high to low; columns: absolute swing-foot height, "
        "low to high (the paper's per-class table).",
        "",
    ]
    for s in summaries:
        lines += [*_per_class_table(s), ""]
    lines += [
        "## Figures",
        "",
        "![Per-class failure rate](failure_heatmap.png)",
        "",
        "![Outcome tiers](outcome_tiers.png)",
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# Figures (matplotlib, Agg canvas: no pyplot, no global backend switch)
# --------------------------------------------------------------------------------------------------


def _new_figure(width: float, height: float) -> Figure:
    """A figure drawn on its own Agg canvas (thread-safe; leaves pyplot's backend alone)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=150, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _plot_failure_heatmap(summaries: Sequence[_PolicySummary], out_png: Path) -> None:
    n = len(summaries)
    ncols = n if n <= 3 else math.ceil(math.sqrt(n))
    nrows = math.ceil(len(summaries) / ncols)
    fig = _new_figure(3.3 * ncols + 0.9, 3.3 * nrows + 0.3)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    x_edges, y_edges = np.asarray(FOOT_EDGES), np.asarray(PELVIS_EDGES)
    x_mid, y_mid = (x_edges[:-1] + x_edges[1:]) / 2, (y_edges[:-1] + y_edges[1:]) / 2
    mesh = None
    for k, ax in enumerate(axes.flat):
        if k >= len(summaries):
            ax.set_visible(False)
            continue
        s = summaries[k]
        # class_grid is in table orientation (pelvis high first); flip to bin order so y grows upward
        failure = class_grid(s.per_class, "failure")[::-1]
        clips = class_grid(s.per_class, "n_clips")[::-1]
        ax.set_facecolor("#eeeeee")
        mesh = ax.pcolormesh(
            x_edges,
            y_edges,
            np.ma.masked_invalid(failure),
            cmap="Reds",
            vmin=0.0,
            vmax=100.0,
            edgecolors="white",
            linewidth=1.5,
        )
        for p in range(3):
            for f in range(3):
                v = failure[p, f]
                if math.isnan(v):
                    ax.text(x_mid[f], y_mid[p], "no trials", ha="center", va="center", fontsize=7, color="#777777")
                    continue
                color = "white" if v > 55 else "black"
                ax.text(
                    x_mid[f],
                    y_mid[p] + 0.012,
                    f"{v:.0f}%",
                    ha="center",
                    va="center",
                    fontsize=11,
                    fontweight="bold",
                    color=color,
                )
                ax.text(
                    x_mid[f],
                    y_mid[p] - 0.03,
                    f"{int(clips[p, f])} clips",
                    ha="center",
                    va="center",
                    fontsize=6.5,
                    color=color,
                )
        ax.set_xticks(x_edges, [f"{e:.2f}" for e in x_edges], fontsize=8)
        ax.set_yticks(y_edges, [f"{e:.2f}" for e in y_edges], fontsize=8)
        top = ax.secondary_xaxis("top")
        top.set_xticks(x_mid, list(BIN_LABELS), fontsize=7.5)
        top.tick_params(length=0)
        right = ax.secondary_yaxis("right")
        right.set_yticks(y_mid, list(BIN_LABELS), fontsize=7.5, rotation=90, va="center")
        right.tick_params(length=0)
        ax.set_xlabel("swing-foot height (m)", fontsize=9)
        if k % ncols == 0:
            ax.set_ylabel("pelvis height (m)", fontsize=9)
        ax.set_title(s.name, fontsize=10, fontweight="bold")
        ax.set_aspect("auto")
    assert mesh is not None
    cbar = fig.colorbar(mesh, ax=axes, shrink=0.85, pad=0.02)
    cbar.set_label("Failure (fall) rate, % of trials", fontsize=9)
    cbar.ax.tick_params(labelsize=8)
    fig.suptitle("Per-class failure rate over the 3 × 3 pose grid", fontsize=11)
    fig.savefig(out_png)


_TIER_SEGMENTS = (
    ("Perfect", "#2e7d32"),
    ("Marginal: hop", "#fbc02d"),
    ("Marginal: touchdown", "#fb8c00"),
    ("Marginal: hop + touchdown", "#e65100"),
    ("Marginal: drift (gate)", "#d7ccc8"),
    ("Failure", "#c62828"),
)


def _tier_partition(agg: Mapping[str, float | int]) -> list[float]:
    """Perfect, hop only, touchdown only, both, drift only, Failure — a partition adding to 100 %."""
    both = float(agg["hop_and_touchdown_rate"])
    return [
        float(agg["perfect"]),
        max(float(agg["hop_rate"]) - both, 0.0),
        max(float(agg["touchdown_rate"]) - both, 0.0),
        both,
        float(agg["drift_rate"]),
        float(agg["failure"]),
    ]


def _plot_outcome_tiers(summaries: Sequence[_PolicySummary], out_png: Path) -> None:
    fig = _new_figure(7.5, 1.6 + 0.45 * len(summaries))
    ax = fig.subplots()
    parts = np.array([_tier_partition(s.aggregate) for s in summaries])  # (n_policies, 6)
    y = np.arange(len(summaries))
    left = np.zeros(len(summaries))
    used = parts.max(axis=0) > 0
    for j, (label, color) in enumerate(_TIER_SEGMENTS):
        width = parts[:, j]
        if not used[j] and label not in ("Perfect", "Failure"):
            left += width
            continue
        ax.barh(y, width, left=left, color=color, edgecolor="white", linewidth=0.8, height=0.62, label=label)
        for yi, (l0, w) in enumerate(zip(left, width)):
            if w >= 6.0:
                dark = color in ("#fbc02d", "#d7ccc8")
                ax.text(
                    l0 + w / 2,
                    yi,
                    f"{w:.0f}",
                    ha="center",
                    va="center",
                    fontsize=8,
                    color="black" if dark else "white",
                    fontweight="bold",
                )
        left += width
    ax.set_yticks(y, [s.name for s in summaries], fontsize=9)
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("% of trials", fontsize=9)
    ax.tick_params(axis="x", labelsize=8)
    ax.spines[["top", "right"]].set_visible(False)
    ax.grid(axis="x", color="#dddddd", linewidth=0.6)
    ax.set_axisbelow(True)
    n_labels = len(ax.get_legend_handles_labels()[1])
    fig.legend(loc="outside lower center", ncol=n_labels if n_labels <= 4 else 3, fontsize=8, frameon=False)
    ax.set_title("Outcome tiers per policy", fontsize=10)
    fig.savefig(out_png)


# --------------------------------------------------------------------------------------------------
# The report folder
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReportFiles:
    """Paths of one written report folder."""

    out_dir: Path
    results_json: Path
    results_csv: Path
    report_md: Path
    failure_heatmap_png: Path
    outcome_tiers_png: Path


def _dump_results(results: Mapping[str, Any]) -> str:
    """Strict JSON, indented, except one line per trial (a 9000-trial noisy run stays readable)."""
    parts = []
    for key, value in results.items():
        if key == "trials":
            rows = ",\n".join("    " + json.dumps(t, allow_nan=False) for t in value)
            text = f"[\n{rows}\n  ]" if rows else "[]"
        else:
            text = json.dumps(value, indent=2, allow_nan=False).replace("\n", "\n  ")
        parts.append(f"  {json.dumps(key)}: {text}")
    return "{\n" + ",\n".join(parts) + "\n}\n"


def _csv_cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)  # exact; 'nan' / 'inf' / '-inf' for the non-finite
    return value


def _build_meta(records: Sequence[TrialRecord], title: str, meta: Mapping[str, Any] | None) -> dict[str, Any]:
    user = dict(meta or {})
    derived: dict[str, Any] = {"protocol": records[0].protocol, "split": records[0].split}
    for name in ("config_hash", "code_version"):
        values = sorted({getattr(r, name) for r in records})
        derived[name] = values[0] if len(values) == 1 else values
    for key, value in derived.items():
        if key in user and user[key] != value:
            raise ValueError(f"write_report: meta[{key!r}] = {user[key]!r} but the records say {value!r}")
    out: dict[str, Any] = {"title": title, **derived}
    out["date"] = user.pop("date", None) or datetime.now(UTC).isoformat(timespec="seconds")
    command = user.pop("command", None)
    if command is not None:
        out["command"] = command if isinstance(command, str) else " ".join(map(str, command))
    out.update({k: v for k, v in user.items() if k not in out})
    return out


def write_report(
    records: Sequence[TrialRecord],
    out_dir: str | Path,
    *,
    title: str = "Single-leg balance benchmark",
    meta: Mapping[str, Any] | None = None,
) -> ReportFiles:
    """Write the report folder for ``records`` (see the module docstring for its files).

    Args:
        records: the scored trials of one protocol on one split, any number of policies.
        out_dir: folder to write into (created if missing; the five files are overwritten).
        title: heading of ``report.md``.
        meta: extra provenance for ``results.json`` / ``report.md``: ``date`` (ISO text; default now,
            UTC), ``command`` (a string or argv list), and any other JSON-able key. ``protocol``,
            ``split``, ``config_hash`` and ``code_version`` are taken from the records; given here they
            must agree.

    Returns:
        The paths written.

    Raises:
        ValueError: no records, mixed protocols or splits, a duplicate (policy, clip, seed), a clip with
            two classes or support sides, a policy name with two policy hashes, or meta contradicting
            the records.
    """
    _validate(records)
    summaries = _summaries(records)
    full_meta = _build_meta(records, title, meta)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = ReportFiles(
        out_dir=out,
        results_json=out / "results.json",
        results_csv=out / "results.csv",
        report_md=out / "report.md",
        failure_heatmap_png=out / "failure_heatmap.png",
        outcome_tiers_png=out / "outcome_tiers.png",
    )

    results = {
        "schema": RESULTS_SCHEMA,
        "version": RESULTS_VERSION,
        "meta": full_meta,
        "policies": {s.name: s.as_json() for s in summaries},
        "trials": [r.to_dict() for r in records],
    }
    files.results_json.write_text(_dump_results(json_safe(results)))

    with files.results_csv.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(CSV_COLUMNS))
        writer.writeheader()
        for r in records:
            writer.writerow({k: _csv_cell(v) for k, v in r.to_dict().items()})

    files.report_md.write_text(_render_markdown(full_meta, summaries))
    _plot_failure_heatmap(summaries, files.failure_heatmap_png)
    _plot_outcome_tiers(summaries, files.outcome_tiers_png)
    return files


def load_results(results_json: str | Path) -> dict[str, Any]:
    """The parsed ``results.json`` (non-finite floats still as their strings), version-checked.

    Raises:
        ValueError: not a results file of this schema, or an unknown version.
    """
    data = json.loads(Path(results_json).read_text())
    if not isinstance(data, dict) or data.get("schema") != RESULTS_SCHEMA:
        raise ValueError(f"{results_json}: not a {RESULTS_SCHEMA} file")
    if data.get("version") != RESULTS_VERSION:
        raise ValueError(
            f"{results_json}: results version {data.get('version')!r}, this code reads version {RESULTS_VERSION}"
        )
    return data


def load_records(results_json: str | Path) -> list[TrialRecord]:
    """The trial records of a ``results.json`` written by `write_report`, in their original order."""
    return [TrialRecord.from_dict(t) for t in load_results(results_json)["trials"]]
