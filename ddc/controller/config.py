"""Configuration of the controller (`ddc control`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True, kw_only=True)
class ControlCfg:
    """The G1 LowCmd loop."""

    mode: Literal["realtime", "lockstep"] = "realtime"
    """realtime: answer every LowState (500 Hz) with a LowCmd, policy at 50 Hz, like on the robot.
    lockstep: answer each LowStateBatch of a lockstep sim worker with one LowCmdBatch."""
    robot: str = ""
    """Robot name in the topic keys; default ``g1`` (realtime) or ``sim0`` (lockstep)."""
    policy: str = "hold"
    """Policy: a built-in (hold, playback, balance), the path of an exported ONNX actor, or another method's
    adapter ``MODULE:FACTORY`` / ``PATH.py:FACTORY`` (see ddc.controller.adapters)."""
    clip: str = "hold"
    """Realtime: reference clip id to track (``hold`` = the default stand); lockstep takes it from
    each episode message."""
    motions: str = ""
    """Motion-set folder to resolve clip ids in (default: the built default set)."""
    protocol: Literal["clean", "noisy"] = "clean"
    """Observation protocol: clean, or noisy (OU IMU-orientation error on gyro and projected gravity,
    one-step-delayed joint-velocity noise; seeded by each episode's seed)."""
    noise: tuple[str, ...] = ()
    """Noisy protocol: overrides of its magnitudes, NAME=VALUE (names of ddc.controller.noise.NoiseCfg, e.g.
    orientation_std=0 to switch the IMU attitude error off for an ablation)."""
    autostart: bool = False
    """Start the policy as soon as the ramp to the default pose ends (otherwise wait for an
    operator `start`)."""
    ramp_time: float = 2.0
    """Seconds of the ramp from the measured pose to the default pose (≥ 2 s on the robot)."""
    stale_periods: int = 3
    """Damping after this many control periods (20 ms) without a valid LowState."""
    max_tilt: float = 1.0
    """Base tilt (rad) that sends the loop to damping."""
    duration: float = 0.0
    """Stop after this many wall-clock seconds (0: until SIGINT/SIGTERM or an operator shutdown)."""
    report_every: float = 5.0
    """Seconds between status lines; 0 for none."""

    def __post_init__(self) -> None:
        if self.ramp_time < 0 or self.stale_periods < 1 or self.duration < 0:
            raise ValueError("ramp_time ≥ 0, stale_periods ≥ 1 and duration ≥ 0 are required")
        if self.noise:  # imported only when needed: a config stays cheap to build
            from ddc.controller.noise import check_overrides

            check_overrides(self.protocol, self.noise)

    @property
    def robot_name(self) -> str:
        return self.robot or ("g1" if self.mode == "realtime" else "sim0")
