"""The controller's two loops as pure cores around `ControllerCore` — messages in, messages out, no Zenoh.

- `LockstepLoop`: a `LowStateBatch` of a lockstep sim worker in, one stamped `LowCmdBatch` out; the
  episode/epoch bookkeeping is the controller side of the lockstep protocol (`runtime.lockstep.ControlSync`):
  a batch waits for the episodes it depends on, and each episode starts with the first state of its epoch.
  Time is the simulated time (one control period per answered batch), so a run is deterministic. An
  episode of a clip ends with its clip: a batch in which every env is past its clip's last frame is not
  answered, so a finished pair blocks (the sim steps only on commands) until the next episodes arrive
  (``hold`` / ``stand`` and an operator ``reset`` are open-ended: answered for as long as they run).
- `RealtimeLoop`: the robot's loop — each `LowState` answered at once with a `LowCmd`, the policy at the
  control rate and the commands in between repeating its targets, operator start / stop / damp / e-stop
  / reset (from `Operator` messages and from the wireless-remote bytes of each state), new episodes,
  and ``autostart``; commands leave through a `CommandGate` (``--dry-run``: computed, counted, none
  sent). Time is the caller's clock. `realtime_loop` builds it with the deploy safeguards
  (`controller.guard`) of the config.

The Zenoh node (`controller.node`) only moves messages between these and its topics.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ddc.controller.config import ControlCfg
from ddc.controller.core import ControllerCore
from ddc.controller.guard import CommandGate, GuardCfg
from ddc.controller.policies import load_policy
from ddc.controller.safety import Mode
from ddc.motions.clip import MotionError
from ddc.motions.reference import Reference, resolve_reference
from ddc.robot.remote import RemoteMapper, decode_remote
from ddc.runtime.histogram import LogHistogram
from ddc.runtime.lockstep import ControlSync
from ddc.schemas import crc
from ddc.schemas.build import LOCKSTEP_EPOCH_WORD, LOCKSTEP_TICK_WORD, lockstep_stamp
from ddc.schemas.messages import ControlStatus, Episode, LowCmd, LowCmdBatch, LowState, LowStateBatch, Operator

__all__ = ["Answer", "EpisodeRejects", "LockstepLoop", "RealtimeLoop", "control_status", "episode_reference",
           "lockstep_loop", "make_core", "realtime_loop", "tracked_reference"]

log = logging.getLogger("ddc.control")

_FAULTS = ("stale_state", "tilt", "bad_action")
REFERENCE_CACHE = 64
"""Clips whose references a lockstep loop keeps resolved."""
OPEN_ENDED_CLIPS = ("hold", "stand", "")
"""Clip ids of episodes without an end (the default stand held): a lockstep pair runs them until told."""


def make_core(cfg: ControlCfg, num_envs: int, reference: Reference | None = None, *,
              guard: GuardCfg | None = None) -> ControllerCore:
    """The controller core a config describes, for ``num_envs`` envs (``guard``: with those deploy
    safeguards; the lockstep loop never passes one)."""
    return ControllerCore(policy=load_policy(cfg.policy, balance=cfg.balance), num_envs=num_envs,
                          safety_cfg=cfg.safety, reference=reference,
                          noise=cfg.noise if cfg.protocol == "noisy" else None, guard=guard)


def realtime_loop(cfg: ControlCfg) -> RealtimeLoop:
    """The realtime loop a config describes: one robot, the deploy safeguards of ``cfg.guard`` (unless
    ``--guard.enabled False``), the dry-run gate, the remote's buttons (unless ``--no-remote``)."""
    def resolve(clip: str) -> Reference:
        return resolve_reference(clip, cfg.motions or None)

    core = make_core(cfg, 1, resolve(cfg.clip), guard=cfg.guard if cfg.guard.enabled else None)
    return RealtimeLoop(core, resolve, autostart=cfg.autostart, gate=CommandGate(cfg.dry_run),
                        remote=RemoteMapper() if cfg.remote else None)


def lockstep_loop(cfg: ControlCfg) -> LockstepLoop:
    """The lockstep core a config describes (its K is taken from the first state batch)."""
    return LockstepLoop(lambda k: make_core(cfg, k), lambda clip: tracked_reference(clip, cfg.motions or None))


def tracked_reference(clip_id: str, motions_dir: str | None = None) -> Reference:
    """`resolve_reference` — the same `Reference`, bit for bit — without deriving the whole clip.

    A controller tracks a clip's joint positions, their velocities, the root pose and the support flags;
    `motions.clip.Clip.reference` takes the velocities from the clip's `Clip.derived`, which also runs
    forward kinematics over every frame for the keypoints, bodies and CoM (≈ 0.3 s per 249-frame clip:
    in noisy scoring ≈ 15 % of a controller's CPU). Here the velocities are the same central
    differences (`np.gradient` at the clip's rate, as `motions.clip.derive` takes them) and nothing else
    is derived; a clip already derived gives its own reference (tests/controller/test_reference_cache.py
    checks that the two agree)."""
    if clip_id in OPEN_ENDED_CLIPS:
        return resolve_reference(clip_id, motions_dir)
    from ddc.motions.dataset import open_motion_set

    clip = open_motion_set(motions_dir).clip(clip_id)
    if "derived" in vars(clip) or clip.num_frames < 2:  # derived already (or too short to difference)
        return clip.reference()
    return Reference(joint_pos=clip.joint_pos.copy(), joint_vel=np.gradient(clip.joint_pos, 1.0 / clip.fps, axis=0),
                     root_quat=clip.root_quat.copy(), root_pos=clip.root_pos.copy(),
                     support=clip.support.astype(np.float64), clip_id=clip.clip_id, ss_window=clip.ss_window)


@dataclass
class EpisodeRejects:
    """Episodes the controller refused (unknown clip, no motion set, malformed), never crashing the loop."""

    count: int = 0
    last: str = ""
    """The last one: which episode and why (the status message carries it)."""

    def reject(self, ep: Episode, why: str) -> None:
        self.count += 1
        self.last = f"episode {ep.episode_id!r} (clip {ep.clip_id!r}): {why}"
        log.warning("rejected %s", self.last)


def episode_reference(ep: Episode, resolve: Callable[[str], Reference], num_envs: int) -> Reference | str:
    """The reference of an episode's clip, or why the episode must be refused: its env out of range, its
    clip not in the motion set (or no motion set), its start frame past the clip's end."""
    if ep.env >= num_envs:
        return f"env {ep.env}, but this controller has {num_envs} env(s)"
    try:
        ref = resolve(ep.clip_id)
    except (MotionError, LookupError, OSError, ValueError) as exc:
        return f"{type(exc).__name__}: {exc}"
    if ref.num_frames > 1 and ep.start_frame >= ref.num_frames:
        return f"start frame {ep.start_frame} past the clip's {ref.num_frames} frames"
    return ref


def control_status(core: ControllerCore, states_received: int, now: float, env: int = 0, *, superseded: int = 0,
                   rejects: EpisodeRejects | None = None) -> ControlStatus:
    """The status message of env ``env`` (``superseded``: states never looked at for newer ones;
    ``rejects``: the refused episodes)."""
    slot = core.slots[env]
    sm = slot.safety
    fault_time = next((t for t, _, to in reversed(sm.transitions) if to == "damping"), -1.0) if sm.fault else -1.0
    d = core.drops
    return ControlStatus(
        time=float(now),
        mode=sm.mode.value,
        fault=sm.fault.value if sm.fault else ("start_refused" if sm.refusal else ""),
        fault_time=float(fault_time),
        last_state_time=-1.0 if sm.last_state_time is None else float(sm.last_state_time),
        fault_counts=np.array([sm.faults.get(f, 0) for f in _FAULTS], np.int64),
        state_drops=np.array([d.undecodable, d.crc, d.non_finite, d.bad_quaternion], np.int64),
        states_received=states_received,
        commands_sent=core.commands_sent,
        policy_steps=core.policy_steps,
        frame=int(slot.frame),
        episode_id=slot.episode_id,
        superseded=int(superseded),
        repeated=int(d.repeated),
        stalls=int(sm.stalls),
        episodes_rejected=0 if rejects is None else rejects.count,
        rejected="" if rejects is None else rejects.last,
    )


@dataclass(frozen=True)
class Answer:
    """The controller's answer to one lockstep state batch."""

    now: float
    """Simulated time of the answered states (s)."""
    cmds: LowCmdBatch | None
    """The stamped commands, CRCs set; None when some env had nothing to send (no mode machine yet)."""


class LockstepLoop:
    """LowStateBatch → stamped LowCmdBatch for a lockstep sim worker's K envs."""

    def __init__(self, make_core: Callable[[int], ControllerCore], resolve: Callable[[str], Reference]) -> None:
        """Args:
            make_core: a fresh core for K envs (called on the first batch, and if K changes).
            resolve: the reference of an episode's clip id.
        """
        self._make_core = make_core
        self._resolve = resolve
        self._refs: OrderedDict[str, Reference] = OrderedDict()
        self.core: ControllerCore | None = None
        self.sync: ControlSync[LowStateBatch, tuple[Episode, Reference]] = ControlSync()
        self.sim_time = 0.0
        self.compute_us = LogHistogram()
        """The core's compute time per answered batch (µs), in a fixed-size histogram."""
        self.rejects = EpisodeRejects()
        """Episodes refused (unknown clip, no motion set, env out of range, start past the clip's end)."""
        self.ends: dict[int, int | None] = {}
        """Per env: the tick (of its epoch) at which its episode is over (its clip's frames from the start
        frame), None when open-ended (a stand held, an operator reset); an env never given one is open."""
        self.answered = 0
        """State batches answered."""
        self.finished = 0
        """State batches left unanswered because every env's episode was over (the pair then idles)."""

    def on_episode(self, ep: Episode) -> Answer | None:
        """A new episode for env ``ep.env``; the answer to a held batch it releases, if any. A bad episode
        is refused (`rejects`) and changes nothing."""
        ref = episode_reference(ep, self.reference, self.core.num_envs if self.core is not None else 2**32)
        if isinstance(ref, str):
            self.rejects.reject(ep, ref)
            return None
        self.sync.on_episode(ep.env, (ep, ref))
        held = self.sync.release()
        return None if held is None else self._answer(held)

    def on_reset_all(self) -> None:
        """The worker reset every env (operator ``reset``): a new epoch each."""
        if self.core is not None:
            self.sync.on_reset_all(self.core.num_envs)
            self.ends = dict.fromkeys(range(self.core.num_envs))

    def on_states(self, batch: LowStateBatch) -> Answer | None:
        """A state batch; its answer, or None if it waits for an episode or every env's episode is over."""
        if self.core is None or self.core.num_envs != batch.k:
            self.core = self._make_core(batch.k)
        if not self.sync.offer(batch, batch.reserve[:, LOCKSTEP_EPOCH_WORD]):
            return None
        return self._answer(batch)

    def reference(self, clip_id: str) -> Reference:
        """The reference of a clip, resolved once for the last `REFERENCE_CACHE` clips: the envs and the
        episodes (seeds) of one clip share one object, and so the per-clip tables policies derive from it."""
        ref = self._refs.get(clip_id)
        if ref is None:
            ref = self._refs[clip_id] = self._resolve(clip_id)
            while len(self._refs) > REFERENCE_CACHE:
                self._refs.popitem(last=False)
        self._refs.move_to_end(clip_id)
        return ref

    def over(self, batch: LowStateBatch) -> bool:
        """Whether every env of ``batch`` is past the end of its episode (the batch is then not answered)."""
        ticks = batch.reserve[:, LOCKSTEP_TICK_WORD]
        for env in range(batch.k):
            end = self.ends.get(env)
            if end is None or int(ticks[env]) < end:
                return False
        return True

    def _answer(self, batch: LowStateBatch) -> Answer | None:
        core = self.core
        assert core is not None
        refs = []
        for env, (ep, ref) in self.sync.take(batch.reserve[:, LOCKSTEP_EPOCH_WORD]):
            if env >= core.num_envs:  # came before the first batch told K
                self.rejects.reject(ep, f"env {env}, but this controller has {core.num_envs} env(s)")
                continue
            refs.append((env, ep, ref))
        for env, ep, ref in refs:
            self.ends[env] = None if ep.clip_id in OPEN_ENDED_CLIPS else max(1, ref.num_frames - ep.start_frame)
        if self.over(batch):
            self.finished += 1
            return None
        now = self.sim_time
        core.on_lowstate_batch(now, batch, crc.crc_ok(batch))  # one vectorized CRC and check for the K states
        for env, ep, ref in refs:
            core.start_episode(now, env, ref, start_frame=ep.start_frame,
                               episode_id=ep.episode_id, skip_ramp=True, seed=int(ep.seed))
        c0 = time.perf_counter()
        cmds = core.step_batch(now, batch.reserve)
        self.compute_us.append((time.perf_counter() - c0) * 1e6)
        self.sim_time += core.safety_cfg.control_period
        self.answered += 1
        return Answer(now=now, cmds=cmds)


@dataclass
class RealtimeOut:
    """What one wake-up of the realtime loop sends."""

    cmd: LowCmd | None = None
    """The command to publish (None: nothing may be sent now)."""
    policy_ran: bool = False
    """The policy stepped this wake-up (the control rate): publish a status then."""
    compute_us: float = 0.0
    """The core's compute time of a policy step (µs)."""


@dataclass
class RealtimeLoop:
    """One robot's LowState → LowCmd loop: every state answered, the policy at the control rate."""

    core: ControllerCore
    resolve: Callable[[str], Reference]
    """The reference of an episode's clip id."""
    autostart: bool = False
    """Start the policy as soon as the ramp ends (otherwise on an operator ``start``)."""
    last_policy: float = -np.inf
    started: bool = False
    superseded: int = 0
    """States not looked at because newer ones had arrived before the loop got to them: older than the
    newest valid one, or than the ``lookback`` newest (a state is exactly one of: answered, invalid —
    counted in ``core.drops`` by reason — or superseded)."""
    lookback: int = 64
    """At most this many of the newest queued states are examined per wake-up (newest first); the older
    ones are superseded unexamined. Bounds what a flood costs per wake-up: at the robot's 500 Hz a good
    state is among the 64 newest unless the flood runs above 30 kHz."""
    states_received: int = 0
    gate: CommandGate = field(default_factory=lambda: CommandGate(False))
    """Where commands leave (`send`): a dry-run gate keeps and counts them instead."""
    remote: RemoteMapper | None = None
    """The wireless remote's default mapping, read from each state (None: the remote is ignored)."""
    remote_bad: int = 0
    """States whose remote bytes did not decode (ignored for the remote, the state itself is used)."""
    remote_actions: dict[str, int] = field(default_factory=dict)
    """Remote button actions taken, by action."""
    rejects: EpisodeRejects = field(default_factory=EpisodeRejects)
    """Episodes refused (unknown clip, no motion set, malformed); the loop goes on with its reference."""
    chosen: int = -1
    """Index, in the last `on_states` call, of the state it returned (-1: none was valid)."""
    repeat_window: int = 256
    """Raw payloads remembered: one identical to any of the last this many looked at is a replay (the
    robot's tick always advances), refused without decoding (``drops.repeated``)."""
    _period: float = field(init=False)
    _validated: LowState | None = field(init=False, default=None)
    _recent: OrderedDict[bytes, None] = field(init=False, default_factory=OrderedDict)

    def __post_init__(self) -> None:
        self._period = self.core.safety_cfg.control_period

    def operator(self, now: float, action: str, source: str = "") -> bool:
        """One operator action (an `Operator` message's, or a remote button's); False for ``shutdown``.
        ``band_on`` / ``band_off`` are the sim's and ignored here."""
        if action == "start":
            self.core.start(now)
        elif action == "stop":
            self.core.stop(now)
        elif action == "damp":
            self.core.damp(now)
        elif action == "estop":
            self.core.estop(now)
        elif action == "reset":
            self.core.operator_reset(now)
        elif action == "shutdown":
            return False
        if action in ("damp", "estop", "reset") or self.core.refusal():
            log.warning("operator %s (%s): mode %s%s", action, source or "?", self.core.mode().value,
                        f", refused: {self.core.refusal()}" if self.core.refusal() else "")
        return True

    def on_control(self, now: float, msgs: Sequence[Operator | Episode]) -> bool:
        """Operator and episode messages, in order; False if one of them was a shutdown."""
        keep_going = True
        for msg in msgs:
            if isinstance(msg, Operator):
                keep_going = self.operator(now, msg.action, msg.source) and keep_going
            elif isinstance(msg, Episode):
                ref = episode_reference(msg, self.resolve, 1)
                if isinstance(ref, str):
                    self.rejects.reject(msg, ref)
                    continue
                self.core.start_episode(now, 0, ref, start_frame=msg.start_frame,
                                        episode_id=msg.episode_id, skip_ramp=False)
        return keep_going

    def on_states(self, states: Sequence[LowState | bytes],
                  decode: Callable[[bytes], LowState | None] | None = None) -> LowState | None:
        """The states that queued up since the last wake-up: the newest *valid* one is answered, so a
        hiccup never turns into a growing backlog of latency. Validation comes before superseding:
        from the newest back, each invalid state is dropped and counted by reason (`ControllerCore.drops`)
        until a valid one is found; the older ones are superseded and counted. A flood of bad states
        therefore never hides a good one (and at most ``lookback`` are examined per wake-up).

        Items may be raw payloads, decoded here with ``decode`` (None: undecodable, which ``decode``
        counts) only when they are looked at: a superseded one is never decoded, so the cost of a flood
        is bounded by the states that arrive after the newest good one."""
        self.states_received += len(states)
        self.chosen = -1
        oldest = max(0, len(states) - self.lookback)
        for i in range(len(states) - 1, oldest - 1, -1):
            item = states[i]
            if isinstance(item, (bytes, bytearray, memoryview)):
                if decode is None:
                    raise ValueError("RealtimeLoop.on_states: raw payloads need a decode function")
                payload = bytes(item)
                if payload in self._recent:  # a replay: refused at the cost of a hash
                    self.core.drops.repeated += 1
                    continue
                self._recent[payload] = None
                if len(self._recent) > self.repeat_window:
                    self._recent.popitem(last=False)
                st = decode(payload)
                if st is None:
                    continue
            else:
                st = item
            if self.core.check_lowstate(st):
                self.superseded += i
                self.chosen = i
                self._validated = st
                return st
        self.superseded += oldest
        return None

    def send(self, cmd: LowCmd, publish: Callable[[LowCmd], None]) -> bool:
        """Publish a command through the gate; False if it was withheld (dry run)."""
        sent = self.gate(cmd, publish)
        if not sent:
            log.debug("dry run: withheld command, mode %s, q %s", self.core.mode().value,
                      np.array2string(np.asarray(cmd.q[:29]), precision=3))
        return sent

    def _remote(self, now: float, state: LowState) -> None:
        if self.remote is None:
            return
        try:
            action = self.remote(decode_remote(state.wireless_remote))
        except ValueError:
            self.remote_bad += 1
            return
        if action is not None:
            self.remote_actions[action] = self.remote_actions.get(action, 0) + 1
            self.operator(now, action, "remote")

    def step(self, now: float, state: LowState | None, *, state_age: float = 0.0) -> RealtimeOut:
        """One wake-up at ``now``, with the newest state (or None when none came), received ``state_age``
        seconds before ``now``."""
        core = self.core
        stamp = None
        if state is not None:
            validated, self._validated = state is self._validated, None
            if core.on_lowstate(now, state, age=state_age, validated=validated):
                self._remote(now, state)
            stamp = lockstep_stamp(int(state.tick), 0)  # echoed: lets `ddc bench loop` pair commands with states
        if self.autostart and not self.started and core.mode() is Mode.HOLD:
            core.start(now)
            self.started = True
        mode_before = core.mode()
        core.tick_safety(now)
        due = now - self.last_policy >= self._period - 1e-4
        if state is None and core.mode() is mode_before and not due:
            return RealtimeOut()
        c0 = time.perf_counter()
        cmds = core.step(now, run_policy=due, stamps=None if stamp is None else [stamp])
        out = RealtimeOut(cmd=cmds[0], policy_ran=due)
        if due:
            self.last_policy = now
            out.compute_us = (time.perf_counter() - c0) * 1e6
        return out
