"""A tiny fake message set and JSON codec with the shape of ``ddc.schemas.codec``: what the runtime's unit
tests and the launcher's stand-in roles (tests/e2e/launcher_roles.py) exchange, so they depend on nothing
but ``ddc.runtime``."""

from __future__ import annotations

import dataclasses
import json
from typing import Any, ClassVar


@dataclasses.dataclass(frozen=True, kw_only=True)
class FakeLowState:
    NAME: ClassVar[str] = "LowState"
    tick: int


@dataclasses.dataclass(frozen=True, kw_only=True)
class FakeLowCmd:
    NAME: ClassVar[str] = "LowCmd"
    tick: int


class JsonCodec:
    """encode/decode/MESSAGE_TYPES with the shape of ``ddc.schemas.codec``."""

    MESSAGE_TYPES: ClassVar[dict[str, type]] = {"LowState": FakeLowState, "LowCmd": FakeLowCmd}

    def encode(self, msg: Any) -> bytes:
        return json.dumps({"type": msg.NAME, "fields": dataclasses.asdict(msg)}).encode()

    def decode(self, data: bytes, expect: Any = None) -> Any:
        obj = json.loads(data)
        cls = self.MESSAGE_TYPES[obj["type"]]
        if expect is not None and cls is not expect:
            raise ValueError(f"expected {expect.NAME}, got {obj['type']}")
        return cls(**obj["fields"])
