"""Training with rollout workers in separate processes over real Zenoh on loopback (the pendulum task):
two workers, one SIGKILLed, training goes on with the other; a late worker joins and gets the *current*
weights (the learner re-publishes when a worker's liveliness token appears); the learner stops cleanly.

Waits poll generously (a loaded 2-core box is slow); nothing asserts on speed.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import threading
import time
from typing import Any

import pytest

from ddc.runtime.session import free_tcp_endpoint
from ddc.runtime.spawn import kill_role, spawn_role, stop_role

pytestmark = pytest.mark.e2e

SMALL = ["--rollout.env", "ddc.trainer.tasks:make_pendulum", "--sac.action-bound", "2", "--net.actor-width", "32",
         "--net.critic-width", "32", "--net.num-atoms", "21", "--sac.batch-size", "64", "--threads", "1"]


def _workers(run_dir: pathlib.Path) -> dict[str, Any]:
    try:
        data: dict[str, Any] = json.loads((run_dir / "workers.json").read_text())
    except (OSError, ValueError):
        return {}
    return data


def _updates(run_dir: pathlib.Path) -> int:
    try:
        rows = (run_dir / "curves.csv").read_text().splitlines()
    except OSError:
        return 0
    return int(rows[-1].split(",")[0]) if len(rows) > 1 else 0


def _wait(pred: Any, timeout: float, what: str) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


class _Lines:
    """Collects a process's stdout lines in a thread."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        assert proc.stdout is not None
        stream = proc.stdout
        threading.Thread(target=lambda: self.lines.extend(iter(stream.readline, "")), daemon=True).start()


def test_workers_killed_and_joining_late(tmp_path: pathlib.Path) -> None:
    endpoint = free_tcp_endpoint()
    run_dir = tmp_path / "w"
    learner = subprocess.Popen(
        [sys.executable, "-m", "ddc", "train", "--name", "w", "--runs-dir", str(tmp_path), "--no-progress",
         "--rollout.workers", "0", "--rollout.listen", endpoint, "--rollout.publish-every", "1000000",
         "--rollout.max-policy-lag", "1000", "--total-updates", "1000000", "--log-every", "10", *SMALL],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    learner_out = _Lines(learner)
    workers: list[subprocess.Popen[str]] = []
    try:
        def worker(wid: str, seed: int) -> subprocess.Popen[str]:
            p = spawn_role(["train", "worker", "--id", wid, "--env", "ddc.trainer.tasks:make_pendulum",
                            "--num-envs", "4", "--chunk-steps", "4", "--seed", str(seed)], endpoint,
                           stdout=subprocess.PIPE, text=True)
            workers.append(p)
            return p

        w1 = worker("w1", 1)
        worker("w2", 2)
        _wait(lambda: all(_workers(run_dir).get(w, {}).get("chunks", 0) > 3 for w in ("w1", "w2")), 240,
              "chunks from both workers")
        assert kill_role(w1, signal.SIGKILL) == -signal.SIGKILL
        _wait(lambda: not _workers(run_dir).get("w1", {}).get("alive", True), 60, "w1's token to vanish")
        after_kill = _workers(run_dir)
        u0, w2_chunks = _updates(run_dir), after_kill["w2"]["chunks"]
        def going_on() -> bool:
            return _workers(run_dir).get("w2", {}).get("chunks", 0) > w2_chunks + 10 and _updates(run_dir) > u0 + 20

        _wait(going_on, 240, "training to go on with w2 alone")
        assert _workers(run_dir)["w1"]["lost"] == 0  # only w1's unsent chunk was lost: no gaps in what arrived

        # a late worker: weights are published only at the start and on a new worker (publish_every is huge),
        # so the weights it reports must be the learner's current ones, not version 0 of update 0
        late = worker("w3", 3)
        late_out = _Lines(late)
        _wait(lambda: any("got weights" in line for line in late_out.lines), 120, "the late worker's weights")
        m = re.search(r"version (\d+) \(update (\d+)\)", next(x for x in late_out.lines if "got weights" in x))
        assert m is not None and int(m.group(1)) >= 1 and int(m.group(2)) > u0
        _wait(lambda: _workers(run_dir).get("w3", {}).get("chunks", 0) > 3, 120, "chunks from the late worker")
        assert learner.poll() is None
    finally:
        for p in workers:
            stop_role(p)
        rc = stop_role(learner, timeout_s=60)
    time.sleep(0.5)
    text = "".join(learner_out.lines)
    assert rc == 0, text[-3000:]
    assert "ddc train w:" in text
    assert (run_dir / "checkpoints").is_dir() and any((run_dir / "checkpoints").glob("ckpt_*.pt"))
