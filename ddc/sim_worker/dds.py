"""``ddc sim --dds``: the G1 emulated on its own protocol (CycloneDDS ``rt/lowstate`` / ``rt/lowcmd``).

The simulated robot behaves as the real one does towards a low-level client (unitree_sdk2 /
unitree_sdk2py, or ``ddc bridge``): `LowState` with a valid CRC and ``mode_machine`` at ``state_hz``
(500 Hz), from a physics loop paced to the wall clock; every ``rt/lowcmd`` checked on arrival — an
undecodable sample, a wrong CRC, a wrong ``mode_machine`` or a non-finite value is dropped and counted
by reason, silently as the robot does; the latest valid command applied at every physics step; damping
once no valid command has arrived for ``command_timeout``. ``SimEnv`` does the physics and the robot's
checks; this module only moves bytes.

On the Zenoh side (the session ``role_main`` opens) it is a sim like the others for everything that is
not the robot's protocol: ground truth (``truth``) every control tick and ``sim_status`` every second for
viewers and scorers, ``operator`` (band on/off, reset, shutdown) and ``episode`` resets.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ddc.deploy.dds import convert, wire
from ddc.deploy.dds.transport import LOWCMD_TOPIC, LOWSTATE_TOPIC, DdsCfg, DdsLink
from ddc.runtime.role import stop_event
from ddc.runtime.topics import Node
from ddc.schemas.messages import Episode, LowCmd, Operator, SimStatus
from ddc.sim_worker.config import SimCfg, env_cfg
from ddc.sim_worker.env import SimEnv

__all__ = ["DdsSimStats", "dds_cfg", "run"]

log = logging.getLogger("ddc.sim.dds")


def dds_cfg(cfg: SimCfg) -> DdsCfg:
    """The DDS side of a ``--dds`` sim config."""
    return DdsCfg(domain_id=cfg.dds_domain, interface=cfg.dds_interface, peers=tuple(cfg.dds_peers),
                  multicast=not cfg.dds_peers, uint8_as=cfg.dds_uint8_as)


@dataclass
class DdsSimStats:
    """What the DDS robot reports when it stops."""

    sim_time: float = 0.0
    wall_time: float = 0.0
    physics_steps: int = 0
    states_published: int = 0
    commands_received: int = 0
    commands_applied: int = 0
    drops: dict[str, int] = field(default_factory=dict)
    late_steps: int = 0

    def summary(self) -> str:
        rtf = self.sim_time / self.wall_time if self.wall_time > 0 else 0.0
        return (f"sim[dds] {self.wall_time:.1f} s wall, {self.sim_time:.1f} s sim (real-time factor {rtf:.3f}), "
                f"{self.states_published} states out, {self.commands_applied}/{self.commands_received} commands "
                f"applied, dropped {self.drops}, late steps {self.late_steps}")


def run(cfg: SimCfg, session: Any, *, stop: threading.Event | None = None) -> DdsSimStats:
    """Play the robot on DDS until ``stop``, ``cfg.duration`` or an operator shutdown."""
    stop = stop_event(stop)
    sys.setswitchinterval(min(sys.getswitchinterval(), 0.0005))  # the DDS receive thread needs the GIL promptly
    env = SimEnv(env_cfg(cfg))
    stats = DdsSimStats()
    lock = threading.Lock()
    latest: list[LowCmd | None] = [None]
    superseded = [0]

    def on_cmd(data: bytes, _t: float) -> None:
        stats.commands_received += 1
        try:
            cmd, crc_good = convert.decode_lowcmd_any(data, link.types)
        except ValueError:
            env.drops.undecodable += 1
            return
        if not crc_good:
            env.drops.crc += 1
            return
        if env.check_lowcmd(cmd, crc_checked=True):  # mode_machine, finite values
            with lock:
                if latest[0] is not None:
                    superseded[0] += 1
                latest[0] = cmd

    link = DdsLink(dds_cfg(cfg))
    writer = link.writer(LOWSTATE_TOPIC)
    link.reader(LOWCMD_TOPIC, on_cmd)
    node = Node(session, robot=cfg.robot_name) if session is not None else None
    inbox: queue.SimpleQueue[Episode | Operator] = queue.SimpleQueue()
    if node is not None:
        node.subscribe("episode", inbox.put)
        node.subscribe("operator", inbox.put)
        node.declare_alive("sim", cfg.robot_name)
    log.info("robot on DDS domain %d (%s), %s / %s", cfg.dds_domain, cfg.dds_interface or "any interface",
             LOWSTATE_TOPIC, LOWCMD_TOPIC)

    def all_drops() -> dict[str, int]:
        return dataclasses.asdict(env.drops)

    def publish_status(wall: float, rtf: float) -> None:
        if node is None:
            return
        d = all_drops()
        node.publish("sim_status", SimStatus(
            sim_time=float(env.data.time), wall_time=float(wall), real_time_factor=float(rtf),
            commands_applied=env.commands_applied,
            drops=np.array([d["crc"], d["mode_machine"], d["undecodable"], d["non_finite"]], np.int64),
            superseded=superseded[0], damping=bool(env.damping), band=bool(env.band_on)))

    dt = env.model.opt.timestep
    state_every = max(1, round(cfg.physics_hz / cfg.state_hz))
    tick_every = env.cfg.decimation
    t0 = time.perf_counter()
    next_status, next_report, mark = 1.0, cfg.report_every, (0.0, 0.0)
    step = 0
    try:
        while not stop.is_set():
            while not inbox.empty():
                msg = inbox.get()
                if isinstance(msg, Episode):
                    env.reset(msg.init_qpos, msg.init_qvel, episode_id=msg.episode_id)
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
                writer.write(wire.encode_lowstate(env.lowstate(with_crc=False), set_crc=True))
                stats.states_published += 1
            if step % tick_every == 0:
                env.tick += 1
                if node is not None:
                    node.publish("truth", env.truth())
            wall = time.perf_counter() - t0
            target = step * dt
            if target > wall:
                time.sleep(target - wall)
            elif wall - target > 5 * dt:
                stats.late_steps += 1
            if wall >= next_status:
                next_status += 1.0
                publish_status(wall, (target - mark[1]) / max(wall - mark[0], 1e-9))
                mark = (wall, target)
            if cfg.report_every and wall >= next_report:
                next_report += cfg.report_every
                log.info("rtf %.3f  states %d  commands %d/%d  drops %s  damping %s", target / max(wall, 1e-9),
                         stats.states_published, env.commands_applied, stats.commands_received, all_drops(),
                         env.damping)
            if cfg.duration and wall >= cfg.duration:
                break
    finally:
        stats.wall_time = time.perf_counter() - t0
        stats.sim_time = step * dt
        stats.physics_steps = step
        stats.commands_applied = env.commands_applied
        stats.drops = all_drops()
        publish_status(stats.wall_time, stats.sim_time / max(stats.wall_time, 1e-9))
        link.close()
        if node is not None:
            node.close()
    return stats
