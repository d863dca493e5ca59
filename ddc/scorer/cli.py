"""``ddc score`` — score policies on the single-leg balance benchmark.

    ddc score --policy playback --policy balance --split test --protocol clean --out runs/score
    ddc score sweep runs/train/ckpts --split val                 # pick the checkpoint to deploy
    ddc score coordinator --jobs jobs.jsonl --store DIR           # distributed: hand out jobs
    ddc score worker --executor ddc.scorer.runner:make_executor   # distributed: run them, on any machine

A scoring run is always the distributed machinery on one machine: a coordinator in this process and
``--workers`` scoring workers as processes (each a lockstep sim worker + controller pair), over a Zenoh
router on loopback. Results are stored per (policy hash, clip, seed, config hash) in ``OUT/store``, so
an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

from ddc.cfgcli import add_config_args, config_from_args
from ddc.scorer.config import ScoreCfg


def code_version() -> str:
    """Package version plus the git commit of the checkout, if any."""
    import ddc

    root = pathlib.Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        sha = "unknown"
    return f"{ddc.__version__}+{sha}"


def policy_identity(policy: str) -> tuple[str, str, str]:
    """(name shown in reports, policy hash, the policy argument a controller takes)."""
    from ddc.controller.adapters import adapter_file_hash, is_adapter_spec
    from ddc.controller.policies import load_policy

    path = pathlib.Path(policy)
    if path.is_file():
        loaded = load_policy(str(path))  # checks the contract now, before any process starts
        return path.stem, loaded.identity(), str(path.resolve())
    if is_adapter_spec(policy):  # another method's adapter: identified by what it runs and by its source
        head, _, attr = policy.rpartition(":")
        arg = f"{pathlib.Path(head).resolve()}:{attr}" if head.endswith(".py") else policy
        loaded = load_policy(arg)
        return loaded.name, f"{loaded.identity()}+{adapter_file_hash(arg)}", arg
    loaded = load_policy(policy)
    return policy, loaded.identity(), policy


def make_jobs(cfg: ScoreCfg, clips: Sequence[Any], cfg_hash: str) -> tuple[list[Any], dict[str, str]]:
    """One job per (policy, clip, seed), policy-major; and policy hash → display name."""
    from ddc.schemas.score import ScoreJob
    from ddc.scorer.runner import PROTOCOL_SEEDS

    jobs, names = [], {}
    for policy in cfg.policy:
        name, phash, arg = policy_identity(policy)
        names[phash] = name
        for clip in clips:
            for seed in PROTOCOL_SEEDS[cfg.protocol]:
                jobs.append(ScoreJob.create(policy_hash=phash, clip_id=clip.clip_id, seed=seed, config_hash=cfg_hash,
                                            policy=arg, protocol=cfg.protocol,
                                            payload={"split": cfg.split, "class": clip.clip_class,
                                                     **({"noise": list(cfg.noise)} if cfg.noise else {})}))
    return jobs, names


def start_workers(cfg: ScoreCfg, endpoint: str, log_dir: pathlib.Path) -> list[subprocess.Popen[bytes]]:
    from ddc.runtime.spawn import spawn_role

    kwargs = json.dumps({"num_envs": cfg.envs, "motions_dir": cfg.motions or None})
    procs = []
    log_dir.mkdir(parents=True, exist_ok=True)
    for i in range(cfg.workers):
        log = (log_dir / f"worker{i}.log").open("wb")
        procs.append(spawn_role(
            ["score", "worker", "--executor", "ddc.scorer.runner:make_executor", "--executor-kwargs", kwargs,
             "--batch", "--capacity", str(cfg.envs), "--worker-id", f"local{i}"], endpoint, stdout=log))
        log.close()
    return procs


def records_from_store(store: Any, jobs: Sequence[Any], names: dict[str, str], cfg: ScoreCfg,
                       version: str) -> list[Any]:
    from ddc.scorer.clips import class_bins
    from ddc.scorer.report import CSV_COLUMNS, TrialRecord
    from ddc.scorer.store import ResultKey

    records = []
    for job in jobs:
        stored = store.get(ResultKey.of(job))
        if stored is None:
            continue
        rec = stored["result"]
        pelvis, foot = class_bins(rec["clip_class"])
        flat = dict(rec["metrics"])
        flat.update(policy=names[job.policy_hash], policy_hash=job.policy_hash, pelvis_bin=pelvis, foot_bin=foot,
                    protocol=cfg.protocol, split=cfg.split, config_hash=job.config_hash, code_version=version)
        flat["class"] = rec["clip_class"]
        records.append(TrialRecord.from_dict({k: flat[k] for k in CSV_COLUMNS}))
    return records


def run(cfg: ScoreCfg, *, quiet: bool = False) -> tuple[list[Any], Any]:
    """Score every policy of ``cfg``; returns the trial records and the report files."""
    from tqdm import tqdm

    from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, open_session, start_router, wait_for_endpoint
    from ddc.scorer.clips import motion_set_id, split_clips
    from ddc.scorer.distributed import CoordinatorCfg, run_coordinator
    from ddc.scorer.live import LiveScoreView
    from ddc.scorer.report import write_report
    from ddc.scorer.runner import config_hash
    from ddc.scorer.store import ResultStore

    clips = split_clips(cfg.split, cfg.motions or None)
    if cfg.limit:
        clips = clips[: cfg.limit]
    motions = motion_set_id(cfg.motions or None)  # results on another motion set never mix with these
    cfg_hash = config_hash(cfg.protocol, cfg.envs, noise=cfg.noise, extra={"motions": motions})
    jobs, names = make_jobs(cfg, clips, cfg_hash)
    store_dir = cfg.out / "store"
    if not cfg.resume and store_dir.exists():
        import shutil

        shutil.rmtree(store_dir)
    store = ResultStore(store_dir)
    version = code_version()
    endpoint = cfg.listen or free_tcp_endpoint()
    router = start_router(endpoint)
    if cfg.workers == 0:
        print(f"waiting for scoring workers: ddc score worker --executor ddc.scorer.runner:make_executor "
              f"--batch --capacity {cfg.envs} --zenoh-connect {endpoint}", flush=True)
    procs: list[subprocess.Popen[bytes]] = []
    t0 = time.monotonic()
    try:
        local = endpoint.replace("0.0.0.0", "127.0.0.1")
        if not wait_for_endpoint(local, 30.0):
            raise RuntimeError("the scoring router did not come up")
        procs = start_workers(cfg, local, cfg.out / "logs")
        with open_session(ZenohCfg(connect=(local,))) as session:
            live = LiveScoreView(session, cfg, names) if (cfg.rrd or cfg.serve) else None
            bar = tqdm(total=len(jobs), desc=f"scoring {cfg.split}/{cfg.protocol}", unit="trial",
                       disable=quiet, dynamic_ncols=True)

            def progress(p: Any) -> None:
                bar.n = p.done + p.skipped
                bar.set_postfix(workers=p.workers, failed=p.failed, refresh=False)
                bar.refresh()
                if live is not None:
                    live.update(store, jobs)

            summary = run_coordinator(CoordinatorCfg(store=store_dir, stop_workers=True), session, jobs=jobs,
                                      progress=progress)
            bar.close()
            if live is not None:
                live.update(store, jobs)
                live.close()
    finally:
        for proc in procs:
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        router.close()
    if summary.failed:
        print(f"ddc score: {len(summary.failed)} trial(s) failed: {list(summary.failed.values())[:3]}",
              file=sys.stderr)
    records = records_from_store(store, jobs, names, cfg, version)
    meta = {"command": " ".join(["ddc", "score", *sys.argv[2:]]) if sys.argv[1:2] == ["score"] else "",
            "wall_time_s": round(time.monotonic() - t0, 1), "envs_per_worker": cfg.envs, "workers": cfg.workers,
            **({"noise_overrides": " ".join(cfg.noise)} if cfg.noise else {})}
    files = write_report(records, cfg.out, title=f"Single-leg balance benchmark — {cfg.split}, {cfg.protocol}",
                         meta=meta)
    return records, files


def _sweep_main(argv: Sequence[str]) -> int:
    from ddc.scorer.sweep import SweepCfg, run_sweep

    parser = argparse.ArgumentParser(prog="ddc score sweep",
                                     description="Score every checkpoint (.onnx) in a folder on the validation "
                                     "split and pick the one to deploy: best Perfect rate, ties by MoS.")
    parser.add_argument("checkpoints", type=pathlib.Path, help="folder of exported .onnx checkpoints")
    add_config_args(parser, SweepCfg, skip=("checkpoints",))
    args = parser.parse_args(list(argv))
    cfg = config_from_args(SweepCfg, args, checkpoints=args.checkpoints)
    best = run_sweep(cfg)
    print(f"best checkpoint: {best.path} (step {best.step}, Perfect {best.perfect:.1f} %, MoS_ml {best.mos_ml:+.3f})")
    return 0


def main(argv: list[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in[:1] == ["coordinator"]:
        from ddc.scorer.distributed import coordinator_main

        return coordinator_main(args_in[1:])
    if args_in[:1] == ["worker"]:
        from ddc.scorer.distributed import worker_main

        return worker_main(args_in[1:])
    if args_in[:1] == ["sweep"]:
        return _sweep_main(args_in[1:])
    if args_in[:1] == ["run"]:
        args_in = args_in[1:]
    parser = argparse.ArgumentParser(prog="ddc score", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(parser, ScoreCfg)
    args = parser.parse_args(args_in)
    try:
        cfg = config_from_args(ScoreCfg, args)
        _records, files = run(cfg)
    except (ValueError, FileNotFoundError) as exc:
        print(f"ddc score: {exc}", file=sys.stderr)
        return 2
    text = files.report_md.read_text()
    main_table = re.split(r"\n(?=## )", text)
    print("\n".join(part for part in main_table if part.startswith("## Main")) or text[:3000])
    print(f"\nreport: {files.report_md}\nresults: {files.results_json}, {files.results_csv}\n"
          f"figures: {files.failure_heatmap_png}, {files.outcome_tiers_png}")
    return 0
