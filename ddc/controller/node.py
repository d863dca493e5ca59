"""The controller as a Zenoh node: the same process runs against a sim worker or the robot's bridge. A thin
shell: the loops themselves are the pure cores of `controller.loops`.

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
from ddc.controller.loops import Answer, RealtimeLoop, control_status, lockstep_loop, make_core
from ddc.motions.reference import resolve_reference
from ddc.runtime.role import stop_event
from ddc.runtime.topics import Node
from ddc.schemas.messages import Episode, LowState, LowStateBatch, Operator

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


def _run_realtime(cfg: ControlCfg, node: Node, stop: threading.Event) -> ControlStats:
    loop = RealtimeLoop(make_core(cfg, 1, resolve_reference(cfg.clip, cfg.motions or None)),
                        lambda clip: resolve_reference(clip, cfg.motions or None), autostart=cfg.autostart)
    core = loop.core
    stats = ControlStats(mode="realtime")
    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    node.subscribe("lowstate", inbox.put)
    node.subscribe("operator", inbox.put)
    node.subscribe("episode", inbox.put)
    node.declare_alive("control", cfg.robot_name)  # after subscribing: alive means listening
    t0 = time.perf_counter()
    next_report = cfg.report_every
    while not stop.is_set():
        batch = _drain(inbox, 0.002)
        state = loop.on_states([m for m in batch if isinstance(m, LowState)])
        now = time.perf_counter() - t0
        if not loop.on_control(now, [m for m in batch if not isinstance(m, LowState)]):
            break
        out = loop.step(now, state)
        if out.policy_ran:
            stats.compute_us.append(out.compute_us)
            core.drops.undecodable = sum(node.drop_counts.values())
            node.publish("control_status", control_status(core, loop.states_received, now))
        if out.cmd is not None:
            node.publish("lowcmd", out.cmd)
        if cfg.report_every and now >= next_report:
            next_report += cfg.report_every
            log.info("mode %s  states %d  commands %d  drops %s", core.modes()[0], loop.states_received,
                     core.commands_sent, vars(core.drops))
        if cfg.duration and now >= cfg.duration:
            break
    stats.states_received, stats.superseded = loop.states_received, loop.superseded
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

    def publish(answer: Answer | None) -> None:
        if answer is None or loop.core is None:
            return
        loop.core.drops.undecodable = sum(node.drop_counts.values())
        node.publish("control_status", control_status(loop.core, stats.states_received, answer.now))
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
    return _finish(stats, loop.core or make_core(cfg, 1), node, t0)
