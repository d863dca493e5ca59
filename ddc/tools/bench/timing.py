"""Timing helpers for `ddc bench`: repeat, keep the best (least disturbed) run, report per call."""

from __future__ import annotations

import time
from collections.abc import Callable


def per_call_seconds(fn: Callable[[], object], *, number: int, repeat: int = 5) -> float:
    """Best-of-``repeat`` seconds per call of ``fn`` over ``number`` calls."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def table(rows: list[tuple[str, str, str]], title: str) -> str:
    """A two-column aligned table with a title: (figure, value, note)."""
    width = max(len(r[0]) for r in rows)
    vwidth = max(len(r[1]) for r in rows)
    lines = [title, "-" * (width + vwidth + 4)]
    lines += [f"{name:<{width}}  {value:>{vwidth}}  {note}" for name, value, note in rows]
    return "\n".join(lines)
