"""Reports as a user reads them: unique policy names, bold only for a passing best, one name per quantity
(CSV, JSON and Markdown), and version-1 results still readable."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest

from ddc.scorer.metrics import Tier
from ddc.scorer.report import load_results, write_report
from ddc.scorer.report.records import unique_policy_names
from tests.scorer.test_report import make_metrics, make_record


def test_names_shared_by_different_policies_get_their_folder_then_their_hash() -> None:
    names = unique_policy_names([
        ("policy", "onnx:aaaa1111bbbb", "/x/runA/policy.onnx"),
        ("policy", "onnx:cccc2222dddd", "/x/runB/policy.onnx"),
        ("balance", "builtin:balance", "balance"),
    ])
    assert names == ["runA/policy", "runB/policy", "balance"]
    same_parent = unique_policy_names([
        ("policy", "onnx:aaaa1111bbbb", "/a/run/policy.onnx"),
        ("policy", "onnx:cccc2222dddd", "/b/run/policy.onnx"),
    ])
    assert same_parent == ["run/policy@aaaa1111", "run/policy@cccc2222"]
    assert len(set(same_parent)) == 2
    # one policy (one hash) keeps its plain name
    assert unique_policy_names([("policy", "onnx:aaaa", "/a/policy.onnx")]) == ["policy"]


def test_two_checkpoints_named_alike_are_two_policies_in_the_jobs_and_the_report(tmp_path: Path) -> None:
    from ddc.scorer.cli import make_jobs
    from ddc.scorer.clips import ClipInfo
    from ddc.scorer.config import score_cfg
    from ddc.tools.bench.loop import write_mlp

    paths = []
    for run, seed in (("runA", 1), ("runB", 2)):
        (tmp_path / run).mkdir()
        write_mlp(tmp_path / run / "policy.onnx", hidden=8, seed=seed, scale=0.01)
        paths.append(str(tmp_path / run / "policy.onnx"))
    cfg = score_cfg(policy=(*paths, paths[0]))  # the first one twice: scored once
    jobs, names = make_jobs(cfg, [ClipInfo("P2F0-000", "P2F0", "left")], "cfg")
    assert sorted(names.values()) == ["runA/policy", "runB/policy"] and len(jobs) == 2
    # the report takes them apart (it refused one name with two hashes: "several policy hashes")
    records = [make_record(make_metrics(names[j.policy_hash], j.clip_id, 0, Tier.FAILURE), 2, 0,
                           policy_hash=j.policy_hash) for j in jobs]
    files = write_report(records, tmp_path / "report")
    assert set(load_results(files.results_json)["policies"]) == {"runA/policy", "runB/policy"}


def _bold_cells(md: str) -> list[str]:
    rows = [line for line in md.splitlines() if line.startswith("| ")]  # table rows, not the captions
    return [cell for line in rows for cell in re.findall(r"\*\*([^*|]+)\*\*", line)]


def test_nothing_is_bold_when_every_policy_fails(tmp_path: Path) -> None:
    records = [make_record(make_metrics(p, f"P2F0-c{c}", 0, Tier.FAILURE, mos_ml=m), 2, 0)
               for p, m in (("a", -0.1), ("b", -0.3)) for c in range(2)]
    md = write_report(records, tmp_path).report_md.read_text()
    assert "-0.100" in md and _bold_cells(md) == []  # a is "best" at MoS, but falls on every clip


def test_a_failing_policys_best_is_not_bold_a_passing_ones_is(tmp_path: Path) -> None:
    records = []
    for c in range(2):
        records.append(make_record(make_metrics("fails", f"P2F0-c{c}", 0, Tier.FAILURE, mos_ml=0.050), 2, 0))
        tier = Tier.PERFECT if c == 0 else Tier.FAILURE
        records.append(make_record(make_metrics("passes", f"P2F0-c{c}", 0, tier, mos_ml=-0.200), 2, 0))
    md = write_report(records, tmp_path).report_md.read_text()
    main = md.split("## Main", 1)[1].split("\n## ", 1)[0]
    row = {line.split("|")[1].strip(): line for line in main.splitlines() if line.startswith("| passes")
           or line.startswith("| fails")}
    assert "**50.0**" in row["passes"]  # Perfect 50 % vs 0 %: best, and passing
    assert "**+0.050**" not in row["fails"] and "+0.050" in row["fails"]  # best MoS, but every trial fails
    assert "**" not in row["fails"]


def test_one_name_per_quantity_across_csv_json_and_markdown(tmp_path: Path) -> None:
    records = [
        make_record(make_metrics("p", "P2F0-c0", 0, Tier.FAILURE, ttf_s=1.5, fall_time_s=2.3), 2, 0),
        make_record(make_metrics("p", "P2F0-c1", 0, Tier.PERFECT), 2, 0),
    ]
    files = write_report(records, tmp_path)
    with files.results_csv.open() as fh:
        rows = list(csv.DictReader(fh))
    episode = [float(r["ttf_episode_s"]) for r in rows]
    window = [float(r["ttf_window_s"]) for r in rows]
    assert episode == [2.3, 4.98] and window == [1.5, 3.3]  # censored at the episode / window length
    agg = load_results(files.results_json)["policies"]["p"]["aggregate"]
    assert "ttf_s" not in agg  # the per-trial ttf_s (None without a fall) is another quantity
    assert agg["ttf_episode_s"] == pytest.approx(sum(episode) / 2)
    assert agg["ttf_window_s"] == pytest.approx(sum(window) / 2)
    trial = json.loads(files.results_json.read_text())["trials"][0]
    assert trial["ttf_episode_s"] == 2.3 and trial["ttf_window_s"] == 1.5
    assert f"{agg['ttf_episode_s']:.2f}" in files.report_md.read_text()  # the TTF column


def test_version_1_results_are_migrated_on_load(tmp_path: Path) -> None:
    files = write_report([make_record(make_metrics("p", "P2F0-c0", 0, Tier.PERFECT), 2, 0)], tmp_path)
    data = json.loads(files.results_json.read_text())
    data["version"] = 1
    for row in (data["policies"]["p"]["aggregate"], *data["policies"]["p"]["per_class"].values()):
        row["ttf_s"] = row.pop("ttf_window_s")
    for t in data["trials"]:
        del t["ttf_window_s"], t["ttf_episode_s"]
    old = tmp_path / "v1.json"
    old.write_text(json.dumps(data))
    back = load_results(old)
    assert back["policies"]["p"]["aggregate"]["ttf_window_s"] == pytest.approx(3.3)
    from ddc.scorer.report import load_records

    assert load_records(old)[0].metrics.ttf_episode_s == pytest.approx(4.98)
