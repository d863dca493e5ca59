"""The G1 wireless remote, as it arrives in ``LowState.wireless_remote`` (40 bytes), and its default mapping.

Layout (Unitree's published remote-controller data; little-endian, C struct of 40 bytes):

| bytes | field |
|---|---|
| 0–1 | header |
| 2–3 | buttons, u16 bit field, bit 0 first: R1 L1 start select R2 L2 F1 F2 A B X Y up right down left |
| 4–7 | lx (f32, left stick x, −1…1) |
| 8–11 | rx (f32, right stick x) |
| 12–15 | ry (f32, right stick y) |
| 16–19 | L2 (f32, analog left trigger) |
| 20–23 | ly (f32, left stick y) |
| 24–39 | unused |

Default mapping (`DEFAULT_MAPPING`), acted on when a button goes *down* (a held button fires once):

| buttons | action |
|---|---|
| ``B`` (alone or with others) | ``estop`` — damping, latched in the bridge until it restarts |
| ``select`` | ``stop`` — the policy stops; the controller holds the default pose |
| ``start`` | ``start`` — the policy starts (from hold, after the ramp) |
| ``L1 + A`` | ``damp`` — damping, recoverable with ``start`` |

The e-stop wins over everything pressed with it. All-zero bytes (no remote paired) decode to nothing
pressed.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["BUTTONS", "DEFAULT_MAPPING", "RemoteMapper", "RemoteState", "decode_remote", "encode_remote"]

BUTTONS: tuple[str, ...] = ("R1", "L1", "start", "select", "R2", "L2", "F1", "F2", "A", "B", "X", "Y",
                            "up", "right", "down", "left")
"""Button names by bit of the u16 at bytes 2–3."""
_LAYOUT = struct.Struct("<2sH5f16s")
assert _LAYOUT.size == 40

DEFAULT_MAPPING: tuple[tuple[frozenset[str], str], ...] = (
    (frozenset({"B"}), "estop"),
    (frozenset({"L1", "A"}), "damp"),
    (frozenset({"select"}), "stop"),
    (frozenset({"start"}), "start"),
)
"""(buttons that must all be down, operator action), in priority order: the first combination that has
just become complete fires."""


@dataclass(frozen=True)
class RemoteState:
    """One decoded remote sample."""

    buttons: frozenset[str]
    """Names of the buttons held down."""
    lx: float
    """Left stick x (−1…1)."""
    ly: float
    """Left stick y."""
    rx: float
    """Right stick x."""
    ry: float
    """Right stick y."""
    l2: float
    """Analog left trigger."""


def decode_remote(raw: bytes | Sequence[int] | npt.NDArray[np.uint8]) -> RemoteState:
    """Decode the 40 remote bytes of a LowState.

    Raises:
        ValueError: not 40 bytes, or a non-finite stick value.
    """
    data = bytes(np.asarray(raw, dtype=np.uint8).tobytes()) if not isinstance(raw, bytes) else raw
    if len(data) != 40:
        raise ValueError(f"the wireless remote is 40 bytes, got {len(data)}")
    _, bits, lx, rx, ry, l2, ly, _ = _LAYOUT.unpack(data)
    if not all(np.isfinite(v) for v in (lx, rx, ry, l2, ly)):
        raise ValueError("wireless remote stick value is not finite")
    pressed = frozenset(name for i, name in enumerate(BUTTONS) if bits >> i & 1)
    return RemoteState(buttons=pressed, lx=lx, ly=ly, rx=rx, ry=ry, l2=l2)


def encode_remote(buttons: Sequence[str] = (), *, lx: float = 0.0, ly: float = 0.0, rx: float = 0.0,
                  ry: float = 0.0, l2: float = 0.0) -> bytes:
    """The 40 bytes a remote with these buttons and sticks sends (for tests and the emulated robot)."""
    unknown = set(buttons) - set(BUTTONS)
    if unknown:
        raise ValueError(f"unknown remote buttons {sorted(unknown)}; known: {BUTTONS}")
    bits = sum(1 << BUTTONS.index(b) for b in set(buttons))
    return _LAYOUT.pack(b"\x00\x00", bits, lx, rx, ry, l2, ly, bytes(16))


class RemoteMapper:
    """Turns successive remote samples into operator actions, each firing once when its combination of
    buttons becomes complete (edge-triggered: holding a button does not repeat it)."""

    def __init__(self, mapping: Sequence[tuple[frozenset[str], str]] = DEFAULT_MAPPING) -> None:
        self.mapping = tuple(mapping)
        self._held: frozenset[str] = frozenset()

    def __call__(self, state: RemoteState) -> str | None:
        """The action this sample triggers, if any."""
        before, now = self._held, state.buttons
        self._held = now
        for combo, action in self.mapping:
            if combo <= now and not combo <= before:
                return action
        return None
