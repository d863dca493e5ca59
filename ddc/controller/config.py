"""Configuration of the controller (`ddc control`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Annotated, Literal

from ddc import verbs
from ddc.controller.balance import BalanceCfg
from ddc.controller.guard import GuardCfg
from ddc.controller.noise import NoiseCfg
from ddc.controller.safety import SafetyCfg


@dataclass(frozen=True, kw_only=True)
class ControlCfg:
    """The G1 LowCmd loop."""

    mode: Literal["realtime", "lockstep"] = "realtime"
    """realtime: answer every LowState (500 Hz) with a LowCmd, policy at 50 Hz, like on the robot.
    lockstep: answer each LowStateBatch of a lockstep sim worker with one LowCmdBatch."""
    robot: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Robot name in the topic keys; default ``g1`` (realtime) or ``sim0`` (lockstep)."""
    policy: str = "hold"
    """Policy: a built-in (hold, playback, balance), the path of an exported ONNX actor, or another method's
    adapter ``MODULE:FACTORY`` / ``PATH.py:FACTORY`` (see ddc.controller.adapters)."""
    balance: BalanceCfg = dataclasses.field(default_factory=BalanceCfg)
    """Gains and options of the model-based ``balance`` policy (and its estimator)."""
    clip: str = "hold"
    """Realtime: reference clip id to track (``hold`` = the default stand); lockstep takes it from
    each episode message."""
    motions: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Motion-set folder to resolve clip ids in (default: the built default set)."""
    protocol: Literal["clean", "noisy"] = "clean"
    """Observation protocol: clean, or noisy (OU IMU-orientation error on gyro and projected gravity,
    one-step-delayed joint-velocity noise; seeded by each episode's seed)."""
    noise: NoiseCfg = dataclasses.field(default_factory=NoiseCfg)
    """Noisy protocol: its magnitudes, e.g. --noise.orientation-std 0 to switch the IMU attitude error off
    for an ablation (the old spelling --noise orientation_std=0 is accepted too)."""
    safety: SafetyCfg = dataclasses.field(default_factory=SafetyCfg)
    """The safety state machine: ramp to the default pose, stale-state and tilt faults, damping."""
    guard: GuardCfg = dataclasses.field(default_factory=GuardCfg)
    """Realtime: the deploy safeguards — observation / action clipping, the waist low-pass, the per-command
    target-change limit, the start check (fresh state, pose near the default). Lockstep runs without them."""
    dry_run: bool = False
    """Realtime: compute every command and log it, publish none (the console status shows DRY RUN): the
    first run on a robot, to see what the controller would do."""
    remote: bool = True
    """Realtime: act on the G1 wireless remote's buttons in each LowState (start, select: stop,
    L1+A: damp, B: e-stop)."""
    autostart: bool = False
    """Start the policy as soon as the ramp to the default pose ends (otherwise wait for an
    operator `start`)."""
    duration: float = 0.0
    """Stop after this many wall-clock seconds (0: until SIGINT/SIGTERM or an operator shutdown)."""
    report_every: float = 5.0
    """Seconds between status lines; 0 for none."""

    def __post_init__(self) -> None:
        if self.duration < 0:
            raise ValueError("--duration must be ≥ 0")
        if self.dry_run and self.mode != "realtime":
            raise ValueError("--dry-run is for the realtime loop (a lockstep sim worker waits for every command)")
        if self.protocol != "noisy" and self.noise != NoiseCfg():
            raise ValueError("--noise.* magnitudes need --protocol noisy")

    @property
    def robot_name(self) -> str:
        return self.robot or ("g1" if self.mode == "realtime" else "sim0")
