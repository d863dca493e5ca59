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
    """Seconds per lockstep tick of each stage of the scoring path for ``envs`` envs, run in this process
    (the same code the sim worker, the controller and the trial runner run, without Zenoh between them),
    the robots playing the first test clip from its first frame."""
    import numpy as np

    from ddc.controller.config import ControlCfg
    from ddc.controller.node import make_core
    from ddc.controller.reference import resolve_reference
    from ddc.schemas import codec, crc
    from ddc.schemas.messages import LowCmdBatch, LowStateBatch, SimTruthBatch
    from ddc.scorer.clips import split_clips
    from ddc.scorer.runner import clip_episode
    from ddc.sim_worker.config import SimCfg
    from ddc.sim_worker.env import SimEnv, truth_rows
    from ddc.sim_worker.node import env_cfg, lowstate_batch

    clip = split_clips("test", motions or None)[0].clip_id
    ep, ref = clip_episode(clip, motions or None), resolve_reference(clip, motions or None)
    sims = [SimEnv(env_cfg(SimCfg(mode="lockstep"))) for _ in range(envs)]
    core = make_core(ControlCfg(mode="lockstep", policy=policy), envs)
    for i, env in enumerate(sims):
        env.reset(ep.init_qpos, ep.init_qvel)
        core.on_lowstate(0.0, env.lowstate(), env=i)
        core.start_episode(0.0, i, ref, skip_ramp=True)
    names = ("sim: state + truth messages", "controller: decode, policy, LowCmds", "sim: decode, apply, physics",
             "trial runner: decode truth")
    spent = dict.fromkeys(names, 0.0)
    epochs = [0] * envs
    for n in range(ticks):
        now = 0.02 * (n + 1)
        t0 = time.perf_counter()
        truth = codec.encode(truth_rows(sims))
        state = codec.encode(lowstate_batch(sims, epochs))
        t1 = time.perf_counter()
        batch = codec.decode(state, LowStateBatch)
        states = batch.unbatch()
        crc.crc_ok(batch)
        for i, st in enumerate(states):
            core.on_lowstate(now, st, env=i, crc_checked=True)
        cmds = core.step(now, stamps=[np.asarray(st.reserve, np.uint32) for st in states], with_crc=False)
        wire = codec.encode(crc.with_crc(LowCmdBatch.from_messages([c for c in cmds if c is not None])))
        t2 = time.perf_counter()
        msg = codec.decode(wire, LowCmdBatch)
        crc.crc_ok(msg)
        for env, cmd in zip(sims, msg.unbatch()):
            env.control_tick(cmd, crc_checked=True)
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
