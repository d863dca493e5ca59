"""The sim worker as a Zenoh node: a thin shell around the pure cores — one `SimEnv` with the pieces of
`sim_worker.realtime` (realtime), or the K-env `sim_worker.batch.SimBatch` (lockstep, the protocol's sim
side in `runtime.lockstep.SimSync`).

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

from ddc.runtime.lockstep import Verdict
from ddc.runtime.role import stop_event
from ddc.runtime.topics import Node
from ddc.schemas.messages import Episode, LowCmdBatch, Operator
from ddc.sim_worker.batch import SimBatch
from ddc.sim_worker.config import SimCfg, env_cfg
from ddc.sim_worker.env import SimEnv
from ddc.sim_worker.realtime import LatestCommand, Pacer, on_control, sim_status

log = logging.getLogger("ddc.sim")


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
    superseded: int = 0
    """Realtime: valid commands replaced by a newer one before a physics step applied them."""
    drops: dict[str, int] = field(default_factory=dict)
    undecodable: dict[str, int] = field(default_factory=dict)
    episodes: int = 0
    late_steps: int = 0
    resyncs: int = 0
    """Realtime: times the sim fell more than 50 ms behind the wall clock and resumed from there."""

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else 0.0

    def summary(self) -> str:
        return (
            f"sim[{self.mode}] {self.wall_time:.1f} s wall, {self.sim_time:.1f} s sim "
            f"(real-time factor {self.real_time_factor:.3f}), {self.physics_steps} physics steps, "
            f"{self.states_published} states out, {self.commands_applied}/{self.commands_received} commands "
            f"applied, stale {self.commands_stale}, superseded {self.superseded}, dropped {self.drops}, "
            f"undecodable {self.undecodable}, "
            f"episodes {self.episodes}, late steps {self.late_steps}, resyncs {self.resyncs}"
        )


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


# -- realtime ---------------------------------------------------------------------------------------

def _run_realtime(cfg: SimCfg, node: Node, stop: threading.Event) -> SimStats:
    env = SimEnv(env_cfg(cfg))
    stats = SimStats(mode="realtime")
    latest = LatestCommand(env, stats)
    inbox: queue.SimpleQueue[Episode | Operator] = queue.SimpleQueue()
    node.subscribe("lowcmd", latest)
    node.subscribe("episode", inbox.put)
    node.subscribe("operator", inbox.put)
    node.declare_alive("sim", cfg.robot_name)  # after subscribing: alive means listening
    clock = Pacer(dt=env.model.opt.timestep, report_every=cfg.report_every)
    state_every = max(1, round(cfg.physics_hz / cfg.state_hz))
    step = 0
    while not stop.is_set():
        while not inbox.empty():
            if not on_control(env, inbox.get(), stats):
                stop.set()
        cmd = latest.take()
        if cmd is not None:
            env.apply_lowcmd(cmd, checked=True)
        env.step(1, check_timeout=True)
        step += 1
        if step % state_every == 0:
            node.publish("lowstate", env.lowstate())
            stats.states_published += 1
        if step % env.cfg.decimation == 0:
            env.tick += 1
            node.publish("truth", env.truth())
        wall = clock.pace(step, stats)
        rtf_now = clock.status_due(wall, step * clock.dt)
        if rtf_now is not None:
            env.drops.undecodable = node.drop_counts.get("lowcmd", 0)
            node.publish("sim_status", sim_status(env, wall, rtf_now, superseded=latest.superseded))
        if clock.report_due(wall):
            log.info("rtf %.3f  states %d  commands %d/%d  drops %s  band %s", step * clock.dt / max(wall, 1e-9),
                     stats.states_published, env.commands_applied, stats.commands_received,
                     dataclasses.asdict(env.drops), "on" if env.band_on else "off")
        if cfg.duration and wall >= cfg.duration:
            break
    stats.wall_time = time.perf_counter() - clock.t0
    stats.sim_time = step * clock.dt
    env.drops.undecodable = node.drop_counts.get("lowcmd", 0)
    stats.superseded = latest.superseded
    node.publish("sim_status", sim_status(env, stats.wall_time, stats.real_time_factor if stats.wall_time else 0.0,
                                          superseded=latest.superseded))
    stats.physics_steps = step
    stats.resyncs = clock.resyncs
    stats.commands_applied = env.commands_applied
    stats.drops = dataclasses.asdict(env.drops)
    stats.undecodable = node.drop_counts
    return stats


# -- lockstep ---------------------------------------------------------------------------------------


def _lockstep_message(sims: SimBatch, msg: Any, stats: SimStats) -> bool | None:
    """Feed one message to the batch: True when the K states are due, None on shutdown."""
    if isinstance(msg, Episode):
        if msg.env >= sims.num_envs:
            log.warning("episode %s for env %d, but this worker has %d envs", msg.episode_id, msg.env,
                        sims.num_envs)
            return False
        stats.episodes += 1
        # batch-synchronous: the first states go out once every env has its new episode
        return sims.reset(msg.env, msg.init_qpos, msg.init_qvel, episode_id=msg.episode_id)
    if isinstance(msg, Operator):
        if msg.action == "shutdown":
            return None
        if msg.action == "reset":
            sims.reset_all()
            return True
        if msg.action in ("band_on", "band_off"):
            sims.set_band(msg.action == "band_on")
        return False
    if isinstance(msg, LowCmdBatch):
        stats.commands_received += 1
        verdict = sims.step(msg)
        if verdict is Verdict.APPLY:
            stats.commands_applied += 1
            stats.physics_steps += sims.cfg.decimation * sims.num_envs
        elif verdict is Verdict.STALE:
            stats.commands_stale += 1
        return verdict is Verdict.APPLY
    return False


def _run_lockstep(cfg: SimCfg, node: Node, stop: threading.Event) -> SimStats:
    sims = SimBatch(env_cfg(cfg), cfg.num_envs)
    stats = SimStats(mode="lockstep")
    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    node.subscribe("lowcmd_batch", inbox.put)
    node.subscribe("episode", inbox.put)
    node.subscribe("operator", inbox.put)
    node.declare_alive("sim", cfg.robot_name)  # after subscribing: alive means listening
    t0 = time.perf_counter()
    tick_wall = sims.cfg.decimation * sims.envs[0].model.opt.timestep / cfg.pace if cfg.pace else 0.0
    next_tick = t0
    while not stop.is_set():
        try:
            msg = inbox.get(timeout=0.1)
        except queue.Empty:
            msg = None
        due = _lockstep_message(sims, msg, stats) if msg is not None else False
        if due is None:
            break
        if due:
            if tick_wall:  # paced for a watching person: each control tick takes at least tick_wall
                next_tick = max(next_tick + tick_wall, time.perf_counter())
                time.sleep(max(0.0, next_tick - time.perf_counter()))
            # truth first: a scorer holds tick n's truth before the controller can answer tick n
            node.publish("truth_batch", sims.truth())
            node.publish("lowstate_batch", sims.lowstate())
            stats.states_published += 1
        if cfg.duration and time.perf_counter() - t0 >= cfg.duration:
            break
    sims.close()
    stats.wall_time = time.perf_counter() - t0
    stats.sim_time = sims.sim_time()
    stats.drops = sims.drops()
    stats.undecodable = node.drop_counts
    return stats


__all__ = ["SimStats", "run"]
