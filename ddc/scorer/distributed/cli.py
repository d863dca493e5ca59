"""``ddc score coordinator`` and ``ddc score worker``: the thin command lines of distributed scoring."""

from __future__ import annotations

import dataclasses
import json
import logging
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from ddc import verbs
from ddc.scorer.distributed.coordinator import Coordinator, CoordinatorCfg, run_coordinator
from ddc.scorer.distributed.jobs import ScoreProgress, load_jobs
from ddc.scorer.distributed.worker import ScoringWorker, WorkerCfg, _cfg_executor, run_worker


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


COORDINATOR_PROG = "ddc score coordinator"
COORDINATOR_DESCRIPTION = ("Hand the jobs of a scoring sweep out to scoring workers over Zenoh and store their "
                           "results; jobs already in the store are skipped, so an interrupted sweep resumes.")
WORKER_PROG = "ddc score worker"
WORKER_DESCRIPTION = ("Take scoring jobs from coordinators over Zenoh, run the executor on each (module:function, "
                      "job -> JSON-able dict), publish the results.")


def parse_coordinator(argv: Sequence[str]) -> Any:
    """``ddc score coordinator``'s command line (`runtime.role.RoleArgs` of `CoordinatorCfg`)."""
    from ddc.runtime.role import parse_role

    args = parse_role(CoordinatorCfg, list(argv), prog=COORDINATOR_PROG, description=COORDINATOR_DESCRIPTION)
    if args.cfg.jobs is None:
        raise verbs.UsageError("--jobs is required", prog=COORDINATOR_PROG)
    return args


def parse_worker(argv: Sequence[str]) -> Any:
    """``ddc score worker``'s command line (`runtime.role.RoleArgs` of `WorkerCfg`)."""
    from ddc.runtime.role import parse_role

    return parse_role(WorkerCfg, list(argv), prog=WORKER_PROG, description=WORKER_DESCRIPTION)


def _logging(level: str) -> None:
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s %(message)s")


def coordinator_main(argv: Sequence[str] | None = None) -> int:
    """``ddc score coordinator``: run one sweep over a job file; exit 0 when every job is stored, 1 when
    the sweep ended incomplete (failed jobs, timeout, interrupted), 2 on bad arguments."""
    return verbs.guard(COORDINATOR_PROG, lambda: _coordinator(sys.argv[1:] if argv is None else argv))


def _coordinator(argv: Sequence[str]) -> int:
    from ddc.runtime.session import open_session

    args = parse_coordinator(argv)
    cfg = args.cfg
    _logging(args.log_level)
    try:
        jobs = load_jobs(cfg.jobs)
    except (ValueError, OSError) as exc:
        raise verbs.UsageError(str(exc), prog=COORDINATOR_PROG) from None
    bar = _TqdmProgress() if cfg.progress else None
    holder: list[Coordinator] = []
    _on_signals(lambda: holder[0].stop() if holder else None)
    try:
        with open_session(args.zenoh) as session:
            summary = run_coordinator(cfg, session, jobs=jobs, progress=bar, coordinator=holder)
    finally:
        if bar is not None:
            bar.close()
    print(summary.format(), flush=True)
    return 0 if summary.complete else 1


def worker_main(argv: Sequence[str] | None = None) -> int:
    """``ddc score worker --executor module:function``: serve scoring coordinators until told to stop or
    none is left; exit 0, or 2 on bad arguments / an executor that cannot be loaded."""
    return verbs.guard(WORKER_PROG, lambda: _worker(sys.argv[1:] if argv is None else argv))


def _worker(argv: Sequence[str]) -> int:
    from ddc.runtime.session import open_session

    args = parse_worker(argv)
    cfg = args.cfg
    _logging(args.log_level)
    try:
        executor = _cfg_executor(cfg)
    except (ValueError, ImportError, AttributeError) as exc:
        raise verbs.UsageError(str(exc), prog=WORKER_PROG) from None
    holder: list[ScoringWorker] = []
    _on_signals(lambda: holder[0].stop("signal") if holder else None)
    with open_session(args.zenoh) as session:
        summary = run_worker(cfg, session, executor=executor, worker=holder)
    print(json.dumps(dataclasses.asdict(summary), sort_keys=True), flush=True)
    return 0
