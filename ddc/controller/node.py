"""The controller as a Zenoh node: the same process runs against a sim worker or the robot's bridge.

Realtime (plain topics of one robot): every valid `LowState` (500 Hz) is answered at once with a
`LowCmd`; the policy runs at 50 Hz (each 20 ms of robot time) and the command in between repeats its
targets, so the robot's 2 ms loop always has a fresh command. A watchdog wakes the loop when states
stop, so a silent robot still gets damping after 3 control periods. The command echoes the state's
``tick`` in ``reserve[0]`` (ignored by the robot; it lets `ddc bench loop` pair commands with states).

Lockstep (batched topics of a lockstep worker): each `LowStateBatch` is answered with one
`LowCmdBatch` stamped with the states' (tick, epoch). A state whose epoch is newer than the last
`Episode` the controller saw for that env waits until the episode arrives: the reference always
matches the sim's reset.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ddc.controller.config import ControlCfg
from ddc.controller.core import ControllerCore
from ddc.controller.policies import load_policy
from ddc.controller.reference import Reference, resolve_reference
from ddc.controller.safety import Mode
from ddc.runtime.role import stop_event
from ddc.runtime.topics import Node
from ddc.schemas import crc
from ddc.schemas.build import LOCKSTEP_EPOCH_WORD, lockstep_stamp
from ddc.schemas.messages import ControlStatus, Episode, LowCmdBatch, LowState, LowStateBatch, Operator

log = logging.getLogger("ddc.control")


@dataclass
class ControlStats:
    """What the controller reports when it stops."""

    mode: str
    wall_time: float = 0.0
    states_received: int = 0
    commands_sent: int = 0
    policy_steps: int = 0
    state_drops: dict[str, int] = field(default_factory=dict)
    undecodable: dict[str, int] = field(default_factory=dict)
    faults: dict[str, int] = field(default_factory=dict)
    transitions: list[tuple[float, str, str]] = field(default_factory=list)
    final_mode: str = ""
    compute_us: list[float] = field(default_factory=list)
    superseded: int = 0
    """Realtime: LowStates skipped because a newer one had arrived before the loop got to them."""

    def summary(self) -> str:
        comp = np.asarray(self.compute_us) if self.compute_us else np.zeros(1)
        return (
            f"control[{self.mode}] {self.wall_time:.1f} s, {self.states_received} states in, "
            f"{self.commands_sent} commands out, {self.policy_steps} policy steps, {self.superseded} superseded, "
            f"state drops {self.state_drops}, undecodable {self.undecodable}, faults {self.faults}, "
            f"mode {self.final_mode}, compute p50 {np.percentile(comp, 50):.0f} µs / p99 "
            f"{np.percentile(comp, 99):.0f} µs"
        )


def make_core(cfg: ControlCfg, num_envs: int, reference: Reference | None = None) -> ControllerCore:
    return ControllerCore(policy=load_policy(cfg.policy, balance=cfg.balance), num_envs=num_envs,
                          safety_cfg=cfg.safety, reference=reference,
                          noise=cfg.noise if cfg.protocol == "noisy" else None)


def run(cfg: ControlCfg, session: Any, *, stop: threading.Event | None = None) -> ControlStats:
    """Run the loop on an open Zenoh session until ``stop``, ``cfg.duration`` or an operator shutdown."""
    stop = stop_event(stop)
    node = Node(session, robot=cfg.robot_name)
    try:
        if cfg.mode == "realtime":
            return _run_realtime(cfg, node, stop)
        return _run_lockstep(cfg, node, stop)
    finally:
        node.close()


_FAULTS = ("stale_state", "tilt", "bad_action")


def control_status(core: ControllerCore, stats: ControlStats, now: float, env: int = 0) -> ControlStatus:
    """The status message of env ``env``."""
    slot = core.slots[env]
    sm = slot.safety
    fault_time = next((t for t, _, to in reversed(sm.transitions) if to == "damping"), -1.0) if sm.fault else -1.0
    d = core.drops
    return ControlStatus(
        time=float(now),
        mode=sm.mode.value,
        fault=sm.fault.value if sm.fault else "",
        fault_time=float(fault_time),
        last_state_time=-1.0 if sm.last_state_time is None else float(sm.last_state_time),
        fault_counts=np.array([sm.faults.get(f, 0) for f in _FAULTS], np.int64),
        state_drops=np.array([d.undecodable, d.crc, d.non_finite, d.bad_quaternion], np.int64),
        states_received=stats.states_received,
        commands_sent=core.commands_sent,
        policy_steps=core.policy_steps,
        frame=int(slot.frame),
        episode_id=slot.episode_id,
    )


def _finish(stats: ControlStats, core: ControllerCore, node: Node, t0: float) -> ControlStats:
    stats.wall_time = time.perf_counter() - t0
    stats.commands_sent = core.commands_sent
    stats.policy_steps = core.policy_steps
    stats.state_drops = {k: v for k, v in vars(core.drops).items() if v}
    stats.undecodable = node.drop_counts
    stats.faults = dict(core.slots[0].safety.faults)
    stats.transitions = list(core.slots[0].safety.transitions)
    stats.final_mode = ",".join(core.modes())
    return stats


def _run_realtime(cfg: ControlCfg, node: Node, stop: threading.Event) -> ControlStats:
    reference = resolve_reference(cfg.clip, cfg.motions or None)
    core = make_core(cfg, 1, reference)
    stats = ControlStats(mode="realtime")
    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    node.subscribe("lowstate", inbox.put)
    node.subscribe("operator", inbox.put)
    node.subscribe("episode", inbox.put)
    node.declare_alive("control", cfg.robot_name)  # after subscribing: alive means listening
    period = core.safety_cfg.control_period
    t0 = time.perf_counter()
    last_policy = -np.inf
    started = False
    next_report = cfg.report_every
    while not stop.is_set():
        try:
            first = inbox.get(timeout=0.002)
        except queue.Empty:
            first = None
        # a realtime loop answers the newest state only: states that queued up while it was busy are
        # superseded (counted), so a hiccup never turns into a growing backlog of latency
        batch = [] if first is None else [first]
        while True:
            try:
                batch.append(inbox.get_nowait())
            except queue.Empty:
                break
        states = [m for m in batch if isinstance(m, LowState)]
        stats.states_received += len(states)
        stats.superseded += max(0, len(states) - 1)
        msg: Any = states[-1] if states else None
        now = time.perf_counter() - t0
        stamp = None
        shutdown = False
        for other in (m for m in batch if not isinstance(m, LowState)):
            if isinstance(other, Operator):
                if other.action == "start":
                    core.start(now)
                elif other.action == "stop":
                    for slot in core.slots:
                        slot.safety.stop(now)
                elif other.action == "shutdown":
                    shutdown = True
            elif isinstance(other, Episode):
                core.start_episode(now, 0, resolve_reference(other.clip_id, cfg.motions or None),
                                   start_frame=other.start_frame, episode_id=other.episode_id, skip_ramp=False)
        if shutdown:
            break
        if isinstance(msg, LowState):
            core.on_lowstate(now, msg)
            stamp = lockstep_stamp(int(msg.tick), 0)
        if cfg.autostart and not started and core.slots[0].safety.mode is Mode.HOLD:
            core.start(now)
            started = True
        mode_before = core.slots[0].safety.mode
        core.slots[0].safety.tick(now)
        due = now - last_policy >= period - 1e-4
        if isinstance(msg, LowState) or core.slots[0].safety.mode is not mode_before or due:
            c0 = time.perf_counter()
            cmds = core.step(now, run_policy=due, stamps=None if stamp is None else [stamp])
            if due:
                last_policy = now
                stats.compute_us.append((time.perf_counter() - c0) * 1e6)
                core.drops.undecodable = sum(node.drop_counts.values())
                node.publish("control_status", control_status(core, stats, now))
            if cmds[0] is not None:
                node.publish("lowcmd", cmds[0])
        if cfg.report_every and now >= next_report:
            next_report += cfg.report_every
            log.info("mode %s  states %d  commands %d  drops %s", core.modes()[0], stats.states_received,
                     core.commands_sent, vars(core.drops))
        if cfg.duration and now >= cfg.duration:
            break
    return _finish(stats, core, node, t0)


def _run_lockstep(cfg: ControlCfg, node: Node, stop: threading.Event) -> ControlStats:
    stats = ControlStats(mode="lockstep")
    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    node.subscribe("lowstate_batch", inbox.put)
    node.subscribe("episode", inbox.put)
    node.subscribe("operator", inbox.put)
    node.declare_alive("control", cfg.robot_name)  # after subscribing: alive means listening
    core: ControllerCore | None = None
    episodes_seen: dict[int, int] = {}
    # (epoch it starts, episode) per env: an episode is applied with the first state of its epoch, never
    # to a state of the episode before it (whose commands the sim worker drops as stale anyway)
    pending_episodes: dict[int, list[tuple[int, Episode]]] = {}
    waiting: LowStateBatch | None = None
    t0 = time.perf_counter()
    sim_time = 0.0

    def answer(batch: LowStateBatch) -> bool:
        """Answer a state batch; False if an episode it depends on has not arrived yet."""
        nonlocal core, sim_time
        k = batch.k
        if core is None or core.num_envs != k:
            core = make_core(cfg, k)
        epochs = batch.reserve[:, LOCKSTEP_EPOCH_WORD]
        if any(int(epochs[i]) > episodes_seen.get(i, 0) for i in range(k)):
            return False
        states = batch.unbatch()
        now = sim_time
        crc_good = crc.crc_ok(batch)  # one vectorized CRC for the K states
        for i, st in enumerate(states):
            if crc_good[i]:
                core.on_lowstate(now, st, env=i, crc_checked=True)
            else:
                core.drops.crc += 1
        for env, queued in pending_episodes.items():
            if env >= k:
                continue
            state_epoch = int(epochs[env])
            due = [ep for epoch, ep in queued if epoch == state_epoch]
            if due:
                ep = due[-1]
                core.start_episode(now, env, resolve_reference(ep.clip_id, cfg.motions or None),
                                   start_frame=ep.start_frame, episode_id=ep.episode_id, skip_ramp=True,
                                   seed=int(ep.seed))
            queued[:] = [(epoch, ep) for epoch, ep in queued if epoch > state_epoch]
        c0 = time.perf_counter()
        cmds = core.step(now, stamps=[np.asarray(st.reserve, np.uint32) for st in states], with_crc=False)
        stats.compute_us.append((time.perf_counter() - c0) * 1e6)
        sim_time += core.safety_cfg.control_period
        core.drops.undecodable = sum(node.drop_counts.values())
        node.publish("control_status", control_status(core, stats, now))
        if all(c is not None for c in cmds):
            batch_out = LowCmdBatch.from_messages([c for c in cmds if c is not None])
            node.publish("lowcmd_batch", crc.with_crc(batch_out))
        return True

    while not stop.is_set():
        try:
            msg = inbox.get(timeout=0.1)
        except queue.Empty:
            if cfg.duration and time.perf_counter() - t0 >= cfg.duration:
                break
            continue
        if isinstance(msg, Episode):
            episodes_seen[msg.env] = episodes_seen.get(msg.env, 0) + 1
            pending_episodes.setdefault(msg.env, []).append((episodes_seen[msg.env], msg))
            if waiting is not None and answer(waiting):
                waiting = None
        elif isinstance(msg, LowStateBatch):
            stats.states_received += 1
            waiting = None if answer(msg) else msg
        elif isinstance(msg, Operator):
            if msg.action == "shutdown":
                break
            if msg.action == "reset" and core is not None:  # the worker resets every env: a new epoch
                for i in range(core.num_envs):
                    episodes_seen[i] = episodes_seen.get(i, 0) + 1
        if cfg.duration and time.perf_counter() - t0 >= cfg.duration:
            break
    if core is None:
        core = make_core(cfg, 1)
    return _finish(stats, core, node, t0)
