"""The benchmark report: the paper's tables and figures for any set of policies.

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

Rooms: `records` (the trial record, CSV columns, JSON floats), `tables` (aggregation and Markdown),
`figures` (PNG), and this module (the report folder: `write_report`, `load_results`, `load_records`).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ddc.scorer.report.figures import (
    _plot_failure_heatmap,
    _plot_outcome_tiers,
)
from ddc.scorer.report.records import (
    BIN_LABELS,
    CSV_COLUMNS,
    RESULTS_SCHEMA,
    RESULTS_VERSION,
    Protocol,
    TrialRecord,
    json_safe,
)
from ddc.scorer.report.tables import (
    _render_markdown,
    _summaries,
    _validate,
    class_grid,
    render_markdown,
)

__all__ = [
    "BIN_LABELS",
    "CSV_COLUMNS",
    "RESULTS_SCHEMA",
    "RESULTS_VERSION",
    "Protocol",
    "ReportFiles",
    "TrialRecord",
    "class_grid",
    "json_safe",
    "load_records",
    "load_results",
    "render_markdown",
    "write_report",
]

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
    if data.get("version") in (1, 2):  # migration: the aggregate's ttf_s became ttf_window_s (one name per
        for policy in data.get("policies", {}).values():  # quantity); trials gained the clip file's hash
            for row in (policy.get("aggregate", {}), *policy.get("per_class", {}).values()):
                if "ttf_s" in row:
                    row["ttf_window_s"] = row.pop("ttf_s")
        for trial in data.get("trials", []):
            trial.setdefault("clip_sha256", "")
        data["version"] = RESULTS_VERSION
    if data.get("version") != RESULTS_VERSION:
        raise ValueError(
            f"{results_json}: results version {data.get('version')!r}, this code reads versions 1 to "
            f"{RESULTS_VERSION}"
        )
    return data


def load_records(results_json: str | Path) -> list[TrialRecord]:
    """The trial records of a ``results.json`` written by `write_report`, in their original order."""
    return [TrialRecord.from_dict(t) for t in load_results(results_json)["trials"]]
