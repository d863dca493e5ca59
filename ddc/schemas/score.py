"""Wire messages of distributed scoring: jobs (which are also lease grants), lease control, results and
worker heartbeats. The protocol that uses them is described in :mod:`ddc.scorer.distributed`.

A job is identified by its *result key* ``(policy_hash, clip_id, seed, config_hash)`` (docs/protocols.md §5):
``job_id`` is a stable hash of exactly those four values (:func:`job_id_for`), so every coordinator,
worker and result store on every machine names the same trial the same way, and a duplicate result is
recognisable as one. ``config_hash`` must cover everything besides policy, clip and seed that changes a
trial's outcome (the protocol included).

Payloads the scoring layer does not interpret (what the executor needs, what it returned) travel as JSON
text, never pickled.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from ddc.schemas.spec import (
    Message,
    bool_spec,
    float_spec,
    int_spec,
    register_message,
    str_seq_spec,
    str_spec,
)

__all__ = [
    "LEASE_KINDS",
    "ScoreHeartbeat",
    "ScoreJob",
    "ScoreLease",
    "ScoreResult",
    "job_id_for",
]

LEASE_KINDS = ("request", "release", "revoke", "stop")
"""``ScoreLease.kind`` values; see :class:`ScoreLease`."""

_JOB_ID_VERSION = "ddc.score.job/1"


def job_id_for(policy_hash: str, clip_id: str, seed: int, config_hash: str) -> str:
    """The stable id of the trial ``(policy_hash, clip_id, seed, config_hash)``: 32 hex digits of a SHA-256
    over a canonical JSON encoding of the four values (the same on every machine and Python version)."""
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise TypeError(f"seed must be an int, got {type(seed).__name__}")
    text = json.dumps([_JOB_ID_VERSION, policy_hash, clip_id, int(seed), config_hash], separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:32]


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class ScoreJob(Message):
    """One trial to compute. Published by a coordinator addressed to one worker, it is also that worker's
    *lease grant* on the job: job and lease travel in one message, so a worker can never hold a lease on a
    job it does not know, whatever order Zenoh delivers other traffic in.

    Build one with :meth:`create` (which computes ``job_id``); a coordinator fills the lease fields.
    """

    NAME: ClassVar[str] = "ddc.ScoreJob"
    VERSION: ClassVar[int] = 1

    job_id: str = field(metadata=str_spec())
    """:func:`job_id_for` of the key fields below."""
    policy_hash: str = field(metadata=str_spec())
    """Hash of the policy artefact (e.g. SHA-256 of the ONNX file): the policy part of the result key."""
    policy: str = field(metadata=str_spec())
    """The policy as the user named it (path, registry name, baseline name); not part of the key."""
    clip_id: str = field(metadata=str_spec())
    """Motion clip id."""
    seed: int = field(metadata=int_spec("<i8", lo=0))
    """Trial seed (noise, randomization)."""
    config_hash: str = field(metadata=str_spec())
    """Hash of everything else that changes the outcome (protocol, noise, sim and metric settings)."""
    protocol: str = field(default="", metadata=str_spec())
    """Scoring protocol name (e.g. ``clean``, ``noisy``); informational, covered by ``config_hash``."""
    payload_json: str = field(default="{}", metadata=str_spec())
    """JSON object with whatever else the executor needs (never interpreted by the scoring layer)."""
    worker_id: str = field(default="", metadata=str_spec())
    """Lease: the worker this job is granted to; empty for a job not (yet) granted."""
    coordinator_id: str = field(default="", metadata=str_spec())
    """Lease: the coordinator that granted it."""
    lease_id: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """Lease: serial number of this grant, unique per coordinator (0: not granted)."""
    lease_s: float = field(default=0.0, metadata=float_spec())
    """Lease: seconds the grant lasts; every heartbeat that lists the job renews it for as long again."""
    attempt: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """Lease: how many times this coordinator has granted the job, this grant included."""

    @classmethod
    def create(
        cls,
        *,
        policy_hash: str,
        clip_id: str,
        seed: int,
        config_hash: str,
        policy: str = "",
        protocol: str = "",
        payload: dict[str, Any] | None = None,
    ) -> ScoreJob:
        """A job with its ``job_id`` computed from the key and ``payload`` encoded as canonical JSON."""
        return cls(
            job_id=job_id_for(policy_hash, clip_id, seed, config_hash),
            policy_hash=policy_hash,
            policy=policy or policy_hash,
            clip_id=clip_id,
            seed=seed,
            config_hash=config_hash,
            protocol=protocol,
            payload_json=json.dumps(payload or {}, sort_keys=True, separators=(",", ":")),
        )

    @property
    def key(self) -> tuple[str, str, int, str]:
        """The result key ``(policy_hash, clip_id, seed, config_hash)``."""
        return (self.policy_hash, self.clip_id, self.seed, self.config_hash)

    @property
    def payload(self) -> dict[str, Any]:
        """``payload_json`` decoded (a fresh dict each call)."""
        value = json.loads(self.payload_json) if self.payload_json else {}
        if not isinstance(value, dict):
            raise ValueError(f"ScoreJob {self.job_id}: payload_json is not a JSON object")
        return value

    def id_ok(self) -> bool:
        """Whether ``job_id`` is the hash of the key fields (a receiver refuses a job or result otherwise)."""
        return self.job_id == job_id_for(*self.key)

    def unassigned(self) -> ScoreJob:
        """This job with the lease fields cleared (what a coordinator's job list holds)."""
        return dataclasses.replace(self, worker_id="", coordinator_id="", lease_id=0, lease_s=0.0, attempt=0)


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class ScoreLease(Message):
    """Lease control, both directions on one key.

    - ``request`` (worker → coordinators): "I am here, I run up to ``capacity`` jobs, ``want`` slots are
      free now". A coordinator grants at most ``capacity`` minus the leases *it* already holds for that
      worker, so repeating a request never over-grants.
    - ``release`` (worker → coordinator): the worker gives back the unstarted lease ``lease_id`` on
      ``job_id`` (it was over capacity, or is shutting down); the coordinator re-queues the job at once.
    - ``revoke`` (coordinator → worker): the lease ``lease_id`` on ``job_id`` is void (the job was done by
      someone else, or re-issued); a worker that has not started it drops it.
    - ``stop`` (coordinator → ``worker_id``, or every worker when empty): finish running jobs and exit.
    """

    NAME: ClassVar[str] = "ddc.ScoreLease"
    VERSION: ClassVar[int] = 1

    kind: Literal["request", "release", "revoke", "stop"] = field(metadata=str_spec(choices=LEASE_KINDS))
    """What this message asks; see the class docstring."""
    worker_id: str = field(metadata=str_spec())
    """The worker that asks (request, release) or is addressed (revoke, stop; empty = every worker)."""
    coordinator_id: str = field(default="", metadata=str_spec())
    """The coordinator addressed (release) or sending (revoke, stop); empty in a request (any)."""
    job_id: str = field(default="", metadata=str_spec())
    """The job concerned (release, revoke); empty otherwise."""
    lease_id: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """The grant concerned (release, revoke); 0 otherwise."""
    capacity: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """Request: how many jobs the worker runs at once."""
    want: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """Request: free slots right now."""
    time: float = field(default=0.0, metadata=float_spec())
    """Sender's wall clock (Unix seconds); informational."""
    reason: str = field(default="", metadata=str_spec())
    """Why (release, revoke, stop); for the log."""


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class ScoreResult(Message):
    """The outcome of one job, from the worker that ran it. Keyed like the job: the coordinator keeps the
    first result per key and ignores the rest."""

    NAME: ClassVar[str] = "ddc.ScoreResult"
    VERSION: ClassVar[int] = 1

    job_id: str = field(metadata=str_spec())
    """:func:`job_id_for` of the key fields below."""
    policy_hash: str = field(metadata=str_spec())
    """Result key: policy hash."""
    policy: str = field(default="", metadata=str_spec())
    """The policy as named in the job."""
    clip_id: str = field(metadata=str_spec())
    """Result key: clip id."""
    seed: int = field(metadata=int_spec("<i8", lo=0))
    """Result key: seed."""
    config_hash: str = field(metadata=str_spec())
    """Result key: config hash."""
    protocol: str = field(default="", metadata=str_spec())
    """Protocol name from the job."""
    worker_id: str = field(metadata=str_spec())
    """Who ran it."""
    coordinator_id: str = field(default="", metadata=str_spec())
    """The coordinator whose grant the worker ran."""
    lease_id: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """The grant the worker ran."""
    attempt: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """``ScoreJob.attempt`` of that grant."""
    ok: bool = field(metadata=bool_spec())
    """The executor returned a result (True) or raised (False)."""
    error: str = field(default="", metadata=str_spec())
    """When not ok: the exception, one line."""
    result_json: str = field(default="{}", metadata=str_spec())
    """When ok: the executor's result as a JSON object."""
    elapsed_s: float = field(default=0.0, metadata=float_spec())
    """Executor wall time, s."""
    time: float = field(default=0.0, metadata=float_spec())
    """Worker's wall clock when the job finished (Unix seconds)."""

    @classmethod
    def for_job(cls, job: ScoreJob, *, worker_id: str, ok: bool, **fields: Any) -> ScoreResult:
        """A result for ``job`` (key, policy, protocol and lease copied from it)."""
        return cls(
            job_id=job.job_id,
            policy_hash=job.policy_hash,
            policy=job.policy,
            clip_id=job.clip_id,
            seed=job.seed,
            config_hash=job.config_hash,
            protocol=job.protocol,
            worker_id=worker_id,
            coordinator_id=job.coordinator_id,
            lease_id=job.lease_id,
            attempt=job.attempt,
            ok=ok,
            **fields,
        )

    @property
    def key(self) -> tuple[str, str, int, str]:
        """The result key ``(policy_hash, clip_id, seed, config_hash)``."""
        return (self.policy_hash, self.clip_id, self.seed, self.config_hash)

    def id_ok(self) -> bool:
        """Whether ``job_id`` is the hash of the key fields."""
        return self.job_id == job_id_for(*self.key)

    @property
    def result(self) -> dict[str, Any]:
        """``result_json`` decoded (a fresh dict each call)."""
        value = json.loads(self.result_json) if self.result_json else {}
        if not isinstance(value, dict):
            raise ValueError(f"ScoreResult {self.job_id}: result_json is not a JSON object")
        return value


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class ScoreHeartbeat(Message):
    """A worker's keep-alive, every heartbeat period while it runs: it renews the leases of the jobs it
    lists, and tells coordinators its capacity (so free slots are known even if a request was lost)."""

    NAME: ClassVar[str] = "ddc.ScoreHeartbeat"
    VERSION: ClassVar[int] = 1

    worker_id: str = field(metadata=str_spec())
    """The worker."""
    job_ids: tuple[str, ...] = field(metadata=str_seq_spec("N"))
    """Jobs the worker holds right now (running or about to run)."""
    capacity: int = field(default=1, metadata=int_spec("<i8", lo=0))
    """How many jobs the worker runs at once."""
    completed: int = field(default=0, metadata=int_spec("<i8", lo=0))
    """Jobs finished since the worker started (ok or not)."""
    time: float = field(default=0.0, metadata=float_spec())
    """Worker's wall clock (Unix seconds)."""
