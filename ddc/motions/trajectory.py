"""Smooth task-space time profiles: minimum-jerk segments between key values.

A minimum-jerk segment ``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` starts and ends with zero velocity *and* zero
acceleration, so a track made of such segments between keys (and holds) is C² everywhere: the joint
trajectories the IK makes from it have bounded velocity and acceleration with no jumps at the keys.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


def minjerk(tau: npt.ArrayLike) -> Array:
    """The minimum-jerk blend 0 → 1 over ``tau`` ∈ [0, 1] (clipped outside)."""
    t = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))


def ramp(frames: npt.ArrayLike, start: float, end: float) -> Array:
    """Minimum-jerk 0 → 1 between frames ``start`` and ``end`` (0 before, 1 after)."""
    f = np.asarray(frames, dtype=np.float64)
    if end <= start:
        return (f >= start).astype(np.float64)
    return minjerk((f - start) / (end - start))


def keyed(num_frames: int, keys: Sequence[tuple[float, float, npt.ArrayLike]]) -> Array:
    """A track through key values: ``keys`` is a list of ``(arrive, leave, value)``, sorted.

    The track holds ``value`` from frame ``arrive`` to ``leave``, then moves with a minimum-jerk
    segment to the next key's value, arriving at the next ``arrive``. Before the first key it holds the
    first value, after the last it holds the last. Returns ``[num_frames, dim]``.
    """
    if not keys:
        raise ValueError("keyed: at least one key is needed")
    vals = [np.atleast_1d(np.asarray(v, dtype=np.float64)) for _, _, v in keys]
    f = np.arange(num_frames, dtype=np.float64)
    out = np.empty((num_frames, vals[0].shape[0]))
    out[:] = vals[0]
    for (a0, l0, _), v0, (a1, _, _), v1 in zip(keys[:-1], vals[:-1], keys[1:], vals[1:]):
        if a1 < l0 or l0 < a0:
            raise ValueError(f"keyed: keys overlap ({a0}, {l0}) → {a1}")
        s = ramp(f, l0, a1)[:, None]
        seg = (f >= l0)[:, None]
        out = np.where(seg, v0 + s * (v1 - v0), out)
    return out
