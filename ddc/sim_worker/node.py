"""The sim worker as a Zenoh node: realtime and lockstep loops around `SimEnv`.

Realtime (one robot, plain topics ``ddc/<robot>/{lowstate,lowcmd,truth,episode,operator}``): physics at
``physics_hz`` paced to the wall clock, the latest valid `LowCmd` applied at every physics step,
`LowState` at ``state_hz``, `SimTruth` every control tick (20 ms); damping when the controller falls
silent; the real-time factor is reported.

Lockstep (K envs, batched topics ``ddc/<robot>/{lowstate_batch,lowcmd_batch,truth_batch}``, plus
``episode`` and ``operator``): episodes are batch-synchronous — once every env has received its new
`Episode` the worker publishes the K first states; each `LowCmdBatch`
whose stamps (reserve words: control tick and episode epoch per env, see `schemas.build`) match the
current ones advances all K envs by one control tick and publishes the new `LowStateBatch` and
`SimTruthBatch`. A batch with a stale stamp (computed from a state before a reset) is dropped and
counted, so the trajectory depends only on the commands, never on message timing.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ddc.runtime.role import stop_event
from ddc.runtime.topics import Node
from ddc.schemas import crc
from ddc.schemas.build import LOCKSTEP_EPOCH_WORD, LOCKSTEP_TICK_WORD, lockstep_stamp
from ddc.schemas.messages import (
    Episode,
    LowCmd,
    LowCmdBatch,
    LowStateBatch,
    Operator,
    SimStatus,
)
from ddc.sim_worker.config import SimCfg
from ddc.sim_worker.env import EnvCfg, SimEnv, lowstate_rows, truth_rows

log = logging.getLogger("ddc.sim")


def env_cfg(cfg: SimCfg) -> EnvCfg:
    return EnvCfg(
        plant=dataclasses.replace(cfg.plant, timestep=cfg.timestep),
        decimation=cfg.decimation,
        command_timeout=cfg.command_timeout,
        band=cfg.band,
    )


@dataclass
class SimStats:
    """What a worker reports when it stops."""

    mode: str
    sim_time: float = 0.0
    wall_time: float = 0.0
    physics_steps: int = 0
    states_published: int = 0
    commands_received: int = 0
    commands_applied: int = 0
    commands_stale: int = 0
    drops: dict[str, int] = field(default_factory=dict)
    undecodable: dict[str, int] = field(default_factory=dict)
    episodes: int = 0
    late_steps: int = 0

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else 0.0

    def summary(self) -> str:
        return (
            f"sim[{self.mode}] {self.wall_time:.1f} s wall, {self.sim_time:.1f} s sim "
            f"(real-time factor {self.real_time_factor:.3f}), {self.physics_steps} physics steps, "
            f"{self.states_published} states out, {self.commands_applied}/{self.commands_received} commands "
            f"applied, stale {self.commands_stale}, dropped {self.drops}, undecodable {self.undecodable}, "
            f"episodes {self.episodes}, late steps {self.late_steps}"
        )


def _reset_env(env: SimEnv, ep: Episode) -> None:
    env.reset(ep.init_qpos, ep.init_qvel, episode_id=ep.episode_id)


def run(cfg: SimCfg, session: Any, *, stop: threading.Event | None = None) -> SimStats:
    """Run the worker on an open Zenoh session until ``stop``, ``cfg.duration`` or a shutdown."""
    stop = stop_event(stop)
    node = Node(session, robot=cfg.robot_name)
    try:
        if cfg.mode == "realtime":
            return _run_realtime(cfg, node, stop)
        return _run_lockstep(cfg, node, stop)
    finally:
        node.close()


def _run_realtime(cfg: SimCfg, node: Node, stop: threading.Event) -> SimStats:
    env = SimEnv(env_cfg(cfg))
    stats = SimStats(mode="realtime")
    latest: list[LowCmd | None] = [None]
    inbox: queue.SimpleQueue[Episode | Operator] = queue.SimpleQueue()
    lock = threading.Lock()

    def on_cmd(cmd: LowCmd) -> None:
        # every command is checked on arrival, so a bad one is counted even if a good one follows
        # within the same physics step; only the latest valid one is applied
        stats.commands_received += 1
        if env.check_lowcmd(cmd):
            with lock:
                latest[0] = cmd

    node.subscribe("lowcmd", on_cmd)
    node.subscribe("episode", inbox.put)
    node.subscribe("operator", inbox.put)
    node.declare_alive("sim", cfg.robot_name)  # after subscribing: alive means listening

    def publish_status(wall: float, rtf: float) -> None:
        d = env.drops
        node.publish("sim_status", SimStatus(
            sim_time=float(env.data.time), wall_time=float(wall), real_time_factor=float(rtf),
            commands_applied=env.commands_applied, drops=np.array([d.crc, d.mode_machine, d.malformed], np.int64),
            damping=bool(env.damping), band=bool(env.band_on)))

    dt = env.model.opt.timestep
    next_status = 1.0
    status_mark = (0.0, 0.0)
    state_every = max(1, round(cfg.physics_hz / cfg.state_hz))
    tick_every = env.cfg.decimation
    t0 = time.perf_counter()
    next_report = cfg.report_every
    step = 0
    while not stop.is_set():
        while not inbox.empty():
            msg = inbox.get()
            if isinstance(msg, Episode):
                _reset_env(env, msg)
                stats.episodes += 1
            elif msg.action in ("band_on", "band_off"):
                env.set_band(msg.action == "band_on")
                log.info("band %s", "on" if env.band_on else "off")
            elif msg.action == "reset":
                env.reset()
            elif msg.action == "shutdown":
                stop.set()
        with lock:
            cmd, latest[0] = latest[0], None
        if cmd is not None:
            env.apply_lowcmd(cmd, checked=True)
        env.step(1, check_timeout=True)
        step += 1
        if step % state_every == 0:
            node.publish("lowstate", env.lowstate())
            stats.states_published += 1
        if step % tick_every == 0:
            env.tick += 1
            node.publish("truth", env.truth())
        wall = time.perf_counter() - t0
        target = step * dt
        if target > wall:
            time.sleep(target - wall)
        elif wall - target > 5 * dt:
            stats.late_steps += 1
        if wall >= next_status:
            next_status += 1.0
            rtf_now = (target - status_mark[1]) / max(wall - status_mark[0], 1e-9)
            status_mark = (wall, target)
            publish_status(wall, rtf_now)
        if cfg.report_every and wall >= next_report:
            next_report += cfg.report_every
            log.info("rtf %.3f  states %d  commands %d/%d  drops %s  band %s", target / max(wall, 1e-9),
                     stats.states_published, env.commands_applied, stats.commands_received,
                     dataclasses.asdict(env.drops), "on" if env.band_on else "off")
        if cfg.duration and wall >= cfg.duration:
            break
    stats.wall_time = time.perf_counter() - t0
    stats.sim_time = step * dt
    publish_status(stats.wall_time, stats.real_time_factor if stats.wall_time else 0.0)
    stats.physics_steps = step
    stats.commands_applied = env.commands_applied
    stats.drops = dataclasses.asdict(env.drops)
    stats.undecodable = node.drop_counts
    return stats


def lowstate_batch(envs: list[SimEnv], epochs: list[int]) -> LowStateBatch:
    """The K envs' stamped LowStates as one batch, CRCs computed for the whole batch at once."""
    return crc.with_crc(lowstate_rows(envs, [lockstep_stamp(env.tick, epoch) for env, epoch in zip(envs, epochs)]))


def _run_lockstep(cfg: SimCfg, node: Node, stop: threading.Event) -> SimStats:
    envs = [SimEnv(env_cfg(cfg)) for _ in range(cfg.num_envs)]
    epochs = [0] * cfg.num_envs
    pending_resets: set[int] = set()
    stats = SimStats(mode="lockstep")
    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    node.subscribe("lowcmd_batch", inbox.put)
    node.subscribe("episode", inbox.put)
    node.subscribe("operator", inbox.put)
    node.declare_alive("sim", cfg.robot_name)  # after subscribing: alive means listening
    t0 = time.perf_counter()

    def publish_state() -> None:
        # truth first: a scorer holds tick n's truth before the controller can answer tick n
        node.publish("truth_batch", truth_rows(envs))
        node.publish("lowstate_batch", lowstate_batch(envs, epochs))
        stats.states_published += 1

    while not stop.is_set():
        try:
            msg = inbox.get(timeout=0.1)
        except queue.Empty:
            if cfg.duration and time.perf_counter() - t0 >= cfg.duration:
                break
            continue
        if isinstance(msg, Episode):
            if msg.env >= len(envs):
                log.warning("episode %s for env %d, but this worker has %d envs", msg.episode_id, msg.env,
                            len(envs))
                continue
            _reset_env(envs[msg.env], msg)
            epochs[msg.env] += 1
            stats.episodes += 1
            # episodes are batch-synchronous: the first state goes out once every env has its new episode,
            # so the controller never answers a batch in which some env is still in its old episode
            pending_resets.add(msg.env)
            if len(pending_resets) == len(envs):
                pending_resets.clear()
                publish_state()
        elif isinstance(msg, Operator):
            if msg.action == "shutdown":
                break
            if msg.action == "reset":
                for i, env in enumerate(envs):
                    env.reset()
                    epochs[i] += 1
                pending_resets.clear()
                publish_state()
            elif msg.action in ("band_on", "band_off"):
                for env in envs:
                    env.set_band(msg.action == "band_on")
        elif isinstance(msg, LowCmdBatch):
            stats.commands_received += 1
            if msg.k != len(envs):
                stats.drops["batch_size"] = stats.drops.get("batch_size", 0) + 1
                continue
            ticks = msg.reserve[:, LOCKSTEP_TICK_WORD]
            msg_epochs = msg.reserve[:, LOCKSTEP_EPOCH_WORD]
            if any(int(t) != e.tick or int(ep) != cur for t, ep, e, cur in zip(ticks, msg_epochs, envs, epochs)):
                stats.commands_stale += 1
                continue
            crc_good = crc.crc_ok(msg)  # one vectorized CRC for the K commands
            for env, cmd, good in zip(envs, msg.unbatch(), crc_good):
                if not good:
                    env.drops.crc += 1
                    env.control_tick(None)
                else:
                    env.control_tick(cmd, crc_checked=True)
            stats.commands_applied += 1
            stats.physics_steps += envs[0].cfg.decimation * len(envs)
            publish_state()
        if cfg.duration and time.perf_counter() - t0 >= cfg.duration:
            break
    stats.wall_time = time.perf_counter() - t0
    stats.sim_time = sum(e.data.time for e in envs) / len(envs)
    drops: dict[str, int] = dict(stats.drops)
    for e in envs:
        for k, v in dataclasses.asdict(e.drops).items():
            drops[k] = drops.get(k, 0) + v
    stats.drops = drops
    stats.undecodable = node.drop_counts
    return stats


__all__ = ["SimStats", "env_cfg", "lowstate_batch", "run"]
