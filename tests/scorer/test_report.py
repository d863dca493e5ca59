"""Report writer and checkpoint sweep on synthetic trial metrics whose tables are known by hand."""

from __future__ import annotations

import csv
import json
import math
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ddc.scorer.metrics import Tier, TrialMetrics, aggregate
from ddc.scorer.report import (
    CSV_COLUMNS,
    RESULTS_VERSION,
    ReportFiles,
    TrialRecord,
    class_grid,
    load_records,
    load_results,
    render_markdown,
    write_report,
)
from ddc.scorer.sweep_plot import SweepPoint, plot_sweep, select_best, selection_key

SEEDS = (0, 1)
CLIPS_PER_CLASS = 3
CLASSES = [(p, f) for p in range(3) for f in range(3)]
META = {"date": "2026-01-02T03:04:05+00:00", "command": ["ddc", "score", "--split", "val"], "operator": "ci"}


def make_metrics(
    policy: str,
    clip_id: str,
    seed: int,
    tier: Tier,
    *,
    hop: bool = False,
    touchdown: bool = False,
    support_side: str = "left",
    **values: Any,
) -> TrialMetrics:
    """A `TrialMetrics` of a chosen tier; continuous values default to a plausible stance."""
    fell = tier is Tier.FAILURE
    base: dict[str, Any] = {
        "clip_id": clip_id,
        "seed": seed,
        "policy": policy,
        "support_side": support_side,
        "tier": tier,
        "fall": fell,
        "hop": hop,
        "touchdown": touchdown,
        "track_fail": False,
        "hop_count": int(hop),
        "stance_lost": False,
        "ttf_s": 1.5 if fell else None,
        "fall_time_s": 2.3 if fell else None,
        "window_s": 3.3,
        "episode_s": 4.98,
        "mos_ml": -0.05,
        "mos_ap": 0.03,
        "mc_ml": -0.04,
        "mc_ap": 0.05,
        "mos_2d": -0.05,
        "mc_2d": -0.03,
        "xcom_out_s": 0.5,
        "ttb_ml": 1.0,
        "ttb_ap": 2.0,
        "e_pos_mm": 100.0,
        "e_vel": 4.0,
        "e_acc": 1.0,
        "slip_mm_s": 10.0,
        "jerk": 0.5,
    }
    base.update(values)
    return TrialMetrics(**base)


def make_record(m: TrialMetrics, pelvis_bin: int, foot_bin: int, **kw: Any) -> TrialRecord:
    ids: dict[str, Any] = {
        "policy_hash": f"sha-{m.policy}",
        "protocol": "noisy",
        "split": "val",
        "config_hash": "cfg-1234",
        "code_version": "0.1.0+gabc",
    }
    ids.update(kw)
    return TrialRecord(metrics=m, pelvis_bin=pelvis_bin, foot_bin=foot_bin, **ids)


def clip_of(p: int, f: int, c: int) -> str:
    return f"P{p}F{f}-c{c}"


def build_records() -> list[TrialRecord]:
    """Three policies, 9 classes × 3 clips × 2 seeds each.

    - alpha: always Perfect; the best MoS_ml (−0.010) and Failure (0 %).
    - beta: Perfect only in the (high pelvis, low foot) class P2F0; elsewhere seed 0 falls and seed 1
      touches down (Marginal).
    - gamma: clip c0 Perfect, c1 Marginal with hop + touchdown, c2 falls; the lowest E_pos (20 mm).
    """
    out = []
    for p, f in CLASSES:
        for c in range(CLIPS_PER_CLASS):
            clip = clip_of(p, f, c)
            side = "left" if c % 2 == 0 else "right"
            for seed in SEEDS:
                extra: dict[str, Any] = {}
                if (p, f, c, seed) == (0, 0, 0, 0):
                    extra = {"slip_mm_s": math.nan, "mos_2d": -math.inf}  # NaN / inf must survive the files
                out.append(
                    make_record(
                        make_metrics("alpha", clip, seed, Tier.PERFECT, support_side=side, mos_ml=-0.010, **extra),
                        p,
                        f,
                    )
                )
                if (p, f) == (2, 0):
                    beta = make_metrics("beta", clip, seed, Tier.PERFECT, support_side=side)
                elif seed == 0:
                    beta = make_metrics("beta", clip, seed, Tier.FAILURE, support_side=side)
                else:
                    beta = make_metrics("beta", clip, seed, Tier.MARGINAL, touchdown=True, support_side=side)
                out.append(make_record(make_metrics_like(beta, mos_ml=-0.200, e_pos_mm=300.0), p, f))
                tier = (Tier.PERFECT, Tier.MARGINAL, Tier.FAILURE)[c]
                gamma = make_metrics(
                    "gamma",
                    clip,
                    seed,
                    tier,
                    hop=c == 1,
                    touchdown=c == 1,
                    support_side=side,
                    mos_ml=-0.300 + 0.01 * seed,
                    e_pos_mm=20.0,
                )
                out.append(make_record(gamma, p, f))
    return out


def make_metrics_like(m: TrialMetrics, **values: Any) -> TrialMetrics:
    return TrialMetrics.from_dict({**m.to_dict(), **values})


@pytest.fixture(scope="module")
def records() -> list[TrialRecord]:
    return build_records()


@pytest.fixture(scope="module")
def report(records: list[TrialRecord], tmp_path_factory: pytest.TempPathFactory) -> ReportFiles:
    return write_report(records, tmp_path_factory.mktemp("report") / "val", title="Validation", meta=META)


def same_number(stored: Any, value: float) -> bool:
    """A results.json number (non-finite ones stored as "NaN" / "Infinity" / "-Infinity") equals value."""
    got = float(stored) if isinstance(stored, str) else stored
    return (math.isnan(got) and math.isnan(value)) or got == value


def by_policy(records: list[TrialRecord], policy: str) -> list[TrialMetrics]:
    return [r.metrics for r in records if r.policy == policy]


# ------------------------------------------------------------------------------------ Markdown parsing


def section(md: str, heading: str) -> str:
    start = md.index(heading + "\n")
    rest = md[start + len(heading) + 1 :]
    ends = [i for i in (rest.find("\n## "), rest.find("\n### ")) if i >= 0]
    return rest[: min(ends)] if ends else rest


def parse_table(text: str) -> tuple[list[str], dict[str, list[str]]]:
    """(header, first cell → the other cells) of the first pipe table in ``text``."""
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]
    split = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in lines]
    header, body = split[0], split[2:]
    return header, {row[0]: row[1:] for row in body}


def unbold(cell: str) -> str:
    return cell.removeprefix("**").removesuffix("**")


# ------------------------------------------------------------------------------------------- records


def test_record_ids_come_from_the_metrics(records: list[TrialRecord]) -> None:
    r = records[0]
    assert (r.policy, r.clip_id, r.seed, r.support_side, r.class_name) == ("alpha", "P0F0-c0", 0, "left", "P0F0")
    assert list(r.to_dict()) == list(CSV_COLUMNS)


def test_record_json_round_trip_is_exact(records: list[TrialRecord]) -> None:
    for r in records[:12]:
        back = TrialRecord.from_json(r.to_json())
        assert back.to_json() == r.to_json()
    odd = records[0]  # NaN slip, −inf mos_2d, ttf None
    back = TrialRecord.from_json(odd.to_json())
    assert math.isnan(back.metrics.slip_mm_s) and back.metrics.mos_2d == -math.inf
    assert back.metrics.ttf_s is None and back.metrics.tier is Tier.PERFECT
    json.loads(odd.to_json(), parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    plain = records[3]
    assert TrialRecord.from_json(plain.to_json()) == plain


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"pelvis_bin": 3}, "pelvis_bin"),
        ({"foot_bin": True}, "foot_bin"),
        ({"protocol": "dirty"}, "protocol"),
        ({"split": ""}, "split"),
    ],
)
def test_record_rejects_bad_ids(records: list[TrialRecord], change: dict[str, Any], match: str) -> None:
    r = records[0]
    kw = {
        "metrics": r.metrics,
        "policy_hash": r.policy_hash,
        "pelvis_bin": r.pelvis_bin,
        "foot_bin": r.foot_bin,
        "protocol": r.protocol,
        "split": r.split,
        "config_hash": r.config_hash,
        "code_version": r.code_version,
    }
    with pytest.raises(ValueError, match=match):
        TrialRecord(**{**kw, **change})


def test_record_from_dict_rejects_missing_unknown_and_mismatched_class(records: list[TrialRecord]) -> None:
    d = records[5].to_dict()
    with pytest.raises(ValueError, match="missing keys"):
        TrialRecord.from_dict({k: v for k, v in d.items() if k != "e_acc"})
    with pytest.raises(ValueError, match="unknown keys"):
        TrialRecord.from_dict({**d, "bogus": 1})
    with pytest.raises(ValueError, match="does not match"):
        TrialRecord.from_dict({**d, "class": "P2F2"})
    with pytest.raises(ValueError, match="hop_count"):
        TrialRecord.from_dict({**d, "hop_count": 1.5})


# ---------------------------------------------------------------------------------------- JSON / CSV


def test_report_folder_layout(report: ReportFiles) -> None:
    names = sorted(p.name for p in report.out_dir.iterdir())
    assert names == ["failure_heatmap.png", "outcome_tiers.png", "report.md", "results.csv", "results.json"]


def test_results_json_round_trips_records(report: ReportFiles, records: list[TrialRecord]) -> None:
    loaded = load_records(report.results_json)
    assert [r.to_json() for r in loaded] == [r.to_json() for r in records]
    assert loaded[1:] == records[1:]  # records[0] holds a NaN, which never compares equal
    # strict JSON: no bare NaN / Infinity anywhere in the file
    json.loads(report.results_json.read_text(), parse_constant=lambda c: pytest.fail(f"bare {c}"))


def test_results_json_meta_and_aggregates(report: ReportFiles, records: list[TrialRecord]) -> None:
    data = load_results(report.results_json)
    assert data["version"] == RESULTS_VERSION
    meta = data["meta"]
    assert meta["protocol"] == "noisy" and meta["split"] == "val"
    assert meta["config_hash"] == "cfg-1234" and meta["code_version"] == "0.1.0+gabc"
    assert meta["date"] == META["date"] and meta["command"] == "ddc score --split val"
    assert meta["operator"] == "ci" and meta["title"] == "Validation"
    assert list(data["policies"]) == ["alpha", "beta", "gamma"]
    for name, entry in data["policies"].items():
        ms = by_policy(records, name)
        expected = aggregate(ms)
        assert entry["policy_hash"] == f"sha-{name}"
        assert entry["seeds"] == list(SEEDS) and entry["n_trials"] == len(ms) == 54 and entry["n_clips"] == 27
        for key, value in expected.items():
            assert same_number(entry["aggregate"][key], value), key
        assert sorted(entry["per_class"]) == sorted(f"P{p}F{f}" for p, f in CLASSES)
        p2f0 = aggregate([m for m in ms if m.clip_id.startswith("P2F0")])
        assert entry["per_class"]["P2F0"]["perfect"] == p2f0["perfect"]


def test_results_csv_one_row_per_trial(report: ReportFiles, records: list[TrialRecord]) -> None:
    with report.results_csv.open(newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        assert tuple(reader.fieldnames or ()) == CSV_COLUMNS
    assert len(rows) == len(records)
    for row, r in zip(rows, records):
        assert (row["policy"], row["clip_id"], int(row["seed"]), row["class"]) == (
            r.policy,
            r.clip_id,
            r.seed,
            r.class_name,
        )
        assert row["tier"] == r.metrics.tier.value and row["policy_hash"] == r.policy_hash
        assert float(row["e_pos_mm"]) == r.metrics.e_pos_mm and float(row["mos_ml"]) == r.metrics.mos_ml
        assert row["config_hash"] == "cfg-1234" and row["code_version"] == "0.1.0+gabc"
        assert (row["ttf_s"] == "") == (r.metrics.ttf_s is None)
    assert rows[0]["slip_mm_s"] == "nan" and rows[0]["mos_2d"] == "-inf"


# --------------------------------------------------------------------------------------------- tables


def test_main_table_rows_match_the_aggregates(report: ReportFiles, records: list[TrialRecord]) -> None:
    md = report.report_md.read_text()
    header, rows = parse_table(section(md, "## Main results"))
    assert header[0] == "Policy" and list(rows) == ["alpha", "beta", "gamma"]
    cols = {name: i for i, name in enumerate(header[1:])}
    for policy in rows:
        agg = aggregate(by_policy(records, policy))
        cells = [unbold(c) for c in rows[policy]]
        for col, key in [
            ("Perfect % ↑", "perfect"),
            ("Marginal %", "marginal"),
            ("↳ hop %", "hop_rate"),
            ("↳ touchdown %", "touchdown_rate"),
            ("Failure % ↓", "failure"),
        ]:
            assert float(cells[cols[col]]) == pytest.approx(agg[key], abs=0.05), (policy, col)
        assert float(cells[cols["MoS_ml ↑"]]) == pytest.approx(agg["mos_ml"], abs=5e-4)
        assert float(cells[cols["MoS_ap ↑"]]) == pytest.approx(agg["mos_ap"], abs=5e-4)
        assert float(cells[cols["xCoM-out ↓"]]) == pytest.approx(agg["xcom_out_s"], abs=5e-3)
        assert cells[cols["n trials / clips"]] == "54 / 27"
    # hand-computed: beta is Perfect in 1 class of 9; elsewhere half its trials fall, half touch down
    beta = [unbold(c) for c in rows["beta"]]
    assert beta[cols["Perfect % ↑"]] == "11.1"
    assert beta[cols["Failure % ↓"]] == "44.4" and beta[cols["↳ touchdown %"]] == "44.4"
    gamma = [unbold(c) for c in rows["gamma"]]
    assert gamma[cols["Marginal %"]] == "33.3" and gamma[cols["↳ hop %"]] == "33.3"


def test_bold_marks_the_best_value_in_the_right_direction(report: ReportFiles) -> None:
    md = report.report_md.read_text()
    header, rows = parse_table(section(md, "## Main results"))
    col = {name: i for i, name in enumerate(header[1:])}
    assert rows["alpha"][col["MoS_ml ↑"]] == "**-0.010**"  # higher is better
    assert not rows["beta"][col["MoS_ml ↑"]].startswith("**")
    assert rows["alpha"][col["Perfect % ↑"]] == "**100.0**"
    assert rows["alpha"][col["Failure % ↓"]] == "**0.0**"  # lower is better
    assert all(not rows[p][col["Marginal %"]].startswith("**") for p in rows)  # no direction: never bold
    assert all(not rows[p][col["MoS_ap ↑"]].startswith("**") for p in rows)  # all tie: not marked

    header, rows = parse_table(section(md, "## Full metrics"))
    col = {name: i for i, name in enumerate(header[1:])}
    assert rows["gamma"][col["E_pos ↓"]] == "**20**"
    assert [rows[p][col["E_pos ↓"]] for p in ("alpha", "beta")] == ["100", "300"]
    assert rows["alpha"][col["TTF ↑"]] == "**4.98**"  # nobody falls: the episode length


def test_per_class_table_orientation_and_values(report: ReportFiles) -> None:
    md = report.report_md.read_text()
    header, rows = parse_table(section(md, "### beta"))
    assert header[0] == "pelvis height \\ swing-foot height"
    assert [h.split()[0] for h in header[1:]] == ["low", "mid", "high"]  # swing-foot height, low → high
    assert [r.split()[0] for r in rows] == ["high", "mid", "low"]  # pelvis height, high → low
    assert header[1] == "low (0.09–0.28 m)" and next(iter(rows)) == "high (0.65–0.78 m)"
    grid = [[float(c) for c in cells] for cells in rows.values()]
    assert grid == [[100.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]  # only (high pelvis, low foot)
    _, rows = parse_table(section(md, "### gamma"))
    assert all(c == "33.3" for cells in rows.values() for c in cells)
    assert "54 trials over 27 clips, seeds 0–1" in section(md, "### beta")


def test_class_grid_orientation() -> None:
    per_class = {"P2F0": {"perfect": 100.0}, "P0F2": {"perfect": 7.0}}
    grid = class_grid(per_class, "perfect")
    assert grid[0, 0] == 100.0 and grid[2, 2] == 7.0
    assert int(np.isnan(grid).sum()) == 7
    with pytest.raises(ValueError, match="unknown key"):
        class_grid(per_class, "nope")


def test_single_policy_report_has_no_bold_and_missing_classes(tmp_path: Path, records: list[TrialRecord]) -> None:
    only = [r for r in records if r.policy == "gamma" and r.pelvis_bin != 1]
    files = write_report(only, tmp_path, meta={"date": "x"})
    md = files.report_md.read_text()
    assert "**" not in section(md, "## Main results").split("\n\n")[1]
    _, rows = parse_table(section(md, "### gamma"))
    assert rows["mid (0.51–0.65 m)"] == ["–", "–", "–"]
    assert is_png(files.failure_heatmap_png) and is_png(files.outcome_tiers_png)
    assert render_markdown(only, load_results(files.results_json)["meta"]) == md


# ------------------------------------------------------------------------------------------ validation


def test_write_report_rejects_inconsistent_records(tmp_path: Path, records: list[TrialRecord]) -> None:
    with pytest.raises(ValueError, match="no trial records"):
        write_report([], tmp_path)
    clean = make_record(make_metrics("delta", "P0F0-c0", 0, Tier.PERFECT), 0, 0, protocol="clean")
    with pytest.raises(ValueError, match="protocols"):
        write_report([*records, clean], tmp_path)
    with pytest.raises(ValueError, match="duplicate trial"):
        write_report([*records, records[4]], tmp_path)
    moved = make_record(make_metrics("delta", "P0F0-c0", 0, Tier.PERFECT), 1, 0)
    with pytest.raises(ValueError, match="one class"):
        write_report([*records, moved], tmp_path)
    rehashed = make_record(make_metrics("alpha", "extra", 0, Tier.PERFECT), 0, 0, policy_hash="other")
    with pytest.raises(ValueError, match="several policy hashes"):
        write_report([*records, rehashed], tmp_path)
    with pytest.raises(ValueError, match="meta"):
        write_report(records, tmp_path, meta={"split": "test"})


def test_load_rejects_unknown_version(tmp_path: Path, report: ReportFiles) -> None:
    data = json.loads(report.results_json.read_text())
    data["version"] = RESULTS_VERSION + 1
    path = tmp_path / "results.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="version"):
        load_records(path)
    path.write_text(json.dumps({"schema": "something.else"}))
    with pytest.raises(ValueError, match="not a"):
        load_records(path)


# ---------------------------------------------------------------------------------------------- figures


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    width, height = struct.unpack(">II", head[16:24])
    return int(width), int(height)


def is_png(path: Path) -> bool:
    width, height = png_size(path)
    return path.stat().st_size > 10_000 and width >= 600 and height >= 300


def test_pngs_are_valid_and_reasonably_sized(report: ReportFiles) -> None:
    for path in (report.failure_heatmap_png, report.outcome_tiers_png):
        assert is_png(path), path
        width, height = png_size(path)
        assert width <= 4000 and height <= 4000
    # three policies: one row of panels, wider than tall
    width, height = png_size(report.failure_heatmap_png)
    assert width > height


def test_importing_the_report_loads_no_matplotlib() -> None:
    code = "import sys, ddc.scorer.report, ddc.scorer.sweep_plot; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ------------------------------------------------------------------------------------- checkpoint sweep


def point(
    step: int, perfect: float, mos_ml: float = -0.05, mos_ap: float = 0.03, reward: float | None = None
) -> SweepPoint:
    return SweepPoint(
        step=step, path=f"ckpt/model_{step}.pt", perfect=perfect, mos_ml=mos_ml, mos_ap=mos_ap, reward=reward
    )


def test_select_best_by_perfect_then_worst_axis_mos_then_lower_step() -> None:
    pts = [point(100, 80.0), point(200, 95.0, mos_ml=-0.08), point(300, 95.0, mos_ml=-0.02), point(400, 90.0)]
    assert select_best(pts).step == 300  # Perfect ties at 95: higher MoS wins
    # the tie-break is min(ML, AP): a better ML does not save a worse AP
    pts = [point(10, 95.0, mos_ml=-0.01, mos_ap=-0.20), point(20, 95.0, mos_ml=-0.05, mos_ap=0.03)]
    assert select_best(pts).step == 20
    # a full tie goes to the earlier checkpoint, in any input order
    pts = [point(500, 95.0), point(300, 95.0), point(700, 95.0)]
    assert select_best(pts).step == 300
    # an unknown margin never wins a tie
    pts = [point(1, 95.0, mos_ml=math.nan), point(2, 95.0, mos_ml=-0.9)]
    assert select_best(pts).step == 2
    assert selection_key(point(5, 50.0, mos_ml=-0.1, mos_ap=0.2)) == (50.0, -0.1, -5)


def test_select_best_rejects_empty_and_duplicate_steps() -> None:
    with pytest.raises(ValueError, match="no checkpoints"):
        select_best([])
    with pytest.raises(ValueError, match="steps \\[100\\]"):
        select_best([point(100, 1.0), point(100, 2.0)])
    with pytest.raises(ValueError, match="perfect"):
        point(1, 120.0)


def test_plot_sweep_writes_a_png(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    pts = [point(2000 * i, float(rng.uniform(0, 100)), reward=float(30 - 30 * np.exp(-i / 20))) for i in range(80)]
    out = plot_sweep(pts, tmp_path / "sweep" / "ckpt_sweep.png")
    assert out == tmp_path / "sweep" / "ckpt_sweep.png" and is_png(out)
    no_reward = plot_sweep([point(i, 10.0 * i) for i in range(5)], tmp_path / "plain.png")
    assert is_png(no_reward)
    with pytest.raises(ValueError, match="not one of the points"):
        plot_sweep(pts, tmp_path / "x.png", best=point(1, 1.0))
