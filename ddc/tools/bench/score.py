"""``ddc bench score``: wall time to score the test split (clean) for one policy, against its
physics-only lower bound — clips × 249 ticks × 4 ``mj_step`` at the raw rate measured in the same run,
on one core, and on every core of this machine.
"""

from __future__ import annotations

import os
import pathlib
import tempfile
import time

from ddc.tools.bench.model import mj_step_rate
from ddc.tools.bench.timing import table


def tick_stages(policy: str, envs: int, motions: str = "", ticks: int = 60) -> dict[str, float]:
    """Seconds per lockstep tick of each stage of the scoring path for ``envs`` envs, run in this process:
    the cores the sim worker and the controller run (`SimBatch`, `LockstepLoop`), with the codec between
    them but no Zenoh, the robots playing the first test clip from its first frame."""
    from ddc.controller.config import ControlCfg
    from ddc.controller.loops import lockstep_loop
    from ddc.motions.dataset import episode_data
    from ddc.schemas import codec
    from ddc.schemas.messages import LowCmdBatch, LowStateBatch, SimTruthBatch
    from ddc.scorer.clips import split_clips
    from ddc.scorer.runner import episode_message
    from ddc.sim_worker.batch import SimBatch
    from ddc.sim_worker.config import SimCfg, env_cfg

    clip = split_clips("test", motions or None)[0].clip_id
    ep = episode_data(clip, motions or None)
    sims = SimBatch(env_cfg(SimCfg(mode="lockstep")), envs)
    loop = lockstep_loop(ControlCfg(mode="lockstep", policy=policy, motions=motions))
    for i in range(envs):
        msg = episode_message(ep, env=i, seed=0, episode_id=f"bench#{i}")
        sims.reset(i, msg.init_qpos, msg.init_qvel, episode_id=msg.episode_id)
        loop.on_episode(msg)
    names = ("sim: state + truth messages", "controller: decode, policy, LowCmds", "sim: decode, apply, physics",
             "trial runner: decode truth")
    spent = dict.fromkeys(names, 0.0)
    for _ in range(ticks):
        t0 = time.perf_counter()
        truth = codec.encode(sims.truth())
        state = codec.encode(sims.lowstate())
        t1 = time.perf_counter()
        answer = loop.on_states(codec.decode(state, LowStateBatch))
        if answer is None or answer.cmds is None:
            raise RuntimeError("the controller core did not answer the bench's state batch")
        wire = codec.encode(answer.cmds)
        t2 = time.perf_counter()
        sims.step(codec.decode(wire, LowCmdBatch))
        t3 = time.perf_counter()
        codec.decode(truth, SimTruthBatch).unbatch()
        t4 = time.perf_counter()
        for name, dt in zip(names, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            spent[name] += dt
    return {name: total / ticks for name, total in spent.items()}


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
    print(flush=True)
    stages = tick_stages(policy, envs, motions)
    physics = envs * 4 / raw
    total = sum(stages.values())
    srows = [(name, f"{sec * 1e3:.2f} ms", f"{sec / physics:.2f}× raw physics ({physics * 1e3:.2f} ms)")
             for name, sec in stages.items()]
    srows.append(("all stages, one process", f"{total * 1e3:.2f} ms",
                  f"{envs / total:,.0f} env-ticks/s; the real path adds Zenoh hops and process switches"))
    print(table(srows, f"per lockstep tick, {envs} envs, {policy}, in one process (where the time goes)"))
    return 0
