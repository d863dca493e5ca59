"""Distributed scoring: the lease bookkeeping (pure, fake clock), job files, executor loading, the CLI
configs, and one coordinator + workers in this process over a real Zenoh router on loopback."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import threading
from typing import Any

import pytest

from ddc.schemas import codec
from ddc.schemas.score import ScoreHeartbeat, ScoreJob, ScoreLease, ScoreResult
from ddc.scorer.distributed import (
    NOT_HELD_MISSES,
    Coordinator,
    CoordinatorCfg,
    JobBoard,
    ScoreProgress,
    ScoringWorker,
    WorkerCfg,
    coordinator_main,
    load_executor,
    load_jobs,
    worker_main,
    write_jobs,
)
from ddc.scorer.store import ResultKey, ResultStore

LEASE_S = 10.0
HB_TIMEOUT_S = 5.0


def _jobs(n: int, **payload: Any) -> list[ScoreJob]:
    return [
        ScoreJob.create(policy_hash="ph", policy="p.onnx", clip_id=f"c{i}", seed=0, config_hash="cfg",
                        protocol="clean", payload=payload)
        for i in range(n)
    ]


def _board(n: int = 4, max_attempts: int = 2) -> JobBoard:
    return JobBoard(_jobs(n), coordinator_id="co", lease_s=LEASE_S, heartbeat_timeout_s=HB_TIMEOUT_S,
                    max_attempts=max_attempts)


def _hb(worker: str, jobs: list[ScoreJob] | tuple[str, ...], capacity: int = 1) -> ScoreHeartbeat:
    ids = tuple(j if isinstance(j, str) else j.job_id for j in jobs)
    return ScoreHeartbeat(worker_id=worker, job_ids=ids, capacity=capacity)


def _ok(grant: ScoreJob, worker: str | None = None, value: int = 1) -> ScoreResult:
    return ScoreResult.for_job(grant, worker_id=worker or grant.worker_id, ok=True,
                               result_json=json.dumps({"v": value}))


def _err(grant: ScoreJob, worker: str | None = None) -> ScoreResult:
    return ScoreResult.for_job(grant, worker_id=worker or grant.worker_id, ok=False, error="RuntimeError: boom")


# --------------------------------------------------------------------------------------------
# Messages
# --------------------------------------------------------------------------------------------


def test_messages_round_trip_and_jobs_carry_their_lease() -> None:
    job = _jobs(1, clip="x")[0]
    assert job.id_ok() and job.payload == {"clip": "x"} and job.key == ("ph", "c0", 0, "cfg")
    grant = dataclasses.replace(job, worker_id="w", coordinator_id="co", lease_id=7, lease_s=3.0, attempt=2)
    for msg in (grant, ScoreLease(kind="request", worker_id="w", capacity=2, want=1),
                _ok(grant), _hb("w", [grant])):
        assert codec.decode(codec.encode(msg)) == msg
    assert grant.unassigned() == job
    assert not dataclasses.replace(job, seed=1).id_ok()


# --------------------------------------------------------------------------------------------
# JobBoard: granting
# --------------------------------------------------------------------------------------------


def test_grants_respect_capacity_and_repeated_requests_never_over_grant() -> None:
    b = _board(5)
    b.seen("w1", 2, 0.0)
    g1 = b.dispatch(0.0, only="w1")
    assert [g.worker_id for g in g1] == ["w1", "w1"]
    assert [g.lease_id for g in g1] == [1, 2] and all(g.attempt == 1 and g.lease_s == LEASE_S for g in g1)
    assert all(g.coordinator_id == "co" for g in g1)
    b.seen("w1", 2, 0.1)  # the same request again (e.g. repeated while the grants were in flight)
    assert b.dispatch(0.1, only="w1") == []
    b.seen("w2", 1, 0.2)
    assert [g.worker_id for g in b.dispatch(0.2)] == ["w2"]
    assert b.count("leased") == 3 and b.count("pending") == 2


def test_dispatch_round_robins_over_free_workers() -> None:
    b = _board(4)
    b.seen("w1", 4, 0.0)
    b.seen("w2", 4, 0.0)
    assert sorted(g.worker_id for g in b.dispatch(0.0)) == ["w1", "w1", "w2", "w2"]


# --------------------------------------------------------------------------------------------
# JobBoard: leases, heartbeats, re-issue
# --------------------------------------------------------------------------------------------


def test_heartbeats_renew_a_lease_and_silence_expires_it() -> None:
    b = _board(1)
    b.seen("w1", 1, 0.0)
    (g,) = b.dispatch(0.0)
    for t in (3.0, 6.0, 9.0, 12.0):  # each heartbeat within lease_s (and within the heartbeat timeout)
        b.heartbeat(_hb("w1", [g]), t)
        assert b.expire(t + 0.5) == []
    # the worker stays alive (requests) but no heartbeat renews the lease: it runs out lease_s after the last
    b.seen("w1", 1, 16.0)
    b.seen("w1", 1, 20.0)
    revokes = b.expire(22.5)
    assert [(r.worker_id, r.job_id, r.lease_id, r.reason) for r in revokes] == [("w1", g.job_id, 1, "lease_expired")]
    assert b.reissued_jobs == [g.job_id] and b.reissue_reasons == {"lease_expired": 1}
    (g2,) = b.dispatch(22.5)  # w1 is still alive: it may get the job again, under a new lease
    assert g2.job_id == g.job_id and g2.lease_id == 2 and g2.attempt == 2


def test_a_silent_worker_is_presumed_dead_and_its_jobs_reissued() -> None:
    b = _board(3)
    b.seen("w1", 2, 0.0)
    grants = b.dispatch(0.0)
    b.heartbeat(_hb("w1", grants, capacity=2), 1.0)
    assert b.expire(1.0 + HB_TIMEOUT_S) == []
    revokes = b.expire(1.0 + HB_TIMEOUT_S + 0.1)
    assert sorted(r.job_id for r in revokes) == sorted(g.job_id for g in grants)
    assert {r.reason for r in revokes} == {"heartbeat_timeout"}
    assert b.dispatch(7.0) == []  # nothing for a dead worker
    b.seen("w2", 3, 7.0)
    assert sorted(g.job_id for g in b.dispatch(7.0))[:2] == sorted(g.job_id for g in grants)


def test_a_vanished_liveliness_token_reissues_at_once() -> None:
    b = _board(2)
    b.seen("w1", 1, 0.0)
    (g,) = b.dispatch(0.0)
    revokes = b.worker_gone("w1", "worker_gone", 0.5)
    assert [r.job_id for r in revokes] == [g.job_id] and b.reissue_reasons == {"worker_gone": 1}
    assert b.worker_gone("w1", "worker_gone", 0.6) == []  # once
    b.seen("w2", 1, 0.7)
    (g2,) = b.dispatch(0.7)
    assert g2.job_id == g.job_id  # re-issued jobs go out first


def test_a_grant_the_worker_never_lists_is_reissued_after_a_few_heartbeats() -> None:
    b = _board(2)
    b.seen("w1", 1, 0.0)
    (g,) = b.dispatch(0.0)
    for i in range(NOT_HELD_MISSES - 1):
        assert b.heartbeat(_hb("w1", ()), 1.0 + i) == []
    revokes = b.heartbeat(_hb("w1", ()), 5.0)
    assert [(r.job_id, r.reason) for r in revokes] == [(g.job_id, "not_held")]


def test_a_stale_holders_heartbeat_renews_nothing() -> None:
    b = _board(1)
    b.seen("w1", 1, 0.0)
    (g,) = b.dispatch(0.0)
    b.worker_gone("w1", "worker_gone", 1.0)
    b.seen("w2", 1, 1.0)
    (g2,) = b.dispatch(1.0)
    assert g2.worker_id == "w2"
    b.heartbeat(_hb("w1", [g]), 2.0)  # the presumed-dead worker comes back, still listing the job
    assert b.jobs[g.job_id].holder == "w2" and b.jobs[g.job_id].expires == 1.0 + LEASE_S


def test_a_worker_whose_token_vanished_gets_nothing_until_it_is_back() -> None:
    b = _board(2)
    b.seen("w1", 1, 0.0)
    (g,) = b.dispatch(0.0)
    b.worker_gone("w1", "worker_gone", 1.0)
    b.heartbeat(_hb("w1", [g]), 1.1)  # still in flight from the killed process
    b.seen("w1", 1, 1.2)
    assert "w1" not in b.alive_workers() and b.dispatch(1.2) == []
    b.worker_back("w1", 2.0)  # a new token (a restarted worker of the same id)
    b.seen("w1", 1, 2.1)
    assert [x.worker_id for x in b.dispatch(2.1)] == ["w1"]


def test_release_requeues_without_counting_a_reissue() -> None:
    b = _board(1)
    b.seen("w1", 1, 0.0)
    (g,) = b.dispatch(0.0)
    assert not b.release("w1", g.job_id, g.lease_id + 1, 0.1)  # not the current lease
    assert b.release("w1", g.job_id, g.lease_id, 0.1)
    assert b.count("pending") == 1 and b.reissued_jobs == [] and b.workers["w1"].counts["released"] == 1


# --------------------------------------------------------------------------------------------
# JobBoard: results
# --------------------------------------------------------------------------------------------


def test_first_result_wins_even_from_a_presumed_dead_worker() -> None:
    b = _board(1)
    b.seen("slow", 1, 0.0)
    (g,) = b.dispatch(0.0)
    b.worker_gone("slow", "worker_gone", 1.0)
    b.seen("fast", 1, 1.0)
    (g2,) = b.dispatch(1.0)
    v = b.result(_ok(g), 2.0)  # the slow one was not dead after all, and finishes first
    assert v.action == "store" and b.late_results == 1
    assert [(r.worker_id, r.lease_id) for r in v.revokes] == [("fast", g2.lease_id)]
    assert b.finished
    assert b.result(_ok(g2), 3.0).action == "duplicate"
    assert b.duplicates == 1 and b.workers["fast"].counts["duplicates"] == 1
    assert b.workers["slow"].counts["stored"] == 1


def test_error_results_retry_then_fail_and_stale_errors_are_ignored() -> None:
    b = _board(1, max_attempts=2)
    b.seen("w1", 1, 0.0)
    b.seen("w2", 1, 0.0)
    (g,) = b.dispatch(0.0)
    other = "w2" if g.worker_id == "w1" else "w1"
    assert b.result(_err(g, worker=other), 0.5).action == "ignored"  # not the holder's error
    assert b.result(_err(g), 1.0).action == "retry"
    (g2,) = b.dispatch(1.0)
    assert g2.attempt == 2
    assert b.result(_err(g2), 2.0).action == "failed"
    assert b.finished and b.failed == {g.job_id: "RuntimeError: boom"} and b.n_done == 0
    # a late success still counts
    assert b.result(_ok(g), 3.0).action == "store" and b.failed == {} and b.n_done == 1


class _Recorder:
    def __init__(self) -> None:
        self.published: list[tuple[str, Any]] = []

    def publish(self, topic: str, msg: Any) -> None:
        self.published.append((topic, msg))


def test_coordinator_stores_the_first_result_and_counts_a_differing_duplicate(tmp_path: pathlib.Path) -> None:
    jobs = _jobs(1)
    store = ResultStore(tmp_path)
    coord = Coordinator(None, jobs, store, coordinator_id="co")
    board = JobBoard(jobs, coordinator_id="co", lease_s=LEASE_S, heartbeat_timeout_s=HB_TIMEOUT_S)
    node = _Recorder()
    board.seen("slow", 1, 0.0)
    (g1,) = board.dispatch(0.0)
    board.worker_gone("slow", "worker_gone", 1.0)
    board.seen("fast", 1, 1.0)
    (g2,) = board.dispatch(1.0)
    coord._result(node, board, _ok(g1, value=1), 2.0)
    assert store.get(ResultKey.of(jobs[0])) == {"protocol": "clean", "result": {"v": 1}}
    revokes = [m for t, m in node.published if t == "score_lease" and m.kind == "revoke"]
    assert [(m.worker_id, m.lease_id) for m in revokes] == [("fast", g2.lease_id)]
    coord._result(node, board, _ok(g2, value=1), 3.0)  # same record: harmless
    coord._result(node, board, _ok(g2, value=2), 3.5)  # differs: counted, first kept
    assert board.duplicates == 2 and board.conflicts == 1
    assert store.get(ResultKey.of(jobs[0])) == {"protocol": "clean", "result": {"v": 1}}
    assert len(list((tmp_path / "conflicts").glob("*.json"))) == 1
    entry = store.get_entry(ResultKey.of(jobs[0]))
    assert entry is not None and entry.meta["worker_id"] == "slow"


def test_foreign_and_forged_results_are_ignored() -> None:
    b = _board(1)
    b.seen("w1", 1, 0.0)
    (g,) = b.dispatch(0.0)
    foreign = _jobs(3)[2]
    assert b.result(_ok(dataclasses.replace(foreign, worker_id="w1")), 1.0).action == "ignored"
    forged = dataclasses.replace(_ok(g), seed=5)  # job_id no longer the hash of the key
    assert b.result(forged, 1.0).action == "ignored"
    assert b.ignored_results == 2 and not b.finished


def test_job_lists_merge_repeats_and_refuse_two_jobs_under_one_key() -> None:
    j = _jobs(2)
    b = JobBoard([*j, j[0]], coordinator_id="co", lease_s=1, heartbeat_timeout_s=1)
    assert len(b.jobs) == 2
    clash = dataclasses.replace(j[0], protocol="noisy")
    with pytest.raises(ValueError, match="share the key"):
        JobBoard([j[0], clash], coordinator_id="co", lease_s=1, heartbeat_timeout_s=1)
    with pytest.raises(ValueError, match="hash of its key"):
        JobBoard([dataclasses.replace(j[0], job_id="0" * 32)], coordinator_id="co", lease_s=1,
                 heartbeat_timeout_s=1)


def test_progress_snapshot_and_eta() -> None:
    b = _board(4)
    b.seen("w1", 1, 0.0)
    (g,) = b.dispatch(0.0)
    b.result(_ok(g), 1.0)
    p = b.progress(total=6, skipped=2, elapsed_s=2.0)
    assert (p.total, p.skipped, p.done, p.pending, p.leased, p.finished) == (6, 2, 1, 3, 0, 3)
    assert p.eta_s == pytest.approx(6.0)
    assert ScoreProgress(total=1, skipped=0, done=0, failed=0, pending=1, leased=0, reissued=0, duplicates=0,
                         workers=0, elapsed_s=1.0).eta_s is None


# --------------------------------------------------------------------------------------------
# Job files, executors, configs
# --------------------------------------------------------------------------------------------


def test_job_files_round_trip(tmp_path: pathlib.Path) -> None:
    jobs = _jobs(3, log="x", sleep_s=0.5)
    write_jobs(tmp_path / "jobs.jsonl", jobs)
    assert load_jobs(tmp_path / "jobs.jsonl") == jobs
    (tmp_path / "jobs.json").write_text(json.dumps([
        {"policy_hash": "ph", "clip_id": "c0", "seed": 0, "config_hash": "cfg", "policy": "p.onnx",
         "protocol": "clean", "payload_json": json.dumps({"sleep_s": 0.5, "log": "x"})}
    ]))
    assert load_jobs(tmp_path / "jobs.json") == jobs[:1]
    (tmp_path / "bad.jsonl").write_text(json.dumps({"policy_hash": "ph", "clip_id": "c0", "seed": 0,
                                                    "config_hash": "cfg", "job_id": "f" * 32}) + "\n")
    with pytest.raises(ValueError, match="job_id"):
        load_jobs(tmp_path / "bad.jsonl")


def test_load_executor_functions_and_factories() -> None:
    job = _jobs(1)[0]
    run = load_executor("tests.support.dist_executor:execute")
    assert run(job)["clip_id"] == "c0"
    scaled = load_executor("tests.support.dist_executor:make_executor", {"scale": 2.0})
    assert scaled(job)["score"] == pytest.approx(2 * run(job)["score"])
    assert load_executor("json:dumps")({"a": 1}) == '{"a": 1}'
    with pytest.raises(ValueError, match="module:function"):
        load_executor("tests.support.dist_executor.execute")
    with pytest.raises(ImportError):
        load_executor("no_such_module_xyz:run")
    with pytest.raises(AttributeError):
        load_executor("tests.support.dist_executor:nope")
    with pytest.raises(ValueError, match="not callable"):
        load_executor("tests.support.dist_executor:HANG_AFTER_ENV")


def test_configs_validate() -> None:
    CoordinatorCfg()
    WorkerCfg(executor="m:f", executor_kwargs='{"a": 1}')
    with pytest.raises(ValueError):
        CoordinatorCfg(lease_s=0)
    with pytest.raises(ValueError):
        CoordinatorCfg(coordinator_id="has space")
    with pytest.raises(ValueError):
        WorkerCfg(capacity=0)
    with pytest.raises(ValueError):
        WorkerCfg(executor_kwargs="[1]")
    with pytest.raises(ValueError):
        ScoringWorker(None, lambda j: {}, worker_id="a/b")


def test_cli_refuses_bad_arguments(tmp_path: pathlib.Path, capsys: Any) -> None:
    assert worker_main(["--executor", "no_such_module_xyz:run"]) == 2
    assert worker_main([]) == 2
    assert coordinator_main(["--store", str(tmp_path)]) == 2
    assert "--jobs" in capsys.readouterr().err
    assert worker_main(["--help"]) == 0
    assert "--executor" in capsys.readouterr().out


# --------------------------------------------------------------------------------------------
# In process, over a real router on loopback
# --------------------------------------------------------------------------------------------


def _flaky(job: ScoreJob) -> dict[str, Any]:
    if job.clip_id == "c1":
        raise RuntimeError("this clip always fails")
    return {"clip": job.clip_id, "value": len(job.clip_id)}


def _batched(jobs: list[ScoreJob]) -> list[dict[str, Any] | Exception]:
    return [RuntimeError("this clip always fails") if j.clip_id == "c1" else {"clip": j.clip_id, "value": 2}
            for j in jobs]


@pytest.fixture
def zenoh_net() -> Any:
    from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, open_session, start_router, wait_for_endpoint

    endpoint = free_tcp_endpoint()
    router = start_router(endpoint)
    assert wait_for_endpoint(endpoint, 20.0)
    sessions: list[Any] = []

    def session() -> Any:
        s = open_session(ZenohCfg(connect=(endpoint,)))
        sessions.append(s)
        return s

    yield session
    for s in sessions:
        s.close()
    router.close()


def _serve(workers: list[ScoringWorker]) -> tuple[list[threading.Thread], dict[str, Any]]:
    out: dict[str, Any] = {}
    threads = [threading.Thread(target=lambda w=w: out.__setitem__(w.worker_id, w.run(timeout=60)), daemon=True)
               for w in workers]
    for t in threads:
        t.start()
    return threads, out


def test_in_process_sweep_with_failures_resume_and_batching(zenoh_net: Any, tmp_path: pathlib.Path) -> None:
    jobs = _jobs(6)
    store = ResultStore(tmp_path)
    # resume: one job is already stored and must never be granted
    store.put(ResultKey.of(jobs[5]), {"protocol": "clean", "result": {"clip": "c5", "value": 2}})
    workers = [
        ScoringWorker(zenoh_net(), _flaky, worker_id="plain", heartbeat_s=0.2),
        ScoringWorker(zenoh_net(), _batched, worker_id="batch", capacity=3, batch=True, batch_wait_s=0.05,
                      heartbeat_s=0.2),
    ]
    threads, done = _serve(workers)
    seen: list[ScoreProgress] = []
    coord = Coordinator(zenoh_net(), jobs, store, lease_s=5, heartbeat_timeout_s=3, max_attempts=2,
                        progress=seen.append, stop_workers=True, coordinator_id="co-test")
    summary = coord.run(timeout=60)
    for t in threads:
        t.join(30)
    assert summary.skipped == 1 and summary.total == 6
    assert jobs[5].job_id not in summary.granted_jobs
    assert set(done) == {"plain", "batch"} and all(s.exit_reason.startswith("stop") for s in done.values())
    c1 = jobs[1]  # fails on either worker, every time: given up after max_attempts, the rest is stored
    assert not summary.complete and summary.stored == 4 and set(summary.failed) == {c1.job_id}
    assert "this clip always fails" in summary.failed[c1.job_id]
    assert done["plain"].errors + done["batch"].errors == 2
    assert summary.per_worker["plain"]["errors"] + summary.per_worker["batch"]["errors"] == 2
    assert not store.has(ResultKey.of(c1))
    for job in jobs:
        if job.job_id not in summary.failed:
            assert store.get(ResultKey.of(job)) == {"protocol": "clean",
                                                    "result": {"clip": job.clip_id, "value": 2}}
    assert seen and seen[-1].finished == 6
    assert summary.per_worker["plain"]["stored"] + summary.per_worker["batch"]["stored"] == summary.stored


def test_in_process_worker_survives_executor_errors(zenoh_net: Any, tmp_path: pathlib.Path) -> None:
    jobs = _jobs(3)
    worker = ScoringWorker(zenoh_net(), load_executor("tests.support.dist_executor:not_json"), worker_id="bad",
                           heartbeat_s=0.2)
    threads, done = _serve([worker])
    coord = Coordinator(zenoh_net(), jobs, ResultStore(tmp_path), lease_s=5, heartbeat_timeout_s=3,
                        max_attempts=1, stop_workers=True)
    summary = coord.run(timeout=60)
    for t in threads:
        t.join(30)
    assert not summary.complete and set(summary.failed) == {j.job_id for j in jobs}
    assert all("JSON" in e or "serializable" in e for e in summary.failed.values()), summary.failed
    assert done["bad"].errors == 3 and done["bad"].completed == 3
    assert ResultStore(tmp_path).keys() == []


def test_coordinator_stop_and_timeout_return_incomplete(zenoh_net: Any, tmp_path: pathlib.Path) -> None:
    coord = Coordinator(zenoh_net(), _jobs(2), ResultStore(tmp_path), lease_s=5, heartbeat_timeout_s=3)
    summary = coord.run(timeout=0.3)  # no workers at all
    assert summary.timed_out and not summary.complete and summary.stored == 0
    coord.stop()
    summary = coord.run(timeout=30)
    assert summary.interrupted and not summary.complete
    # nothing to do: returns at once, complete
    empty = Coordinator(zenoh_net(), [], ResultStore(tmp_path), lease_s=5, heartbeat_timeout_s=3).run(timeout=5)
    assert empty.complete and empty.total == 0


class _ClosingExecutor:
    def __init__(self) -> None:
        self.closed = False

    def __call__(self, job: ScoreJob) -> dict[str, Any]:
        return {"clip": job.clip_id}

    def close(self) -> None:
        self.closed = True


def test_run_worker_closes_its_executor(zenoh_net: Any) -> None:
    from ddc.scorer.distributed import run_worker

    executor = _ClosingExecutor()
    summary = run_worker(WorkerCfg(executor="unused:unused", wait_coordinator_s=0.2, heartbeat_s=0.1),
                         zenoh_net(), executor=executor)
    assert summary.exit_reason == "no coordinator" and executor.closed


class _Streaming:
    """A batch executor that reports job 0 first and finishes the batch only once the coordinator has
    stored that result: it can only finish if a streamed result goes out before the batch returns."""

    streams_results = True

    def __init__(self) -> None:
        self.stored_first = threading.Event()
        self.calls: list[int] = []

    def __call__(self, jobs: list[ScoreJob], on_result: Any = None) -> list[dict[str, Any]]:
        self.calls.append(len(jobs))
        values = [{"clip": j.clip_id, "value": 3} for j in jobs]
        on_result(0, values[0])
        on_result(0, values[0])  # a repeat is ignored
        assert self.stored_first.wait(30), "the streamed result never reached the coordinator"
        return values


def test_a_streaming_batch_executor_publishes_each_result_as_it_is_done(zenoh_net: Any,
                                                                         tmp_path: pathlib.Path) -> None:
    jobs = _jobs(3)
    store = ResultStore(tmp_path)
    ex = _Streaming()
    worker = ScoringWorker(zenoh_net(), ex, worker_id="stream", capacity=3, batch=True, batch_wait_s=0.3,
                           heartbeat_s=0.2)
    threads, done = _serve([worker])

    def progress(p: ScoreProgress) -> None:
        if p.done >= 1:
            ex.stored_first.set()

    coord = Coordinator(zenoh_net(), jobs, store, lease_s=5, heartbeat_timeout_s=3, progress=progress,
                        stop_workers=True, coordinator_id="co-stream")
    summary = coord.run(timeout=60)
    for t in threads:
        t.join(30)
    assert summary.complete and summary.stored == 3 and summary.duplicates_ignored == 0
    assert ex.calls == [3] and done["stream"].completed == 3  # one batch; job 0 counted once
    for job in jobs:
        assert store.get(ResultKey.of(job)) == {"protocol": "clean", "result": {"clip": job.clip_id, "value": 3}}
