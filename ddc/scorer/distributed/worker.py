"""A distributed-scoring worker: takes leases from coordinators, runs the executor, publishes results."""

from __future__ import annotations

import collections
import dataclasses
import json
import logging
import pathlib
import queue
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Annotated, Any

from ddc import verbs
from ddc.schemas.score import ScoreHeartbeat, ScoreJob, ScoreLease, ScoreResult
from ddc.scorer.distributed.jobs import (
    COORDINATOR_ROLE,
    LINGER_S,
    WORKER_ROLE,
    _check_id,
    _default_id,
    _positive,
    load_executor,
)

log = logging.getLogger(__name__)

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
        """Worker thread: run the executor, turn the outcome into results, hand them to the main loop.

        A batch executor with ``streams_results = True`` is called as ``executor(jobs, on_result=f)`` and may
        call ``f(i, value)`` as soon as job ``i`` is done: that result is published at once (the sweep's
        progress advances per finished trial, not per batch) and not again when the batch returns."""
        t0 = time.perf_counter()
        sent: set[int] = set()
        lock = threading.Lock()

        def result(job: ScoreJob, value: Any) -> ScoreResult:
            elapsed = time.perf_counter() - t0
            try:
                if isinstance(value, BaseException):  # a batch executor failing just this job
                    raise value
                return ScoreResult.for_job(job, worker_id=self.worker_id, ok=True, result_json=_result_json(value),
                                           elapsed_s=elapsed, time=time.time())
            except Exception as exc:
                return ScoreResult.for_job(job, worker_id=self.worker_id, ok=False, error=_one_line(exc),
                                           elapsed_s=elapsed, time=time.time())

        def on_result(i: int, value: Any) -> None:
            with lock:
                if not 0 <= i < len(jobs) or i in sent:
                    return
                sent.add(i)
            self._inbox.put(("done", [(jobs[i], result(jobs[i], value))]))

        out: list[tuple[ScoreJob, ScoreResult]] = []
        try:
            if self.batch:
                if getattr(self.executor, "streams_results", False):
                    values = list(self.executor(list(jobs), on_result=on_result))
                else:
                    values = list(self.executor(list(jobs)))
                if len(values) != len(jobs):
                    raise ValueError(f"batch executor returned {len(values)} results for {len(jobs)} jobs")
            else:
                values = [self.executor(jobs[0])]
            with lock:
                out = [(job, result(job, value)) for i, (job, value) in enumerate(zip(jobs, values)) if i not in sent]
                sent.update(range(len(jobs)))
        except Exception as exc:
            log.exception("executor failed on %s", ", ".join(j.job_id for j in jobs))
            with lock:
                out = [(job, result(job, exc)) for i, job in enumerate(jobs) if i not in sent]
                sent.update(range(len(jobs)))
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



@dataclass(frozen=True, kw_only=True)
class WorkerCfg:
    """A distributed-scoring worker."""

    executor: Annotated[str, verbs.DOC_DEFAULT] = ""
    """What a job computes, as module:function (executor(job) -> dict); required."""
    executor_kwargs: Annotated[str, verbs.DOC_DEFAULT] = ""
    """JSON object; when given, executor names a factory called once with these keyword arguments, and its
    return value is the executor."""
    worker_id: Annotated[str, verbs.DOC_DEFAULT] = ""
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
    wait_coordinator_s: Annotated[float | None, verbs.OPT_FLOAT] = None
    """Exit if no coordinator appears within this many seconds (default: wait forever)."""
    max_jobs: Annotated[int | None, verbs.OPT_INT] = None
    """Exit after this many jobs (default: no limit)."""
    drain_s: float = 300.0
    """When stopping, seconds to wait for running jobs."""
    timeout_s: Annotated[float | None, verbs.OPT_FLOAT] = None
    """Exit after this many seconds (default: no limit)."""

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



