"""``ddc bench score``: wall time to score the test split (clean) for one policy, against its
physics-only lower bound — clips × 249 ticks × 4 ``mj_step`` at the raw rate measured in the same run,
on one core, and on every core of this machine.
"""

from __future__ import annotations

import os
import pathlib
import tempfile
import time

from ddc.bench.model import mj_step_rate
from ddc.bench.timing import table


def main(*, policy: str = "playback", envs: int = 24, workers: int = 2, limit: int = 0, motions: str = "") -> int:
    from ddc.scorer.cli import run
    from ddc.scorer.clips import split_clips
    from ddc.scorer.config import ScoreCfg

    print("measuring raw mj_step ...", flush=True)
    raw = mj_step_rate(1.0)
    clips = split_clips("test", motions or None)
    n = min(limit, len(clips)) if limit else len(clips)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = ScoreCfg(policy=(policy,), split="test", protocol="clean", out=pathlib.Path(tmp), envs=envs,
                       workers=workers, limit=n, resume=False, motions=motions)
        t0 = time.time()
        records, _ = run(cfg, quiet=False)
        wall = time.time() - t0
        stored = sorted(f.stat().st_mtime for f in (pathlib.Path(tmp) / "store").glob("*.json"))
    first, last = (stored[0] - t0, stored[-1] - t0) if stored else (wall, wall)
    later = len(stored) - workers * envs  # trials of the batches after each worker's first one
    steady = later * 249 / (last - first) if later > 0 and last > first else None
    ticks = n * 249
    bound_1 = ticks * 4 / raw
    cores = os.cpu_count() or 1
    rows = [
        ("raw mj_step (same run)", f"{raw:,.0f} steps/s", "one core"),
        (f"score {n} test clips, {policy}", f"{wall:.1f} s",
         f"{len(records)} trials, {workers} worker(s) × {envs} envs"),
        ("physics-only bound, 1 core", f"{bound_1:.1f} s", f"{n} × 249 ticks × 4 steps; ratio {wall / bound_1:.2f}×"),
        (f"physics-only bound, {cores} cores", f"{bound_1 / cores:.1f} s", f"ratio {wall / (bound_1 / cores):.2f}×"),
        ("throughput", f"{ticks / wall:,.0f} env-ticks/s", f"limit {raw / 4:,.0f} per core"),
        ("first result stored after", f"{first:.1f} s", "process start-up + the first batch"),
        ("steady state (later batches)", "n/a" if steady is None else f"{steady:,.0f} env-ticks/s",
         "one batch per worker: no steady state" if steady is None
         else f"{steady / (raw / 4):.2f}× the one-core limit; last result at {last:.1f} s"),
    ]
    print(table(rows, "ddc bench score — the real path: lockstep sim workers + controllers over Zenoh"))
    return 0
