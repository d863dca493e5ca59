"""Shared fixtures for the runtime tests: an in-memory fake session (unit tests only) and a JSON codec."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

# one fake message set and JSON codec, shared with the launcher's stand-in roles
from tests.support.fake_wire import FakeLowCmd, FakeLowState, JsonCodec

__all__ = ["FakeLowCmd", "FakeLowState", "JsonCodec"]


class FakePayload:
    def __init__(self, data: bytes) -> None:
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


class FakeSample:
    def __init__(self, key: str, data: bytes) -> None:
        self.key_expr = key
        self.payload = FakePayload(data)


class FakePublisher:
    def __init__(self, key: str, qos: dict[str, Any]) -> None:
        self.key = key
        self.qos = qos
        self.puts: list[bytes] = []
        self.undeclared = False

    def put(self, payload: bytes) -> None:
        self.puts.append(payload)

    def undeclare(self) -> None:
        self.undeclared = True


class FakeSubscriber:
    def __init__(self, key: str, handler: Callable[[Any], None]) -> None:
        self.key = key
        self.handler = handler
        self.undeclared = False

    def undeclare(self) -> None:
        self.undeclared = True


class FakeSession:
    """Records declarations; ``deliver(key, data)`` plays a sample into matching subscribers."""

    def __init__(self) -> None:
        self.publishers: list[FakePublisher] = []
        self.subscribers: list[FakeSubscriber] = []

    def declare_publisher(self, key: str, **qos: Any) -> FakePublisher:
        pub = FakePublisher(key, qos)
        self.publishers.append(pub)
        return pub

    def declare_subscriber(self, key: str, handler: Callable[[Any], None]) -> FakeSubscriber:
        sub = FakeSubscriber(key, handler)
        self.subscribers.append(sub)
        return sub

    def deliver(self, key: str, data: bytes) -> None:
        for sub in self.subscribers:
            if sub.key == key and not sub.undeclared:
                sub.handler(FakeSample(key, data))


@pytest.fixture
def fake_session() -> FakeSession:
    return FakeSession()


@pytest.fixture
def json_codec() -> JsonCodec:
    return JsonCodec()
