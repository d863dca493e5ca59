"""Distributed scoring: a coordinator leases jobs to scoring workers on any machine, over Zenoh.

Generic over what a job computes: a worker runs an *executor* — ``executor(job: ScoreJob) -> dict`` (a
JSON-serialisable result), named ``module:function`` so a worker on any machine can load it — and the
coordinator stores what comes back in a :class:`~ddc.scorer.store.ResultStore`, keyed
``(policy_hash, clip_id, seed, config_hash)``. A dead worker costs no data, duplicates are harmless and
sweeps resume (DESIGN.md §10).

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
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import importlib
import json
import logging
import math
import os
import pathlib
import queue
import re
import signal
import socket
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from ddc.schemas.score import ScoreHeartbeat, ScoreJob, ScoreLease, ScoreResult
from ddc.scorer.store import PutOutcome, ResultKey, ResultStore

__all__ = [
    "COORDINATOR_ROLE",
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

log = logging.getLogger(__name__)

COORDINATOR_ROLE = "score-coordinator"
"""Liveliness role of a coordinator (``ddc/alive/score-coordinator/<id>``)."""
WORKER_ROLE = "score-worker"
"""Liveliness role of a scoring worker (``ddc/alive/score-worker/<id>``)."""

LINGER_S = 0.2
"""Pause before a coordinator or worker undeclares its publishers, so its last messages get out."""

NOT_HELD_MISSES = 3
"""Heartbeats in a row from a lease's holder that do not list the job before it is re-issued."""

Executor = Callable[[ScoreJob], Mapping[str, Any]]
"""``executor(job) -> result``: a JSON-serialisable mapping."""
BatchExecutor = Callable[[Sequence[ScoreJob]], Sequence[Mapping[str, Any] | BaseException]]
"""``executor(jobs) -> results``, one per job in order (workers started with ``batch=True``); an exception
instance in place of a result fails just that job, an exception raised fails the whole batch."""

ReissueReason = Literal["lease_expired", "worker_gone", "heartbeat_timeout", "not_held", "released"]

_ID_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")


def _default_id(prefix: str = "") -> str:
    host = re.sub(r"[^A-Za-z0-9_.\-]", "-", socket.gethostname() or "host")
    return f"{prefix}{host}-{os.getpid()}"


def _check_id(what: str, value: str) -> str:
    if not _ID_RE.match(value):
        raise ValueError(f"{what} {value!r} must be one key chunk of letters, digits, '_', '-', '.'")
    return value


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


# --------------------------------------------------------------------------------------------
# Executors and job files
# --------------------------------------------------------------------------------------------


def load_executor(spec: str, kwargs: Mapping[str, Any] | None = None) -> Callable[..., Any]:
    """Resolve ``"package.module:attribute"`` (the attribute may be dotted, ``module:Class.method``).

    Args:
        spec: where the executor lives.
        kwargs: if given (even empty), the resolved object is a *factory*: it is called with these keyword
            arguments once, and what it returns is the executor (expensive setup then happens once per
            worker process, not once per job).

    Raises:
        ValueError: ``spec`` is not ``module:attribute``, or the result is not callable.
        ImportError / AttributeError: the module or attribute does not exist.
    """
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"executor {spec!r} must be given as module:function, e.g. ddc.scorer.runner:score_job")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    if kwargs is not None:
        if not callable(obj):
            raise ValueError(f"executor factory {spec!r} is not callable")
        obj = obj(**dict(kwargs))
    if not callable(obj):
        raise ValueError(f"executor {spec!r} is not callable")
    return obj  # type: ignore[no-any-return]


def _job_from_dict(d: Mapping[str, Any]) -> ScoreJob:
    if "payload" in d and "payload_json" in d:
        raise ValueError("a job gives payload or payload_json, not both")
    payload = d.get("payload")
    if "payload_json" in d:
        payload = json.loads(d["payload_json"])
    job = ScoreJob.create(
        policy_hash=str(d["policy_hash"]),
        clip_id=str(d["clip_id"]),
        seed=int(d["seed"]),
        config_hash=str(d["config_hash"]),
        policy=str(d.get("policy", "")),
        protocol=str(d.get("protocol", "")),
        payload=payload,
    )
    if "job_id" in d and d["job_id"] != job.job_id:
        raise ValueError(f"job {d['job_id']!r}: job_id is not the hash of its key (expected {job.job_id})")
    return job


def load_jobs(path: str | os.PathLike[str]) -> list[ScoreJob]:
    """Read jobs from a JSON file (a list of objects) or a JSON-lines file (one object a line).

    Each object: ``policy_hash``, ``clip_id``, ``seed``, ``config_hash`` (the key), optionally ``policy``,
    ``protocol``, ``payload`` (an object) or ``payload_json``, and ``job_id`` (checked if present).
    """
    text = pathlib.Path(path).read_text(encoding="utf-8")
    stripped = text.lstrip()
    items: list[Any]
    if stripped.startswith("["):
        items = json.loads(text)
    else:
        items = [json.loads(line) for line in text.splitlines() if line.strip()]
    jobs = []
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ValueError(f"{path}: job {i} is not a JSON object")
        try:
            jobs.append(_job_from_dict(item))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: job {i}: {exc!r}") from exc
    return jobs


def write_jobs(path: str | os.PathLike[str], jobs: Iterable[ScoreJob]) -> None:
    """Write jobs as JSON lines (what :func:`load_jobs` reads)."""
    lines = []
    for job in jobs:
        d = {
            "job_id": job.job_id,
            "policy_hash": job.policy_hash,
            "policy": job.policy,
            "clip_id": job.clip_id,
            "seed": job.seed,
            "config_hash": job.config_hash,
            "protocol": job.protocol,
            "payload": job.payload,
        }
        lines.append(json.dumps(d, sort_keys=True))
    pathlib.Path(path).write_text("".join(line + "\n" for line in lines), encoding="utf-8")


def _unique_jobs(jobs: Iterable[ScoreJob]) -> list[ScoreJob]:
    """The jobs with exact repeats removed; refuses a bad ``job_id`` and two different jobs under one key."""
    out: dict[str, ScoreJob] = {}
    for job in jobs:
        if not isinstance(job, ScoreJob):
            raise TypeError(f"jobs must be ScoreJob messages, got {type(job).__name__}")
        job = job.unassigned()
        if not job.id_ok():
            raise ValueError(f"job {job.job_id!r}: job_id is not the hash of its key {job.key}")
        seen = out.get(job.job_id)
        if seen is None:
            out[job.job_id] = job
        elif seen != job:
            raise ValueError(
                f"two different jobs share the key {job.key} (protocol/payload/policy differ): a key must "
                "name one trial, so config_hash must cover whatever differs"
            )
    return list(out.values())


# --------------------------------------------------------------------------------------------
# Progress and summary
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ScoreProgress:
    """A snapshot of a running sweep, handed to the progress callback whenever it changes."""

    total: int
    """Jobs in the sweep, those already stored before it started included."""
    skipped: int
    """Already in the store when the sweep started (resume)."""
    done: int
    """Stored by this run."""
    failed: int
    """Given up after ``max_attempts`` error results."""
    pending: int
    """Waiting for a worker."""
    leased: int
    """Held by a worker now."""
    reissued: int
    """Leases put back so far."""
    duplicates: int
    """Results ignored because the key was already done."""
    workers: int
    """Workers alive now."""
    elapsed_s: float
    """Since the sweep started."""

    @property
    def finished(self) -> int:
        """Jobs with a final outcome (skipped, stored or failed)."""
        return self.skipped + self.done + self.failed

    @property
    def eta_s(self) -> float | None:
        """Seconds left at this run's rate so far; None before the first result."""
        if self.done == 0 or self.elapsed_s <= 0:
            return None
        left = self.total - self.finished
        return left * self.elapsed_s / self.done


@dataclass(frozen=True, kw_only=True)
class ScoreSummary:
    """What a coordinator run did."""

    coordinator_id: str
    """Who ran the sweep."""
    total: int
    """Jobs in the sweep."""
    skipped: int
    """Already stored before the sweep (resume)."""
    stored: int
    """Stored by this run."""
    failed: dict[str, str]
    """``job_id`` -> last error, for jobs given up after ``max_attempts`` error results."""
    reissued: int
    """Leases put back for another worker (see ``reissue_reasons``)."""
    reissued_jobs: tuple[str, ...]
    """The job ids re-issued, one entry per re-issue, in order."""
    reissue_reasons: dict[str, int]
    """Re-issues by cause: lease_expired, worker_gone, heartbeat_timeout, not_held, released."""
    granted: int
    """Leases granted (re-grants included)."""
    granted_jobs: tuple[str, ...]
    """Distinct job ids granted by this run, in first-grant order."""
    duplicates_ignored: int
    """Results for keys already done (by this run or found in the store), ignored."""
    conflicts: int
    """Duplicates whose result differed from the stored one (the first was kept)."""
    late_results: int
    """Results accepted from a worker that no longer held the lease (e.g. one presumed dead)."""
    ignored_results: int
    """Results for jobs not in this sweep, or with a job_id that does not match their key."""
    per_worker: dict[str, dict[str, int]]
    """Per worker: granted, stored, errors, duplicates, released."""
    elapsed_s: float
    """Wall time of the run, s."""
    complete: bool
    """Every job of the sweep is in the store."""
    interrupted: bool = False
    """The run was stopped before finishing."""
    timed_out: bool = False
    """The run hit its timeout before finishing."""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict of every field."""
        d = dataclasses.asdict(self)
        d["reissued_jobs"] = list(self.reissued_jobs)
        d["granted_jobs"] = list(self.granted_jobs)
        return d

    def format(self) -> str:
        """A few human-readable lines."""
        state = (
            "complete"
            if self.complete
            else "timed out"
            if self.timed_out
            else ("interrupted" if self.interrupted else "incomplete")
        )
        reasons = " (" + ", ".join(f"{k} {v}" for k, v in sorted(self.reissue_reasons.items())) + ")"
        reasons = reasons if self.reissue_reasons else ""
        lines = [
            f"scoring {state}: {self.skipped + self.stored}/{self.total} stored "
            f"({self.skipped} already, {self.stored} now), {len(self.failed)} failed, "
            f"{self.elapsed_s:.1f} s",
            f"  re-issued {self.reissued}{reasons}, duplicates ignored "
            f"{self.duplicates_ignored}, conflicts {self.conflicts}, late results {self.late_results}",
        ]
        for worker, counts in sorted(self.per_worker.items()):
            lines.append("  " + worker + ": " + ", ".join(f"{k} {v}" for k, v in counts.items()))
        for job_id, err in sorted(self.failed.items()):
            lines.append(f"  failed {job_id}: {err}")
        return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# The pure core: lease bookkeeping
# --------------------------------------------------------------------------------------------


@dataclass
class _Job:
    job: ScoreJob
    status: Literal["pending", "leased", "done", "failed"] = "pending"
    holder: str = ""
    lease_id: int = 0
    expires: float = 0.0
    misses: int = 0
    grants: int = 0
    errors: list[str] = field(default_factory=list)


@dataclass
class _Worker:
    worker_id: str
    capacity: int = 0
    last_seen: float = 0.0
    alive: bool = True
    leases: set[str] = field(default_factory=set)
    last_grant: float = -math.inf
    token_gone: bool = False
    counts: dict[str, int] = field(
        default_factory=lambda: {"granted": 0, "stored": 0, "errors": 0, "duplicates": 0, "released": 0}
    )


@dataclass(frozen=True)
class Revoke:
    """A lease the coordinator withdrew: tell ``worker_id`` (it may still be running the job)."""

    worker_id: str
    job_id: str
    lease_id: int
    reason: str


@dataclass(frozen=True)
class Verdict:
    """What :meth:`JobBoard.result` decided about one result."""

    action: Literal["store", "duplicate", "retry", "failed", "ignored"]
    """``store`` it (first ok result for the key); ``duplicate`` (key already done); ``retry`` (error from
    the holder, re-queued); ``failed`` (error, attempts used up); ``ignored`` (stale error, foreign job)."""
    revokes: tuple[Revoke, ...] = ()
    """Leases to withdraw as a consequence."""


class JobBoard:
    """The coordinator's bookkeeping: which job is pending, leased to whom until when, done or failed.

    Pure (no Zenoh, no I/O, the clock passed in as ``now``), single-threaded. The :class:`Coordinator`
    feeds it the messages it receives and publishes what it returns.
    """

    def __init__(
        self,
        jobs: Sequence[ScoreJob],
        *,
        coordinator_id: str,
        lease_s: float,
        heartbeat_timeout_s: float,
        max_attempts: int = 2,
    ) -> None:
        _positive("lease_s", lease_s)
        _positive("heartbeat_timeout_s", heartbeat_timeout_s)
        if max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {max_attempts}")
        self.coordinator_id = coordinator_id
        self.lease_s = float(lease_s)
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.max_attempts = int(max_attempts)
        self.jobs: dict[str, _Job] = {j.job_id: _Job(j) for j in _unique_jobs(jobs)}
        self._pending: collections.deque[str] = collections.deque(self.jobs)
        self._status_counts: collections.Counter[str] = collections.Counter(pending=len(self.jobs))
        self._leased: set[str] = set()
        self.workers: dict[str, _Worker] = {}
        self._lease_ids = 0
        self.reissued_jobs: list[str] = []
        self.reissue_reasons: collections.Counter[str] = collections.Counter()
        self.granted = 0
        self.granted_jobs: dict[str, None] = {}
        self.duplicates = 0
        self.conflicts = 0
        self.late_results = 0
        self.ignored_results = 0
        self.failed: dict[str, str] = {}
        self.n_done = 0

    # -- state -----------------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        """Every job is done or failed."""
        return self.n_done + len(self.failed) == len(self.jobs)

    def count(self, status: str) -> int:
        """How many jobs are in ``status`` (pending, leased, done, failed)."""
        return self._status_counts[status]

    def _set(self, j: _Job, status: Literal["pending", "leased", "done", "failed"]) -> None:
        self._status_counts[j.status] -= 1
        self._status_counts[status] += 1
        if status == "leased":
            self._leased.add(j.job.job_id)
        else:
            self._leased.discard(j.job.job_id)
        j.status = status

    def alive_workers(self) -> list[str]:
        """Workers currently considered alive."""
        return [w.worker_id for w in self.workers.values() if w.alive]

    # -- workers ---------------------------------------------------------------------------------

    def seen(self, worker_id: str, capacity: int, now: float) -> _Worker:
        """Note a sign of life from ``worker_id`` with its capacity. A worker whose liveliness token went
        away stays dead whatever messages of it are still in flight, until its token is back
        (:meth:`worker_back`)."""
        w = self.workers.get(worker_id)
        if w is None:
            w = self.workers[worker_id] = _Worker(worker_id)
        w.capacity = max(0, int(capacity))
        w.last_seen = now
        w.alive = not w.token_gone
        return w

    def worker_back(self, worker_id: str, now: float) -> None:
        """``worker_id``'s liveliness token is there (again): its messages count as signs of life."""
        w = self.workers.get(worker_id)
        if w is not None and w.token_gone:
            w.token_gone = False
            w.last_seen = now

    def heartbeat(self, hb: ScoreHeartbeat, now: float) -> list[Revoke]:
        """Renew the leases ``hb`` lists that this board holds for its worker; count misses of the others."""
        w = self.seen(hb.worker_id, hb.capacity, now)
        listed = set(hb.job_ids)
        revokes: list[Revoke] = []
        for job_id in list(w.leases):
            j = self.jobs[job_id]
            if job_id in listed:
                j.expires = now + self.lease_s
                j.misses = 0
            else:
                j.misses += 1
                if j.misses >= NOT_HELD_MISSES:
                    revokes.append(self._requeue(j, "not_held"))
        return revokes

    def release(self, worker_id: str, job_id: str, lease_id: int, now: float) -> bool:
        """The worker gave back an unstarted lease: re-queue the job if that lease is still current."""
        j = self.jobs.get(job_id)
        if j is None or j.status != "leased" or j.holder != worker_id or j.lease_id != lease_id:
            return False
        w = self.workers.get(worker_id)
        if w is not None:
            w.last_seen = max(w.last_seen, now)
            w.counts["released"] += 1
        self._requeue(j, "released")
        return True

    def worker_gone(self, worker_id: str, reason: ReissueReason, now: float) -> list[Revoke]:
        """``worker_id`` is presumed dead: re-issue all its leases and grant it nothing until heard again."""
        w = self.workers.get(worker_id)
        if w is None:
            return []
        if reason == "worker_gone":
            w.token_gone = True
        if not w.alive:
            return []
        w.alive = False
        return [self._requeue(self.jobs[job_id], reason) for job_id in sorted(w.leases)]

    def expire(self, now: float) -> list[Revoke]:
        """Presume silent workers dead and re-issue leases that ran out; returns the withdrawn leases."""
        revokes: list[Revoke] = []
        for w in list(self.workers.values()):
            if w.alive and now - w.last_seen > self.heartbeat_timeout_s:
                revokes += self.worker_gone(w.worker_id, "heartbeat_timeout", now)
        for job_id in sorted(
            (k for k in self._leased if now > self.jobs[k].expires), key=lambda k: self.jobs[k].expires
        ):
            revokes.append(self._requeue(self.jobs[job_id], "lease_expired"))
        return revokes

    def _drop_lease(self, j: _Job) -> None:
        w = self.workers.get(j.holder)
        if w is not None:
            w.leases.discard(j.job.job_id)
        j.holder, j.lease_id, j.misses = "", 0, 0

    def _requeue(self, j: _Job, reason: ReissueReason) -> Revoke:
        revoke = Revoke(j.holder, j.job.job_id, j.lease_id, reason)
        self._drop_lease(j)
        self._set(j, "pending")
        self._pending.appendleft(j.job.job_id)  # the oldest work goes out first
        if reason != "released":
            self.reissued_jobs.append(j.job.job_id)
        self.reissue_reasons[reason] += 1
        log.info("re-issuing %s (was %s's lease %d): %s", j.job.job_id, revoke.worker_id, revoke.lease_id, reason)
        return revoke

    # -- granting --------------------------------------------------------------------------------

    def dispatch(self, now: float, only: str | None = None) -> list[ScoreJob]:
        """Grant pending jobs to live workers with free slots (least recently served first); returns the
        grants to publish. With ``only``, just to that worker."""
        grants: list[ScoreJob] = []
        if not self._pending:
            return grants
        candidates = [self.workers[only]] if only in self.workers else [] if only else list(self.workers.values())
        candidates = sorted((w for w in candidates if w.alive), key=lambda w: w.last_grant)
        progressed = True
        while self._pending and progressed:  # round-robin, one grant per worker per round
            progressed = False
            for w in candidates:
                if len(w.leases) >= w.capacity:
                    continue
                j = self._next_pending()
                if j is None:
                    return grants
                grants.append(self._grant(j, w, now))
                progressed = True
        return grants

    def _next_pending(self) -> _Job | None:
        while self._pending:
            j = self.jobs[self._pending.popleft()]
            if j.status == "pending":  # entries of jobs finished meanwhile are skipped
                return j
        return None

    def _grant(self, j: _Job, w: _Worker, now: float) -> ScoreJob:
        self._lease_ids += 1
        self._set(j, "leased")
        j.holder, j.lease_id = w.worker_id, self._lease_ids
        j.expires, j.misses = now + self.lease_s, 0
        j.grants += 1
        w.leases.add(j.job.job_id)
        w.last_grant = now
        w.counts["granted"] += 1
        self.granted += 1
        self.granted_jobs.setdefault(j.job.job_id, None)
        return dataclasses.replace(
            j.job,
            worker_id=w.worker_id,
            coordinator_id=self.coordinator_id,
            lease_id=j.lease_id,
            lease_s=self.lease_s,
            attempt=j.grants,
        )

    # -- results ---------------------------------------------------------------------------------

    def result(self, res: ScoreResult, now: float) -> Verdict:
        """Decide what to do with a result (see :class:`Verdict`); updates the board accordingly."""
        j = self.jobs.get(res.job_id)
        if j is None or not res.id_ok() or res.key != j.job.key:
            self.ignored_results += 1
            return Verdict("ignored")
        w = self.workers.get(res.worker_id)
        if w is None:  # e.g. a worker still finishing an earlier coordinator's grant
            w = self.workers[res.worker_id] = _Worker(res.worker_id, last_seen=now)
        w.last_seen = max(w.last_seen, now)
        counts = w.counts
        if j.status == "done":
            self.duplicates += 1
            counts["duplicates"] += 1
            return Verdict("duplicate")
        current = j.status == "leased" and j.holder == res.worker_id
        if not res.ok:
            counts["errors"] += 1
            if not current:  # a stale lease's error: the job's current holder is still at it
                return Verdict("ignored")
            j.errors.append(res.error)
            self._drop_lease(j)
            if len(j.errors) >= self.max_attempts:
                self._set(j, "failed")
                self.failed[res.job_id] = res.error
                return Verdict("failed")
            self._set(j, "pending")
            self._pending.append(res.job_id)  # to the back: maybe another worker has better luck
            return Verdict("retry")
        revokes: tuple[Revoke, ...] = ()
        if j.status == "leased" and not current:
            revokes = (Revoke(j.holder, res.job_id, j.lease_id, "done elsewhere"),)
        if not current:
            self.late_results += 1
        if j.status == "failed":
            del self.failed[res.job_id]
        self._drop_lease(j)
        self._set(j, "done")
        self.n_done += 1
        counts["stored"] += 1
        return Verdict("store", revokes)

    def note_stored(self, outcome: PutOutcome) -> None:
        """Record what the store made of a result handed to it (``duplicate``: the same record was there
        already; ``conflict``: a different one was, and was kept)."""
        if outcome == "conflict":
            self.conflicts += 1

    # -- reporting -------------------------------------------------------------------------------

    def progress(self, *, total: int, skipped: int, elapsed_s: float) -> ScoreProgress:
        """A :class:`ScoreProgress` snapshot."""
        return ScoreProgress(
            total=total,
            skipped=skipped,
            done=self.n_done,
            failed=len(self.failed),
            pending=self.count("pending"),
            leased=self.count("leased"),
            reissued=len(self.reissued_jobs),
            duplicates=self.duplicates,
            workers=len(self.alive_workers()),
            elapsed_s=elapsed_s,
        )


# --------------------------------------------------------------------------------------------
# Coordinator
# --------------------------------------------------------------------------------------------


class Coordinator:
    """Hands out the jobs of one sweep to scoring workers and stores their results (see the module doc).

    Args:
        session: an open Zenoh session (not owned).
        jobs: the sweep; exact repeats are merged, two different jobs under one key are refused.
        store: where results go; jobs whose key is already there are skipped (resume).
        lease_s: how long a grant lasts without a heartbeat listing the job.
        heartbeat_timeout_s: a worker silent this long is presumed dead and its leases re-issued.
        max_attempts: error results from the holder before a job is given up as failed.
        coordinator_id: this coordinator's id (default: host and pid plus a random suffix).
        progress: called with a :class:`ScoreProgress` whenever the sweep's state changes.
        stop_workers: when the sweep is complete, tell every worker to exit.
        poll_s: how often leases are checked for expiry.
    """

    def __init__(
        self,
        session: Any,
        jobs: Iterable[ScoreJob],
        store: ResultStore,
        *,
        lease_s: float = 30.0,
        heartbeat_timeout_s: float = 10.0,
        max_attempts: int = 2,
        coordinator_id: str | None = None,
        progress: Callable[[ScoreProgress], Any] | None = None,
        stop_workers: bool = False,
        poll_s: float = 0.1,
    ) -> None:
        _positive("lease_s", lease_s)
        _positive("heartbeat_timeout_s", heartbeat_timeout_s)
        _positive("poll_s", poll_s)
        if max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {max_attempts}")
        self.session = session
        self.jobs = _unique_jobs(jobs)
        self.store = store
        self.lease_s = float(lease_s)
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.max_attempts = int(max_attempts)
        self.coordinator_id = _check_id(
            "coordinator id", coordinator_id or f"{_default_id('coord-')}-{uuid.uuid4().hex[:6]}"
        )
        self.progress = progress
        self.stop_workers = stop_workers
        self.poll_s = float(poll_s)
        self._inbox: queue.SimpleQueue[tuple[Any, ...]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self.board: JobBoard | None = None
        """The bookkeeping of the current (or last) run."""

    def stop(self) -> None:
        """Make the current (or next) :meth:`run` return early; thread- and signal-safe, and final. Leases
        out stay with their workers; their results are lost unless a coordinator runs when they arrive."""
        self._stop.set()
        self._inbox.put(("stop",))

    def run(self, timeout: float | None = None) -> ScoreSummary:
        """Run the sweep until every job is stored or failed, :meth:`stop`, or ``timeout`` seconds."""
        from ddc.runtime.topics import Node

        t0 = time.monotonic()
        todo = [j for j in self.jobs if not self.store.has(j.key)]
        skipped = len(self.jobs) - len(todo)
        board = self.board = JobBoard(
            todo,
            coordinator_id=self.coordinator_id,
            lease_s=self.lease_s,
            heartbeat_timeout_s=self.heartbeat_timeout_s,
            max_attempts=self.max_attempts,
        )
        total = len(self.jobs)
        log.info("coordinator %s: %d jobs, %d already stored, %d to do", self.coordinator_id, total, skipped, len(todo))
        interrupted = timed_out = False
        node = Node(self.session, logger=log)
        inbox = self._inbox
        try:
            node.subscribe("score_lease", lambda m: inbox.put(("lease", m)))
            node.subscribe("score_heartbeat", lambda m: inbox.put(("heartbeat", m)))
            node.subscribe("score_result", lambda m: inbox.put(("result", m)))
            node.watch_alive(WORKER_ROLE, lambda _role, wid, alive: inbox.put(("alive", wid, alive)))
            node.declare_alive(COORDINATOR_ROLE, self.coordinator_id)
            self._report(board, total, skipped, t0)
            last_scan = time.monotonic()
            while not board.finished:
                if self._stop.is_set():
                    interrupted = True
                    break
                now = time.monotonic()
                if timeout is not None and now - t0 >= timeout:
                    timed_out = True
                    break
                wait = self.poll_s - (now - last_scan)
                try:
                    event = inbox.get(timeout=max(0.0, wait))
                except queue.Empty:
                    event = None
                now = time.monotonic()
                changed = False
                if event is not None:
                    changed = self._handle(node, board, event, now)
                if now - last_scan >= self.poll_s:
                    last_scan = now
                    revokes = board.expire(now)
                    self._revoke(node, revokes)
                    self._grant(node, board.dispatch(now))
                    changed = changed or bool(revokes)
                if changed:
                    self._report(board, total, skipped, t0)
            if board.finished and self.stop_workers:
                node.publish(
                    "score_lease",
                    ScoreLease(
                        kind="stop",
                        worker_id="",
                        coordinator_id=self.coordinator_id,
                        time=time.time(),
                        reason="sweep complete",
                    ),
                )
                time.sleep(LINGER_S)
        finally:
            node.close()
        summary = self._summary(board, total, skipped, t0, interrupted=interrupted, timed_out=timed_out)
        log.info("%s", summary.format())
        return summary

    # -- event handling --------------------------------------------------------------------------

    def _handle(self, node: Any, board: JobBoard, event: tuple[Any, ...], now: float) -> bool:
        kind = event[0]
        if kind == "lease":
            msg: ScoreLease = event[1]
            if msg.kind == "request":
                board.seen(msg.worker_id, msg.capacity, now)
                self._grant(node, board.dispatch(now, only=msg.worker_id))
            elif (
                msg.kind == "release"
                and msg.coordinator_id in ("", self.coordinator_id)
                and board.release(msg.worker_id, msg.job_id, msg.lease_id, now)
            ):
                self._grant(node, board.dispatch(now))
                return True
            return False
        if kind == "heartbeat":
            revokes = board.heartbeat(event[1], now)
            self._revoke(node, revokes)
            self._grant(node, board.dispatch(now, only=event[1].worker_id))
            return bool(revokes)
        if kind == "result":
            self._result(node, board, event[1], now)
            return True
        if kind == "alive":
            _, worker_id, alive = event
            if alive:
                board.worker_back(worker_id, now)
            else:
                revokes = board.worker_gone(worker_id, "worker_gone", now)
                if revokes:
                    log.warning("worker %s is gone; re-issuing %d job(s)", worker_id, len(revokes))
                self._grant(node, board.dispatch(now))
                return bool(revokes)
        return False

    def _result(self, node: Any, board: JobBoard, res: ScoreResult, now: float) -> None:
        record: dict[str, Any] | None = None
        if res.ok:
            try:
                record = {"protocol": res.protocol, "result": res.result}
            except ValueError as exc:  # result_json unreadable: treat as the executor's failure
                res = dataclasses.replace(res, ok=False, error=f"bad result_json: {exc}", result_json="{}")
        verdict = board.result(res, now)
        if verdict.action in ("store", "duplicate") and record is not None:
            # a duplicate goes to the store too, which only compares it with the first (and counts and keeps a
            # differing one aside): a trial that does not reproduce is worth knowing about
            meta = {
                "policy": res.policy,
                "worker_id": res.worker_id,
                "coordinator_id": self.coordinator_id,
                "lease_id": res.lease_id,
                "attempt": res.attempt,
                "elapsed_s": res.elapsed_s,
                "finished_at": res.time,
                "stored_at": time.time(),
            }
            board.note_stored(self.store.put(ResultKey.of(res), record, meta=meta))
        elif verdict.action in ("retry", "failed"):
            log.warning("job %s failed on %s (attempt %d): %s", res.job_id, res.worker_id, res.attempt, res.error)
        self._revoke(node, verdict.revokes)
        self._grant(node, board.dispatch(now))

    def _grant(self, node: Any, grants: Sequence[ScoreJob]) -> None:
        for job in grants:
            node.publish("score_job", job)

    def _revoke(self, node: Any, revokes: Sequence[Revoke]) -> None:
        for r in revokes:
            if r.worker_id:
                node.publish(
                    "score_lease",
                    ScoreLease(
                        kind="revoke",
                        worker_id=r.worker_id,
                        coordinator_id=self.coordinator_id,
                        job_id=r.job_id,
                        lease_id=r.lease_id,
                        time=time.time(),
                        reason=r.reason,
                    ),
                )

    def _report(self, board: JobBoard, total: int, skipped: int, t0: float) -> None:
        if self.progress is None:
            return
        try:
            self.progress(board.progress(total=total, skipped=skipped, elapsed_s=time.monotonic() - t0))
        except Exception:  # a broken progress bar must not stop a sweep
            log.exception("progress callback failed")

    def _summary(
        self, board: JobBoard, total: int, skipped: int, t0: float, *, interrupted: bool, timed_out: bool
    ) -> ScoreSummary:
        return ScoreSummary(
            coordinator_id=self.coordinator_id,
            total=total,
            skipped=skipped,
            stored=board.n_done,
            failed=dict(board.failed),
            reissued=len(board.reissued_jobs),
            reissued_jobs=tuple(board.reissued_jobs),
            reissue_reasons=dict(board.reissue_reasons),
            granted=board.granted,
            granted_jobs=tuple(board.granted_jobs),
            duplicates_ignored=board.duplicates,
            conflicts=board.conflicts,
            late_results=board.late_results,
            ignored_results=board.ignored_results,
            per_worker={w.worker_id: dict(w.counts) for w in board.workers.values()},
            elapsed_s=time.monotonic() - t0,
            complete=board.n_done == len(board.jobs),
            interrupted=interrupted,
            timed_out=timed_out,
        )


# --------------------------------------------------------------------------------------------
# Scoring worker
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class WorkerSummary:
    """What a worker run did."""

    worker_id: str
    """The worker."""
    completed: int
    """Jobs finished (ok or not)."""
    errors: int
    """Jobs whose executor raised (reported as error results)."""
    released: int
    """Grants given back unstarted."""
    revoked: int
    """Unstarted grants dropped because the coordinator withdrew them."""
    republished: int
    """Results sent again for a job granted anew after it was already done here."""
    exit_reason: str
    """Why the worker stopped."""
    elapsed_s: float
    """Wall time of the run, s."""


def _one_line(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {pathlib.Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}{where}"[:2000]


def _result_json(value: Any) -> str:
    if not isinstance(value, Mapping):
        raise TypeError(f"the executor must return a mapping (a JSON object), got {type(value).__name__}")
    return json.dumps(dict(value), sort_keys=True, separators=(",", ":"))


class ScoringWorker:
    """Takes leases from coordinators, runs ``executor`` on each job, heartbeats meanwhile, publishes the
    results (see the module doc for the protocol).

    Args:
        session: an open Zenoh session (not owned).
        executor: ``executor(job) -> dict`` (JSON-serialisable); with ``batch``, ``executor(jobs) -> [dict]``
            (see :data:`BatchExecutor`).
            It runs on worker threads, up to ``capacity`` at once (one batch at a time with ``batch``); an
            exception becomes an error result.
        worker_id: unique id of this worker (one key chunk; default: host and pid).
        capacity: jobs held and run at once.
        batch: hand the executor a list of up to ``capacity`` jobs at a time (e.g. K envs of one sim).
        batch_wait_s: with ``batch``, how long to wait for a batch to fill once its first job arrived.
        heartbeat_s: heartbeat (and idle re-request) period; keep it well below the coordinator's
            ``heartbeat_timeout_s``.
        exit_when_coordinator_gone: exit once no coordinator has been alive for ``coordinator_grace_s``.
        coordinator_grace_s: how long to wait for a coordinator to come back (or a new one to start).
        wait_coordinator_s: exit if no coordinator shows up at all within this long (None: wait forever).
        max_jobs: exit after this many jobs (None: no limit).
        drain_s: when stopping, how long to wait for running jobs before exiting anyway.
    """

    def __init__(
        self,
        session: Any,
        executor: Callable[..., Any],
        *,
        worker_id: str | None = None,
        capacity: int = 1,
        batch: bool = False,
        batch_wait_s: float = 0.2,
        heartbeat_s: float = 1.0,
        exit_when_coordinator_gone: bool = True,
        coordinator_grace_s: float = 10.0,
        wait_coordinator_s: float | None = None,
        max_jobs: int | None = None,
        drain_s: float = 300.0,
    ) -> None:
        if not callable(executor):
            raise TypeError("executor must be callable")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        _positive("heartbeat_s", heartbeat_s)
        if batch_wait_s < 0 or coordinator_grace_s < 0 or drain_s < 0:
            raise ValueError("batch_wait_s, coordinator_grace_s and drain_s must be >= 0")
        if max_jobs is not None and max_jobs < 1:
            raise ValueError(f"max_jobs must be >= 1 or None, got {max_jobs}")
        self.session = session
        self.executor = executor
        self.worker_id = _check_id("worker id", worker_id or _default_id("worker-"))
        self.capacity = int(capacity)
        self.batch = batch
        self.batch_wait_s = float(batch_wait_s)
        self.heartbeat_s = float(heartbeat_s)
        self.exit_when_coordinator_gone = exit_when_coordinator_gone
        self.coordinator_grace_s = float(coordinator_grace_s)
        self.wait_coordinator_s = wait_coordinator_s
        self.max_jobs = max_jobs
        self.drain_s = float(drain_s)
        self._inbox: queue.SimpleQueue[tuple[Any, ...]] = queue.SimpleQueue()

    def stop(self, reason: str = "told to stop") -> None:
        """Ask :meth:`run` to finish running jobs, release unstarted ones and return (thread-safe)."""
        self._inbox.put(("stop", reason))

    def run(self, timeout: float | None = None) -> WorkerSummary:
        """Serve coordinators until told to stop, no coordinator is left, ``max_jobs``, or ``timeout`` s."""
        from ddc.runtime.topics import Node

        t0 = time.monotonic()
        node = Node(self.session, logger=log)
        inbox = self._inbox
        st = _WorkerState()
        try:
            node.subscribe("score_job", lambda m: inbox.put(("job", m)) if m.worker_id == self.worker_id else None)
            node.subscribe("score_lease", lambda m: inbox.put(("lease", m)))
            node.watch_alive(COORDINATOR_ROLE, lambda _role, cid, alive: inbox.put(("coordinator", cid, alive)))
            node.declare_alive(WORKER_ROLE, self.worker_id)
            log.info(
                "scoring worker %s up (capacity %d%s)", self.worker_id, self.capacity, ", batched" if self.batch else ""
            )
            next_beat = time.monotonic()
            while True:
                now = time.monotonic()
                if timeout is not None and now - t0 >= timeout and st.stopping is None:
                    st.stopping = "timeout"
                if st.stopping is None:
                    st.stopping = self._exit_reason(st, now, t0)
                if st.stopping is not None:
                    self._release_unstarted(node, st)
                    if not st.running:
                        break
                    if st.stop_since is None:
                        st.stop_since = now
                        log.info(
                            "worker %s stopping (%s); waiting for %d running job(s)",
                            self.worker_id,
                            st.stopping,
                            len(st.running),
                        )
                    if now - st.stop_since >= self.drain_s:
                        log.warning(
                            "worker %s: %d job(s) still running after %.0f s; leaving them",
                            self.worker_id,
                            len(st.running),
                            self.drain_s,
                        )
                        break
                if now >= next_beat:
                    next_beat = now + self.heartbeat_s
                    self._heartbeat(node, st)
                    if st.stopping is None and self._free(st) > 0:
                        self._request(node, st)
                self._maybe_start_batch(st, now)
                wait = min(next_beat - now, self.batch_wait_s if st.ready else self.heartbeat_s)
                try:
                    event = inbox.get(timeout=max(0.005, wait))
                except queue.Empty:
                    continue
                self._handle(node, st, event)
            if st.held:  # anything still held is abandoned: say so in a last heartbeat
                st.held.clear()
            self._heartbeat(node, st)
            time.sleep(LINGER_S)
        finally:
            node.close()
        summary = WorkerSummary(
            worker_id=self.worker_id,
            completed=st.completed,
            errors=st.errors,
            released=st.released,
            revoked=st.revoked,
            republished=st.republished,
            exit_reason=st.stopping or "done",
            elapsed_s=time.monotonic() - t0,
        )
        log.info(
            "scoring worker %s exits (%s): %d jobs, %d errors",
            self.worker_id,
            summary.exit_reason,
            summary.completed,
            summary.errors,
        )
        return summary

    # -- decisions -------------------------------------------------------------------------------

    def _free(self, st: _WorkerState) -> int:
        return self.capacity - len(st.held)

    def _exit_reason(self, st: _WorkerState, now: float, t0: float) -> str | None:
        if self.max_jobs is not None and st.completed >= self.max_jobs:
            return "max_jobs"
        if not self.exit_when_coordinator_gone:
            return None
        if st.coordinators:
            return None
        if st.gone_since is not None and now - st.gone_since >= self.coordinator_grace_s:
            return "coordinator gone"
        if st.gone_since is None and self.wait_coordinator_s is not None and now - t0 >= self.wait_coordinator_s:
            return "no coordinator"
        return None

    # -- events ----------------------------------------------------------------------------------

    def _handle(self, node: Any, st: _WorkerState, event: tuple[Any, ...]) -> None:
        kind = event[0]
        if kind == "job":
            self._on_grant(node, st, event[1])
        elif kind == "done":
            for job, res in event[1]:
                self._on_done(node, st, job, res)
            if st.stopping is None and self._free(st) > 0:
                self._request(node, st)
        elif kind == "lease":
            msg: ScoreLease = event[1]
            if msg.kind == "stop" and msg.worker_id in ("", self.worker_id) and st.stopping is None:
                st.stopping = f"stop from {msg.coordinator_id or 'a coordinator'}"
            elif msg.kind == "revoke" and msg.worker_id == self.worker_id:
                held = st.held.get(msg.job_id)
                if held is not None and held.lease_id == msg.lease_id and msg.job_id not in st.running:
                    del st.held[msg.job_id]
                    st.ready = [j for j in st.ready if j != msg.job_id]
                    st.revoked += 1
        elif kind == "coordinator":
            _, cid, alive = event
            if alive:
                st.coordinators.add(cid)
                st.gone_since = None
                if st.stopping is None and self._free(st) > 0:
                    self._request(node, st)
            else:
                st.coordinators.discard(cid)
                if not st.coordinators:
                    st.gone_since = time.monotonic()
        elif kind == "stop" and st.stopping is None:
            st.stopping = event[1]

    def _on_grant(self, node: Any, st: _WorkerState, job: ScoreJob) -> None:
        if not job.id_ok():
            log.warning("ignoring grant of job %r: its job_id does not match its key", job.job_id)
            return
        cached = st.results.get(job.job_id)
        if cached is not None and cached.ok:  # done here already; the result must have been lost: resend
            node.publish(
                "score_result",
                dataclasses.replace(
                    cached, coordinator_id=job.coordinator_id, lease_id=job.lease_id, attempt=job.attempt
                ),
            )
            st.republished += 1
            return
        st.results.pop(job.job_id, None)  # an error result is retried, not repeated
        if job.job_id in st.held:  # granted anew while we hold it: adopt the new lease, run it once
            st.held[job.job_id] = job
            return
        if (
            st.stopping is not None
            or self._free(st) <= 0
            or (self.max_jobs is not None and st.accepted >= self.max_jobs)
        ):
            self._release(node, job, "worker full" if st.stopping is None else "worker stopping")
            st.released += 1
            return
        st.held[job.job_id] = job
        st.accepted += 1
        if self.batch:
            if not st.ready:
                st.ready_since = time.monotonic()
            st.ready.append(job.job_id)
            self._maybe_start_batch(st, time.monotonic())
        else:
            self._start(st, [job])

    def _on_done(self, node: Any, st: _WorkerState, job: ScoreJob, res: ScoreResult) -> None:
        st.running.discard(job.job_id)
        latest = st.held.pop(job.job_id, job)
        if latest.lease_id != job.lease_id:  # re-granted while running: report under the newest lease
            res = dataclasses.replace(
                res, coordinator_id=latest.coordinator_id, lease_id=latest.lease_id, attempt=latest.attempt
            )
        st.completed += 1
        if not res.ok:
            st.errors += 1
        st.results[job.job_id] = res
        while len(st.results) > 256:
            st.results.popitem(last=False)
        node.publish("score_result", res)

    def _maybe_start_batch(self, st: _WorkerState, now: float) -> None:
        if not self.batch or not st.ready or st.running or st.stopping is not None:
            return
        if len(st.ready) < self.capacity and now - st.ready_since < self.batch_wait_s:
            return
        jobs = [st.held[j] for j in st.ready if j in st.held]
        st.ready = []
        if jobs:
            self._start(st, jobs)

    def _start(self, st: _WorkerState, jobs: list[ScoreJob]) -> None:
        for job in jobs:
            st.running.add(job.job_id)
        threading.Thread(
            target=self._execute, args=(jobs,), name=f"score-exec-{jobs[0].job_id[:8]}", daemon=True
        ).start()

    def _execute(self, jobs: list[ScoreJob]) -> None:
        """Worker thread: run the executor, turn the outcome into results, hand them to the main loop."""
        t0 = time.perf_counter()
        out: list[tuple[ScoreJob, ScoreResult]] = []
        try:
            if self.batch:
                values = list(self.executor(list(jobs)))
                if len(values) != len(jobs):
                    raise ValueError(f"batch executor returned {len(values)} results for {len(jobs)} jobs")
            else:
                values = [self.executor(jobs[0])]
            elapsed = time.perf_counter() - t0
            for job, value in zip(jobs, values):
                try:
                    if isinstance(value, BaseException):  # a batch executor failing just this job
                        raise value
                    res = ScoreResult.for_job(
                        job,
                        worker_id=self.worker_id,
                        ok=True,
                        result_json=_result_json(value),
                        elapsed_s=elapsed,
                        time=time.time(),
                    )
                except Exception as exc:
                    res = ScoreResult.for_job(
                        job,
                        worker_id=self.worker_id,
                        ok=False,
                        error=_one_line(exc),
                        elapsed_s=elapsed,
                        time=time.time(),
                    )
                out.append((job, res))
        except Exception as exc:
            log.exception("executor failed on %s", ", ".join(j.job_id for j in jobs))
            elapsed = time.perf_counter() - t0
            out = [
                (
                    job,
                    ScoreResult.for_job(
                        job,
                        worker_id=self.worker_id,
                        ok=False,
                        error=_one_line(exc),
                        elapsed_s=elapsed,
                        time=time.time(),
                    ),
                )
                for job in jobs
            ]
        self._inbox.put(("done", out))

    # -- publishing ------------------------------------------------------------------------------

    def _heartbeat(self, node: Any, st: _WorkerState) -> None:
        node.publish(
            "score_heartbeat",
            ScoreHeartbeat(
                worker_id=self.worker_id,
                job_ids=tuple(st.held),
                capacity=self.capacity,
                completed=st.completed,
                time=time.time(),
            ),
        )

    def _request(self, node: Any, st: _WorkerState) -> None:
        node.publish(
            "score_lease",
            ScoreLease(
                kind="request",
                worker_id=self.worker_id,
                capacity=self.capacity,
                want=max(0, self._free(st)),
                time=time.time(),
            ),
        )

    def _release(self, node: Any, job: ScoreJob, reason: str) -> None:
        node.publish(
            "score_lease",
            ScoreLease(
                kind="release",
                worker_id=self.worker_id,
                coordinator_id=job.coordinator_id,
                job_id=job.job_id,
                lease_id=job.lease_id,
                time=time.time(),
                reason=reason,
            ),
        )

    def _release_unstarted(self, node: Any, st: _WorkerState) -> None:
        for job_id in [j for j in st.held if j not in st.running]:
            self._release(node, st.held.pop(job_id), f"worker stopping ({st.stopping})")
            st.released += 1
        st.ready = []


@dataclass
class _WorkerState:
    """A worker run's state, owned by its main loop."""

    held: dict[str, ScoreJob] = field(default_factory=dict)
    """Granted and not finished (running or waiting for a batch), by job id; the newest grant."""
    running: set[str] = field(default_factory=set)
    ready: list[str] = field(default_factory=list)
    ready_since: float = 0.0
    results: collections.OrderedDict[str, ScoreResult] = field(default_factory=collections.OrderedDict)
    """Recent results, to re-send when a job is granted again after its result was lost."""
    coordinators: set[str] = field(default_factory=set)
    gone_since: float | None = None
    stopping: str | None = None
    stop_since: float | None = None
    accepted: int = 0
    completed: int = 0
    errors: int = 0
    released: int = 0
    revoked: int = 0
    republished: int = 0


# --------------------------------------------------------------------------------------------
# Configs, run functions and command lines
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class CoordinatorCfg:
    """A distributed-scoring coordinator."""

    jobs: pathlib.Path | None = None
    """Job file: a JSON list or JSON lines of {policy_hash, clip_id, seed, config_hash, policy, protocol,
    payload} objects."""
    store: pathlib.Path = pathlib.Path("results/score")
    """Result store folder (one JSON file per result key); jobs already in it are skipped."""
    lease_s: float = 30.0
    """Seconds a lease lasts without a heartbeat listing the job."""
    heartbeat_timeout_s: float = 10.0
    """A worker silent this long is presumed dead and its jobs re-issued."""
    max_attempts: int = 2
    """Error results from the lease holder before a job is reported failed."""
    timeout_s: float | None = None
    """Give up after this many seconds (None: run until done)."""
    coordinator_id: str = ""
    """This coordinator's id (empty: host, pid and a random suffix)."""
    stop_workers: bool = False
    """Tell every worker to exit when the sweep is complete."""
    summary: pathlib.Path | None = None
    """Write the run's summary here as JSON."""
    progress: bool = True
    """Show a progress bar with ETA (on a terminal)."""

    def __post_init__(self) -> None:
        _positive("lease_s", self.lease_s)
        _positive("heartbeat_timeout_s", self.heartbeat_timeout_s)
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {self.max_attempts}")
        if self.timeout_s is not None:
            _positive("timeout_s", self.timeout_s)
        if self.coordinator_id:
            _check_id("coordinator_id", self.coordinator_id)


@dataclass(frozen=True, kw_only=True)
class WorkerCfg:
    """A distributed-scoring worker."""

    executor: str = ""
    """What a job computes, as module:function (executor(job) -> dict); required."""
    executor_kwargs: str = ""
    """JSON object; when given, executor names a factory called once with these keyword arguments, and its
    return value is the executor."""
    worker_id: str = ""
    """Unique id of this worker (empty: host and pid)."""
    capacity: int = 1
    """Jobs held and run at once."""
    batch: bool = False
    """Hand the executor a list of up to capacity jobs at a time."""
    batch_wait_s: float = 0.2
    """With batch: seconds to wait for a batch to fill."""
    heartbeat_s: float = 1.0
    """Heartbeat period, s (well below the coordinator's heartbeat_timeout_s)."""
    exit_when_coordinator_gone: bool = True
    """Exit once no coordinator has been alive for coordinator_grace_s."""
    coordinator_grace_s: float = 10.0
    """Seconds to wait for a coordinator to come back before exiting."""
    wait_coordinator_s: float | None = None
    """Exit if no coordinator appears within this many seconds (None: wait forever)."""
    max_jobs: int | None = None
    """Exit after this many jobs (None: no limit)."""
    drain_s: float = 300.0
    """When stopping, seconds to wait for running jobs."""
    timeout_s: float | None = None
    """Exit after this many seconds (None: no limit)."""

    def __post_init__(self) -> None:
        if self.capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {self.capacity}")
        _positive("heartbeat_s", self.heartbeat_s)
        if self.worker_id:
            _check_id("worker_id", self.worker_id)
        if self.executor_kwargs:
            kwargs = json.loads(self.executor_kwargs)
            if not isinstance(kwargs, dict):
                raise ValueError("executor_kwargs must be a JSON object")


def run_coordinator(
    cfg: CoordinatorCfg,
    session: Any,
    *,
    jobs: Iterable[ScoreJob] | None = None,
    progress: Callable[[ScoreProgress], Any] | None = None,
    coordinator: list[Coordinator] | None = None,
) -> ScoreSummary:
    """Run one sweep as configured; ``jobs`` overrides ``cfg.jobs``. ``coordinator``, if given, receives
    the :class:`Coordinator` before it runs (so a signal handler can stop it)."""
    if jobs is None:
        if cfg.jobs is None:
            raise ValueError("no jobs: give a job file (--jobs) or a job list")
        jobs = load_jobs(cfg.jobs)
    coord = Coordinator(
        session,
        jobs,
        ResultStore(cfg.store),
        lease_s=cfg.lease_s,
        heartbeat_timeout_s=cfg.heartbeat_timeout_s,
        max_attempts=cfg.max_attempts,
        coordinator_id=cfg.coordinator_id or None,
        progress=progress,
        stop_workers=cfg.stop_workers,
    )
    if coordinator is not None:
        coordinator.append(coord)
    summary = coord.run(timeout=cfg.timeout_s)
    if cfg.summary is not None:
        cfg.summary.parent.mkdir(parents=True, exist_ok=True)
        tmp = cfg.summary.with_name(cfg.summary.name + ".tmp")
        tmp.write_text(json.dumps(summary.to_dict(), indent=1, sort_keys=True) + "\n", encoding="utf-8")
        os.replace(tmp, cfg.summary)
    return summary


def _cfg_executor(cfg: WorkerCfg) -> Callable[..., Any]:
    if not cfg.executor:
        raise ValueError("no executor: give --executor module:function")
    kwargs = json.loads(cfg.executor_kwargs) if cfg.executor_kwargs else None
    return load_executor(cfg.executor, kwargs)


def run_worker(
    cfg: WorkerCfg,
    session: Any,
    *,
    executor: Callable[..., Any] | None = None,
    worker: list[ScoringWorker] | None = None,
) -> WorkerSummary:
    """Serve coordinators as configured, with ``executor`` (default: loaded from ``cfg.executor``); an
    executor with a ``close()`` method has it called when the worker exits. ``worker``, if given, receives
    the :class:`ScoringWorker` before it runs (so a signal handler can stop it)."""
    if executor is None:
        executor = _cfg_executor(cfg)
    w = ScoringWorker(
        session,
        executor,
        worker_id=cfg.worker_id or None,
        capacity=cfg.capacity,
        batch=cfg.batch,
        batch_wait_s=cfg.batch_wait_s,
        heartbeat_s=cfg.heartbeat_s,
        exit_when_coordinator_gone=cfg.exit_when_coordinator_gone,
        coordinator_grace_s=cfg.coordinator_grace_s,
        wait_coordinator_s=cfg.wait_coordinator_s,
        max_jobs=cfg.max_jobs,
        drain_s=cfg.drain_s,
    )
    if worker is not None:
        worker.append(w)
    try:
        return w.run(timeout=cfg.timeout_s)
    finally:
        close = getattr(executor, "close", None)
        if callable(close):  # an executor holding processes (sim, controller) releases them here
            close()


class _TqdmProgress:
    """A progress callback drawing a tqdm bar (jobs stored, with ETA)."""

    def __init__(self) -> None:
        self._bar: Any = None

    def __call__(self, p: ScoreProgress) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=p.total, initial=p.skipped, unit="job", desc="scoring", disable=None)
        self._bar.n = p.finished
        self._bar.set_postfix(workers=p.workers, leased=p.leased, reissued=p.reissued, failed=p.failed, refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _on_signals(handler: Callable[[], None]) -> None:
    """First SIGTERM/SIGINT: ``handler()`` (graceful); the second one: the default action."""
    if threading.current_thread() is not threading.main_thread():
        return

    def _handle(signum: int, _frame: Any) -> None:
        signal.signal(signum, signal.SIG_DFL)
        handler()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, _handle)


def _parse(prog: str, description: str, cfg_cls: type, argv: Sequence[str] | None) -> tuple[Any, Any]:
    """Parse ``cfg_cls``, the ``--zenoh-*`` flags and ``--log-level``; set up logging; (args, config).
    Raises ValueError for a config its dataclass refuses."""
    from ddc.cfgcli import add_config_args, config_from_args
    from ddc.runtime.session import add_zenoh_args

    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_config_args(parser, cfg_cls)
    add_zenoh_args(parser)
    parser.add_argument("--log-level", default="INFO", help="logging level (default: INFO)")
    args = parser.parse_args(None if argv is None else list(argv))
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    return args, config_from_args(cfg_cls, args)


def coordinator_main(argv: Sequence[str] | None = None) -> int:
    """``ddc score coordinator``: run one sweep over a job file; exit 0 when every job is stored, 1 when
    the sweep ended incomplete (failed jobs, timeout, interrupted), 2 on bad arguments."""
    from ddc.runtime.session import open_session, zenoh_cfg_from_args

    try:
        args, cfg = _parse("ddc score coordinator",
                           "Hand the jobs of a scoring sweep out to scoring workers over Zenoh and store their "
                           "results; jobs already in the store are skipped, so an interrupted sweep resumes.",
                           CoordinatorCfg, argv)
        if cfg.jobs is None:
            raise ValueError("--jobs is required")
        jobs = load_jobs(cfg.jobs)
    except (ValueError, OSError) as exc:
        print(f"ddc score coordinator: {exc}", file=sys.stderr)
        return 2
    bar = _TqdmProgress() if cfg.progress else None
    holder: list[Coordinator] = []
    _on_signals(lambda: holder[0].stop() if holder else None)
    try:
        with open_session(zenoh_cfg_from_args(args)) as session:
            summary = run_coordinator(cfg, session, jobs=jobs, progress=bar, coordinator=holder)
    finally:
        if bar is not None:
            bar.close()
    print(summary.format(), flush=True)
    return 0 if summary.complete else 1


def worker_main(argv: Sequence[str] | None = None) -> int:
    """``ddc score worker --executor module:function``: serve scoring coordinators until told to stop or
    none is left; exit 0, or 2 on bad arguments / an executor that cannot be loaded."""
    from ddc.runtime.session import open_session, zenoh_cfg_from_args

    try:
        args, cfg = _parse("ddc score worker",
                           "Take scoring jobs from coordinators over Zenoh, run the executor on each "
                           "(module:function, job -> JSON-able dict), publish the results.", WorkerCfg, argv)
        executor = _cfg_executor(cfg)
    except (ValueError, ImportError, AttributeError) as exc:
        print(f"ddc score worker: {exc}", file=sys.stderr)
        return 2
    holder: list[ScoringWorker] = []
    _on_signals(lambda: holder[0].stop("signal") if holder else None)
    with open_session(zenoh_cfg_from_args(args)) as session:
        summary = run_worker(cfg, session, executor=executor, worker=holder)
    print(json.dumps(dataclasses.asdict(summary), sort_keys=True), flush=True)
    return 0
