"""Job files, executors, ids and the progress / summary records of distributed scoring."""

from __future__ import annotations

import dataclasses
import importlib
import json
import logging
import math
import os
import pathlib
import re
import socket
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from ddc.schemas.score import ScoreJob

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


