"""The result store: atomic first-wins writes, harmless duplicates, counted conflicts, many writers."""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
import os
import pathlib
from typing import Any

import pytest

from ddc.schemas.score import ScoreJob, ScoreResult, job_id_for
from ddc.scorer.store import FORMAT, ResultKey, ResultStore

KEY = ResultKey("a" * 64, "squat_low/clip_007", 3, "cfg0123")


def test_key_names_the_file_by_the_job_id() -> None:
    job = ScoreJob.create(policy_hash=KEY.policy_hash, clip_id=KEY.clip_id, seed=3, config_hash=KEY.config_hash)
    assert KEY.job_id == job.job_id == job_id_for(KEY.policy_hash, KEY.clip_id, 3, KEY.config_hash)
    assert len(KEY.job_id) == 32 and int(KEY.job_id, 16) >= 0
    assert ResultKey.of(job) == KEY == ResultKey.of(tuple(job.key)) == ResultKey.from_dict(KEY.to_dict())
    res = ScoreResult.for_job(job, worker_id="w", ok=True)
    assert ResultKey.of(res) == KEY
    # every key field matters
    others = [dataclasses.replace(KEY, policy_hash="b"), dataclasses.replace(KEY, clip_id="x"),
              dataclasses.replace(KEY, seed=4), dataclasses.replace(KEY, config_hash="c")]
    assert all(other.job_id != KEY.job_id for other in others)
    with pytest.raises(TypeError):
        ResultKey("p", "c", True, "h")  # type: ignore[arg-type]


def test_put_get_has_keys_records(tmp_path: pathlib.Path) -> None:
    store = ResultStore(tmp_path / "results")
    assert not store.has(KEY) and store.get(KEY) is None and store.keys() == [] and len(store) == 0
    record = {"tier": "perfect", "mos_ml": 0.031, "per_tick": [1, 2, 3], "nan": float("nan")}
    assert store.put(KEY, record, meta={"worker_id": "w0"}) == "stored"
    assert store.has(KEY) and KEY in store
    got = store.get(KEY)
    assert got is not None and got["tier"] == "perfect" and got["per_tick"] == [1, 2, 3]
    entry = store.get_entry(KEY)
    assert entry is not None and entry.meta == {"worker_id": "w0"} and entry.key == KEY
    assert store.keys() == [KEY] and len(store) == 1
    assert [k for k, _ in store.records()] == [KEY]
    doc = json.loads(store.path(KEY).read_text())
    assert doc["format"] == FORMAT and doc["version"] == 1 and doc["job_id"] == KEY.job_id
    assert doc["key"] == KEY.to_dict()
    assert math.isnan(got["nan"])  # what Python's json writes, it reads back
    # a second store instance (another process) sees the same
    again = ResultStore(tmp_path / "results").get(KEY)
    assert again is not None and json.dumps(again, sort_keys=True) == json.dumps(got, sort_keys=True)


def test_a_crash_mid_write_leaves_no_partial_result(tmp_path: pathlib.Path) -> None:
    store = ResultStore(tmp_path)
    # what a writer killed before its rename leaves behind: a complete or partial temporary
    tmp = tmp_path / f".{KEY.job_id}.{os.getpid()}.deadbeef.tmp"
    tmp.write_text('{"format": "ddc.score.result", "version": 1, "key": {"policy_ha')
    assert not store.has(KEY) and store.get(KEY) is None and store.keys() == [] and len(store) == 0
    assert store.put(KEY, {"tier": "failure"}) == "stored"
    assert store.get(KEY) == {"tier": "failure"}
    assert store.keys() == [KEY]
    assert tmp.exists() and store.remove_stale_temporaries(older_than_s=0) == 1 and not tmp.exists()
    assert store.get(KEY) == {"tier": "failure"}


def _put_then_die(root: str) -> None:
    """A writer process that dies (no cleanup, no finally) between writing its temporary and publishing."""
    def die(*_: Any) -> None:
        os._exit(17)

    os.link = die  # type: ignore[assignment]
    os.replace = die  # type: ignore[assignment]
    ResultStore(root).put(KEY, {"tier": "perfect"})


def test_a_writer_killed_before_publishing_leaves_no_result(tmp_path: pathlib.Path) -> None:
    proc = multiprocessing.get_context("spawn").Process(target=_put_then_die, args=(str(tmp_path),))
    proc.start()
    proc.join(60)
    assert proc.exitcode == 17
    leftovers = [p.name for p in tmp_path.iterdir()]
    assert len(leftovers) == 1 and leftovers[0].startswith(".") and leftovers[0].endswith(".tmp")
    store = ResultStore(tmp_path)
    assert not store.has(KEY) and store.keys() == []
    assert store.put(KEY, {"tier": "marginal"}) == "stored"
    assert store.get(KEY) == {"tier": "marginal"}


def test_duplicates_are_harmless_and_conflicts_keep_the_first(tmp_path: pathlib.Path, caplog: Any) -> None:
    store = ResultStore(tmp_path)
    assert store.put(KEY, {"tier": "perfect", "x": (1, 2)}, meta={"worker_id": "a"}) == "stored"
    # same record (a tuple reads back as a list), other provenance: a harmless duplicate
    assert store.put(KEY, {"x": [1, 2], "tier": "perfect"}, meta={"worker_id": "b"}) == "duplicate"
    entry = store.get_entry(KEY)
    assert entry is not None and entry.meta == {"worker_id": "a"}
    with caplog.at_level("WARNING", logger="ddc.scorer.store"):
        assert store.put(KEY, {"tier": "failure"}, meta={"worker_id": "c"}) == "conflict"
    assert "keeping the first" in caplog.text
    assert store.get(KEY) == {"tier": "perfect", "x": [1, 2]}
    assert store.stats == {"stored": 1, "duplicates": 1, "conflicts": 1}
    kept = list((tmp_path / "conflicts").glob("*.json"))
    assert len(kept) == 1 and json.loads(kept[0].read_text())["record"] == {"tier": "failure"}
    assert store.keys() == [KEY]  # the conflict copy is not a result


def test_refuses_foreign_files_and_versions(tmp_path: pathlib.Path) -> None:
    store = ResultStore(tmp_path)
    store.put(KEY, {"tier": "perfect"})
    doc = json.loads(store.path(KEY).read_text())
    doc["version"] = 99
    store.path(KEY).write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="version"):
        store.get(KEY)
    other = ResultKey("p", "c", 0, "h")
    doc["version"] = 1
    store.path(other).write_text(json.dumps(doc))  # KEY's result under other's name
    with pytest.raises(ValueError, match="holds the result of"):
        store.get(other)
    with pytest.raises(TypeError):
        store.put(ResultKey("p", "c", 1, "h"), {"x": object()})
    assert not store.has(ResultKey("p", "c", 1, "h"))


N_KEYS = 30


def _writer(root: str, wid: int, barrier: Any, differ: bool) -> dict[str, list[str]]:
    keys = [ResultKey("p" * 8, f"clip_{i:02d}", i % 3, "cfg") for i in range(N_KEYS)]
    order = keys[wid:] + keys[:wid]  # every writer starts somewhere else
    store = ResultStore(root)
    barrier.wait()
    outcomes: dict[str, list[str]] = {}
    for k in order:
        record = {"clip": k.clip_id, "writer": wid if differ else 0}
        outcomes.setdefault(store.put(k, record, meta={"writer": wid}), []).append(k.job_id)
    return outcomes


@pytest.mark.parametrize("differ", [False, True], ids=["same-records", "differing-records"])
def test_concurrent_writers_store_each_key_once(tmp_path: pathlib.Path, differ: bool) -> None:
    n = 4
    ctx = multiprocessing.get_context("spawn")
    with ctx.Manager() as manager:
        barrier = manager.Barrier(n)
        with ctx.Pool(n) as pool:
            results = pool.starmap(_writer, [(str(tmp_path), w, barrier, differ) for w in range(n)])
    stored = [j for r in results for j in r.get("stored", [])]
    assert sorted(stored) == sorted({j for j in stored}) and len(stored) == N_KEYS  # each key won once
    losers = "conflict" if differ else "duplicate"
    assert sum(len(r.get(losers, [])) for r in results) == (n - 1) * N_KEYS
    store = ResultStore(tmp_path)
    assert len(store.keys()) == N_KEYS
    assert not [p for p in tmp_path.glob(".*.tmp")]  # no temporaries left by live writers
    for key, record in store.records():
        entry = store.get_entry(key)
        assert entry is not None and record["clip"] == key.clip_id
        if differ:  # the record kept is the winner's, whole
            winner = next(w for w, r in enumerate(results) if key.job_id in r.get("stored", []))
            assert record["writer"] == winner == entry.meta["writer"]
