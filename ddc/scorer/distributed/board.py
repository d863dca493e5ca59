"""The pure core of the coordinator: lease bookkeeping (`JobBoard`, an injected clock, no Zenoh)."""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from ddc.schemas.score import ScoreHeartbeat, ScoreJob, ScoreResult
from ddc.scorer.distributed.jobs import NOT_HELD_MISSES, ReissueReason, ScoreProgress, _positive, _unique_jobs
from ddc.scorer.store import PutOutcome

log = logging.getLogger(__name__)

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


