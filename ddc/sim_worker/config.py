"""Configuration of a sim worker (`ddc sim`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from ddc.robot.g1 import CONTROL_PERIOD, PHYSICS_PERIOD

if TYPE_CHECKING:
    from ddc.sim_worker.env import EnvCfg


@dataclass(frozen=True, kw_only=True)
class SimCfg:
    """A MuJoCo sim worker playing one robot (realtime) or K robots (lockstep)."""

    mode: Literal["realtime", "lockstep"] = "realtime"
    """realtime: physics at wall-clock rate, LowState at 500 Hz, like the robot. lockstep: one control
    tick (4 × 5 ms) per received command batch, deterministic, as fast as the CPU allows."""
    robot: str = ""
    """Robot name in the topic keys (``ddc/<robot>/...``); default ``g1`` (realtime) or ``sim0`` (lockstep)."""
    num_envs: int = 1
    """Lockstep: environments in this worker (one batched message per tick for all of them)."""
    physics_hz: float = 1000.0
    """Realtime: physics rate (Hz); the plant's timestep becomes 1 / physics_hz."""
    state_hz: float = 500.0
    """Realtime: LowState rate (Hz), the robot's 500 Hz loop."""
    band: bool = False
    """Start with the elastic band (gantry) holding the torso."""
    band_stiffness: float = 2000.0
    """Band spring stiffness (N/m)."""
    band_damping: float = 300.0
    """Band damping (N·s/m)."""
    command_timeout: float = 0.1
    """Realtime: seconds without a valid LowCmd before the motors go to damping, as the drivers do."""
    self_collision: bool = False
    """Let link meshes collide with each other (slower)."""
    duration: float = 0.0
    """Stop after this many wall-clock seconds (0: run until SIGINT/SIGTERM or an operator shutdown)."""
    report_every: float = 5.0
    """Realtime: seconds between status lines (real-time factor, rates, drops); 0 for none."""

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise ValueError(f"--num-envs must be ≥ 1, got {self.num_envs}")
        if self.mode == "realtime" and self.num_envs != 1:
            raise ValueError("realtime mode plays exactly one robot (--num-envs 1)")
        if self.physics_hz < 200.0:
            raise ValueError(f"--physics-hz must be ≥ 200, got {self.physics_hz}")
        if not 0 < self.state_hz <= self.physics_hz:
            raise ValueError("--state-hz must be in (0, physics_hz]")
        if self.duration < 0:
            raise ValueError("--duration must be ≥ 0")

    @property
    def robot_name(self) -> str:
        return self.robot or ("g1" if self.mode == "realtime" else "sim0")


def env_cfg(cfg: SimCfg) -> EnvCfg:
    """The config of each env of a worker: realtime physics at ``physics_hz``, lockstep at the fixed
    physics period (4 steps per 20 ms control tick)."""
    from ddc.robot.plant import PlantCfg
    from ddc.sim_worker.env import BandCfg, EnvCfg

    timestep = 1.0 / cfg.physics_hz if cfg.mode == "realtime" else PHYSICS_PERIOD
    decimation = max(1, round(CONTROL_PERIOD / timestep))
    return EnvCfg(
        plant=PlantCfg(timestep=timestep, self_collision=cfg.self_collision, visual_meshes=False),
        decimation=decimation,
        command_timeout=cfg.command_timeout,
        band=BandCfg(enabled=cfg.band, stiffness=cfg.band_stiffness, damping=cfg.band_damping),
    )
