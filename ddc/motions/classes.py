"""The 3 × 3 pose classes of the motion set (docs/metrics.md §10, paper appendix "Dataset Details").

Two per-clip means over all 249 frames:

- **pelvis height** — the height of the pelvis (root) origin above the floor, m; bins
  ``0.38 / 0.51 / 0.65 / 0.78``: P0 deep squat, P1 mid, P2 tall;
- **swing-foot height** — the *absolute* height above the floor of the centre of the swing foot's
  support polygon (`feet.SOLE_CENTER_FOOT`, the mid-point of the four contact-sphere bottoms, i.e. the
  sole centre), m; exactly 0 while that foot stands flat on the floor. The swing foot is the non-support
  foot of the clip (the foot lifted in single support), in every frame including the double-support ones.
  Bins ``0.09 / 0.28 / 0.48 / 0.67``: F0 low, F1 mid, F2 high.

A class is named ``P{i}F{j}``; `CLASS_NAMES` lists the nine in row-major order (pelvis major).
"""

from __future__ import annotations

import numpy as np

PELVIS_EDGES: tuple[float, float, float, float] = (0.38, 0.51, 0.65, 0.78)
"""Bin edges of the per-clip mean pelvis height (m)."""
FOOT_EDGES: tuple[float, float, float, float] = (0.09, 0.28, 0.48, 0.67)
"""Bin edges of the per-clip mean absolute swing-foot (sole-centre) height (m)."""

PELVIS_LABELS = ("deep", "mid", "tall")
FOOT_LABELS = ("low", "mid", "high")

CLASS_NAMES: tuple[str, ...] = tuple(f"P{i}F{j}" for i in range(3) for j in range(3))
"""The nine classes, pelvis-major: P0F0, P0F1, …, P2F2."""

SIDES = ("left", "right")
"""Support side names; index 0 = left support (the right foot swings), as in `g1.FOOT_BODIES`."""


def class_name(pelvis_bin: int, foot_bin: int) -> str:
    """``P{pelvis_bin}F{foot_bin}``."""
    if not (0 <= pelvis_bin < 3 and 0 <= foot_bin < 3):
        raise ValueError(f"bins must be 0..2, got ({pelvis_bin}, {foot_bin})")
    return f"P{pelvis_bin}F{foot_bin}"


def class_bins(name: str) -> tuple[int, int]:
    """(pelvis bin, foot bin) of a class name."""
    if name not in CLASS_NAMES:
        raise ValueError(f"unknown class {name!r}; expected one of {', '.join(CLASS_NAMES)}")
    return int(name[1]), int(name[3])


def class_label(name: str) -> str:
    """Human label, e.g. ``P0F2`` → ``deep squat / high foot``."""
    p, f = class_bins(name)
    return f"{PELVIS_LABELS[p]} pelvis / {FOOT_LABELS[f]} foot"


def _bin(value: float, edges: tuple[float, float, float, float]) -> int | None:
    if not np.isfinite(value) or value < edges[0] or value >= edges[3]:
        return None
    return int(np.searchsorted(edges, value, side="right") - 1)


def classify(pelvis_height: float, swing_height: float) -> str | None:
    """The class of a clip from its two per-clip means, or None when outside the grid."""
    p = _bin(pelvis_height, PELVIS_EDGES)
    f = _bin(swing_height, FOOT_EDGES)
    if p is None or f is None:
        return None
    return class_name(p, f)


def bin_range(name: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """((pelvis lo, hi), (foot lo, hi)) of a class."""
    p, f = class_bins(name)
    return (PELVIS_EDGES[p], PELVIS_EDGES[p + 1]), (FOOT_EDGES[f], FOOT_EDGES[f + 1])
