"""The learner's bounded drain of rollout chunks (`ddc.trainer.run._drain`), on fakes of its server and loop."""

from __future__ import annotations

import threading
from collections import deque
from types import SimpleNamespace
from typing import Any

import pytest

from ddc.schemas.spec import SchemaError
from ddc.trainer import run as trainer_run


class _Chunk:
    def __init__(self, version: int, *, bad: bool = False) -> None:
        self.policy_version = version
        self.worker = "w0"
        self._bad = bad

    def check_consistent(self) -> None:
        if self._bad:
            raise SchemaError("RolloutChunk.reward: 7 rows, expected 8", field="reward")


class _Server:
    """A queue of chunks; ``get`` returns None once it is empty and records each timeout asked for."""

    def __init__(self, chunks: list[_Chunk], stop: threading.Event | None = None, stop_after: int = -1) -> None:
        self.queue = deque(chunks)
        self.recorded: list[_Chunk] = []
        self.timeouts: list[float] = []
        self._stop, self._stop_after = stop, stop_after

    def get(self, timeout: float) -> _Chunk | None:
        self.timeouts.append(timeout)
        if self._stop is not None and len(self.recorded) == self._stop_after:
            self._stop.set()
        return self.queue.popleft() if self.queue else None

    def record(self, chunk: _Chunk) -> None:
        self.recorded.append(chunk)


def _loop(version: int = 10, lag: int = 2, owed: float = 0.0) -> Any:
    state = SimpleNamespace(policy_version=version, chunks_dropped=0, chunks_bad=0)
    cfg = SimpleNamespace(rollout=SimpleNamespace(max_policy_lag=lag))
    return SimpleNamespace(state=state, cfg=cfg, owed=owed)


@pytest.fixture
def ingested(monkeypatch: pytest.MonkeyPatch) -> list[_Chunk]:
    got: list[_Chunk] = []
    monkeypatch.setattr(trainer_run, "_ingest", lambda loop, chunk: got.append(chunk))
    return got


def test_a_backlog_is_drained_at_most_the_bound_per_pass(ingested: list[_Chunk]) -> None:
    server = _Server([_Chunk(10) for _ in range(150)])
    loop = _loop()
    assert trainer_run._drain(server, loop, threading.Event()) == trainer_run._MAX_DRAIN
    assert len(ingested) == trainer_run._MAX_DRAIN and len(server.queue) == 150 - trainer_run._MAX_DRAIN
    # the rest comes on the next passes, none lost
    while trainer_run._drain(server, loop, threading.Event()):
        pass
    assert len(ingested) == 150 and not server.queue


def test_a_stop_ends_the_drain_before_the_backlog(ingested: list[_Chunk]) -> None:
    stop = threading.Event()
    server = _Server([_Chunk(10) for _ in range(50)], stop=stop, stop_after=5)
    assert trainer_run._drain(server, _loop(), stop) == 6  # the chunk in hand when the stop came is taken
    assert len(server.queue) == 44
    assert trainer_run._drain(server, _loop(), stop) == 0


def test_stale_and_inconsistent_chunks_are_counted_and_not_ingested(ingested: list[_Chunk]) -> None:
    chunks = [_Chunk(10), _Chunk(7), _Chunk(8), _Chunk(9, bad=True), _Chunk(10)]
    loop = _loop(version=10, lag=2)
    assert trainer_run._drain(_Server(chunks), loop, threading.Event()) == 5
    assert ingested == [chunks[0], chunks[2], chunks[4]]  # version 7 is 3 behind (> lag 2), 8 is 2 behind
    assert loop.state.chunks_dropped == 1 and loop.state.chunks_bad == 1


def test_it_waits_for_a_first_chunk_only_when_no_update_is_owed(ingested: list[_Chunk]) -> None:
    idle = _Server([])
    trainer_run._drain(idle, _loop(owed=0.0), threading.Event())
    assert idle.timeouts == [0.2]
    busy = _Server([_Chunk(10)])
    trainer_run._drain(busy, _loop(owed=3.0), threading.Event())
    assert busy.timeouts == [0.0, 0.0]
