"""The deploy safeguards wired into the controller: the realtime loop on a clock the test drives, the
states built from the sim core (no Zenoh)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import numpy.typing as npt
import pytest

from ddc.controller.config import ControlCfg
from ddc.controller.core import ControllerCore
from ddc.controller.guard import GuardCfg
from ddc.controller.loops import RealtimeLoop, control_status, lockstep_loop, realtime_loop
from ddc.controller.node import _status_line
from ddc.controller.policies import StepInput, targets_from_actions
from ddc.controller.safety import MotorTargets, SafetyCfg
from ddc.motions.reference import Reference
from ddc.robot import g1
from ddc.robot.remote import encode_remote
from ddc.runtime.role import parse_role
from ddc.schemas import crc
from ddc.schemas.messages import Episode, LowCmd, LowState, Operator
from ddc.sim_worker.env import SimEnv

REFS = {"hold": Reference.hold()}
DT = 0.002  # the robot's 500 Hz
BASE = SimEnv().lowstate()  # standing at the default pose


def state(dq: dict[int, float] | None = None, *, buttons: tuple[str, ...] = (), tick: int = 0,
          vel: dict[int, float] | None = None) -> LowState:
    """The standing state with joint offsets ``dq`` (rad) / velocities ``vel`` and remote buttons held."""
    q, v = np.array(BASE.q), np.array(BASE.dq)
    for j, d in (dq or {}).items():
        q[j] += d
    for j, d in (vel or {}).items():
        v[j] = d
    remote = np.frombuffer(encode_remote(buttons), np.uint8)
    return crc.with_crc(BASE.replace_unchecked(q=q, dq=v, wireless_remote=remote, tick=tick))


class FixedPolicy:
    """Always the same action (K, 29 rows of ``action``); keeps the observations it was given."""

    name = "fixed"

    def __init__(self, action: npt.ArrayLike, needs_obs: bool = False) -> None:
        self.action = np.asarray(action, dtype=np.float64)
        self.needs_obs = needs_obs
        self.seen: list[npt.NDArray[np.float32] | None] = []

    def reset(self, env: int = 0) -> None:
        pass

    def act(self, steps: list[StepInput]) -> tuple[list[MotorTargets], npt.NDArray[np.float64]]:
        self.seen += [s.obs for s in steps]
        a = np.tile(self.action, (len(steps), 1))
        return targets_from_actions(a), a

    def identity(self) -> str:
        return "test:fixed"


def action(**by_joint: float) -> npt.NDArray[np.float64]:
    a = np.zeros(g1.NUM_DOF)
    for name, v in by_joint.items():
        a[g1.JOINT_NAMES.index(f"{name}_joint")] = v
    return a


def rt(policy: FixedPolicy, guard: GuardCfg | None, ramp: float = 0.0) -> RealtimeLoop:
    core = ControllerCore(policy=policy, safety_cfg=SafetyCfg(ramp_time=ramp), guard=guard)  # type: ignore[arg-type]
    return RealtimeLoop(core, REFS.__getitem__)


def run_policy(loop: RealtimeLoop, n: int, t0: float = 0.0) -> tuple[list[LowCmd], float]:
    """Start the policy and answer ``n`` standing states; the commands and the clock after them."""
    now = t0
    cmds = []
    loop.on_control(now, [Operator(action="start", source="test")])
    for _ in range(n):
        out = loop.step(now, state())
        assert out.cmd is not None
        cmds.append(out.cmd)
        now += DT
    return cmds, now


# -- the pieces, in the core -----------------------------------------------------------------------

def test_a_waist_encoder_step_is_low_passed_in_realtime_and_not_without_the_guard() -> None:
    guard = GuardCfg(waist_cutoff_hz=20.0)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 20.0 / 500.0)
    guarded, plain = rt(FixedPolicy(action()), guard), rt(FixedPolicy(action()), None)
    for loop in (guarded, plain):
        loop.step(0.0, state())
        loop.step(DT, state({12: 0.3, 0: 0.2}, vel={13: 1.0}))  # waist yaw and left hip jump, waist roll spins
    g, p = guarded.core.slots[0].proprio, plain.core.slots[0].proprio
    assert g is not None and p is not None
    q12 = float(np.float32(0.3))
    assert g.q[12] == pytest.approx(alpha * q12, abs=1e-7)  # one step of the one-pole filter
    assert g.dq[13] == pytest.approx(alpha * 1.0, abs=1e-7)
    assert g.q[0] == p.q[0]  # a leg joint is not filtered
    assert p.q[12] == pytest.approx(q12, abs=1e-7) and p.dq[13] == 1.0  # unguarded: the raw encoder
    guarded.step(2 * DT, state({12: 0.3}))
    assert guarded.core.slots[0].proprio.q[12] == pytest.approx(q12 * (1 - (1 - alpha) ** 2), abs=1e-7)
    # after a gap in the stream (> 3 control periods) the filter restarts from the new sample
    guarded.step(2 * DT + 0.1, state({12: -0.2}))
    assert guarded.core.slots[0].proprio.q[12] == pytest.approx(float(np.float32(-0.2)), abs=1e-7)


def test_an_out_of_range_action_is_clipped_before_it_becomes_a_target() -> None:
    a = action(waist_yaw=3.0, left_knee=0.5)
    guard = GuardCfg(action_clip=1.0, max_target_step=0.0)
    (cmd, *_), _ = run_policy(rt(FixedPolicy(a), guard), 1)
    (raw, *_), _ = run_policy(rt(FixedPolicy(a), None), 1)
    scale = g1.ACTION_SCALE
    assert cmd.q[12] == pytest.approx(scale[12] * 1.0, abs=1e-6)  # clipped to +1 action unit
    assert raw.q[12] == pytest.approx(scale[12] * 3.0, abs=1e-6)  # unguarded: the full action
    assert cmd.q[3] == raw.q[3] == pytest.approx(g1.DEFAULT_POSE[3] + 0.5 * scale[3], abs=1e-6)  # in range
    loop = rt(FixedPolicy(a), guard)
    run_policy(loop, 1)
    assert loop.core.slots[0].builder.prev_action[12] == 1.0  # the policy sees what was commanded
    assert loop.core.guard_counters()["clipped_action"] == 1


def test_observations_are_clipped_and_a_non_finite_one_damps() -> None:
    policy = FixedPolicy(action(), needs_obs=True)
    loop = rt(policy, GuardCfg(obs_clip=50.0))
    builder = loop.core.slots[0].builder
    real_actor = builder.actor

    def loud(p, frame):  # type: ignore[no-untyped-def]
        obs = real_actor(p, frame).copy()
        obs[0], obs[1] = 1e6, -75.0
        return obs

    builder.actor = loud  # type: ignore[method-assign]
    run_policy(loop, 1)
    seen = policy.seen[-1]
    assert seen is not None and seen.dtype == np.float32 and seen[0] == 50.0 and seen[1] == -50.0
    assert seen[2] == real_actor(loop.core.slots[0].proprio, 0)[2]  # others untouched
    builder.actor = lambda p, frame: np.full(len(seen), np.nan, np.float32)  # type: ignore[method-assign]
    out = loop.step(1.0, state())
    assert loop.core.mode().value == "damping" and loop.core.slots[0].safety.fault.value == "bad_action"
    assert out.cmd is not None and np.all(out.cmd.kp[:29] == 0) and len(policy.seen) == 1  # not run on NaN
    assert loop.core.guard_counters() == {"clipped_obs": 1, "clipped_action": 0, "bad_obs": 1, "rate_limited": 0}


def test_a_target_jump_is_rate_limited_per_command() -> None:
    a = action(left_knee=1.0)  # +0.35 rad from hold in one policy step
    cmds, _ = run_policy(rt(FixedPolicy(a), GuardCfg(max_target_step=0.05)), 12)
    knee = np.array([c.q[3] for c in cmds], np.float64)
    goal = g1.DEFAULT_POSE[3] + g1.ACTION_SCALE[3]
    assert knee[0] == pytest.approx(g1.DEFAULT_POSE[3] + 0.05, abs=1e-6)
    assert np.abs(np.diff(np.r_[g1.DEFAULT_POSE[3], knee])).max() <= 0.05 + 1e-6
    assert knee[-1] == pytest.approx(goal, abs=1e-6)  # 7 commands of 0.05 rad, then there
    raw, _ = run_policy(rt(FixedPolicy(a), None), 1)
    assert raw[0].q[3] == pytest.approx(goal, abs=1e-6)  # unguarded: the whole jump at once


def test_start_is_refused_far_from_the_default_pose_until_the_operator_starts_again() -> None:
    loop = rt(FixedPolicy(action()), GuardCfg(start_max_pose_error=0.5))
    far = state({3: 0.8})
    out = loop.step(0.0, far)
    assert loop.core.mode().value == "wait" and out.cmd is None  # nothing commanded: the motors stay off
    assert "left_knee_joint is 0.80 rad" in loop.core.refusal()
    assert control_status(loop.core, 1, 0.0).fault == "start_refused"
    loop.step(DT, state())  # placed near the default: still no motion by itself
    assert loop.core.mode().value == "wait"
    loop.on_control(2 * DT, [Operator(action="start", source="test")])
    assert loop.core.mode().value == "policy" and loop.core.refusal() == ""
    assert loop.core.faults() == {"start_refused": 1}
    # near the default (0.3 rad off): accepted at once, the ramp starts from there
    near = rt(FixedPolicy(action()), GuardCfg(start_max_pose_error=0.5), ramp=1.0)
    out = near.step(0.0, state({3: 0.3}))
    assert near.core.mode().value == "ramp" and out.cmd is not None
    assert out.cmd.q[3] == pytest.approx(g1.DEFAULT_POSE[3] + 0.3, abs=1e-6)
    # unguarded (lockstep's core): today's behaviour, the ramp starts from anywhere
    plain = rt(FixedPolicy(action()), None)
    plain.step(0.0, far)
    assert plain.core.mode().value == "hold"


def test_start_is_refused_on_a_stale_first_state_and_taken_on_the_next_fresh_one() -> None:
    loop = rt(FixedPolicy(action()), GuardCfg(start_max_age=0.05), ramp=1.0)
    loop.step(0.0, state(), state_age=0.2)
    assert loop.core.mode().value == "wait" and "200 ms old" in loop.core.refusal()
    loop.step(DT, state(), state_age=0.001)
    assert loop.core.mode().value == "ramp"


# -- the realtime loop as `ddc control` builds it -----------------------------------------------------

def test_dry_run_computes_every_command_and_publishes_none() -> None:
    for dry in (True, False):
        loop = realtime_loop(ControlCfg(dry_run=dry, autostart=True, safety=SafetyCfg(ramp_time=0.05)))
        published: list[LowCmd] = []
        computed = 0
        for k in range(60):
            out = loop.step(k * DT, state(tick=k))
            if out.cmd is not None:
                computed += 1
                assert loop.send(out.cmd, published.append) is not dry
        assert loop.core.mode().value == "policy" and computed == 60
        if dry:
            assert published == [] and loop.gate.withheld == 60 and loop.gate.sent == 0
            assert loop.gate.recent[-1].reserve[0] == 59  # kept for the log
            node = SimpleNamespace(drop_counts={"lowstate": 0})
            line = _status_line(loop, node, 60 * DT)  # type: ignore[arg-type]
            assert line.startswith("[DRY RUN] mode policy | fault - | state 2 ms") and "withheld 60" in line
        else:
            assert len(published) == 60 and loop.gate.sent == 60 and loop.gate.withheld == 0


def test_remote_start_runs_the_policy_and_b_estops_until_an_operator_reset() -> None:
    loop = realtime_loop(ControlCfg(safety=SafetyCfg(ramp_time=0.0)))
    core = loop.core
    now = 0.0

    def press(*buttons: str) -> LowCmd | None:
        nonlocal now
        now += DT
        return loop.step(now, state(buttons=buttons)).cmd

    press()
    assert core.mode().value == "hold"
    press("start")
    assert core.mode().value == "policy"
    press("start")  # held: fires once
    assert loop.remote_actions == {"start": 1}
    press()
    cmd = press("B")
    assert core.mode().value == "damping" and core.slots[0].safety.fault.value == "estop"
    assert cmd is not None and np.all(cmd.kp[:29] == 0) and np.all(cmd.kd[:29] > 0)
    press()
    press("start")  # refused while the e-stop is latched
    assert core.mode().value == "damping" and "e-stop" in core.refusal()
    loop.on_control(now, [Episode(episode_id="e", clip_id="hold", seed=0, support_side="left", start_frame=0)])
    assert core.mode().value == "damping"  # a new episode does not clear it either
    loop.on_control(now, [Operator(action="reset", source="test")])
    assert core.mode().value == "hold" and core.refusal() == ""  # reset: ramp, hold, wait for a start
    press()
    press("start")
    assert core.mode().value == "policy"
    press("L1", "A")  # damp: recoverable with start
    assert core.mode().value == "damping" and core.slots[0].safety.fault.value == "damp"
    press()
    press("start")
    assert core.mode().value == "policy"
    assert loop.remote_actions == {"start": 4, "estop": 1, "damp": 1}
    assert core.faults() == {"estop": 1, "damp": 1}


def test_operator_damp_and_estop_messages() -> None:
    loop = realtime_loop(ControlCfg(safety=SafetyCfg(ramp_time=0.0), remote=False))
    loop.step(0.0, state())
    loop.on_control(DT, [Operator(action="start", source="t"), Operator(action="damp", source="t")])
    assert loop.core.mode().value == "damping"
    loop.on_control(2 * DT, [Operator(action="start", source="t")])
    assert loop.core.mode().value == "policy"
    loop.on_control(3 * DT, [Operator(action="estop", source="t"), Operator(action="start", source="t")])
    assert loop.core.mode().value == "damping"
    loop.step(4 * DT, state(buttons=("start",)))  # remote off: its buttons are ignored
    assert loop.core.mode().value == "damping" and loop.remote_actions == {}


def test_the_config_switches_the_safeguards_and_lockstep_never_has_them() -> None:
    args = parse_role(ControlCfg, ["--guard.max-target-step", "0.1", "--guard.waist-cutoff-hz", "0", "--dry-run",
                                   "--no-remote"], prog="ddc control", description="")
    cfg = args.cfg
    assert cfg.guard.max_target_step == 0.1 and cfg.guard.waist_cutoff_hz == 0.0 and cfg.dry_run and not cfg.remote
    loop = realtime_loop(cfg)
    assert loop.gate.dry_run and loop.remote is None and loop.core.slots[0].guard is not None
    off = realtime_loop(ControlCfg(guard=GuardCfg(enabled=False)))
    assert off.core.slots[0].guard is None and off.core.slots[0].safety.start_guard is None
    lockstep = lockstep_loop(ControlCfg(mode="lockstep"))
    batch = SimEnv().lowstate()
    from ddc.schemas.messages import LowStateBatch

    lockstep.on_states(crc.with_crc(LowStateBatch.from_messages([batch])))
    assert lockstep.core is not None and lockstep.core.guard is None
    with pytest.raises(ValueError, match="dry-run"):
        ControlCfg(mode="lockstep", dry_run=True)


def test_the_estop_outranks_faults_and_a_reset_far_from_default_waits_for_start() -> None:
    from ddc.controller.safety import SafetyMachine

    upright, tipped = np.array([1.0, 0.0, 0.0, 0.0]), np.array([math.cos(0.7), math.sin(0.7), 0.0, 0.0])
    sm = SafetyMachine(cfg=SafetyCfg(ramp_time=0.0), start_guard=GuardCfg())
    sm.on_state(0.0, g1.DEFAULT_POSE, upright)
    sm.estop(0.01)
    sm.on_state(0.02, g1.DEFAULT_POSE, tipped)  # 1.4 rad tilt while e-stopped
    assert sm.fault is not None and sm.fault.value == "estop" and sm.faults == {"estop": 1}
    sm.reset(0.03)  # an episode's reset
    assert sm.mode.value == "damping" and sm.estopped
    far = g1.DEFAULT_POSE.copy()
    far[18] -= 0.9  # the left elbow hangs straight
    sm.on_state(0.04, far, upright)
    sm.operator_reset(0.05)
    assert sm.mode.value == "damping" and not sm.estopped and "left_elbow_joint" in sm.refusal
    sm.on_state(0.06, g1.DEFAULT_POSE, upright)  # placed: still damping until the operator says so
    assert sm.mode.value == "damping"
    sm.start(0.07)
    assert sm.mode.value == "policy" and sm.fault is None and sm.refusal == ""
