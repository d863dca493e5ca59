"""Grouping and aggregation of trials per policy, and the Markdown of the report."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from ddc.motions.classes import FOOT_EDGES, PELVIS_EDGES, class_name
from ddc.scorer.metrics import AGGREGATE_KEYS, Tier, TrialMetrics, aggregate

if TYPE_CHECKING:
    pass
from ddc.scorer.report.records import _GRID_COLS, _GRID_ROWS, BIN_LABELS, TrialRecord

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

_BOLD_NOTE = (" Best per column in **bold** (as printed; a column where all policies tie is not marked), and only"
              " where the best is a passing policy's: one that does not fail every trial.")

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


def passing(aggregate_row: Mapping[str, float | int]) -> bool:
    """A policy passes when it does not fail every trial (its Failure rate is below 100 %): only a passing
    policy's value is ever bold."""
    return float(aggregate_row["failure"]) < 100.0


def _metric_table(summaries: Sequence[_PolicySummary], cols: Sequence[_Col], extra: bool) -> list[str]:
    best = [_best_texts(c, [s.aggregate[c.key] for s in summaries]) for c in cols]
    header = ["Policy", *(c.header for c in cols)] + (["n trials / clips"] if extra else [])
    rows = []
    for s in summaries:
        cells = [s.name]
        for c, wins in zip(cols, best):
            t = c.text(s.aggregate[c.key])
            cells.append(f"**{t}**" if t in wins and passing(s.aggregate) else t)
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
