"""Shared fixtures for the runtime tests: an in-memory fake session (unit tests only) and a JSON codec."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from typing import Any, ClassVar

import pytest


@dataclasses.dataclass(frozen=True, kw_only=True)
class FakeLowState:
    NAME: ClassVar[str] = "LowState"
    tick: int


@dataclasses.dataclass(frozen=True, kw_only=True)
class FakeLowCmd:
    NAME: ClassVar[str] = "LowCmd"
    tick: int


class JsonCodec:
    """A stand-in with the shape of ``ddc.schemas.codec`` (encode / decode(expect=) / MESSAGE_TYPES)."""

    MESSAGE_TYPES: ClassVar[dict[str, type]] = {"LowState": FakeLowState, "LowCmd": FakeLowCmd}

    def encode(self, msg: Any) -> bytes:
        return json.dumps({"type": msg.NAME, "fields": dataclasses.asdict(msg)}).encode()

    def decode(self, data: bytes, expect: Any = None) -> Any:
        obj = json.loads(data)
        cls = self.MESSAGE_TYPES[obj["type"]]
        if expect is not None and cls is not expect:
            raise ValueError(f"expected {expect.NAME}, got {obj['type']}")
        return cls(**obj["fields"])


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
