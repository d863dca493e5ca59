"""One scored trial with its provenance (`TrialRecord`), the CSV columns and strict-JSON floats."""

from __future__ import annotations

import json
import math
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ddc.motions.classes import class_name
from ddc.scorer.metrics import DERIVED_KEYS, Tier, TrialMetrics

if TYPE_CHECKING:
    pass


Protocol = Literal["clean", "noisy"]
"""Evaluation protocol: clean (K = 1, deterministic) or noisy (K = 10 seeds, observation noise)."""

RESULTS_SCHEMA = "ddc.scorer.results"
"""Schema name written into ``results.json``."""
RESULTS_VERSION = 3
"""Schema version of ``results.json``. 3: the aggregate's ``ttf_window_s`` (1 and 2 called it ``ttf_s``) and
each trial's ``clip_sha256`` (the clip file's hash; 1 and 2 may lack it). `load_results` migrates 1 and 2
and rejects any other."""

BIN_LABELS: tuple[str, str, str] = ("low", "mid", "high")
"""Names of bins 0 / 1 / 2 on both axes (pelvis: low = deep squat; swing foot: low = barely lifted)."""

_GRID_ROWS = (2, 1, 0)
"""Pelvis bins top to bottom (the paper's per-class table: high, mid, low)."""
_GRID_COLS = (0, 1, 2)
"""Swing-foot bins left to right (low, mid, high)."""

_PROTOCOLS = ("clean", "noisy")

# Metric fields that the record holds as its ids (read through the record's properties).
_ID_METRIC_FIELDS = ("policy", "clip_id", "seed", "support_side")

_RECORD_ID_KEYS = (
    "policy",
    "policy_hash",
    "clip_id",
    "class",
    "pelvis_bin",
    "foot_bin",
    "support_side",
    "seed",
    "protocol",
    "split",
    "config_hash",
    "clip_sha256",
    "code_version",
)
_METRIC_VALUE_KEYS = tuple(f.name for f in fields(TrialMetrics) if f.name not in _ID_METRIC_FIELDS)
_METRIC_COLUMNS = tuple(k for k in TrialMetrics.__dataclass_fields__ if k not in _ID_METRIC_FIELDS)
_at = _METRIC_COLUMNS.index("fall_time_s") + 1
_METRIC_COLUMNS = (*_METRIC_COLUMNS[:_at], *DERIVED_KEYS, *_METRIC_COLUMNS[_at:])

CSV_COLUMNS: tuple[str, ...] = _RECORD_ID_KEYS + _METRIC_COLUMNS
"""Columns of ``results.csv`` (and keys of `TrialRecord.to_dict`), in order: ids, then metrics (with the
derived ``ttf_window_s`` / ``ttf_episode_s``, whose means are the aggregate's of the same names)."""



def unique_policy_names(policies: Sequence[tuple[str, str, str]]) -> list[str]:
    """Report names for ``(name, policy hash, path or argument)`` triples that never collide.

    A name shared by policies with different hashes (``runA/policy.onnx``, ``runB/policy.onnx``) gets
    its parent folder (``runA/policy``); where that still collides, the hash's first 8 characters are
    appended (``policy@3f2a9c1e``). Triples with the same hash keep one name. Order is kept.
    """
    def short(h: str) -> str:
        return h.rpartition(":")[2][:8]

    hashes_of: dict[str, set[str]] = {}
    for name, h, _ in policies:
        hashes_of.setdefault(name, set()).add(h)
    names = []
    for name, h, where in policies:
        if len(hashes_of[name]) > 1:
            parent = Path(where).parent.name if Path(where).is_absolute() or "/" in where else ""
            name = f"{parent}/{name}" if parent else f"{name}@{short(h)}"
        names.append(name)
    by_name: dict[str, set[str]] = {}
    for name, (_, h, _) in zip(names, policies):
        by_name.setdefault(name, set()).add(h)
    return [f"{n}@{short(h)}" if len(by_name[n]) > 1 else n for n, (_, h, _) in zip(names, policies)]


# --------------------------------------------------------------------------------------------------
# JSON encoding of floats (strict JSON has no NaN / inf)
# --------------------------------------------------------------------------------------------------

_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _encode_float(value: float) -> float | str:
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "Infinity" if value > 0 else "-Infinity"
    return value


def _decode_float(value: Any, where: str) -> float:
    if isinstance(value, str):
        if value not in _NONFINITE:
            raise ValueError(f"{where}: expected a number or one of {sorted(_NONFINITE)}, got {value!r}")
        return _NONFINITE[value]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: expected a number, got {value!r}")
    return float(value)


def json_safe(obj: Any) -> Any:
    """A copy of ``obj`` that strict JSON can hold: non-finite floats as strings, numpy scalars as
    Python ones, tuples as lists."""
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    if isinstance(obj, float):
        return _encode_float(obj)
    return obj


# --------------------------------------------------------------------------------------------------
# One scored trial with its provenance
# --------------------------------------------------------------------------------------------------

_METRIC_HINTS = typing.get_type_hints(TrialMetrics)


def _decode_metric(name: str, value: Any) -> Any:
    """One `TrialMetrics` field from its JSON value, by the field's declared type."""
    hint = _METRIC_HINTS[name]
    where = f"TrialMetrics.{name}"
    if hint is Tier:
        return Tier(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true/false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {value!r}")
        return value
    if hint is float:
        return _decode_float(value, where)
    if hint == float | None:
        return None if value is None else _decode_float(value, where)
    raise TypeError(f"{where}: no JSON decoding for type {hint}")  # a new field type: extend here


@dataclass(frozen=True, kw_only=True)
class TrialRecord:
    """One scored trial and where it came from: the row unit of results.json / results.csv.

    The policy name, clip id, seed and support side live once, in ``metrics`` (`score_trial` fills
    them from the `Trial`); the record exposes them as properties so they can never disagree.
    """

    metrics: TrialMetrics
    """Every metric of the trial (`ddc.scorer.metrics.score_trial`)."""
    policy_hash: str
    """Hash of the policy artifact (checkpoint / ONNX file) that produced the trial."""
    pelvis_bin: int
    """Clip class, pelvis-height bin: 0 low (deep squat), 1 mid, 2 high (`ddc.motions.classes`)."""
    foot_bin: int
    """Clip class, swing-foot-height bin: 0 low, 1 mid, 2 high."""
    protocol: Protocol
    """'clean' (K = 1, deterministic) or 'noisy' (K = 10 seeds, observation noise)."""
    split: str
    """Motion split the clip belongs to, e.g. 'val' or 'test'."""
    config_hash: str
    """Hash of the scoring configuration that produced the trial."""
    code_version: str
    """Version of the code that produced the trial (package version + git revision)."""
    clip_sha256: str = ""
    """SHA-256 of the clip file the trial played (with ``config_hash`` part of its result key: results on
    another motion set, or on a changed clip file, never stand in for these)."""

    def __post_init__(self) -> None:
        if not isinstance(self.metrics, TrialMetrics):
            raise TypeError(
                f"TrialRecord.metrics: expected a TrialMetrics, got {type(self.metrics).__name__} "
                "(build one from a dict with TrialRecord.from_dict)"
            )
        for name in ("pelvis_bin", "foot_bin"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value <= 2:
                raise ValueError(f"TrialRecord.{name}: expected a bin 0, 1 or 2, got {value!r}")
        if self.protocol not in _PROTOCOLS:
            raise ValueError(f"TrialRecord.protocol: expected 'clean' or 'noisy', got {self.protocol!r}")
        for name in ("policy_hash", "split", "config_hash", "code_version", "clip_sha256"):
            if not isinstance(getattr(self, name), str):
                raise TypeError(f"TrialRecord.{name}: expected a string, got {getattr(self, name)!r}")
        if not self.split:
            raise ValueError("TrialRecord.split: must not be empty")
        if not self.metrics.policy:
            raise ValueError("TrialRecord.metrics.policy: the trial carries no policy name")

    # ---------------------------------------------------------------------------------------- ids

    @property
    def policy(self) -> str:
        """Policy name."""
        return self.metrics.policy

    @property
    def clip_id(self) -> str:
        """Motion clip id."""
        return self.metrics.clip_id

    @property
    def seed(self) -> int:
        """Episode seed."""
        return self.metrics.seed

    @property
    def support_side(self) -> str:
        """Stance leg, 'left' or 'right'."""
        return self.metrics.support_side

    @property
    def class_name(self) -> str:
        """Clip class ``P{pelvis_bin}F{foot_bin}`` (`ddc.motions.classes.class_name`)."""
        return class_name(int(self.pelvis_bin), int(self.foot_bin))

    # ------------------------------------------------------------------------------------ codec

    def to_dict(self) -> dict[str, Any]:
        """Flat dict, keys `CSV_COLUMNS` in order: the ids, then every metric (tier as its string;
        floats as floats, NaN / inf included — see `to_json` for strict JSON)."""
        m = self.metrics.to_dict()
        ids: dict[str, Any] = {
            "policy": self.policy,
            "policy_hash": self.policy_hash,
            "clip_id": self.clip_id,
            "class": self.class_name,
            "pelvis_bin": int(self.pelvis_bin),
            "foot_bin": int(self.foot_bin),
            "support_side": self.support_side,
            "seed": self.seed,
            "protocol": self.protocol,
            "split": self.split,
            "config_hash": self.config_hash,
            "clip_sha256": self.clip_sha256,
            "code_version": self.code_version,
        }
        return {**ids, **{k: m[k] for k in _METRIC_COLUMNS}}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrialRecord:
        """Inverse of `to_dict` (also accepts the strict-JSON form of `to_json`).

        Raises:
            ValueError: a missing or unknown key, a value of the wrong type, or a ``class`` that does not
                match the bins.
        """
        missing = [k for k in CSV_COLUMNS if k not in data and k not in DERIVED_KEYS]  # derived: recomputed
        unknown = [k for k in data if k not in CSV_COLUMNS]
        if missing or unknown:
            raise ValueError(f"TrialRecord.from_dict: missing keys {missing}, unknown keys {unknown}")
        metric_values = {k: _decode_metric(k, data[k]) for k in (*_ID_METRIC_FIELDS, *_METRIC_VALUE_KEYS)}
        for name in ("pelvis_bin", "foot_bin"):
            if isinstance(data[name], bool) or not isinstance(data[name], int):
                raise ValueError(f"TrialRecord.{name}: expected an integer bin, got {data[name]!r}")
        record = cls(
            metrics=TrialMetrics(**metric_values),
            policy_hash=data["policy_hash"],
            pelvis_bin=data["pelvis_bin"],
            foot_bin=data["foot_bin"],
            protocol=data["protocol"],
            split=data["split"],
            config_hash=data["config_hash"],
            code_version=data["code_version"],
            clip_sha256=data["clip_sha256"],
        )
        if data["class"] != record.class_name:
            raise ValueError(
                f"TrialRecord.from_dict: class {data['class']!r} does not match bins "
                f"(pelvis {record.pelvis_bin}, foot {record.foot_bin}) = {record.class_name}"
            )
        return record

    def to_json(self) -> str:
        """The record as one strict-JSON object (NaN / ±inf as the strings "NaN" / "Infinity" /
        "-Infinity")."""
        return json.dumps(json_safe(self.to_dict()), allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> TrialRecord:
        """Inverse of `to_json`; exact (floats survive ``repr``)."""
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError(f"TrialRecord.from_json: expected a JSON object, got {type(data).__name__}")
        return cls.from_dict(data)
