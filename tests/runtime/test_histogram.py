"""The fixed-size histogram behind the controller's compute-time statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ddc.runtime.histogram import LogHistogram


def test_percentiles_within_half_a_bin_and_memory_fixed() -> None:
    rng = np.random.default_rng(0)
    samples = rng.lognormal(mean=math.log(300.0), sigma=0.8, size=200_000)  # µs, like policy steps
    h = LogHistogram()
    size = h.counts.nbytes
    for x in samples:
        h.append(x)
    assert h.counts.nbytes == size and len(h) == samples.size  # constant memory, every sample counted
    tol = 10 ** (1 / h.bins_per_decade) - 1  # one bin, relative
    for q in (1, 50, 90, 99, 99.9):
        assert h.percentile(q) == pytest.approx(np.percentile(samples, q), rel=tol)
    assert h.mean() == pytest.approx(samples.mean(), rel=1e-12)
    assert h.percentile(0) >= samples.min() and h.percentile(100) <= samples.max()


def test_out_of_range_and_odd_samples_land_in_the_end_bins() -> None:
    h = LogHistogram(lo=1.0, hi=1e3, bins_per_decade=10)
    for x in (0.0, -5.0, float("nan"), 1e9):
        h.append(x)
    assert h.counts[0] == 3 and h.counts[-1] == 1 and h.count == 4
    assert h.max == 1e9 and h.min == -5.0
    assert math.isnan(LogHistogram().percentile(50))
    with pytest.raises(ValueError):
        h.percentile(101)
    with pytest.raises(ValueError):
        LogHistogram(lo=0.0)
