"""The controller's pure core: LowState in, LowCmd out, for K envs — no Zenoh here.

`ControllerCore` validates each incoming `LowState` (CRC, DoF slots, finite values, unit quaternion;
a bad one is dropped and counted, the loop goes on), feeds the safety state machine, builds the actor
observation with the one `ObservationBuilder`, runs the policy (batched over envs when the runner
supports it) and writes `LowCmd`s with the robot's ``mode_machine`` echoed and the CRC set.

With a `GuardCfg` (the realtime loop's deploy safeguards, `controller.guard`) each env also gets a
`SlotGuard`: the waist encoders low-passed as each state arrives, the actor observation and the action
clipped at each policy step (a NaN/Inf observation → the bad-action fault), every command's position
targets rate-limited, and the start check on every ramp. Without one (lockstep scoring) none of that
runs and the commands are bit for bit what they were.

The loops around it (`controller.loops`: lockstep and realtime) drive it; the Zenoh node (`controller.node`)
only moves messages between those loops and its topics.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from ddc.controller.guard import GuardCfg, SlotGuard
from ddc.controller.noise import NoiseCfg, ObservationNoise
from ddc.controller.obs import ObservationBuilder, Proprio
from ddc.controller.policies import Policy, StepInput
from ddc.controller.safety import Mode, MotorTargets, SafetyCfg, SafetyMachine
from ddc.motions.reference import Reference
from ddc.robot import g1
from ddc.schemas import crc
from ddc.schemas.build import lowcmd_batch_from_targets, lowcmd_from_targets
from ddc.schemas.messages import LowCmd, LowCmdBatch, LowState, LowStateBatch


@dataclass
class StateDrops:
    """LowStates the controller refused, by reason."""

    undecodable: int = 0
    crc: int = 0
    non_finite: int = 0
    bad_quaternion: int = 0
    repeated: int = 0
    """Payloads identical to one seen moments before (a replay: the robot's tick always advances),
    refused without decoding."""

    def total(self) -> int:
        return self.undecodable + self.crc + self.non_finite + self.bad_quaternion + self.repeated


def validate_lowstate(st: LowState, *, crc_checked: bool = False) -> str | None:
    """Why a decoded LowState must be dropped, or None if it is usable (``crc_checked``: the CRC was
    verified already, e.g. for a whole batch at once)."""
    if not crc_checked and not crc.crc_ok(st):
        return "crc"
    quat = st.imu_quaternion
    if not np.isfinite(np.concatenate((st.q, st.dq, st.imu_gyroscope, quat))).all():  # one pass, not four
        return "non_finite"
    if abs(math.sqrt(quat.dot(quat)) - 1.0) > 1e-3:  # np.linalg.norm's sqrt(q·q)
        return "bad_quaternion"
    return None


def proprio_of(st: LowState) -> Proprio:
    n = g1.NUM_DOF
    return Proprio(
        q=np.asarray(st.q[:n], dtype=np.float64),
        dq=np.asarray(st.dq[:n], dtype=np.float64),
        gyro=np.asarray(st.imu_gyroscope, dtype=np.float64),
        quat=np.asarray(st.imu_quaternion, dtype=np.float64),
    )


@dataclass
class EnvSlot:
    """Per-env state of the controller."""

    safety: SafetyMachine
    builder: ObservationBuilder
    reference: Reference
    frame: int = 0
    mode_machine: int | None = None
    proprio: Proprio | None = None
    episode_id: str = ""
    noise: ObservationNoise | None = None
    guard: SlotGuard | None = None


@dataclass
class ControllerCore:
    """LowState → LowCmd for K envs."""

    policy: Policy
    num_envs: int = 1
    safety_cfg: SafetyCfg = field(default_factory=SafetyCfg)
    reference: Reference | None = None
    noise: NoiseCfg | None = None
    """The noisy protocol's observation corruption (None: clean). Seeded per episode."""
    guard: GuardCfg | None = None
    """The deploy safeguards (realtime; None: none, as in lockstep scoring)."""
    slots: list[EnvSlot] = field(init=False)
    _last_targets: dict[int, MotorTargets] = field(init=False, default_factory=dict)
    drops: StateDrops = field(default_factory=StateDrops)
    commands_sent: int = 0
    policy_steps: int = 0

    def __post_init__(self) -> None:
        ref = self.reference or Reference.hold()
        builder0 = ObservationBuilder(reference=ref)
        self.slots = []
        for i in range(self.num_envs):
            builder = builder0 if i == 0 else ObservationBuilder(reference=ref, dyncom=builder0.dyncom)
            noise = ObservationNoise(self.noise) if self.noise is not None else None
            guard = SlotGuard(self.guard) if self.guard is not None else None
            self.slots.append(EnvSlot(safety=SafetyMachine(cfg=self.safety_cfg, start_guard=self.guard),
                                      builder=builder, reference=ref, noise=noise, guard=guard))

    # -- inputs ---------------------------------------------------------------------------------
    def check_lowstate(self, st: LowState, *, crc_checked: bool = False) -> bool:
        """Validate one LowState; a bad one is counted in `drops` by reason. True if it is usable."""
        reason = validate_lowstate(st, crc_checked=crc_checked)
        if reason is not None:
            setattr(self.drops, reason, getattr(self.drops, reason) + 1)
            return False
        return True

    def on_lowstate(self, now: float, st: LowState, env: int = 0, *, crc_checked: bool = False,
                    age: float = 0.0, validated: bool = False) -> bool:
        """Take one LowState (received ``age`` seconds before ``now``); returns False if it was dropped
        (``validated``: `check_lowstate` passed it already)."""
        if not validated and not self.check_lowstate(st, crc_checked=crc_checked):
            return False
        self._take(now, env, proprio_of(st), int(st.mode_machine), age)
        return True

    def on_lowstate_batch(self, now: float, batch: LowStateBatch, crc_good: npt.NDArray[np.bool_]) -> None:
        """Take the K LowStates of a lockstep batch at once (env i from row i; ``crc_good``: the batch's
        per-env CRC verdicts): the checks of `validate_lowstate` and the float64 conversion for the whole
        batch, no per-env message objects."""
        n = g1.NUM_DOF
        finite = np.asarray(np.isfinite(batch.q).all(axis=1) & np.isfinite(batch.dq).all(axis=1)
                            & np.isfinite(batch.imu_gyroscope).all(axis=1)
                            & np.isfinite(batch.imu_quaternion).all(axis=1))
        q = batch.q[:, :n].astype(np.float64)
        dq = batch.dq[:, :n].astype(np.float64)
        gyro = batch.imu_gyroscope.astype(np.float64)
        quat = batch.imu_quaternion.astype(np.float64)
        machines = batch.mode_machine.tolist()
        quat_off = np.abs(np.sqrt(np.einsum("ki,ki->k", batch.imu_quaternion, batch.imu_quaternion)) - 1.0) > 1e-3
        for i in range(batch.k):
            if not crc_good[i]:
                self.drops.crc += 1
            elif not finite[i]:
                self.drops.non_finite += 1
            elif quat_off[i]:
                self.drops.bad_quaternion += 1
            else:
                self._take(now, i, Proprio(q=q[i], dq=dq[i], gyro=gyro[i], quat=quat[i]), machines[i], 0.0)

    def _take(self, now: float, env: int, proprio: Proprio, mode_machine: int, age: float) -> None:
        slot = self.slots[env]
        slot.mode_machine = mode_machine
        if slot.guard is not None:
            last = slot.safety.last_state_time
            gap = last is not None and now - last > self.safety_cfg.stale_periods * self.safety_cfg.control_period
            q, dq = slot.guard.state(proprio.q, proprio.dq, gap=gap)
            proprio = dataclasses.replace(proprio, q=q, dq=dq)
        slot.proprio = proprio
        slot.safety.on_state(now, proprio.q, proprio.quat, age=age)

    def start_episode(self, now: float, env: int, reference: Reference, *, start_frame: int = 0,
                      episode_id: str = "", skip_ramp: bool = True, seed: int = 0) -> None:
        """A new episode: new reference, previous action cleared, policy (re)started."""
        slot = self.slots[env]
        slot.reference = reference
        slot.frame = start_frame
        self._last_targets.pop(env, None)
        if slot.noise is not None:
            slot.noise.reset(seed)
        if slot.guard is not None:
            slot.guard.waist.reset()
        slot.episode_id = episode_id
        self.policy.reset(env)
        if slot.proprio is not None:
            slot.builder.reset(reference, slot.proprio, start_frame)
        else:
            slot.builder.reference = reference
        slot.safety.policy_requested = True
        slot.safety.reset(now, skip_ramp=skip_ramp)

    def start(self, now: float) -> None:
        """Operator ``start``: every env ramps to the default pose, then runs the policy."""
        for slot in self.slots:
            slot.safety.start(now)

    def stop(self, now: float) -> None:
        """Operator ``stop``: every env leaves the policy (see `SafetyMachine.stop`)."""
        for slot in self.slots:
            slot.safety.stop(now)

    def damp(self, now: float) -> None:
        """Operator ``damp``: every env damps until the next ``start``."""
        for slot in self.slots:
            slot.safety.damp(now)

    def estop(self, now: float) -> None:
        """E-stop (operator or remote): every env damps, latched until `operator_reset`."""
        for slot in self.slots:
            slot.safety.estop(now)

    def operator_reset(self, now: float) -> None:
        """Operator ``reset``: clear e-stops, latched faults and refused starts; ramp, then hold."""
        for slot in self.slots:
            slot.safety.operator_reset(now)

    def refusal(self, env: int = 0) -> str:
        """Why env ``env`` does not start now (a start check or an e-stop), or empty."""
        return self.slots[env].safety.refusal

    def guard_counters(self) -> dict[str, int]:
        """The safeguards' counters summed over envs (empty without safeguards)."""
        out: dict[str, int] = {}
        for slot in self.slots:
            if slot.guard is not None:
                for k, v in slot.guard.counters().items():
                    out[k] = out.get(k, 0) + v
        return out

    def mode(self, env: int = 0) -> Mode:
        """The safety mode of env ``env``."""
        return self.slots[env].safety.mode

    def tick_safety(self, now: float, env: int = 0) -> Mode:
        """Advance env ``env``'s safety machine to ``now`` (stale-state detection, ramp end) without a
        control step; its mode then."""
        return self.slots[env].safety.tick(now)

    def faults(self, env: int = 0) -> dict[str, int]:
        """Faults of env ``env`` so far, by kind."""
        return dict(self.slots[env].safety.faults)

    def transitions(self, env: int = 0) -> list[tuple[float, str, str]]:
        """Mode transitions of env ``env`` so far: (time, from, to)."""
        return list(self.slots[env].safety.transitions)

    # -- output ---------------------------------------------------------------------------------
    def step(self, now: float, *, run_policy: bool = True,
             stamps: list[npt.NDArray[np.uint32]] | None = None, with_crc: bool = True) -> list[LowCmd | None]:
        """One control step for every env: a LowCmd per env (None where nothing may be sent).

        ``run_policy=False`` repeats the last policy targets (the realtime loop's 500 Hz commands between
        50 Hz policy steps) while the safety machine still decides the mode. ``stamps`` (per env, 4 reserve
        words) are echoed in the commands' reserve words (lockstep ticks,
        or the realtime state tick for latency measurement)."""
        out: list[LowCmd | None] = []
        for i, t in enumerate(self._step_targets(now, run_policy)):
            slot = self.slots[i]
            if t is None or slot.mode_machine is None:
                out.append(None)
                continue
            out.append(lowcmd_from_targets(t.q, t.dq, t.kp, t.kd, t.tau, mode_machine=slot.mode_machine,
                                           enable=t.enable, reserve=None if stamps is None else stamps[i],
                                           with_crc=with_crc))
            self.commands_sent += 1
        return out

    def step_batch(self, now: float, stamps: npt.NDArray[np.uint32]) -> LowCmdBatch | None:
        """`step` for a lockstep batch: the K commands as one `LowCmdBatch` (CRCs set, ``stamps`` (K, 4)
        echoed), built from the K targets at once — the same bytes as `step`'s K commands stacked; None
        when some env may not be sent a command."""
        targets = self._step_targets(now, True)
        ts = [t for t in targets if t is not None]
        machines = [slot.mode_machine for slot in self.slots if slot.mode_machine is not None]
        if len(ts) < len(targets) or len(machines) < len(targets):
            return None
        self.commands_sent += len(ts)
        return lowcmd_batch_from_targets(
            np.stack([t.q for t in ts]), np.stack([t.dq for t in ts]), np.stack([t.kp for t in ts]),
            np.stack([t.kd for t in ts]), np.stack([t.tau for t in ts]), mode_machine=machines,
            enable=[t.enable for t in ts], reserve=stamps)

    def _step_targets(self, now: float, run_policy: bool) -> list[MotorTargets | None]:
        """The policy step (if due) and, per env, the motor targets to send now (None: nothing)."""
        modes = [slot.safety.tick(now) for slot in self.slots]
        # a stalled env (short stall) keeps its last targets: the policy never steps on an old state
        active = [i for i, m in enumerate(modes)
                  if m is Mode.POLICY and self.slots[i].proprio is not None and not self.slots[i].safety.stalled]
        if not run_policy:
            active = []
        policy_targets = self._last_targets
        steps: list[StepInput] = []
        for i in active:
            slot = self.slots[i]
            assert slot.proprio is not None
            seen = slot.noise(slot.proprio) if slot.noise is not None else slot.proprio
            obs = slot.builder.actor(seen, slot.frame) if self.policy.needs_obs else None
            if obs is not None and slot.guard is not None:
                try:
                    obs = slot.guard.observation(obs)
                except ValueError:  # NaN/Inf in the observation: the bad-action fault (damping)
                    slot.guard.bad_obs += 1
                    slot.safety.on_action(now, np.array([np.nan]))
                    continue
            steps.append(StepInput(proprio=seen, reference=slot.reference, frame=slot.frame, obs=obs, env=i))
        if steps:
            targets, actions = self.policy.act(steps)
            self.policy_steps += 1
            for i, pt, a in zip([s.env for s in steps], targets, actions):
                slot = self.slots[i]
                if slot.safety.on_action(now, a) and np.all(np.isfinite(pt.q)) and np.all(np.isfinite(pt.tau)):
                    if slot.guard is not None:
                        q, a = slot.guard.action(pt.q, a)
                        pt = dataclasses.replace(pt, q=q)
                    slot.builder.record_action(a)
                    policy_targets[i] = pt
                elif slot.safety.mode is not Mode.DAMPING:
                    slot.safety.on_action(now, np.array([np.nan]))
                slot.frame += 1
        out: list[MotorTargets | None] = []
        for i, slot in enumerate(self.slots):
            t = slot.safety.targets(now, policy_targets.get(i))
            if t is not None and slot.guard is not None and slot.mode_machine is not None:
                measured = None if slot.proprio is None else slot.proprio.q
                t = dataclasses.replace(t, q=slot.guard.target(t.q, slot.safety.mode.value, measured))
            out.append(t)
        return out

    def modes(self) -> list[str]:
        return [slot.safety.mode.value for slot in self.slots]
