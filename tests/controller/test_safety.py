"""The LowCmd loop's safety state machine (docs/protocols.md §4)."""

from __future__ import annotations

import numpy as np
import pytest

from ddc.controller.safety import (
    Fault,
    Mode,
    MotorTargets,
    SafetyCfg,
    SafetyMachine,
    clamp_to_limits,
    tilt_of,
)
from ddc.robot import g1, kinematics

UPRIGHT = np.array([1.0, 0.0, 0.0, 0.0])


def booted(ramp_time: float = 2.0) -> SafetyMachine:
    sm = SafetyMachine(cfg=SafetyCfg(ramp_time=ramp_time))
    sm.on_state(0.0, np.zeros(g1.NUM_DOF), UPRIGHT)
    return sm


def test_waits_for_state_then_ramps_from_measured_pose_over_ramp_time() -> None:
    sm = SafetyMachine()
    assert sm.tick(0.0) is Mode.WAIT
    assert sm.targets(0.0) is None
    q0 = np.full(g1.NUM_DOF, 0.05)
    sm.on_state(1.0, q0, UPRIGHT)
    assert sm.mode is Mode.RAMP
    start = sm.targets(1.0)
    assert start is not None
    np.testing.assert_allclose(start.q, clamp_to_limits(q0))
    mid = sm.targets(2.0)
    assert mid is not None
    np.testing.assert_allclose(mid.q, clamp_to_limits(0.5 * q0 + 0.5 * g1.DEFAULT_POSE))
    sm.on_state(2.9, q0, UPRIGHT)
    assert sm.tick(2.9) is Mode.RAMP  # 1.9 s < 2 s
    sm.on_state(3.0, q0, UPRIGHT)
    assert sm.tick(3.0) is Mode.HOLD


def test_policy_only_on_explicit_start_and_after_ramp() -> None:
    sm = booted()
    sm.on_state(0.5, np.zeros(g1.NUM_DOF), UPRIGHT)
    sm.start(0.5)
    assert sm.mode is Mode.RAMP  # start requested during the ramp does not cut it short
    sm.on_state(2.0, np.zeros(g1.NUM_DOF), UPRIGHT)
    assert sm.tick(2.0) is Mode.POLICY
    sm.stop(2.1)
    assert sm.mode is Mode.HOLD


def test_a_short_stall_holds_a_long_one_damps_and_recovers_with_a_ramp() -> None:
    sm = booted(ramp_time=0.0)
    sm.start(0.0)
    assert sm.mode is Mode.POLICY
    assert sm.tick(0.06) is Mode.POLICY and not sm.stalled  # exactly 3 periods: not yet a stall
    assert sm.tick(0.061) is Mode.POLICY and sm.stalled and sm.stalls == 1  # a short stall: no fault
    assert sm.tick(0.15) is Mode.POLICY and sm.fault is None and sm.stalls == 1
    assert sm.tick(0.151) is Mode.DAMPING and not sm.stalled  # longer than stall_hold (0.15 s)
    assert sm.fault is Fault.STALE_STATE
    damp = sm.targets(0.07)
    assert damp is not None and np.all(damp.kp == 0) and np.all(damp.tau == 0) and np.all(damp.kd > 0)
    sm2 = booted(ramp_time=1.0)
    sm2.start(0.0)
    sm2.on_state(1.0, np.zeros(g1.NUM_DOF), UPRIGHT)
    sm2.tick(1.0)
    assert sm2.mode is Mode.POLICY
    sm2.tick(1.5)
    assert sm2.mode is Mode.DAMPING
    sm2.on_state(2.0, np.full(g1.NUM_DOF, 0.1), UPRIGHT)
    assert sm2.mode is Mode.RAMP  # ramp again before the policy resumes
    sm2.on_state(3.0, np.zeros(g1.NUM_DOF), UPRIGHT)
    assert sm2.tick(3.0) is Mode.POLICY
    assert sm2.faults == {"stale_state": 1}


def test_tilt_and_bad_action_latch_damping_until_reset() -> None:
    sm = booted(ramp_time=0.0)
    sm.start(0.0)
    tilted = np.array([np.cos(0.6), np.sin(0.6), 0.0, 0.0])  # 1.2 rad about x
    assert tilt_of(tilted) == pytest.approx(1.2)
    sm.on_state(0.02, np.zeros(g1.NUM_DOF), tilted)
    assert sm.mode is Mode.DAMPING and sm.fault is Fault.TILT
    sm.on_state(0.04, np.zeros(g1.NUM_DOF), UPRIGHT)
    assert sm.tick(0.04) is Mode.DAMPING  # latched
    sm.reset(0.05, skip_ramp=True)
    assert sm.mode is Mode.POLICY
    assert not sm.on_action(0.06, np.array([0.0, np.nan]))
    assert sm.mode is Mode.DAMPING and sm.fault is Fault.BAD_ACTION


def test_policy_targets_are_clamped_per_joint() -> None:
    sm = booted(ramp_time=0.0)
    sm.start(0.0)
    lo, hi = kinematics.joint_limits()
    wild = MotorTargets.pose(np.zeros(g1.NUM_DOF))
    wild = MotorTargets(q=np.where(np.arange(g1.NUM_DOF) % 2 == 0, 10.0, -10.0), dq=wild.dq, kp=wild.kp,
                        kd=wild.kd, tau=wild.tau, enable=True)
    out = sm.targets(0.0, wild)
    assert out is not None
    np.testing.assert_allclose(out.q, np.where(np.arange(g1.NUM_DOF) % 2 == 0, hi, lo))
