"""Distributed scoring: a coordinator leases jobs to scoring workers on any machine, over Zenoh.

Generic over what a job computes: a worker runs an *executor* — ``executor(job: ScoreJob) -> dict`` (a
JSON-serialisable result), named ``module:function`` so a worker on any machine can load it — and the
coordinator stores what comes back in a :class:`~ddc.scorer.store.ResultStore`, keyed
``(policy_hash, clip_id, seed, config_hash)``. A dead worker costs no data, duplicates are harmless and
sweeps resume.

Protocol
--------
Keys from the topic registry: ``ddc/score/job`` (ScoreJob), ``ddc/score/lease`` (ScoreLease),
``ddc/score/heartbeat`` (ScoreHeartbeat), ``ddc/score/result`` (ScoreResult), plus liveliness tokens
``ddc/alive/score-coordinator/<id>`` and ``ddc/alive/score-worker/<id>``.

*Workers pull, the coordinator grants.*

1. A worker announces itself with a ``ScoreLease(kind="request", capacity=C, want=free)`` when it starts,
   when a coordinator appears, after every finished job, and with every heartbeat while it has free slots.
2. The coordinator (the only party that assigns work) grants at most ``C`` minus the leases it already
   holds for that worker — so a repeated or duplicated request never over-grants — by publishing the
   ``ScoreJob`` itself addressed to the worker: job and lease (``worker_id``, ``lease_id``, ``lease_s``,
   ``attempt``) travel in *one* message, so there is no join of two messages whose relative order Zenoh
   would not guarantee. Each grant has a fresh ``lease_id``: a job has at most one current lease.
3. The worker runs the job and publishes ``ScoreHeartbeat(job_ids=held)`` every ``heartbeat_s`` meanwhile.
   Each heartbeat renews, for another ``lease_s``, the leases the coordinator holds *for that worker on the
   listed jobs* (a stale holder's heartbeat renews nothing). A worker that receives more grants than it
   has slots (e.g. two coordinators share it) gives the extras back with ``ScoreLease(kind="release")``.
4. The worker publishes ``ScoreResult`` (ok with ``result_json``, or not ok with the exception — an
   executor that raises costs the worker nothing) and asks for more.
5. Re-issue: a lease is put back at the front of the queue (and counted as re-issued) when it expires
   without renewal, when its worker's liveliness token disappears (a killed process: at once; messages of
   it still in flight do not revive it, only a new token does), when its worker is silent for
   ``heartbeat_timeout_s`` (a hung or frozen process), or when three heartbeats of the holder in a row do
   not list it (the grant or the result was lost). The former holder is sent ``ScoreLease(kind="revoke")``
   (it drops the job if it has not started it). A worker granted a job it already holds adopts the new
   lease and runs the job once; one granted a job it already finished re-sends its result.
6. Results are accepted by key, not by lease: the *first* result for a key wins — from whichever worker,
   the presumed-dead slow one included — and is stored atomically, first-wins, by the store; every later
   one is counted as a duplicate and ignored (the store compares it with the first: a differing one is
   counted as a conflict and kept aside, never stored). An error result from the current holder re-queues
   the job until it has failed ``max_attempts`` times; the job is then reported failed (not stored, so a
   resumed sweep retries it).
7. The coordinator finishes when every job is stored (or failed); with ``stop_workers`` it then tells
   every worker ``ScoreLease(kind="stop")``. A worker exits when told (``stop``, a signal,
   :meth:`ScoringWorker.stop`, ``max_jobs``) or when no coordinator has been alive for
   ``coordinator_grace_s``; it finishes running jobs first and releases unstarted ones.

Resume: a coordinator skips every job whose key is already in the store, so a stopped sweep restarted on
the same store issues only what is missing. Results of an earlier coordinator's grants that arrive late
are accepted by key like any other.

All coordinator and worker state is owned by one thread each: Zenoh callbacks only enqueue, so the
bookkeeping (:class:`JobBoard`, a pure class with an injected clock) needs no locks and is unit-tested
without Zenoh.

Rooms: `jobs` (job files, executors, ids, progress and summary records), `board` (the pure lease
bookkeeping), `coordinator`, `worker`, and `cli` (``ddc score coordinator | worker``).
"""

from __future__ import annotations

from ddc.scorer.distributed.board import JobBoard
from ddc.scorer.distributed.cli import coordinator_main, worker_main
from ddc.scorer.distributed.coordinator import Coordinator, CoordinatorCfg, run_coordinator
from ddc.scorer.distributed.jobs import (
    COORDINATOR_ROLE,
    NOT_HELD_MISSES,
    WORKER_ROLE,
    ScoreProgress,
    ScoreSummary,
    load_executor,
    load_jobs,
    write_jobs,
)
from ddc.scorer.distributed.worker import ScoringWorker, WorkerCfg, WorkerSummary, run_worker

__all__ = [
    "COORDINATOR_ROLE",
    "NOT_HELD_MISSES",
    "WORKER_ROLE",
    "Coordinator",
    "CoordinatorCfg",
    "JobBoard",
    "ScoreProgress",
    "ScoreSummary",
    "ScoringWorker",
    "WorkerCfg",
    "WorkerSummary",
    "coordinator_main",
    "load_executor",
    "load_jobs",
    "run_coordinator",
    "run_worker",
    "worker_main",
    "write_jobs",
]
