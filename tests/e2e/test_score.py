"""``ddc score`` end to end: real lockstep sim workers and controllers over Zenoh, scoring workers under
a coordinator, a small real motion set, the full report."""

from __future__ import annotations

import csv
import json
import math
import pathlib
import subprocess
import sys

import pytest

from ddc.motions.config import MotionsCfg
from ddc.motions.dataset import build

pytestmark = pytest.mark.e2e
METRICS = ("tier", "mos_ml", "mos_ap", "e_pos_mm", "slip_mm_s", "jerk", "ttf_s")


@pytest.fixture(scope="module")
def motions(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("score-motions") / "set"
    return build(MotionsCfg(per_class=4, classes=("P2F0", "P1F1"), out=out, workers=2, progress=False))


def score(motions: pathlib.Path, out: pathlib.Path, *args: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run([sys.executable, "-m", "ddc", "score", "--motions", str(motions), "--split", "test",
                           "--out", str(out), *args], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def rows(out: pathlib.Path) -> dict[tuple[str, str, str], dict[str, str]]:
    with (out / "results.csv").open() as fh:
        return {(r["policy"], r["clip_id"], r["seed"]): r for r in csv.DictReader(fh)}


def test_score_two_baselines_writes_the_full_report(motions: pathlib.Path, tmp_path: pathlib.Path) -> None:
    out = tmp_path / "clean"
    proc = score(motions, out, "--policy", "playback", "--policy", "balance", "--envs", "4", "--workers", "2")
    assert "Main results" in proc.stdout
    for name in ("results.json", "results.csv", "report.md", "failure_heatmap.png", "outcome_tiers.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 200, name
    results = json.loads((out / "results.json").read_text())
    trials = results["trials"]
    assert len(trials) == 2 * 4  # two policies × four test clips × one seed
    for t in trials:
        assert t["policy_hash"] and t["config_hash"] and t["code_version"] and t["clip_id"]
    agg = {name: p["aggregate"] for name, p in results["policies"].items()}
    # the default PD cannot even hold the stand (docs/robot.md §1): naive playback falls on every clip
    assert agg["playback"]["failure"] == 100.0
    # the model-based controller holds the robot up far longer than naive tracking does
    assert agg["balance"]["ttf_episode_s"] > agg["playback"]["ttf_episode_s"] + 1.0
    assert agg["balance"]["perfect"] + agg["balance"]["marginal"] + agg["balance"]["failure"] == pytest.approx(100.0)


def test_one_worker_and_two_workers_give_identical_trials(motions: pathlib.Path, tmp_path: pathlib.Path) -> None:
    one, two = tmp_path / "one", tmp_path / "two"
    score(motions, one, "--policy", "balance", "--envs", "2", "--workers", "1")
    score(motions, two, "--policy", "balance", "--envs", "2", "--workers", "2")
    a, b = rows(one), rows(two)
    assert a.keys() == b.keys() and len(a) == 4
    for key in a:
        assert {m: a[key][m] for m in METRICS} == {m: b[key][m] for m in METRICS}, key


def test_an_interrupted_run_resumes_from_its_store(motions: pathlib.Path, tmp_path: pathlib.Path) -> None:
    out = tmp_path / "resume"
    score(motions, out, "--policy", "playback", "--envs", "4", "--limit", "2")
    stored = sorted((out / "store").glob("*.json"))
    assert len(stored) == 2
    before = {p.name: p.stat().st_mtime_ns for p in stored}
    score(motions, out, "--policy", "playback", "--envs", "4")
    after = sorted((out / "store").glob("*.json"))
    assert len(after) == 4
    assert all(p.stat().st_mtime_ns == before[p.name] for p in after if p.name in before)  # not redone
    # everything stored: the third run starts no worker and writes the same report
    import shutil

    shutil.rmtree(out / "logs")
    trials = rows(out)
    again = score(motions, out, "--policy", "playback", "--envs", "4")
    assert "nothing to do, all 4 results" in again.stdout and not (out / "logs").exists()
    assert rows(out) == trials


def test_checkpoint_sweep_scores_onnx_checkpoints_and_picks_one(motions: pathlib.Path,
                                                                tmp_path: pathlib.Path) -> None:
    from ddc.tools.bench.loop import write_mlp

    ckpts = tmp_path / "ckpts"
    ckpts.mkdir()
    for step, scale in ((1000, 0.01), (2000, 0.02)):  # small random actors: near the default pose
        write_mlp(ckpts / f"actor_{step}.onnx", hidden=32, seed=step, scale=scale, step=str(step),
                  train_reward=str(step / 100))
    proc = subprocess.run([sys.executable, "-m", "ddc", "score", "sweep", str(ckpts), "--split", "val",
                           "--motions", str(motions), "--envs", "4"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    sweep = json.loads((ckpts / "sweep" / "sweep.json").read_text())
    assert [p["step"] for p in sweep["points"]] == [1000, 2000]
    assert [p["reward"] for p in sweep["points"]] == [10.0, 20.0]
    # the documented rule, on the scored points: Perfect rate, then the worse-axis MoS (NaN last), then the
    # earlier step
    def rank(p: dict) -> tuple[float, float, int]:
        mos = min(p["mos_ml"], p["mos_ap"])
        return p["perfect"], -math.inf if math.isnan(mos) else mos, -p["step"]

    assert sweep["best"]["step"] == max(sweep["points"], key=rank)["step"]
    assert (ckpts / "sweep" / "sweep.png").stat().st_size > 1000
    assert "best checkpoint" in proc.stdout


def test_another_methods_adapter_is_scored_through_the_controller_process(motions: pathlib.Path,
                                                                          tmp_path: pathlib.Path) -> None:
    import numpy as np

    from tests.controller.test_adapters import adapter_file, write_linear

    model = write_linear(tmp_path / "legs.onnx", np.zeros((44, 12)), np.zeros(12))  # legs at the default
    spec = f"{adapter_file(tmp_path, model)}:make"
    out = tmp_path / "adapter"
    score(motions, out, "--policy", spec, "--policy", "playback", "--envs", "2", "--limit", "2")
    results = json.loads((out / "results.json").read_text())
    assert set(results["policies"]) == {"legs-only:legs", "playback"}
    trials = [t for t in results["trials"] if t["policy"] == "legs-only:legs"]
    assert len(trials) == 2 and all(t["policy_hash"].startswith("legs-only:") for t in trials)
    # a different policy from playback, graded on the same clips: the trajectories differ
    by_clip = {(t["policy"], t["clip_id"]): t for t in results["trials"]}
    assert any(by_clip[("legs-only:legs", t["clip_id"])]["e_pos_mm"] != by_clip[("playback", t["clip_id"])]["e_pos_mm"]
               for t in trials)


def test_bench_score_reports_wall_time_against_the_physics_bound(motions: pathlib.Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "ddc", "bench", "score", "--motions", str(motions), "--limit", "3",
                           "--envs", "2", "--workers", "1"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = proc.stdout
    for row in ("raw mj_step (same run)", "score 3 test clips, playback", "physics-only bound, 1 core",
                "first result stored after", "steady state (later batches)"):
        assert row in out, row
    assert "3 trials, 1 worker(s) × 2 envs" in out
    assert "one batch per worker" not in out  # two batches: the second gives a steady-state rate
    assert "per lockstep tick, 2 envs, playback, in one process" in out and "all stages, one process" in out


def test_a_noise_ablation_runs_through_the_controller_and_is_keyed_apart(motions: pathlib.Path,
                                                                         tmp_path: pathlib.Path) -> None:
    from ddc.scorer.clips import motion_set_id
    from ddc.scorer.runner import config_hash

    out = tmp_path / "ablation"
    score(motions, out, "--policy", "playback", "--protocol", "noisy", "--noise", "orientation_std=0",
          "--noise", "gyro_bias_std=0", "--limit", "1", "--envs", "10", "--workers", "1")
    results = json.loads((out / "results.json").read_text())
    assert results["meta"]["noise_overrides"] == "orientation_std=0.0 gyro_bias_std=0.0"  # NoiseCfg field order
    trials = results["trials"]
    assert sorted(t["seed"] for t in trials) == list(range(10))
    keyed = {"motions": motion_set_id(str(motions))}  # results of another motion set never mix with these
    want = config_hash("noisy", 10, noise=("orientation_std=0", "gyro_bias_std=0"), extra=keyed)
    assert {t["config_hash"] for t in trials} == {want} and want != config_hash("noisy", 10, extra=keyed)
    assert want != config_hash("noisy", 10, noise=("orientation_std=0", "gyro_bias_std=0"))


def test_a_store_reused_across_motion_sets_never_mixes_their_results(motions: pathlib.Path,
                                                                      tmp_path: pathlib.Path) -> None:
    """Two sets with the same build config and clip ids, one clip file changed: scoring both into one
    store (resumed) scores the changed clip anew and records which file each result was scored on."""
    import hashlib
    import shutil

    import numpy as np

    other = tmp_path / "other-set"
    shutil.copytree(motions, other)
    manifest = json.loads((other / "manifest.json").read_text())
    test_clips = [c for c in manifest["clips"] if c.get("split") == "test"] or manifest["clips"]
    first = json.loads((motions / "manifest.json").read_text())
    out = tmp_path / "shared"
    score(motions, out, "--policy", "playback", "--envs", "1", "--limit", "1")
    a = json.loads((out / "results.json").read_text())["trials"][0]
    clip = next(c for c in test_clips if c["clip_id"] == a["clip_id"])
    path = other / clip["file"]
    with np.load(path, allow_pickle=False) as data:
        fields = {k: data[k] for k in data.files}
    fields["joint_pos"] = fields["joint_pos"] + 0.05  # another clip under the same id and build config
    with path.open("wb") as fh:
        np.savez(fh, **fields)
    assert first["config_hash"] == manifest["config_hash"]  # the motion-set identity alone cannot tell them apart
    score(other, out, "--policy", "playback", "--envs", "1", "--limit", "1")  # --resume is the default
    b = json.loads((out / "results.json").read_text())["trials"][0]
    assert a["clip_id"] == b["clip_id"]
    assert a["clip_sha256"] == hashlib.sha256((motions / clip["file"]).read_bytes()).hexdigest()
    assert b["clip_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest() != a["clip_sha256"]
    assert a["config_hash"] == b["config_hash"]  # the run's config is the same; the key differs by the data
    stored = [json.loads(p.read_text()) for p in (out / "store").glob("*.json")]
    assert len(stored) == 2  # the first result was not reused for the changed clip
    assert {s["record"]["result"]["clip_sha256"] for s in stored} == {a["clip_sha256"], b["clip_sha256"]}
