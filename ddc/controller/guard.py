"""Deploy safeguards: small, pure pieces the controller applies on the real robot (docs/deploy.md; protocols.md §4).

The paper's deploy additions — numeric clipping of observations and actions, a light low-pass on the
waist encoders — and the runbook's: a per-tick limit on how far a joint target may move, a start check
(refuse unless the first LowState is fresh and the measured pose is near the default), a dry run
(compute and log every command, send none) and a one-line console status of mode and faults.

Nothing here does I/O or keeps time: every function takes what it needs, so each piece is unit-tested
on constructed numbers and the controller shell decides where to call it. The order per LowState:
`WaistLowPass` on the decoded joint state before the estimator and the observation builder; at a
policy step `clip_observation` on the actor input, `clip_action` on its output, then the targets
through `TargetRateLimiter` after the per-joint limit clamp; `check_start` when leaving ``wait``;
`CommandGate` in place of the publish call; `status_line` in the periodic report.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ddc.robot import g1

__all__ = [
    "CommandGate",
    "GuardCfg",
    "SlotGuard",
    "StartVerdict",
    "TargetRateLimiter",
    "WaistLowPass",
    "check_start",
    "clip_action",
    "clip_observation",
    "status_line",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class GuardCfg:
    """The deploy safeguards' settings (``ddc control --guard.*``).

    They apply to the realtime loop only (the robot's): a lockstep sim worker is scored unguarded, so
    benchmark results do not depend on them. Each piece has its own off switch; ``enabled`` is all of them.
    """

    enabled: bool = True
    """Realtime: apply the safeguards below (False: the controller as it was, for A/B runs in sim)."""
    obs_clip: float = 100.0
    """Observation entries are clipped to ±obs_clip (the normalized range the actor saw in training); a
    NaN/Inf entry is not clipped but sends the loop to damping (fault ``bad_action``). ``inf``: no clip."""
    action_clip: float = 10.0
    """Action entries (residuals about the default pose, in action-scale units) are clipped to ±action_clip
    before they become joint targets; ``inf``: no clip."""
    waist_cutoff_hz: float = 20.0
    """Cut-off of the first-order low-pass on the waist encoders (q and dq of joints 12-14); 0: off."""
    control_hz: float = 500.0
    """Rate at which the low-pass is fed: every LowState (the robot's 500 Hz)."""
    max_target_step: float = 0.05
    """Largest change of any joint's position target from one command to the next (rad; 25 rad/s at
    500 Hz); 0: no limit."""
    start_max_age: float = 0.05
    """Start (leave ``wait``, or ramp again after a fault) only if the newest LowState is at most this old
    (s); ``inf``: no check."""
    start_max_pose_error: float = 0.5
    """Start only if every joint is within this distance (rad) of the default pose; a refusal holds until
    the operator sends ``start`` or ``reset`` again; ``inf``: no check."""

    def __post_init__(self) -> None:
        for name in ("obs_clip", "action_clip", "start_max_age", "start_max_pose_error", "control_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GuardCfg.{name} must be > 0")
        if not (self.waist_cutoff_hz >= 0 and self.max_target_step >= 0):
            raise ValueError("GuardCfg.waist_cutoff_hz and max_target_step must be ≥ 0")


def clip_observation(obs: npt.ArrayLike, limit: float) -> tuple[FloatArray, int]:
    """``obs`` clipped to ±limit and the number of entries that were clipped.

    Raises:
        ValueError: a NaN/Inf entry (clipping would hide it; the caller's fault path must see it).
    """
    a = np.asarray(obs, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"observation has {int(np.sum(~np.isfinite(a)))} non-finite entries")
    clipped = np.clip(a, -limit, limit)
    return clipped, int(np.count_nonzero(clipped != a))


def clip_action(action: npt.ArrayLike, limit: float) -> tuple[FloatArray, int]:
    """``action`` clipped to ±limit and the number of clipped entries (NaN/Inf raise, as in observations)."""
    a = np.asarray(action, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action has {int(np.sum(~np.isfinite(a)))} non-finite entries")
    clipped = np.clip(a, -limit, limit)
    return clipped, int(np.count_nonzero(clipped != a))


class WaistLowPass:
    """First-order low-pass ``y += alpha (x - y)`` on the waist joints' q and dq; other joints pass through.

    ``alpha = 1 - exp(-2 pi fc / fs)``: the discrete equivalent of a one-pole filter with cut-off ``fc``.
    The first sample initializes the state (no start-up transient from zero).
    """

    def __init__(self, cutoff_hz: float, rate_hz: float, joints: tuple[int, ...] = g1.WAIST) -> None:
        if cutoff_hz < 0 or rate_hz <= 0:
            raise ValueError("cutoff_hz ≥ 0 and rate_hz > 0 are required")
        self.alpha = 1.0 if cutoff_hz == 0 else 1.0 - math.exp(-2.0 * math.pi * cutoff_hz / rate_hz)
        self.joints = np.asarray(joints, dtype=np.intp)
        self._q: FloatArray | None = None
        self._dq: FloatArray | None = None

    def reset(self) -> None:
        """Forget the state (after a stall or a reset the next sample starts fresh)."""
        self._q = self._dq = None

    def __call__(self, q: npt.ArrayLike, dq: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Filtered copies of the joint positions and velocities (29-vectors)."""
        q_out = np.array(q, dtype=np.float64)
        dq_out = np.array(dq, dtype=np.float64)
        j = self.joints
        if self._q is None or self._dq is None:
            self._q, self._dq = q_out[j].copy(), dq_out[j].copy()
        else:
            self._q += self.alpha * (q_out[j] - self._q)
            self._dq += self.alpha * (dq_out[j] - self._dq)
        q_out[j], dq_out[j] = self._q, self._dq
        return q_out, dq_out


class TargetRateLimiter:
    """Limits how far each joint's position target moves from one command to the next.

    The first target after `reset` is taken from the measured pose (``reset(q_measured)``), so a policy
    that starts far from where the robot is cannot jerk it there in one step.
    """

    def __init__(self, max_step: float) -> None:
        if max_step < 0:
            raise ValueError("max_step must be ≥ 0")
        self.max_step = max_step
        self._last: FloatArray | None = None
        self.limited = 0
        """Commands in which at least one joint was limited."""

    def reset(self, q: npt.ArrayLike | None = None) -> None:
        """Start from ``q`` (the measured pose) or, with None, from the next target as is."""
        self._last = None if q is None else np.array(q, dtype=np.float64)

    def __call__(self, target: npt.ArrayLike) -> FloatArray:
        """The target, moved at most ``max_step`` per joint from the previous one."""
        t = np.array(target, dtype=np.float64)
        if self.max_step > 0 and self._last is not None:
            lo, hi = self._last - self.max_step, self._last + self.max_step
            limited = np.clip(t, lo, hi)
            if np.any(limited != t):
                self.limited += 1
            t = limited
        self._last = t.copy()
        return t


@dataclass(frozen=True)
class StartVerdict:
    """Whether the controller may leave ``wait`` and begin its ramp, and why not."""

    ok: bool
    reason: str


def check_start(state_age: float, q: npt.ArrayLike, cfg: GuardCfg,
                default: npt.ArrayLike = g1.DEFAULT_POSE) -> StartVerdict:
    """Refuse to start unless the newest LowState is fresh and the pose is near the default.

    Args:
        state_age: seconds since the newest valid LowState arrived (inf if none yet).
        q: measured joint positions (29).
        cfg: the limits.
        default: the pose the ramp goes to.
    """
    if not state_age <= cfg.start_max_age:
        return StartVerdict(False, f"state is {state_age * 1e3:.0f} ms old (limit {cfg.start_max_age * 1e3:.0f} ms)")
    err = np.abs(np.asarray(q, dtype=np.float64) - np.asarray(default, dtype=np.float64))
    if not np.all(np.isfinite(err)):
        return StartVerdict(False, "pose has non-finite joint positions")
    worst = int(np.argmax(err))
    if err[worst] > cfg.start_max_pose_error:
        return StartVerdict(False, f"{g1.JOINT_NAMES[worst]} is {err[worst]:.2f} rad from the default pose "
                                   f"(limit {cfg.start_max_pose_error:.2f} rad): put the robot near its stand pose")
    return StartVerdict(True, "")


def status_line(mode: str, fault: str, counters: Mapping[str, int], *, dry_run: bool = False,
                state_age: float | None = None) -> str:
    """One console line: mode, fault, state age and the non-zero counters, e.g.
    ``[DRY RUN] mode policy | fault - | state 2 ms | crc 3 clipped_obs 1``."""
    parts = [f"mode {mode}", f"fault {fault or '-'}"]
    if state_age is not None:
        parts.append("state none" if not math.isfinite(state_age) else f"state {state_age * 1e3:.0f} ms")
    nonzero = " ".join(f"{k} {v}" for k, v in sorted(counters.items()) if v)
    parts.append(nonzero or "no drops")
    return ("[DRY RUN] " if dry_run else "") + " | ".join(parts)


class CommandGate:
    """Sends commands, or in a dry run keeps and counts them instead (the newest ``keep`` for the log)."""

    def __init__(self, dry_run: bool, keep: int = 1000) -> None:
        self.dry_run = dry_run
        self.sent = 0
        self.withheld = 0
        self.recent: collections.deque[Any] = collections.deque(maxlen=keep)

    def __call__(self, cmd: Any, publish: Callable[[Any], None]) -> bool:
        """``publish(cmd)`` unless this is a dry run; returns whether it was sent."""
        self.recent.append(cmd)
        if self.dry_run:
            self.withheld += 1
            return False
        publish(cmd)
        self.sent += 1
        return True


class SlotGuard:
    """One env's safeguards as the controller core applies them, with their counters.

    Per LowState `state` (the waist low-pass); per policy step `observation` and `action`; per command
    `target` (the rate limit, restarted from the measured pose whenever the loop damps, waits or begins a
    ramp, so the ramp and the motion after a fault start where the robot is).
    """

    def __init__(self, cfg: GuardCfg) -> None:
        self.cfg = cfg
        self.waist = WaistLowPass(cfg.waist_cutoff_hz, cfg.control_hz)
        self.rate = TargetRateLimiter(cfg.max_target_step)
        self.clipped_obs = 0
        """Policy steps whose observation had at least one entry clipped."""
        self.clipped_action = 0
        """Policy steps whose action had at least one entry clipped."""
        self.bad_obs = 0
        """Policy steps refused for a non-finite observation (each sends the loop to damping)."""
        self._mode = ""

    def counters(self) -> dict[str, int]:
        """The counters by name (for the status line)."""
        return {"clipped_obs": self.clipped_obs, "clipped_action": self.clipped_action, "bad_obs": self.bad_obs,
                "rate_limited": self.rate.limited}

    def state(self, q: npt.ArrayLike, dq: npt.ArrayLike, *, gap: bool = False) -> tuple[FloatArray, FloatArray]:
        """The joint state with the waist low-passed; ``gap``: the stream was interrupted (the filter
        restarts from this sample instead of gliding from a pose the robot left long ago)."""
        if gap:
            self.waist.reset()
        return self.waist(q, dq)

    def observation(self, obs: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """The actor observation clipped (float32 again; entries within the limit are unchanged bit for bit).

        Raises:
            ValueError: a NaN/Inf entry.
        """
        clipped, n = clip_observation(obs, self.cfg.obs_clip)
        if n:
            self.clipped_obs += 1
            return clipped.astype(np.float32)
        return obs

    def action(self, q_target: npt.ArrayLike, action: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The joint targets and the action with the action clipped: a clipped entry's target becomes
        ``default + scale · a_clipped`` (how every runner maps actions to targets); the others are untouched.

        Raises:
            ValueError: a NaN/Inf action entry.
        """
        a = np.asarray(action, dtype=np.float64)
        clipped, n = clip_action(a, self.cfg.action_clip)
        q = np.asarray(q_target, dtype=np.float64)
        if not n:
            return q, a
        self.clipped_action += 1
        return np.where(clipped != a, g1.DEFAULT_POSE + g1.ACTION_SCALE * clipped, q), clipped

    def target(self, q: npt.ArrayLike, mode: str, measured_q: npt.ArrayLike | None) -> FloatArray:
        """The position targets of one command in safety mode ``mode``, rate-limited (damping and wait:
        passed as is, the limiter follows the measured pose; the first command, and the first of a ramp,
        are limited about the measured pose)."""
        before, self._mode = self._mode, mode
        if mode in ("damping", "wait"):
            self.rate.reset(measured_q)
            return np.asarray(q, dtype=np.float64)
        if mode != before and (mode == "ramp" or before in ("", "wait")):  # also the very first command
            self.rate.reset(measured_q)
        return self.rate(q)
