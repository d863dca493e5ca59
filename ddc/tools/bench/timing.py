"""Timing helpers for `ddc bench`: repeat, keep the best (least disturbed) run, report per call."""

from __future__ import annotations

import time
from collections.abc import Callable


def per_call_seconds(fn: Callable[[], object], *, number: int, repeat: int = 5, cpu: bool = False) -> float:
    """Best-of-``repeat`` seconds per call of ``fn`` over ``number`` calls: wall time, or with ``cpu`` this
    thread's CPU time (what the call costs, without the time slices other processes take on a loaded
    machine — the honest figure for single-threaded compute on a shared one)."""
    clock = time.thread_time if cpu else time.perf_counter
    best = float("inf")
    for _ in range(repeat):
        t0 = clock()
        for _ in range(number):
            fn()
        best = min(best, (clock() - t0) / number)
    return best


def table(rows: list[tuple[str, str, str]], title: str) -> str:
    """A two-column aligned table with a title: (figure, value, note)."""
    width = max(len(r[0]) for r in rows)
    vwidth = max(len(r[1]) for r in rows)
    lines = [title, "-" * (width + vwidth + 4)]
    lines += [f"{name:<{width}}  {value:>{vwidth}}  {note}" for name, value, note in rows]
    return "\n".join(lines)
