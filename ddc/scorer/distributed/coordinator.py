"""The distributed-scoring coordinator: hands out leases over Zenoh, stores results (`run_coordinator`)."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import pathlib
import queue
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Annotated, Any

from ddc import verbs
from ddc.schemas.score import ScoreJob, ScoreLease, ScoreResult
from ddc.scorer.distributed.board import JobBoard, Revoke
from ddc.scorer.distributed.jobs import (
    COORDINATOR_ROLE,
    LINGER_S,
    WORKER_ROLE,
    ScoreProgress,
    ScoreSummary,
    _check_id,
    _default_id,
    _positive,
    _unique_jobs,
    load_jobs,
)
from ddc.scorer.store import ResultKey, ResultStore

log = logging.getLogger(__name__)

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



@dataclass(frozen=True, kw_only=True)
class CoordinatorCfg:
    """A distributed-scoring coordinator."""

    jobs: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """Job file: a JSON list or JSON lines of {policy_hash, clip_id, seed, config_hash, policy, protocol,
    payload} objects."""
    store: pathlib.Path = pathlib.Path("runs/score/store")
    """Result store folder (one JSON file per result key); jobs already in it are skipped."""
    lease_s: float = 30.0
    """Seconds a lease lasts without a heartbeat listing the job."""
    heartbeat_timeout_s: float = 10.0
    """A worker silent this long is presumed dead and its jobs re-issued."""
    max_attempts: int = 2
    """Error results from the lease holder before a job is reported failed."""
    timeout_s: Annotated[float | None, verbs.OPT_FLOAT] = None
    """Give up after this many seconds (default: run until done)."""
    coordinator_id: Annotated[str, verbs.DOC_DEFAULT] = ""
    """This coordinator's id (empty: host, pid and a random suffix)."""
    stop_workers: bool = False
    """Tell every worker to exit when the sweep is complete."""
    summary: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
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



