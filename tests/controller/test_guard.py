"""Deploy safeguards on constructed numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ddc.controller.guard import (
    CommandGate,
    GuardCfg,
    TargetRateLimiter,
    WaistLowPass,
    check_start,
    clip_action,
    clip_observation,
    status_line,
)
from ddc.robot import g1


def test_clipping_counts_and_refuses_non_finite() -> None:
    out, n = clip_observation([0.5, -200.0, 150.0], 100.0)
    np.testing.assert_array_equal(out, [0.5, -100.0, 100.0])
    assert n == 2
    out, n = clip_action(np.array([1.0, -2.0]), 1.5)
    np.testing.assert_array_equal(out, [1.0, -1.5])
    assert n == 1
    with pytest.raises(ValueError, match="non-finite"):
        clip_observation([0.0, np.nan], 1.0)
    with pytest.raises(ValueError, match="non-finite"):
        clip_action([np.inf], 1.0)


def test_waist_low_pass_filters_only_the_waist_with_the_one_pole_response() -> None:
    f = WaistLowPass(cutoff_hz=20.0, rate_hz=500.0)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 20.0 / 500.0)
    q0 = np.zeros(g1.NUM_DOF)
    f(q0, q0)
    step = np.ones(g1.NUM_DOF)
    outs = [f(step, 2 * step) for _ in range(3)]
    for k, (q, dq) in enumerate(outs, start=1):
        expect = 1.0 - (1.0 - alpha) ** k  # step response of the discrete one-pole filter
        np.testing.assert_allclose(q[list(g1.WAIST)], expect)
        np.testing.assert_allclose(dq[list(g1.WAIST)], 2 * expect)
        others = [i for i in range(g1.NUM_DOF) if i not in g1.WAIST]
        np.testing.assert_array_equal(q[others], 1.0)  # legs and arms pass unfiltered
    f.reset()
    q, _ = f(3 * step, step)
    np.testing.assert_array_equal(q, 3.0)  # a reset starts from the next sample, no transient
    q, _ = WaistLowPass(0.0, 500.0)(step, step)
    np.testing.assert_array_equal(q, 1.0)


def test_target_rate_limiter_moves_at_most_max_step_per_tick() -> None:
    lim = TargetRateLimiter(0.05)
    lim.reset(np.zeros(3))
    seq = [lim(np.array([1.0, -1.0, 0.01])) for _ in range(25)]
    np.testing.assert_allclose(seq[0], [0.05, -0.05, 0.01])
    np.testing.assert_allclose(seq[19], [1.0, -1.0, 0.01])  # reached after 20 ticks of 0.05
    assert lim.limited == 19
    assert np.abs(np.diff(np.array(seq), axis=0)).max() <= 0.05 + 1e-12
    free = TargetRateLimiter(0.0)
    free.reset(np.zeros(1))
    np.testing.assert_array_equal(free(np.array([5.0])), [5.0])


def test_start_refused_unless_fresh_and_near_default() -> None:
    cfg = GuardCfg(start_max_age=0.05, start_max_pose_error=0.5)
    q = np.array(g1.DEFAULT_POSE)
    assert check_start(0.01, q, cfg).ok
    stale = check_start(0.2, q, cfg)
    assert not stale.ok and "200 ms old" in stale.reason
    assert not check_start(math.inf, q, cfg).ok
    q_far = q.copy()
    q_far[3] += 0.8  # left knee
    far = check_start(0.01, q_far, cfg)
    assert not far.ok and "left_knee_joint" in far.reason
    q_nan = q.copy()
    q_nan[0] = np.nan
    assert not check_start(0.01, q_nan, cfg).ok


def test_dry_run_gate_withholds_every_command() -> None:
    sent: list[int] = []
    dry = CommandGate(dry_run=True, keep=2)
    for i in range(3):
        assert dry(i, sent.append) is False
    assert sent == [] and dry.withheld == 3 and list(dry.recent) == [1, 2]
    live = CommandGate(dry_run=False)
    assert live(7, sent.append) and sent == [7] and live.sent == 1


def test_status_line_and_cfg_checks() -> None:
    line = status_line("policy", "", {"crc": 3, "nan": 0}, dry_run=True, state_age=0.002)
    assert line == "[DRY RUN] mode policy | fault - | state 2 ms | crc 3"
    assert "state none" in status_line("wait", "stale_state", {}, state_age=math.inf)
    with pytest.raises(ValueError):
        GuardCfg(obs_clip=0.0)
    with pytest.raises(ValueError):
        GuardCfg(max_target_step=-1.0)
