"""Deterministic test executors for distributed scoring (loaded by workers as ``module:function``).

The result is a pure function of the job key (a SHA-256 digest), so any worker on any machine computes
the same record. Each execution appends ``start <job_id> <pid>`` and ``end <job_id> <pid>`` lines to the
log file named in the job payload (``O_APPEND`` writes of one short line are atomic), so a test can count
executions and see which process holds which job right now. The payload may also ask for a sleep (to
make a run long enough to kill a worker mid-job) and for a failure on given clips.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Sequence
from typing import Any

from ddc.schemas.score import ScoreJob


def _log(job: ScoreJob, what: str) -> None:
    path = job.payload.get("log")
    if not path:
        return
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, f"{what} {job.job_id} {os.getpid()}\n".encode())
    finally:
        os.close(fd)


def result_for(job: ScoreJob, scale: float = 1.0) -> dict[str, Any]:
    """The deterministic result of ``job`` (what every executor below returns for it)."""
    digest = hashlib.sha256(f"{job.policy_hash}|{job.clip_id}|{job.seed}|{job.config_hash}".encode()).hexdigest()
    return {
        "clip_id": job.clip_id,
        "seed": job.seed,
        "score": scale * int(digest[:8], 16) / 2**32,
        "tier": ("perfect", "marginal", "failure")[int(digest[8:10], 16) % 3],
        "digest": digest[:16],
        "per_tick": [int(digest[i : i + 2], 16) for i in range(0, 16, 2)],
    }


def _sleep_for(job: ScoreJob) -> float:
    """The job's sleep: ``sleep_s`` from the payload, spread deterministically by up to ``jitter_s``."""
    p = job.payload
    base = float(p.get("sleep_s", 0.0))
    jitter = float(p.get("jitter_s", 0.0))
    return base + jitter * (int(job.job_id[:4], 16) / 0xFFFF)


HANG_AFTER_ENV = "DDC_TEST_HANG_AFTER"
"""When set to N in a worker's environment, that process's job number N + 1 never finishes (it sleeps
until the process is killed): a deterministic way to kill a worker while it holds a lease."""

SLOW_AFTER_ENV = "DDC_TEST_SLOW_AFTER"
"""When set to N, that process's job number N + 1 first sleeps ``DDC_TEST_SLOW_S`` seconds (default 2): a
window in which a test can freeze the worker (SIGSTOP) while it holds a lease, and let it finish later."""
SLOW_S_ENV = "DDC_TEST_SLOW_S"

_executed = 0


def execute(job: ScoreJob) -> dict[str, Any]:
    """``executor(job) -> dict``: log, sleep, maybe fail, return :func:`result_for`."""
    global _executed
    _log(job, "start")
    _executed += 1
    hang_after = os.environ.get(HANG_AFTER_ENV)
    if hang_after is not None and _executed > int(hang_after):
        time.sleep(3600)
    slow_after = os.environ.get(SLOW_AFTER_ENV)
    if slow_after is not None and _executed == int(slow_after) + 1:
        time.sleep(float(os.environ.get(SLOW_S_ENV, "2")))
    time.sleep(_sleep_for(job))
    if job.clip_id in job.payload.get("fail_clips", ()):
        _log(job, "fail")
        raise RuntimeError(f"clip {job.clip_id} is set to fail")
    out = result_for(job)
    _log(job, "end")
    return out


def execute_batch(jobs: Sequence[ScoreJob]) -> list[dict[str, Any]]:
    """The batched form: one sleep for the whole batch, results in job order."""
    for job in jobs:
        _log(job, "start")
    time.sleep(max((_sleep_for(j) for j in jobs), default=0.0))
    out = [result_for(j) for j in jobs]
    for job in jobs:
        _log(job, "end")
    return out


def make_executor(scale: float = 1.0) -> Any:
    """A factory (for ``--executor-kwargs``): the executor it returns scales ``score`` by ``scale``."""

    def run(job: ScoreJob) -> dict[str, Any]:
        _log(job, "start")
        out = result_for(job, scale)
        _log(job, "end")
        return out

    return run


def not_json(job: ScoreJob) -> dict[str, Any]:
    """An executor whose result cannot be serialised (the worker must report an error, not crash)."""
    return {"value": object()}


def read_log(path: str | os.PathLike[str]) -> list[tuple[str, str, int]]:
    """The log as ``(event, job_id, pid)`` tuples, in order."""
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except FileNotFoundError:
        return []
    out = []
    for line in lines:
        parts = line.split()
        if len(parts) == 3:
            out.append((parts[0], parts[1], int(parts[2])))
    return out
