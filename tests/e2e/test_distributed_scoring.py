"""Distributed scoring end to end: the coordinator and the scoring workers as real processes over real
Zenoh (a router in the test process on a free loopback port), a deterministic executor
(``tests.support.dist_executor``) that logs every execution, and a result store on disk.

Waits poll generously (a loaded 2-core box is slow); nothing asserts on speed.
"""

from __future__ import annotations

import collections
import os
import pathlib
import signal

import pytest

from ddc.runtime.session import free_tcp_port
from ddc.schemas.score import ScoreJob
from ddc.scorer.store import ResultKey, ResultStore
from tests.e2e.dist_util import NetNs, dist_stack, make_jobs, netns_unavailable, wait_until
from tests.support.dist_executor import HANG_AFTER_ENV, SLOW_AFTER_ENV, SLOW_S_ENV, read_log, result_for

pytestmark = pytest.mark.e2e

LEASE = ("--lease-s", "6", "--heartbeat-timeout-s", "4")


def _counts(log: pathlib.Path, event: str) -> collections.Counter[str]:
    return collections.Counter(job_id for e, job_id, _ in read_log(log) if e == event)


def _assert_store_exact(store_dir: pathlib.Path, jobs: list[ScoreJob]) -> ResultStore:
    """The store holds exactly one result per job of the sweep, each the executor's deterministic result."""
    store = ResultStore(store_dir)
    assert sorted(store.keys()) == sorted(ResultKey.of(j) for j in jobs)
    names = sorted(p.name for p in store_dir.iterdir())
    assert names == sorted(f"{j.job_id}.json" for j in jobs), names  # no temporaries, no conflicts
    for job in jobs:
        assert store.get(ResultKey.of(job)) == {"protocol": "clean", "result": result_for(job)}
    return store


def test_killed_worker_costs_no_data(tmp_path: pathlib.Path) -> None:
    """(a) Two workers; one is SIGKILLed while it holds a lease (its third job never ends). The sweep
    completes, the store holds each trial exactly once, and the coordinator re-issued the dead worker's
    job to the survivor."""
    log = tmp_path / "exec.log"
    jobs = make_jobs(12, log, sleep_s=0.15, jitter_s=0.1)
    with dist_stack(tmp_path) as s:
        victim = s.worker("victim", env={HANG_AFTER_ENV: "2"})
        steady = s.worker("steady")
        s.wait_up(victim, steady)
        coord = s.coordinator("coord", jobs, tmp_path / "store", *LEASE, "--stop-workers", "--timeout-s", "80")

        def victim_job() -> str | None:  # the job the victim is stuck in, once it is
            events = [(e, j) for e, j, pid in read_log(log) if pid == victim.pid]
            started = [j for e, j in events if e == "start"]
            ended = {j for e, j in events if e == "end"}
            return started[-1] if len(started) == 3 and started[-1] not in ended else None

        assert wait_until(lambda: victim_job() is not None, 60), s.outputs()
        held = victim_job()
        assert held is not None
        victim.signal(signal.SIGKILL)
        assert victim.wait(20) == -signal.SIGKILL

        assert coord.wait(80) == 0, s.outputs()
        assert steady.wait(30) == 0, s.outputs()
        summary = s.summary("coord")
        assert summary["complete"] and summary["stored"] == 12 and summary["skipped"] == 0
        assert held in summary["reissued_jobs"], summary
        assert summary["per_worker"]["victim"]["stored"] == 2
        assert summary["per_worker"]["steady"]["stored"] == 10

    _assert_store_exact(tmp_path / "store", jobs)
    ends, starts = _counts(log, "end"), _counts(log, "start")
    assert all(ends[j.job_id] == 1 for j in jobs), ends  # every trial finished exactly once
    assert starts[held] == 2  # started by the victim, then again by the survivor


def test_a_frozen_worker_is_presumed_dead_and_its_late_result_is_harmless(tmp_path: pathlib.Path) -> None:
    """A worker frozen (SIGSTOP) mid-job keeps its Zenoh link and liveliness token but stops heart-beating:
    its lease is re-issued to the other worker after the heartbeat timeout. Thawed, it finishes the job
    anyway; of the two results for that key exactly one is stored and the other is ignored."""
    log = tmp_path / "exec.log"
    jobs = make_jobs(30, log, sleep_s=0.15, jitter_s=0.05)
    with dist_stack(tmp_path) as s:
        frozen = s.worker("frozen", env={SLOW_AFTER_ENV: "2", SLOW_S_ENV: "1.0"})
        steady = s.worker("steady")
        s.wait_up(frozen, steady)
        coord = s.coordinator("coord", jobs, tmp_path / "store", "--lease-s", "6", "--heartbeat-timeout-s", "2",
                              "--stop-workers", "--timeout-s", "80")

        def third_job() -> str | None:
            started = [j for e, j, pid in read_log(log) if pid == frozen.pid and e == "start"]
            return started[2] if len(started) >= 3 else None

        assert wait_until(lambda: third_job() is not None, 60), s.outputs()
        frozen.signal(signal.SIGSTOP)
        held = third_job()
        assert held is not None
        try:  # thaw it only once the survivor has the job: then the key gets two results
            assert wait_until(lambda: ("start", held, steady.pid) in read_log(log), 30), s.outputs()
        finally:
            frozen.signal(signal.SIGCONT)
        assert coord.wait(80) == 0, s.outputs()
        for w in (frozen, steady):
            assert w.wait(30) == 0, s.outputs()
        summary = s.summary("coord")
    assert summary["complete"] and summary["stored"] == len(jobs)
    assert summary["reissue_reasons"].get("heartbeat_timeout", 0) >= 1 and held in summary["reissued_jobs"]
    assert summary["late_results"] + summary["duplicates_ignored"] >= 1, summary
    assert summary["conflicts"] == 0
    assert _counts(log, "end")[held] == 2  # computed twice ...
    _assert_store_exact(tmp_path / "store", jobs)  # ... stored once


def test_distributed_and_single_worker_results_are_identical(tmp_path: pathlib.Path) -> None:
    """(b) The same sweep on two workers (one of capacity 2), on one worker, and on one batching worker
    stores identical records."""
    jobs = make_jobs(8, tmp_path / "exec.log", sleep_s=0.02, jitter_s=0.05, seeds=2)
    with dist_stack(tmp_path) as s:
        runs: dict[str, list[tuple[str, list[str]]]] = {
            "dist": [("wa", ["--capacity", "2"]), ("wb", [])],
            "single": [("wc", [])],
            "batch": [("wd", ["--capacity", "4", "--batch"])],
        }
        for name, workers in runs.items():
            procs = [
                s.worker(wid, *args, executor="tests.support.dist_executor:execute_batch" if "--batch" in args
                         else "tests.support.dist_executor:execute")
                for wid, args in workers
            ]
            s.wait_up(*procs)  # all up before the coordinator, so that all take part
            coord = s.coordinator(f"coord-{name}", jobs, tmp_path / name, *LEASE, "--stop-workers",
                                  "--timeout-s", "60")
            assert coord.wait(60) == 0, s.outputs()
            for p in procs:
                assert p.wait(30) == 0, s.outputs()
            summary = s.summary(f"coord-{name}")
            assert summary["complete"] and summary["stored"] == len(jobs)
            assert sum(c["stored"] for c in summary["per_worker"].values()) == len(jobs)
        dist_summary = s.summary("coord-dist")
        assert all(dist_summary["per_worker"][w]["stored"] > 0 for w in ("wa", "wb")), dist_summary

    stores = {name: _assert_store_exact(tmp_path / name, jobs) for name in runs}
    records = {name: dict(store.records()) for name, store in stores.items()}
    assert records["dist"] == records["single"] == records["batch"]
    provenance = {name: {e.meta["worker_id"] for e in store.entries()} for name, store in stores.items()}
    assert provenance == {"dist": {"wa", "wb"}, "single": {"wc"}, "batch": {"wd"}}  # provenance differs, results not


def test_resumed_sweep_issues_only_the_remaining_jobs(tmp_path: pathlib.Path) -> None:
    """(c) Stop the coordinator mid-way; a new one on the same store skips what is stored and grants only
    the rest. The workers stay up across the restart and serve the new coordinator."""
    log = tmp_path / "exec.log"
    store_dir = tmp_path / "store"
    jobs = make_jobs(20, log, sleep_s=0.1, jitter_s=0.1)
    with dist_stack(tmp_path) as s:
        workers = [s.worker(w, "--coordinator-grace-s", "60") for w in ("w1", "w2")]
        s.wait_up(*workers)
        first = s.coordinator("first", jobs, store_dir, *LEASE, "--timeout-s", "60")
        assert wait_until(lambda: len(ResultStore(store_dir)) >= 5, 60), s.outputs()
        first.signal(signal.SIGTERM)
        assert first.wait(30) == 1, s.outputs()  # incomplete
        stopped = s.summary("first")
        assert stopped["interrupted"] and not stopped["complete"]
        before = set(ResultStore(store_dir).keys())
        assert 5 <= len(before) < len(jobs), len(before)

        second = s.coordinator("second", jobs, store_dir, *LEASE, "--stop-workers", "--timeout-s", "60")
        assert second.wait(60) == 0, s.outputs()
        for w in workers:
            assert w.wait(30) == 0, s.outputs()
        summary = s.summary("second")

    assert summary["complete"]
    assert summary["skipped"] == len(before)
    assert summary["stored"] == len(jobs) - len(before)
    before_ids = {k.job_id for k in before}
    assert not before_ids & set(summary["granted_jobs"])  # nothing stored was issued again
    assert set(summary["granted_jobs"]) <= {j.job_id for j in jobs} - before_ids
    starts = _counts(log, "start")
    assert all(starts[j] == 1 for j in before_ids), starts  # ... nor executed again
    _assert_store_exact(store_dir, jobs)


def test_worker_on_a_second_machine(tmp_path: pathlib.Path) -> None:
    """(d) A worker in its own network namespace — a second machine reachable only over a veth pair —
    connects to the coordinator's router at its veth address and does the whole sweep."""
    why = netns_unavailable()
    if why is not None:
        pytest.skip(f"no network namespace for a second machine: {why}")
    ns = NetNs()
    log = tmp_path / "exec.log"
    jobs = make_jobs(6, log, sleep_s=0.05)
    try:
        ns.create()
        remote = f"tcp/{ns.host_ip}:{free_tcp_port(ns.host_ip)}"
        with dist_stack(tmp_path, extra_listen=(remote,)) as s:
            worker = s.worker("remote", prefix=ns.exec_prefix(), connect=remote, listen=f"tcp/{ns.ns_ip}:0")

            def worker_netns() -> str | None:
                try:
                    if "python" not in os.readlink(f"/proc/{worker.pid}/exe"):
                        return None  # still `ip netns exec`, before it execs the worker
                    return os.readlink(f"/proc/{worker.pid}/ns/net")
                except OSError:
                    return None

            assert wait_until(lambda: worker_netns() is not None, 30), s.outputs()
            assert worker_netns() != os.readlink("/proc/self/ns/net")  # it really is elsewhere

            coord = s.coordinator("coord", jobs, tmp_path / "store", *LEASE, "--stop-workers", "--timeout-s", "60")
            assert coord.wait(60) == 0, s.outputs()
            assert worker.wait(30) == 0, s.outputs()
            summary = s.summary("coord")
            assert summary["complete"]
            assert summary["per_worker"]["remote"]["stored"] == len(jobs)
    finally:
        ns.destroy()
    _assert_store_exact(tmp_path / "store", jobs)
    assert {pid for _, _, pid in read_log(log)} == {worker.pid}
