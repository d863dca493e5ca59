"""``ddc bench all``: every speed figure of the scoring and control paths in one run, each with its goal
and as a ratio to raw ``mj_step`` measured in the same run (issue 15's table).

Figures, all measured here and now (real processes over real Zenoh where the figure is about them):

- scoring the test split, clean, ``playback`` and ``balance`` (each alone, then both in one run) and
  noisy ``balance``: wall time against the physics-only bound on every core (trials × ticks × 4
  ``mj_step`` at the raw rate ÷ cores);
- the in-process cost per env-tick of the scoring path at K = 1 and at K = ``--envs`` (flat in K is the
  goal);
- the CPU a finished lockstep pair burns while it waits for its next episodes (a real pair, its two
  processes' CPU time over a wait);
- lockstep control ticks over Zenoh at K = 16 and K = 1, as env-ticks/s ÷ the raw limit;
- controller compute per tick (hold; a 512×512 ONNX MLP) and LowState encode / decode, as the CPU time of
  the thread that computes (the wall time, in the notes, is mostly other processes' slices on a shared
  machine), realtime LowState → LowCmd latency.

``--quick`` does the same on a small motion set built in a temporary folder (one clip, one worker, short
measurements): a smoke test of the whole table, not a measurement to quote.
"""

from __future__ import annotations

import math
import os
import pathlib
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from ddc import verbs
from ddc.scorer.config import DEFAULT_ENVS, DEFAULT_WORKERS

__all__ = ["AllBenchCfg", "Figure", "format_table", "main", "run"]


@dataclass(frozen=True, kw_only=True)
class AllBenchCfg:
    """Every speed figure, with its goal, in one run."""

    quick: bool = False
    """Small and short: a motion set of a few clips built in a temporary folder, short measurements (a
    smoke test of the table, not figures to quote)."""
    motions: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Motion-set folder (default: the built default set; with --quick: a small set built for the run)."""
    limit: int = 0
    """Score only the first N test clips (0: all; --quick: 1)."""
    envs: int = DEFAULT_ENVS
    """Envs per scoring worker, at most (as ``ddc score``)."""
    workers: int = DEFAULT_WORKERS
    """Scoring workers (as ``ddc score``)."""


@dataclass(frozen=True)
class Figure:
    """One row of the table."""

    name: str
    value: float
    """The measurement, in ``unit``."""
    unit: str
    goal: float
    """The goal, in ``unit``."""
    higher_is_better: bool
    vs_raw: float
    """The measurement as a ratio to raw ``mj_step`` (for times: this time ÷ the physics time of the
    same work; for rates: this rate ÷ the raw rate), nan where none applies."""
    note: str = ""

    @property
    def met(self) -> bool:
        return self.value >= self.goal if self.higher_is_better else self.value <= self.goal


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a live process so far (Linux /proc)."""
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _score_wall(motions: str, policies: tuple[str, ...], protocol: str, *, limit: int, envs: int,
                workers: int) -> tuple[float, int]:
    """Seconds to score ``policies`` from nothing, and the trials scored."""
    from ddc.scorer.cli import run as score
    from ddc.scorer.config import ScoreCfg

    with tempfile.TemporaryDirectory() as tmp:
        cfg = ScoreCfg(policy=policies, split="test", protocol=protocol,  # type: ignore[arg-type]
                       out=pathlib.Path(tmp), envs=envs, workers=workers, limit=limit, resume=False, motions=motions)
        t0 = time.perf_counter()
        records, _ = score(cfg, quiet=True)
        return time.perf_counter() - t0, len(records)


def _idle_cpu(motions: str, clip: str, wait_s: float) -> float:
    """Fraction of one core a real lockstep pair (sim + controller processes) uses while it waits, after
    its episodes are over."""
    from ddc.scorer.runner import TrialRunner

    with TrialRunner("playback", "clean", num_envs=2, motions_dir=motions or None) as runner:
        runner.run([(clip, 0), (clip, 0)])
        pids = runner.pids()
        c0, t0 = sum(_cpu_seconds(p) for p in pids), time.perf_counter()
        time.sleep(wait_s)
        c1, t1 = sum(_cpu_seconds(p) for p in pids), time.perf_counter()
    return (c1 - c0) / (t1 - t0)


def run(cfg: AllBenchCfg, *, log: Callable[[str], None] = print) -> list[Figure]:
    """Measure every figure; the rows of the table, in its order."""
    from ddc.robot.g1 import CONTROL_PERIOD
    from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, open_session, start_router, wait_for_endpoint
    from ddc.schemas import codec
    from ddc.scorer.clips import split_clips
    from ddc.sim_worker.env import SimEnv
    from ddc.tools.bench.loop import controller_compute, lockstep_rate, realtime_latency, write_mlp
    from ddc.tools.bench.model import mj_step_rate
    from ddc.tools.bench.score import tick_stages
    from ddc.tools.bench.timing import per_call_seconds

    q = cfg.quick
    with tempfile.TemporaryDirectory() as tmp:
        motions = cfg.motions
        if q and not motions:
            from ddc.motions.config import MotionsCfg
            from ddc.motions.dataset import build

            log("building a small motion set ...")
            motions = str(build(MotionsCfg(per_class=4, classes=("P2F0",), out=pathlib.Path(tmp) / "set", workers=1,
                                           progress=False)))
        log("raw mj_step ...")
        raw = mj_step_rate(0.3 if q else 1.0)
        step_s = 1.0 / raw
        cores = os.cpu_count() or 1
        clips = split_clips("test", motions or None)
        limit = cfg.limit or (1 if q else 0)
        n = min(limit, len(clips)) if limit else len(clips)
        from ddc.motions.dataset import episode_data

        frames = episode_data(clips[0].clip_id, motions or None).num_frames
        envs, workers = (2, 1) if q else (cfg.envs, cfg.workers)
        figs: list[Figure] = []

        def bound(trials: int) -> float:
            return trials * frames * 4 * step_s / cores

        def score_row(name: str, policies: tuple[str, ...], protocol: str, goal_x: float,
                      goal_s: float | None = None, clips_: int = n) -> None:
            log(f"{name} ...")
            wall, trials = _score_wall(motions, policies, protocol, limit=clips_, envs=envs, workers=workers)
            b = bound(trials)
            goal = goal_s if goal_s is not None else goal_x * b
            figs.append(Figure(name, wall, "s", goal, False, wall / (b * cores),
                               f"{trials} trials = {wall / b:.1f} × the {cores}-core physics bound ({b:.1f} s)"))

        tag = f"test-{n}"
        score_row(f"{tag} clean, playback", ("playback",), "clean", 2.0)
        score_row(f"{tag} clean, balance", ("balance",), "clean", 3.0)
        score_row(f"{tag} clean, playback + balance", ("playback", "balance"), "clean", 3.0)
        noisy = 1 if q else n
        score_row(f"test-{noisy} noisy, balance", ("balance",), "noisy", 3.0, goal_s=None if noisy < 90 else 120.0,
                  clips_=noisy)

        log("cost per env-tick at K = 1 and K = envs ...")
        k_big = 4 if q else cfg.envs
        ticks = 10 if q else 60
        per1 = sum(tick_stages("balance", 1, motions, ticks=ticks).values())
        perk = sum(tick_stages("balance", k_big, motions, ticks=ticks).values()) / k_big
        figs.append(Figure(f"balance, cost per env-tick at K = {k_big} ÷ at K = 1", perk / per1, "×", 1.0, False,
                           perk / (4 * step_s), f"{perk * 1e3:.2f} vs {per1 * 1e3:.2f} ms per env-tick, in process; "
                           f"vs raw: ÷ the tick's 4 mj_step"))

        log("a finished pair's CPU ...")
        idle = _idle_cpu(motions, clips[0].clip_id, 0.5 if q else 2.0)
        figs.append(Figure("finished lockstep pair, CPU while waiting", 100 * idle, "% core", 2.0, False, math.nan,
                           "sim + controller processes after their episodes ended"))

        onnx_path = pathlib.Path(tmp) / "mlp512.onnx"
        write_mlp(onnx_path)
        endpoint = free_tcp_endpoint()
        router = start_router(endpoint)
        try:
            if not wait_for_endpoint(endpoint, 20.0):
                raise RuntimeError("the bench's Zenoh router did not come up")
            with open_session(ZenohCfg(connect=(endpoint,))) as session:
                limit_ticks = raw / 4
                for k, goal in ((16, 0.7), (1, 0.3)):
                    log(f"lockstep K={k} over Zenoh ...")
                    rate = lockstep_rate(session, endpoint, k, 40 if q else 300) * k
                    figs.append(Figure(f"lockstep K = {k} over Zenoh", rate / limit_ticks, "× raw", goal, True,
                                       rate / limit_ticks, f"{rate:,.0f} env-ticks/s; raw limit {limit_ticks:,.0f}"))
                log("realtime latency ...")
                lat = realtime_latency(session, endpoint, 1.0 if q else 5.0) * 1e3
        finally:
            router.close()
        log("controller compute ...")
        # CPU time of the one thread that computes (wall time in the note): on a shared machine the wall
        # time of a sub-millisecond step is mostly other processes' time slices
        onnx, onnx_wall = controller_compute(str(onnx_path), cpu=True), controller_compute(str(onnx_path))
        hold, hold_wall = controller_compute("hold", cpu=True), controller_compute("hold")
        figs.append(Figure("controller compute, ONNX 512×512 + 463-d obs", onnx * 1e6, "µs/tick", 150.0, False,
                           onnx / step_s, f"CPU; {onnx / CONTROL_PERIOD * 100:.1f} % of the 20 ms period; "
                           f"wall {onnx_wall * 1e6:.0f} µs"))
        figs.append(Figure("controller compute, hold (validate + safety + LowCmd + CRC)", hold * 1e6, "µs/tick", 50.0,
                           False, hold / step_s, f"CPU; wall {hold_wall * 1e6:.0f} µs"))
        p50, p99 = float(np.percentile(lat, 50)), float(np.percentile(lat, 99))
        figs.append(Figure("realtime LowState → LowCmd p50", p50, "ms", 1.0, False, p50 * 1e-3 / step_s))
        figs.append(Figure("realtime LowState → LowCmd p99", p99, "ms", 1.0, False, p99 * 1e-3 / step_s,
                           f"{lat.size} states"))
        st = SimEnv().lowstate()
        blob = codec.encode(st)
        number = 200 if q else 2000
        dec = per_call_seconds(lambda: codec.decode(blob), number=number, cpu=True)
        enc = per_call_seconds(lambda: codec.encode(st), number=number, cpu=True)
        figs.append(Figure("LowState decode (all checks)", dec * 1e6, "µs", 20.0, False, dec / step_s, "CPU"))
        figs.append(Figure("LowState encode", enc * 1e6, "µs", 20.0, False, enc / step_s, "CPU"))
        figs.insert(0, Figure("raw mj_step (the baseline)", raw, "steps/s", 0.0, True, 1.0,
                              f"{step_s * 1e6:.1f} µs/step, one core; {cores} cores"))
    return figs


def format_table(figs: list[Figure], title: str) -> str:
    """The figures as an aligned text table: figure, now, goal, ratio to raw mj_step, at goal."""
    rows = [("figure", "now", "goal", "vs raw mj_step", "at goal", "note")]
    for f in figs:
        fmt = "{:,.0f}" if abs(f.value) >= 100 else "{:.2f}"
        goal = "—" if f.goal == 0 else ("≥ " if f.higher_is_better else "≤ ") + fmt.format(f.goal) + f" {f.unit}"
        vs = "—" if math.isnan(f.vs_raw) else f"{f.vs_raw:.2f}×"
        rows.append((f.name, f"{fmt.format(f.value)} {f.unit}", goal, vs, "yes" if f.met else "NO", f.note))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = [title, "-" * (sum(widths) + 10)]
    for r in rows:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r[:5], widths)) + "  " + r[5])
    return "\n".join(lines)


def main(cfg: AllBenchCfg) -> int:
    figs = run(cfg, log=lambda s: print(s, flush=True))
    title = "ddc bench all — issue 15's table, measured in one run on this machine"
    title += " (--quick)" if cfg.quick else ""
    print(format_table(figs, title))
    return 0
