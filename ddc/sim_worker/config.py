"""Configuration of a sim worker (`ddc sim`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Annotated, Literal

from ddc import verbs
from ddc.robot.g1 import CONTROL_PERIOD
from ddc.robot.plant import PlantCfg
from ddc.sim_worker.env import BandCfg, EnvCfg


def _sim_plant() -> PlantCfg:
    return PlantCfg(visual_meshes=False)


@dataclass(frozen=True, kw_only=True)
class SimCfg:
    """A MuJoCo sim worker playing one robot (realtime) or K robots (lockstep)."""

    mode: Literal["realtime", "lockstep"] = "realtime"
    """realtime: physics at wall-clock rate, LowState at --state-hz, like the robot. lockstep: one control
    tick (20 ms of physics) per received command batch, deterministic, as fast as the CPU allows."""
    robot: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Robot name in the topic keys (``ddc/<robot>/...``); default ``g1`` (realtime) or ``sim0`` (lockstep)."""
    num_envs: int = 1
    """Lockstep: environments in this worker (one batched message per tick for all of them)."""
    plant: PlantCfg = dataclasses.field(default_factory=_sim_plant)
    """How the MuJoCo plant is built. Lockstep steps the physics at ``plant.timestep`` (it must divide the
    20 ms control tick); realtime replaces the timestep by 1 / --physics-hz."""
    physics_hz: float = 1000.0
    """Realtime: physics rate (Hz); the plant's timestep becomes 1 / physics_hz."""
    state_hz: float = 500.0
    """Realtime: LowState rate (Hz), the robot's 500 Hz loop."""
    band: BandCfg = dataclasses.field(default_factory=BandCfg)
    """The elastic band (gantry) holding the torso: --band.enabled starts with it on."""
    command_timeout: float = 0.1
    """Realtime: seconds without a valid LowCmd before the motors go to damping, as the drivers do."""
    duration: float = 0.0
    """Stop after this many wall-clock seconds (0: run until SIGINT/SIGTERM or an operator shutdown)."""
    report_every: float = 5.0
    """Realtime: seconds between status lines (real-time factor, rates, drops); 0 for none."""
    pace: float = 0.0
    """Lockstep: at most this multiple of real time (1: a person can watch, `ddc score --watch`); 0: as fast
    as the controller answers. Results do not depend on it."""
    dds: bool = False
    """Realtime: be the robot on DDS (``rt/lowstate`` out at state_hz, ``rt/lowcmd`` in, checked as the G1
    does) instead of on Zenoh lowstate/lowcmd; truth, status and operator stay on Zenoh."""
    dds_domain: int = 1
    """--dds: DDS domain id (1, like Unitree's simulator; the real robot uses 0)."""
    dds_interface: str = "lo"
    """--dds: network interface CycloneDDS uses (empty: its choice)."""
    dds_peers: tuple[str, ...] = ()
    """--dds: unicast discovery peers; given, multicast is off (tests: 127.0.0.1)."""
    dds_uint8_as: Literal["byte", "uint8"] = "byte"
    """--dds: 8-bit member flavour of the unitree_hg types (byte: CycloneDDS 0.10.x peers, as the robot)."""

    def __post_init__(self) -> None:
        if self.pace < 0:
            raise ValueError(f"--pace must be ≥ 0, got {self.pace}")
        if self.num_envs < 1:
            raise ValueError(f"--num-envs must be ≥ 1, got {self.num_envs}")
        if self.mode == "realtime" and self.num_envs != 1:
            raise ValueError("realtime mode plays exactly one robot (--num-envs 1)")
        if self.physics_hz < 200.0:
            raise ValueError(f"--physics-hz must be ≥ 200, got {self.physics_hz}")
        if not 0 < self.state_hz <= self.physics_hz:
            raise ValueError("--state-hz must be in (0, physics_hz]")
        steps = CONTROL_PERIOD / self.timestep
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(f"the physics step ({self.timestep} s) must divide the 20 ms control tick")
        if self.duration < 0:
            raise ValueError("--duration must be ≥ 0")
        if self.dds and self.mode != "realtime":
            raise ValueError("--dds plays the robot in realtime mode only")

    @property
    def robot_name(self) -> str:
        return self.robot or ("g1" if self.mode == "realtime" else "sim0")

    @property
    def timestep(self) -> float:
        """The physics step (s): 1 / physics_hz in realtime, ``plant.timestep`` in lockstep."""
        return 1.0 / self.physics_hz if self.mode == "realtime" else self.plant.timestep

    @property
    def decimation(self) -> int:
        """Physics steps per control tick."""
        return max(1, round(CONTROL_PERIOD / self.timestep))


def env_cfg(cfg: SimCfg) -> EnvCfg:
    """The config of each env of a worker: realtime physics at ``physics_hz``, lockstep at ``plant.timestep``
    (the fixed physics period, 4 steps per 20 ms control tick)."""
    return EnvCfg(
        plant=dataclasses.replace(cfg.plant, timestep=cfg.timestep),
        decimation=cfg.decimation,
        command_timeout=cfg.command_timeout,
        band=cfg.band,
    )
