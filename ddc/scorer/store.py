"""A result store that many processes (on one file system) may write at once: one JSON file per result key.

A result is keyed ``(policy_hash, clip_id, seed, config_hash)`` (docs/protocols.md §5) and lives in
``root/<job_id>.json``, ``job_id`` being :func:`ddc.schemas.score.job_id_for` of the key (the same name on
every machine). Each file holds::

    {"format": "ddc.score.result", "version": 1, "job_id": ..., "key": {...},
     "record": {...},   # the result proper: what duplicates are compared on
     "meta": {...}}     # provenance (worker, timings, policy path): never compared

Writes are atomic and first-wins: the file is written under a temporary name in ``root`` (so the rename
never crosses file systems), fsynced, then published under its final name with ``os.link`` — which, unlike
``os.replace``, refuses to overwrite, so when two writers race for one key exactly one wins and the other
learns it lost. A crash at any point leaves either no file or the complete file under the final name; a
leftover temporary (``.<job_id>.*.tmp``) is never read as a result. Where the file system has no hard
links, publication falls back to ``os.replace`` after an existence check (still atomic, but two writers of
one key in the same instant may then both "win"; with deterministic results their files are equal).

A duplicate with the same record is harmless; one whose record differs is not stored — the first is kept,
the conflict is counted and logged, and the losing version is kept for inspection under
``root/conflicts/``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import pathlib
import threading
import time
import uuid
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from ddc.schemas.score import job_id_for

__all__ = ["FORMAT", "FORMAT_VERSION", "PutOutcome", "ResultKey", "ResultStore", "StoredResult"]

log = logging.getLogger(__name__)

FORMAT = "ddc.score.result"
"""The ``format`` tag of a result file."""
FORMAT_VERSION = 1
"""The version of the result-file layout; files of other versions are refused."""

PutOutcome = Literal["stored", "duplicate", "conflict"]
"""What :meth:`ResultStore.put` did: wrote the result, found the same one already there, or found a
different one already there (and kept it)."""

_NO_LINK_ERRNOS = {errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EXDEV, errno.EMLINK, errno.ENOSYS}


@dataclass(frozen=True, order=True)
class ResultKey:
    """The key of one trial's result."""

    policy_hash: str
    clip_id: str
    seed: int
    config_hash: str

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise TypeError(f"ResultKey.seed must be an int, got {type(self.seed).__name__}")
        for name in ("policy_hash", "clip_id", "config_hash"):
            if not isinstance(getattr(self, name), str):
                raise TypeError(f"ResultKey.{name} must be a str")

    @property
    def job_id(self) -> str:
        """The stable hash of the key (:func:`ddc.schemas.score.job_id_for`); also the file name."""
        return job_id_for(self.policy_hash, self.clip_id, self.seed, self.config_hash)

    def to_dict(self) -> dict[str, Any]:
        """The key as a JSON object."""
        return {
            "policy_hash": self.policy_hash,
            "clip_id": self.clip_id,
            "seed": self.seed,
            "config_hash": self.config_hash,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ResultKey:
        """Inverse of :meth:`to_dict`."""
        return cls(str(d["policy_hash"]), str(d["clip_id"]), int(d["seed"]), str(d["config_hash"]))

    @classmethod
    def of(cls, obj: Any) -> ResultKey:
        """The key of anything with ``policy_hash``, ``clip_id``, ``seed`` and ``config_hash`` attributes
        (a ``ScoreJob``, a ``ScoreResult``), or of a 4-tuple."""
        if isinstance(obj, ResultKey):
            return obj
        if isinstance(obj, tuple):
            return cls(*obj)
        return cls(obj.policy_hash, obj.clip_id, obj.seed, obj.config_hash)


@dataclass(frozen=True)
class StoredResult:
    """One result file, parsed."""

    key: ResultKey
    record: dict[str, Any]
    """The result proper."""
    meta: dict[str, Any] = field(default_factory=dict)
    """Provenance; not compared between duplicates."""


def _canonical(value: Any) -> str:
    """Canonical JSON text of a JSON-able value (sorted keys; NaN/Inf spelled as Python's json does)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def _fsync_dir(path: pathlib.Path) -> None:
    """Make a rename/link in ``path`` durable (best effort: some platforms cannot open directories)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(fd)
    finally:
        os.close(fd)


class ResultStore:
    """Results on disk under ``root``, one JSON file per :class:`ResultKey` (see the module docstring).

    Safe to use from several threads and several processes at once. The counters (:attr:`stats`) count
    what *this instance* did.
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = pathlib.Path(root)
        self._lock = threading.Lock()
        self._stats = {"stored": 0, "duplicates": 0, "conflicts": 0}
        self._made = False

    # -- paths -----------------------------------------------------------------------------------

    def path(self, key: ResultKey | tuple[str, str, int, str]) -> pathlib.Path:
        """The file of ``key`` (whether or not it exists)."""
        return self.root / f"{ResultKey.of(key).job_id}.json"

    def _ensure_root(self) -> None:
        if not self._made:
            self.root.mkdir(parents=True, exist_ok=True)
            self._made = True

    # -- reading ---------------------------------------------------------------------------------

    def has(self, key: ResultKey | tuple[str, str, int, str]) -> bool:
        """Whether a result for ``key`` is stored."""
        return self.path(key).is_file()

    __contains__ = has

    def get(self, key: ResultKey | tuple[str, str, int, str]) -> dict[str, Any] | None:
        """The stored record of ``key``, or None."""
        entry = self.get_entry(key)
        return None if entry is None else entry.record

    def get_entry(self, key: ResultKey | tuple[str, str, int, str]) -> StoredResult | None:
        """The stored record and provenance of ``key``, or None."""
        k = ResultKey.of(key)
        try:
            entry = self._read(self.path(k))
        except FileNotFoundError:
            return None
        if entry.key != k:  # a 128-bit hash collision or a hand-edited file: never return someone else's
            raise ValueError(f"{self.path(k)} holds the result of {entry.key}, not of {k}")
        return entry

    def _read(self, path: pathlib.Path) -> StoredResult:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ValueError(f"{path} is not a {FORMAT} file")
        if doc.get("version") != FORMAT_VERSION:
            raise ValueError(f"{path}: result file version {doc.get('version')!r}, expected {FORMAT_VERSION}")
        return StoredResult(ResultKey.from_dict(doc["key"]), dict(doc["record"]), dict(doc.get("meta") or {}))

    def _files(self) -> list[pathlib.Path]:
        if not self.root.is_dir():
            return []
        # the final names only: temporaries start with '.', conflicts live in a subfolder
        return sorted(p for p in self.root.glob("*.json") if not p.name.startswith(".") and p.is_file())

    def keys(self) -> list[ResultKey]:
        """Every stored key (sorted)."""
        return sorted(e.key for e in self.entries())

    def entries(self) -> Iterator[StoredResult]:
        """Every stored result with its provenance, in file-name order."""
        for path in self._files():
            try:
                yield self._read(path)
            except FileNotFoundError:  # removed meanwhile by someone cleaning up
                continue

    def records(self) -> Iterator[tuple[ResultKey, dict[str, Any]]]:
        """Every stored ``(key, record)``, in file-name order."""
        for entry in self.entries():
            yield entry.key, entry.record

    def __len__(self) -> int:
        return len(self._files())

    # -- writing ---------------------------------------------------------------------------------

    @property
    def stats(self) -> dict[str, int]:
        """What this instance's :meth:`put` calls did: ``stored``, ``duplicates``, ``conflicts``."""
        with self._lock:
            return dict(self._stats)

    def _count(self, outcome: PutOutcome) -> PutOutcome:
        name = {"stored": "stored", "duplicate": "duplicates", "conflict": "conflicts"}[outcome]
        with self._lock:
            self._stats[name] += 1
        return outcome

    def put(
        self,
        key: ResultKey | tuple[str, str, int, str],
        record: Mapping[str, Any],
        *,
        meta: Mapping[str, Any] | None = None,
    ) -> PutOutcome:
        """Store ``record`` (a JSON-able mapping) under ``key`` unless a result is already there.

        Returns:
            ``"stored"`` if this call wrote it; ``"duplicate"`` if the same record was already stored
            (harmless); ``"conflict"`` if a *different* record was already stored — the first is kept,
            the conflict logged and the losing version saved under ``root/conflicts/``.

        Raises:
            TypeError / ValueError: ``record`` or ``meta`` is not JSON-serialisable.
        """
        k = ResultKey.of(key)
        doc = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "job_id": k.job_id,
            "key": k.to_dict(),
            "record": dict(record),
            "meta": dict(meta or {}),
        }
        text = json.dumps(doc, sort_keys=True, indent=1, ensure_ascii=False) + "\n"
        # compare records as they will read back (tuples become lists, etc.)
        canonical = _canonical(json.loads(text)["record"])
        final = self.path(k)
        if final.exists():
            return self._count(self._judge(k, final, canonical, text))
        self._ensure_root()
        tmp = self.root / f".{k.job_id}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
        self._write_tmp(tmp, text)
        try:
            try:
                os.link(tmp, final)
            except FileExistsError:
                return self._count(self._judge(k, final, canonical, text))
            except OSError as exc:
                if exc.errno not in _NO_LINK_ERRNOS:
                    raise
                if final.exists():
                    return self._count(self._judge(k, final, canonical, text))
                os.replace(tmp, final)
            _fsync_dir(self.root)
            return self._count("stored")
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)

    @staticmethod
    def _write_tmp(tmp: pathlib.Path, text: str) -> None:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise

    def _judge(self, key: ResultKey, final: pathlib.Path, canonical: str, text: str) -> PutOutcome:
        existing = self._read(final)
        if existing.key != key:
            raise ValueError(f"{final} holds the result of {existing.key}, not of {key}")
        if _canonical(existing.record) == canonical:
            return "duplicate"
        log.warning(
            "result store %s: a different result for %s (%s) arrived after the first; keeping the first",
            self.root,
            key,
            key.job_id,
        )
        conflicts = self.root / "conflicts"
        conflicts.mkdir(exist_ok=True)
        with contextlib.suppress(FileExistsError):
            name = f"{key.job_id}-{uuid.uuid4().hex[:8]}.json"
            tmp = conflicts / f".{name}.tmp"
            self._write_tmp(tmp, text)
            os.replace(tmp, conflicts / name)
        return "conflict"

    def remove_stale_temporaries(self, older_than_s: float = 3600.0) -> int:
        """Delete temporaries left by crashed writers that are older than ``older_than_s``; returns how
        many. (They are never read as results either way; this only reclaims the space.)"""
        if not self.root.is_dir():
            return 0
        cutoff = time.time() - older_than_s
        removed = 0
        for p in self.root.glob(".*.tmp"):
            with contextlib.suppress(FileNotFoundError):
                if p.stat().st_mtime < cutoff:
                    p.unlink()
                    removed += 1
        return removed
