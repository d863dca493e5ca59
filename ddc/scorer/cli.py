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

import json
import pathlib
import re
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

from ddc import verbs
from ddc.scorer.config import ScoreCfg
from ddc.scorer.distributed.coordinator import CoordinatorCfg
from ddc.scorer.distributed.worker import WorkerCfg
from ddc.scorer.sweep import SweepCfg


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
    """One job per (policy, clip, seed), policy-major; and policy hash → display name. Each job's key
    carries the clip file's hash (`clips.trial_config_hash`); the payload names both hashes, so the
    worker checks its clip file is that one and the record keeps them."""
    from ddc.schemas.score import ScoreJob
    from ddc.scorer.clips import trial_config_hash
    from ddc.scorer.report.records import unique_policy_names
    from ddc.scorer.runner import PROTOCOL_SEEDS

    jobs, names = [], {}
    noise = {"noise": list(cfg.noise_overrides)} if cfg.noise_overrides else {}
    identities: dict[str, tuple[str, str, str]] = {}
    for policy in cfg.policy:  # the same policy given twice is scored once
        name, phash, arg = policy_identity(policy)
        identities.setdefault(phash, (name, phash, arg))
    shown = unique_policy_names(list(identities.values()))  # runA/policy.onnx, runB/policy.onnx: two names
    for (_name, phash, arg), unique in zip(identities.values(), shown):
        names[phash] = unique
        for clip in clips:
            for seed in PROTOCOL_SEEDS[cfg.protocol]:
                jobs.append(ScoreJob.create(policy_hash=phash, clip_id=clip.clip_id, seed=seed,
                                            config_hash=trial_config_hash(cfg_hash, clip.sha256),
                                            policy=arg, protocol=cfg.protocol,
                                            payload={"split": cfg.split, "class": clip.clip_class,
                                                     "run_config_hash": cfg_hash, "clip_sha256": clip.sha256,
                                                     **noise}))
    return jobs, names


def split_jobs(jobs: int, workers: int, envs: int) -> tuple[int, int]:
    """(workers to start, envs per worker) for ``jobs`` trials on at most ``workers`` local workers of at
    most ``envs`` envs each: every worker gets work (no more workers than jobs), and the batches are as
    even as the fewest rounds of batches allow — 24 jobs on 2 × 24 envs become 2 × 12, 90 become 2 × 23
    (two rounds each), not one worker with everything and the other idle. Nothing to do: (0, 0)."""
    if jobs < 0 or workers < 0 or envs < 1:
        raise ValueError(f"split_jobs needs jobs ≥ 0, workers ≥ 0, envs ≥ 1; got {jobs}, {workers}, {envs}")
    if jobs == 0:
        return 0, 0
    if workers == 0:  # remote workers only: they bring their own capacity
        return 0, envs
    used = min(workers, jobs)
    rounds = -(-jobs // (used * envs))
    return used, -(-jobs // (used * rounds))


def start_workers(cfg: ScoreCfg, endpoint: str, log_dir: pathlib.Path, *, workers: int | None = None,
                  envs: int | None = None, stream: bool = False) -> list[subprocess.Popen[bytes]]:
    """Start the local scoring workers (default: ``cfg.workers`` of ``cfg.envs`` envs each); with ``stream``
    their sim workers and controllers join the run's router (``endpoint``) so the live view sees their
    robots; ``--watch`` runs one paced worker with one env."""
    from ddc.runtime.spawn import spawn_role

    workers = cfg.workers if workers is None else workers
    envs = cfg.envs if envs is None else envs
    if cfg.watch:
        envs, workers = 1, 1
    kwargs = json.dumps({"num_envs": envs, "motions_dir": cfg.motions or None,
                         **({"endpoint": endpoint} if stream else {}), **({"pace": 1.0} if cfg.watch else {})})
    procs = []
    log_dir.mkdir(parents=True, exist_ok=True)
    for i in range(workers):
        log = (log_dir / f"worker{i}.log").open("wb")
        procs.append(spawn_role(
            ["score", "worker", "--executor", "ddc.scorer.runner:make_executor", "--executor-kwargs", kwargs,
             "--batch", "--capacity", str(envs), "--worker-id", f"local{i}"], endpoint, stdout=log))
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
        payload = job.payload
        if rec.get("clip_sha256", "") != payload.get("clip_sha256", ""):  # never a result of other data
            raise RuntimeError(f"result {job.job_id} was scored on clip data {rec.get('clip_sha256')!r}, "
                               f"the job names {payload.get('clip_sha256')!r}")
        flat.update(policy=names[job.policy_hash], policy_hash=job.policy_hash, pelvis_bin=pelvis, foot_bin=foot,
                    protocol=cfg.protocol, split=cfg.split,
                    config_hash=payload.get("run_config_hash", job.config_hash),
                    clip_sha256=payload.get("clip_sha256", ""), code_version=version)
        flat["class"] = rec["clip_class"]
        records.append(TrialRecord.from_dict({k: flat[k] for k in CSV_COLUMNS if k in flat}))
    return records


def run(cfg: ScoreCfg, *, quiet: bool = False) -> tuple[list[Any], Any]:
    """Score every policy of ``cfg``; returns the trial records and the report files. The jobs are split
    over the local workers by `split_jobs`; a run whose results are all stored starts no process."""
    from ddc.scorer.clips import clip_info, motion_set_id, split_clips
    from ddc.scorer.report import write_report
    from ddc.scorer.runner import config_hash
    from ddc.scorer.store import ResultStore

    clips = [clip_info(cfg.watch, cfg.motions or None)] if cfg.watch else split_clips(cfg.split, cfg.motions or None)
    if cfg.limit:
        clips = clips[: cfg.limit]
    motions = motion_set_id(cfg.motions or None)  # results on another motion set never mix with these
    cfg_hash = config_hash(cfg.protocol, cfg.envs, noise=cfg.noise_overrides, extra={"motions": motions})
    jobs, names = make_jobs(cfg, clips, cfg_hash)
    store_dir = cfg.out / "store"
    if not cfg.resume and store_dir.exists():
        import shutil

        shutil.rmtree(store_dir)
    store = ResultStore(store_dir)
    version = code_version()
    todo = sum(not store.has(job.key) for job in jobs)
    workers, envs = split_jobs(todo, cfg.workers, cfg.envs)
    summary = None
    t0 = time.monotonic()
    if todo == 0:  # every result is stored already: no router, no workers, straight to the report
        if not quiet:
            print(f"ddc score: nothing to do, all {len(jobs)} results are in {store_dir}", flush=True)
    else:
        summary = _score(cfg, jobs, names, store, workers=workers, envs=envs, quiet=quiet)
    if summary is not None and summary.failed:
        print(f"ddc score: {len(summary.failed)} trial(s) failed: {list(summary.failed.values())[:3]}",
              file=sys.stderr)
    records = records_from_store(store, jobs, names, cfg, version)
    meta = {"command": " ".join(["ddc", "score", *sys.argv[2:]]) if sys.argv[1:2] == ["score"] else "",
            "wall_time_s": round(time.monotonic() - t0, 1), "envs_per_worker": envs or cfg.envs,
            "workers": workers if cfg.workers else 0,
            **({"noise_overrides": " ".join(cfg.noise_overrides)} if cfg.noise_overrides else {})}
    files = write_report(records, cfg.out, title=f"Single-leg balance benchmark — {cfg.split}, {cfg.protocol}",
                         meta=meta)
    return records, files


def _score(cfg: ScoreCfg, jobs: Sequence[Any], names: dict[str, str], store: Any, *, workers: int, envs: int,
           quiet: bool) -> Any:
    """Run the coordinator over ``workers`` local workers of ``envs`` envs (plus any remote ones); its summary."""
    from tqdm import tqdm

    from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, open_session, start_router, wait_for_endpoint
    from ddc.scorer.distributed.coordinator import run_coordinator
    from ddc.scorer.viewer.live import LiveScoreView

    store_dir = cfg.out / "store"
    endpoint = cfg.listen or free_tcp_endpoint()
    router = start_router(endpoint)
    if cfg.workers == 0:
        print(f"waiting for scoring workers: ddc score worker --executor ddc.scorer.runner:make_executor "
              f"--batch --capacity {cfg.envs} --zenoh.connect {endpoint}", flush=True)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        local = endpoint.replace("0.0.0.0", "127.0.0.1")
        if not wait_for_endpoint(local, 30.0):
            raise RuntimeError("the scoring router did not come up")
        serve = cfg.serve or (bool(cfg.watch) and cfg.rrd is None)
        stream = bool(cfg.rrd) or serve
        with open_session(ZenohCfg(connect=(local,))) as session:
            # the view subscribes before any worker starts: it sees the first robot from its first tick
            live = LiveScoreView(session, names, rrd=cfg.rrd, serve=serve, motions=cfg.motions) if stream else None
            procs = start_workers(cfg, local, cfg.out / "logs", workers=workers, envs=envs, stream=stream)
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
    return summary


PROG = "ddc score"
SUBCOMMANDS: dict[str, tuple[type, str]] = {
    "run": (ScoreCfg, "score policies on one split under one protocol (the default subcommand)"),
    "sweep": (SweepCfg, "score every checkpoint (.onnx) of a folder on the validation split, pick the one to deploy"),
    "coordinator": (CoordinatorCfg, "distributed scoring: hand the jobs of a job file out to scoring workers"),
    "worker": (WorkerCfg, "distributed scoring: take jobs from coordinators, run them, publish the results"),
}


def parse(argv: list[str]) -> tuple[str, Any]:
    """(subcommand, its config); ``run`` when the first argument is a flag. Raises `verbs.UsageError`."""
    from ddc.controller.noise import expand_noise_flags
    from ddc.scorer.distributed.cli import parse_coordinator, parse_worker

    if argv[:1] == ["coordinator"]:
        return "coordinator", parse_coordinator(argv[1:])
    if argv[:1] == ["worker"]:
        return "worker", parse_worker(argv[1:])
    try:
        argv = expand_noise_flags(argv)
    except ValueError as exc:
        raise verbs.UsageError(str(exc), prog=PROG) from None
    return verbs.parse_subcommand(SUBCOMMANDS, argv, prog=PROG, description=_DESCRIPTION, default="run")


_DESCRIPTION = ("Score policies on the single-leg balance benchmark: a coordinator in this process and --workers "
                "scoring workers (each a lockstep sim worker + controller pair) over a Zenoh router on loopback; "
                "results are stored per (policy hash, clip, seed, config hash) in OUT/store, so an interrupted "
                "run resumes where it stopped.")


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    if argv[:1] in (["coordinator"], ["worker"]) and not {"-h", "--help"} & set(argv):
        from ddc.scorer.distributed.cli import coordinator_main, worker_main

        return (coordinator_main if argv[0] == "coordinator" else worker_main)(argv[1:])
    what, cfg = parse(argv)
    if what == "sweep":
        from ddc.scorer.sweep import run_sweep

        try:
            best = run_sweep(cfg)
        except (ValueError, FileNotFoundError) as exc:
            raise verbs.UsageError(str(exc), prog=f"{PROG} sweep") from None
        print(f"best checkpoint: {best.path} (step {best.step}, Perfect {best.perfect:.1f} %, "
              f"MoS_ml {best.mos_ml:+.3f})")
        return 0
    try:
        _records, files = run(cfg)
    except (ValueError, FileNotFoundError) as exc:
        raise verbs.UsageError(str(exc), prog=PROG) from None
    text = files.report_md.read_text()
    main_table = re.split(r"\n(?=## )", text)
    print("\n".join(part for part in main_table if part.startswith("## Main")) or text[:3000])
    print(f"\nreport: {files.report_md}\nresults: {files.results_json}, {files.results_csv}\n"
          f"figures: {files.failure_heatmap_png}, {files.outcome_tiers_png}")
    return 0
