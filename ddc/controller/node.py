"""The controller as a Zenoh node: the same process runs against a sim worker or the robot's bridge. A thin
shell: the loops themselves are the pure cores of `controller.loops`.

Realtime (plain topics of one robot): every valid `LowState` (500 Hz) is answered at once with a
`LowCmd`; the policy runs at 50 Hz (each 20 ms of robot time) and the command in between repeats its
targets, so the robot's 2 ms loop always has a fresh command. A watchdog wakes the loop when states
stop, so a silent robot still gets damping after 3 control periods. The command echoes the state's
``tick`` in ``reserve[0]`` (ignored by the robot; it lets `ddc bench loop` pair commands with states).
The deploy safeguards of ``--guard.*`` apply; ``--dry-run`` computes every command and publishes none;
the wireless remote's buttons in each state act like operator commands; every ``--report-every``
seconds one status line (`guard.status_line`): mode, fault or refused start, state age, counters.

Lockstep (batched topics of a lockstep worker): each `LowStateBatch` is answered with one
`LowCmdBatch` stamped with the states' (tick, epoch). A state whose epoch is newer than the last
`Episode` the controller saw for that env waits until the episode arrives: the reference always
matches the sim's reset. The status (of env 0) goes out when its mode, fault, episode or drop counts
change, else at most every `LOCKSTEP_STATUS_PERIOD` of wall time, and once more when the pair stops.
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
from ddc.controller.guard import status_line
from ddc.controller.loops import Answer, RealtimeLoop, control_status, lockstep_loop, make_core, realtime_loop
from ddc.runtime.histogram import LogHistogram
from ddc.runtime.role import stop_event
from ddc.runtime.topics import Node
from ddc.schemas.messages import Episode, LowStateBatch, Operator

log = logging.getLogger("ddc.control")

LOCKSTEP_STATUS_PERIOD = 0.1
"""Lockstep: wall seconds between two control statuses whose mode, fault, episode and drop counts are the
same (any change is published at once, and so is the newest one when the pair stops answering)."""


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
    compute_us: LogHistogram = field(default_factory=LogHistogram)
    """The core's compute time per policy step (µs), a fixed-size histogram (bounded over hours)."""
    superseded: int = 0
    """Realtime: LowStates never looked at because newer ones had arrived before the loop got to them."""
    stalls: int = 0
    """Realtime: short stalls (no valid state for 3 control periods; last targets held)."""
    episodes_rejected: int = 0
    """Episodes refused (unknown clip, no motion set, malformed)."""
    withheld: int = 0
    """Realtime dry run: commands computed and not published."""
    guard: dict[str, int] = field(default_factory=dict)
    """Realtime: the safeguards' counters (clipped observations / actions, rate-limited commands, ...)."""
    remote: dict[str, int] = field(default_factory=dict)
    """Realtime: wireless-remote actions taken, by action."""

    def summary(self) -> str:
        comp = self.compute_us
        extra = ""
        if self.mode == "realtime":
            extra = (f"{f'DRY RUN: {self.withheld} commands withheld, ' if self.withheld else ''}"
                     f"guard {self.guard or 'off'}, remote {self.remote}, ")
        return (
            f"control[{self.mode}] {self.wall_time:.1f} s, {self.states_received} states in, "
            f"{self.commands_sent} commands out, {self.policy_steps} policy steps, {self.superseded} superseded, "
            f"{self.stalls} short stalls, {self.episodes_rejected} episodes rejected, "
            f"state drops {self.state_drops}, undecodable {self.undecodable}, faults {self.faults}, "
            f"{extra}mode {self.final_mode}, compute p50 {comp.percentile(50) if comp else 0.0:.0f} µs / p99 "
            f"{comp.percentile(99) if comp else 0.0:.0f} µs"
        )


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


def _finish(stats: ControlStats, core: ControllerCore, node: Node, t0: float) -> ControlStats:
    stats.wall_time = time.perf_counter() - t0
    stats.commands_sent = core.commands_sent
    stats.policy_steps = core.policy_steps
    stats.state_drops = {k: v for k, v in vars(core.drops).items() if v}
    stats.undecodable = node.drop_counts
    stats.faults = core.faults(0)
    stats.transitions = core.transitions(0)
    stats.final_mode = ",".join(core.modes())
    return stats


def _drain(inbox: queue.SimpleQueue[Any], timeout: float) -> list[Any]:
    """Everything in the inbox, waiting up to ``timeout`` for the first message."""
    try:
        batch = [inbox.get(timeout=timeout)]
    except queue.Empty:
        return []
    while True:
        try:
            batch.append(inbox.get_nowait())
        except queue.Empty:
            return batch


def _status_line(loop: RealtimeLoop, node: Node, now: float) -> str:
    core = loop.core
    sm = core.slots[0].safety
    fault = " / ".join(x for x in (sm.fault.value if sm.fault else "", sm.refusal) if x)
    counters = {**{k: v for k, v in vars(core.drops).items() if k != "undecodable"}, **node.drop_counts,
                **core.guard_counters(), "superseded": loop.superseded, "stalls": sm.stalls,
                "episodes_rejected": loop.rejects.count, "remote_bad": loop.remote_bad,
                "withheld" if loop.gate.dry_run else "sent": loop.gate.withheld or loop.gate.sent}
    age = np.inf if sm.last_state_time is None else now - sm.last_state_time
    return status_line(sm.mode.value, fault, counters, dry_run=loop.gate.dry_run, state_age=age)


def _run_realtime(cfg: ControlCfg, node: Node, stop: threading.Event) -> ControlStats:
    loop = realtime_loop(cfg)
    core = loop.core
    stats = ControlStats(mode="realtime")
    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    t0 = time.perf_counter()
    # each state with its arrival time: the start check refuses a state that waited too long in the queue
    # raw payloads, decoded by the loop only when it looks at them (newest first): a flood of bad states
    # costs a queue append each here, not a decode in Zenoh's callback thread
    node.subscribe_raw("lowstate", lambda b: inbox.put((time.perf_counter() - t0, b)))
    node.subscribe("operator", inbox.put)
    node.subscribe("episode", inbox.put)
    node.declare_alive("control", cfg.robot_name)  # after subscribing: alive means listening
    if cfg.dry_run:
        log.warning("DRY RUN: every command is computed and logged (debug level), none is published")
    next_report = cfg.report_every

    def publish(cmd: Any) -> None:
        node.publish("lowcmd", cmd)

    def decode(payload: bytes) -> Any:
        return node.decode("lowstate", payload)

    while not stop.is_set():
        batch = _drain(inbox, 0.002)
        arrived = [m for m in batch if isinstance(m, tuple)]
        state = loop.on_states([st for _, st in arrived], decode=decode)
        now = time.perf_counter() - t0
        if not loop.on_control(now, [m for m in batch if not isinstance(m, tuple)]):
            break
        out = loop.step(now, state, state_age=now - arrived[loop.chosen][0] if state is not None else 0.0)
        if out.policy_ran:
            stats.compute_us.append(out.compute_us)
            core.drops.undecodable = sum(node.drop_counts.values())
            node.publish("control_status", control_status(core, loop.states_received, now,
                                                          superseded=loop.superseded, rejects=loop.rejects))
        if out.cmd is not None:
            loop.send(out.cmd, publish)
        if cfg.report_every and now >= next_report:
            next_report += cfg.report_every
            log.info("%s", _status_line(loop, node, now))
        if cfg.duration and now >= cfg.duration:
            break
    stats.states_received, stats.superseded = loop.states_received, loop.superseded
    stats.stalls, stats.episodes_rejected = core.slots[0].safety.stalls, loop.rejects.count
    stats.withheld, stats.guard = loop.gate.withheld, core.guard_counters()
    stats.remote = dict(loop.remote_actions)
    return _finish(stats, core, node, t0)


def _run_lockstep(cfg: ControlCfg, node: Node, stop: threading.Event) -> ControlStats:
    loop = lockstep_loop(cfg)
    stats = ControlStats(mode="lockstep")
    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    node.subscribe("lowstate_batch", inbox.put)
    node.subscribe("episode", inbox.put)
    node.subscribe("operator", inbox.put)
    node.declare_alive("control", cfg.robot_name)  # after subscribing: alive means listening
    t0 = time.perf_counter()

    rejected = [0]
    shown: list[Any] = [None, -np.inf, False, 0.0]  # the last status's key, wall time; one withheld (its time)

    def status(now: float, *, force: bool = False) -> None:
        """The status, at once where its mode, fault, episode or drop counts changed, else at most every
        `LOCKSTEP_STATUS_PERIOD` (a lockstep pair answers thousands of batches a second; a viewer needs ~10
        a second): building and sending one per batch cost ≈ 6 % of a noisy balance controller."""
        core = loop.core
        assert core is not None
        core.drops.undecodable = sum(node.drop_counts.values())
        sm = core.slots[0].safety
        key = (sm.mode, sm.fault, sm.refusal, core.slots[0].episode_id, core.drops.total(), core.drops.undecodable,
               loop.rejects.count)
        t = time.perf_counter()
        if force or key != shown[0] or t - shown[1] >= LOCKSTEP_STATUS_PERIOD:
            node.publish("control_status", control_status(core, stats.states_received, now, rejects=loop.rejects))
            shown[:] = [key, t, False, now]
        else:
            shown[2:] = [True, now]

    def publish(answer: Answer | None) -> None:
        if loop.core is not None and loop.rejects.count != rejected[0]:  # a refused episode: say so at once
            rejected[0] = loop.rejects.count
            status(loop.sim_time, force=True)
        if loop.core is None:
            return
        if answer is None:
            if shown[2]:  # the pair waits or is done: the newest status, not one from up to a period ago
                status(shown[3], force=True)
            return
        status(answer.now)
        if answer.cmds is not None:
            node.publish("lowcmd_batch", answer.cmds)

    while not stop.is_set():
        try:
            msg = inbox.get(timeout=0.1)
        except queue.Empty:
            msg = None
        if isinstance(msg, Episode):
            publish(loop.on_episode(msg))
        elif isinstance(msg, LowStateBatch):
            stats.states_received += 1
            publish(loop.on_states(msg))
        elif isinstance(msg, Operator):
            if msg.action == "shutdown":
                break
            if msg.action == "reset":
                loop.on_reset_all()
        if cfg.duration and time.perf_counter() - t0 >= cfg.duration:
            break
    stats.compute_us = loop.compute_us
    stats.episodes_rejected = loop.rejects.count
    return _finish(stats, loop.core or make_core(cfg, 1), node, t0)
