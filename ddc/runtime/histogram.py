"""A fixed-size histogram for timings that run for hours: constant memory whatever the sample count.

`LogHistogram` keeps counts in log-spaced bins (``bins_per_decade`` per decade between ``lo`` and
``hi``; values outside fall in the first / last bin) plus the exact count, sum, min and max. A percentile
is the geometric centre of the bin it falls in, so its relative error is at most half a bin
(``10 ** (0.5 / bins_per_decade) - 1``: 1.2 % with the default 100 bins per decade).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["LogHistogram"]


class LogHistogram:
    """Counts of positive samples in log-spaced bins; `append` one, `percentile` of all so far."""

    def __init__(self, lo: float = 1.0, hi: float = 1e7, bins_per_decade: int = 100) -> None:
        """Args:
            lo: lower edge of the first bin (smaller samples, zero and negatives included, count there).
            hi: upper edge of the last bin (larger samples count there).
            bins_per_decade: resolution.
        """
        if not 0 < lo < hi or bins_per_decade < 1:
            raise ValueError("LogHistogram: 0 < lo < hi and bins_per_decade ≥ 1 required")
        self.lo, self.hi, self.bins_per_decade = float(lo), float(hi), int(bins_per_decade)
        self._log_lo = math.log10(self.lo)
        n = math.ceil((math.log10(self.hi) - self._log_lo) * self.bins_per_decade)
        self.counts: npt.NDArray[np.int64] = np.zeros(n, np.int64)
        self.count = 0
        self.total = 0.0
        self.min = math.inf
        self.max = -math.inf

    def _bin(self, x: float) -> int:
        if not x > self.lo:  # NaN, zero and negatives too
            return 0
        return min(int((math.log10(x) - self._log_lo) * self.bins_per_decade), len(self.counts) - 1)

    def append(self, x: float) -> None:
        """Count one sample."""
        x = float(x)
        self.counts[self._bin(x)] += 1
        self.count += 1
        if math.isfinite(x):
            self.total += x
            self.min = min(self.min, x)
            self.max = max(self.max, x)

    def __len__(self) -> int:
        return self.count

    def __bool__(self) -> bool:
        return self.count > 0

    def mean(self) -> float:
        """Exact mean of the finite samples (NaN before any)."""
        return self.total / self.count if self.count else math.nan

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0–100): the geometric centre of its bin, clamped to [min, max]
        (NaN before any sample)."""
        if not self.count:
            return math.nan
        if not 0 <= q <= 100:
            raise ValueError(f"percentile must be in [0, 100], got {q}")
        rank = max(1, math.ceil(q / 100 * self.count))
        i = int(np.searchsorted(np.cumsum(self.counts), rank))
        centre = 10 ** (self._log_lo + (i + 0.5) / self.bins_per_decade)
        return float(min(max(centre, self.min), self.max))
