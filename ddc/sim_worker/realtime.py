"""The realtime sim worker's pieces around one `SimEnv`, no Zenoh: the newest-valid-command slot the
receiving thread fills, the operator / episode handling, the wall-clock pacer and the status message.
The Zenoh node (`sim_worker.node`) runs the physics loop with them."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ddc.schemas.messages import Episode, LowCmd, Operator, SimStatus
from ddc.sim_worker.env import SimEnv

__all__ = ["LatestCommand", "Pacer", "on_control", "sim_status"]

log = logging.getLogger("ddc.sim")


class _Counts(Protocol):
    commands_received: int
    episodes: int
    late_steps: int


class LatestCommand:
    """The newest valid LowCmd, checked on arrival (so a bad one is counted even if a good one follows
    within the same physics step); the physics loop takes it."""

    def __init__(self, env: SimEnv, stats: _Counts) -> None:
        self.env, self.stats = env, stats
        self._cmd: LowCmd | None = None
        self._lock = threading.Lock()
        self.superseded = 0
        """Valid commands replaced by a newer valid one before the physics loop took them."""

    def __call__(self, cmd: LowCmd) -> None:
        self.stats.commands_received += 1
        if self.env.check_lowcmd(cmd):
            with self._lock:
                if self._cmd is not None:
                    self.superseded += 1
                self._cmd = cmd

    def take(self) -> LowCmd | None:
        with self._lock:
            cmd, self._cmd = self._cmd, None
        return cmd


def on_control(env: SimEnv, msg: Episode | Operator, stats: _Counts) -> bool:
    """Handle an episode or operator message; False on shutdown."""
    if isinstance(msg, Episode):
        env.reset(msg.init_qpos, msg.init_qvel, episode_id=msg.episode_id)
        stats.episodes += 1
    elif msg.action in ("band_on", "band_off"):
        env.set_band(msg.action == "band_on")
        log.info("band %s", "on" if env.band_on else "off")
    elif msg.action == "reset":
        env.reset()
    elif msg.action == "shutdown":
        return False
    return True


def sim_status(env: SimEnv, wall: float, rtf: float, *, superseded: int = 0) -> SimStatus:
    """The 1 Hz status message: every drop by reason (``env.drops``, its ``undecodable`` kept current by
    the node) and the superseded commands."""
    d = env.drops
    return SimStatus(sim_time=float(env.data.time), wall_time=float(wall), real_time_factor=float(rtf),
                     commands_applied=env.commands_applied,
                     drops=np.array([d.crc, d.mode_machine, d.undecodable, d.non_finite], np.int64),
                     superseded=int(superseded), damping=bool(env.damping), band=bool(env.band_on))


@dataclass
class Pacer:
    """Paces physics steps to the wall clock and says when the status and report lines are due.

    A sim that falls behind by up to ``max_lag`` catches up (runs faster for a moment: jitter). One that
    falls further behind — the process was stopped, or starved for that long — resumes in real time from
    where it is instead of sprinting through the backlog (``resyncs``): the world froze, as the robot's
    would not but as a paused sim must, and never jumps ahead of its controller."""

    dt: float
    report_every: float
    max_lag: float = 0.05
    """Seconds behind the wall clock beyond which the backlog is dropped instead of caught up."""
    t0: float = field(default_factory=time.perf_counter)
    lost: float = 0.0
    """Wall seconds dropped by resyncs (not simulated)."""
    resyncs: int = 0
    """Times the sim fell more than ``max_lag`` behind and resumed from there."""
    next_status: float = 1.0
    status_mark: tuple[float, float] = (0.0, 0.0)
    next_report: float = 0.0

    def __post_init__(self) -> None:
        self.next_report = self.report_every

    def pace(self, step: int, stats: _Counts) -> float:
        """Sleep until physics step ``step`` is due; the wall time (s) since the start."""
        wall = time.perf_counter() - self.t0
        target = step * self.dt + self.lost
        if target > wall:
            time.sleep(target - wall)
        elif wall - target > self.max_lag:
            self.lost += wall - target
            self.resyncs += 1
            log.warning("sim %.0f ms behind the wall clock (stopped or starved): resuming from here",
                        (wall - target) * 1e3)
        elif wall - target > 5 * self.dt:
            stats.late_steps += 1
        return wall

    def status_due(self, wall: float, sim: float) -> float | None:
        """The real-time factor since the last status, when one is due (every wall second)."""
        if wall < self.next_status:
            return None
        self.next_status += 1.0
        rtf = (sim - self.status_mark[1]) / max(wall - self.status_mark[0], 1e-9)
        self.status_mark = (wall, sim)
        return rtf

    def report_due(self, wall: float) -> bool:
        if not self.report_every or wall < self.next_report:
            return False
        self.next_report += self.report_every
        return True
