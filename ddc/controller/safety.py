"""The G1 LowCmd loop's safety state machine (docs/protocols.md §4), a pure class on arrays and times.

States and transitions::

    WAIT ──first valid LowState──▶ RAMP ──ramp done──▶ HOLD ──start()──▶ POLICY
      ▲                              ▲                                    │
      │                              └──────── recovered ◀── DAMPING ◀────┘ fault (any state)

- WAIT: no valid `LowState` yet; nothing is commanded (motors disabled).
- RAMP: from the measured pose to the default pose over ``ramp_time`` (≥ 2 s on the robot), default
  gains.
- HOLD: default pose, default gains, until an explicit `start`.
- POLICY: the policy's joint targets.
- DAMPING: kp = 0, small kd, tau = 0 — what Unitree's drivers do. Entered on a stale state (no valid
  `LowState` for longer than ``stall_hold``), on a tilt above ``max_tilt``, or on a non-finite
  action. A stale fault recovers on the next valid state (ramp again from the measured pose, then the
  policy resumes if it was running and ``resume_after_fault``); a tilt or action fault is latched until
  `reset` (a new episode or an operator command).

Stalls have two levels (docs/protocols.md §4). A *short stall* — no valid `LowState` for more than
``stale_periods`` control periods but at most ``stall_hold`` seconds — changes no mode: the policy pauses
(`stalled`: it never steps on an old state), the last targets stay in force (what the motor drivers do
with the last command anyway) and the policy resumes with the next valid state, without a ramp. Only a
longer gap is the stale-state fault above (damping, then a ramp).

Operator commands (realtime): `damp` — damping until the next `start` (which ramps from the measured
pose first); `estop` — damping latched against everything (faults, episodes, `start`) until an explicit
`operator_reset`; `operator_reset` also clears a latched tilt / action fault and ramps, then holds.

With a ``start_guard`` (the deploy safeguards, realtime only) every ramp from the measured pose —
leaving WAIT, recovering from a stale state, an operator start or reset — first passes
`guard.check_start`: the newest state fresh and the pose near the default. A refusal for the pose stays
(``start_blocked``, reason in ``refusal``) until the operator sends `start` or `operator_reset`: the
robot never starts moving by itself while someone places its limbs. Without one (lockstep scoring)
the machine behaves exactly as before.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from ddc.controller.guard import GuardCfg, check_start
from ddc.robot import g1


class Mode(enum.Enum):
    WAIT = "wait"
    RAMP = "ramp"
    HOLD = "hold"
    POLICY = "policy"
    DAMPING = "damping"


class Fault(enum.Enum):
    STALE_STATE = "stale_state"
    TILT = "tilt"
    BAD_ACTION = "bad_action"
    DAMP = "damp"
    """Operator damping (``damp``): recovers on the next ``start``."""
    ESTOP = "estop"
    """Operator / remote e-stop: damping until an explicit operator reset."""


@dataclass(frozen=True, kw_only=True)
class SafetyCfg:
    """Thresholds of the safety state machine."""

    control_period: float = g1.CONTROL_PERIOD
    """Policy period (s); 50 Hz."""
    stale_periods: int = 3
    """A stall begins after this many control periods without a valid LowState: the policy pauses and the
    last targets stay in force (a short stall; see ``stall_hold``)."""
    stall_hold: float = 0.15
    """Longest gap (s) without a valid LowState that keeps the last targets in force; the policy resumes
    with the next state, no ramp. A longer gap is the stale-state fault: damping, then a ramp. Set it to
    ``stale_periods * control_period`` to damp at the first sign of a stall."""
    ramp_time: float = 2.0
    """Duration of the ramp to the default pose (s); ≥ 2 s on the robot."""
    max_tilt: float = 1.0
    """Base tilt (rad) beyond which the loop goes to damping."""
    damping_kd: float = 1.0
    """kd of every motor while damping (N·m·s/rad)."""
    resume_after_fault: bool = True
    """After a stale-state fault recovers and the ramp ends, resume the policy if it was running."""

    def __post_init__(self) -> None:
        if self.control_period <= 0 or self.stale_periods < 1 or self.ramp_time < 0:
            raise ValueError("SafetyCfg: control_period > 0, stale_periods ≥ 1, ramp_time ≥ 0 required")
        if self.stall_hold < self.stale_periods * self.control_period - 1e-12:
            raise ValueError(f"SafetyCfg: stall_hold ({self.stall_hold} s) must be ≥ stale_periods × "
                             f"control_period ({self.stale_periods * self.control_period:g} s)")


@dataclass(frozen=True)
class MotorTargets:
    """What one LowCmd carries for the 29 joints."""

    q: npt.NDArray[np.float64]
    dq: npt.NDArray[np.float64]
    kp: npt.NDArray[np.float64]
    kd: npt.NDArray[np.float64]
    tau: npt.NDArray[np.float64]
    enable: bool

    @classmethod
    def damping(cls, kd: float) -> MotorTargets:
        z = np.zeros(g1.NUM_DOF)
        return cls(q=z, dq=z, kp=z, kd=np.full(g1.NUM_DOF, kd), tau=z, enable=True)

    @classmethod
    def pose(cls, q: npt.ArrayLike, kp: npt.ArrayLike = g1.KP, kd: npt.ArrayLike = g1.KD) -> MotorTargets:
        z = np.zeros(g1.NUM_DOF)
        return cls(q=clamp_to_limits(q), dq=z, kp=np.asarray(kp, float), kd=np.asarray(kd, float), tau=z,
                   enable=True)


@functools.cache
def _limits() -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    from ddc.robot.kinematics import joint_limits

    return joint_limits()


def clamp_to_limits(q: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Clamp each joint target to its own URDF limit (``np.clip``'s values — NaN stays NaN — without its
    wrapper; the limits read once)."""
    lo, hi = _limits()
    return np.minimum(np.maximum(np.asarray(q, dtype=np.float64), lo), hi)


def tilt_of(quat: npt.ArrayLike) -> float:
    """Angle (rad) between the base z axis and the world vertical, from a w x y z quaternion."""
    w, x, y, z = np.asarray(quat, dtype=np.float64)
    n = w * w + x * x + y * y + z * z
    cos_tilt = 1.0 - 2.0 * (x * x + y * y) / n
    return float(np.arccos(np.clip(cos_tilt, -1.0, 1.0)))


@dataclass
class SafetyMachine:
    """The loop's mode, advanced by `on_state`, `tick`, `start`, `reset`."""

    cfg: SafetyCfg = field(default_factory=SafetyCfg)
    mode: Mode = Mode.WAIT
    fault: Fault | None = None
    faults: dict[str, int] = field(default_factory=dict)
    """How many times each fault fired."""
    policy_requested: bool = False
    last_state_time: float | None = None
    last_q: npt.NDArray[np.float64] | None = None
    ramp_start_time: float = 0.0
    ramp_from: npt.NDArray[np.float64] | None = None
    transitions: list[tuple[float, str, str]] = field(default_factory=list)
    start_guard: GuardCfg | None = None
    """The start check's limits (None: every ramp starts unchecked, as in lockstep scoring)."""
    refusal: str = ""
    """Why the machine does not start (ramp) now, for the status line; empty if nothing is refused."""
    start_blocked: bool = False
    """A start was refused for the pose: no ramp until the operator's next `start` / `operator_reset`."""
    estopped: bool = False
    """An e-stop is latched: damping whatever happens, until `operator_reset`."""
    stalled: bool = False
    """A short stall is on: no valid state for ``stale_periods`` periods, not yet ``stall_hold`` (the
    policy pauses, the last targets stay in force)."""
    stalls: int = 0
    """Short stalls so far (each one that began, whether it ended with the next state or in damping)."""

    def _go(self, now: float, mode: Mode) -> None:
        if self.estopped and mode is not Mode.DAMPING:
            return
        if mode is not self.mode:
            self.transitions.append((now, self.mode.value, mode.value))
            self.mode = mode

    def _raise(self, now: float, fault: Fault) -> None:
        if not self.estopped:  # the e-stop stays the active fault
            self.fault = fault
        self.faults[fault.value] = self.faults.get(fault.value, 0) + 1
        self._go(now, Mode.DAMPING)

    def _try_ramp(self, now: float, age: float) -> bool:
        """Start the ramp from the measured pose, unless the start check refuses it."""
        if self.estopped:
            return False
        if self.start_guard is not None:
            if self.start_blocked:
                return False
            assert self.last_q is not None
            verdict = check_start(age, self.last_q, self.start_guard)
            if not verdict.ok:
                if not self.refusal:
                    self.faults["start_refused"] = self.faults.get("start_refused", 0) + 1
                self.refusal = verdict.reason
                # a stale state clears with the next one; a pose far from the default waits for the operator
                self.start_blocked = age <= self.start_guard.start_max_age
                return False
        self.refusal = ""
        self._start_ramp(now)
        return True

    def _resume(self, now: float) -> None:
        """The operator asks to move again: re-check and ramp from the measured pose (a refused start,
        operator damping, a stale or a latched fault)."""
        self.start_blocked = False
        if self.last_state_time is None:
            self.fault = None
            self.refusal = ""
            self._go(now, Mode.WAIT)
            return
        if self._try_ramp(now, now - self.last_state_time):
            self.fault = None

    def _start_ramp(self, now: float) -> None:
        self.ramp_from = None if self.last_q is None else self.last_q.copy()
        self.ramp_start_time = now
        self._go(now, Mode.RAMP if self.cfg.ramp_time > 0 else Mode.HOLD)

    def on_state(self, now: float, q: npt.ArrayLike, quat: npt.ArrayLike, *, age: float = 0.0) -> None:
        """A valid LowState arrived (decoded, CRC checked, finite); ``age``: how long before ``now`` it
        was received (for the start check's freshness)."""
        self.last_state_time = now
        self.last_q = np.asarray(q, dtype=np.float64).copy()
        self.stalled = False
        if (tilt_of(quat) > self.cfg.max_tilt and self.mode is not Mode.WAIT and self.fault is not Fault.TILT
                and not self.estopped):
            self._raise(now, Fault.TILT)
            return
        if self.mode is Mode.WAIT:
            self._try_ramp(now, age)
        elif self.mode is Mode.DAMPING and self.fault is Fault.STALE_STATE and self._try_ramp(now, age):
            self.fault = None

    def on_action(self, now: float, action: npt.ArrayLike) -> bool:
        """Check a policy action; a non-finite one sends the loop to damping. Returns True if usable."""
        if np.all(np.isfinite(np.asarray(action, dtype=np.float64))):
            return True
        self._raise(now, Fault.BAD_ACTION)
        return False

    def tick(self, now: float) -> Mode:
        """Advance time: detect a stall (short: pause the policy; long: the stale-state fault), finish the
        ramp. Returns the mode to command."""
        gap = np.inf if self.last_state_time is None else now - self.last_state_time
        live = self.last_state_time is not None and self.mode not in (Mode.WAIT, Mode.DAMPING)
        if live and gap > self.cfg.stale_periods * self.cfg.control_period:
            if not self.stalled:
                self.stalled = True
                self.stalls += 1
            if gap > self.cfg.stall_hold:
                self.stalled = False
                self._raise(now, Fault.STALE_STATE)
        if self.mode is Mode.RAMP and now - self.ramp_start_time >= self.cfg.ramp_time:
            self._go(now, Mode.HOLD)
        if self.mode is Mode.HOLD and self.policy_requested and self.fault is None:
            self._go(now, Mode.POLICY)
        return self.mode

    def start(self, now: float) -> None:
        """The explicit start: the policy takes over once the ramp has ended. From operator damping or a
        refused start it first ramps again from the measured pose (if the start check passes); during an
        e-stop it is refused."""
        if self.estopped:
            self.refusal = "e-stop latched: send reset first"
            return
        self.policy_requested = True
        resumable = self.mode is Mode.WAIT or self.fault in (None, Fault.DAMP, Fault.STALE_STATE)
        if resumable and (self.fault is Fault.DAMP or self.start_blocked):
            self._resume(now)
        self.tick(now)

    def damp(self, now: float) -> None:
        """Operator damping: the policy stops, the motors damp until the next `start` (a latched fault
        stays the active one)."""
        self.policy_requested = False
        if self.fault not in (Fault.TILT, Fault.BAD_ACTION):
            self._raise(now, Fault.DAMP)

    def estop(self, now: float) -> None:
        """E-stop: damping, latched until `operator_reset`."""
        self.policy_requested = False
        self._raise(now, Fault.ESTOP)
        self.fault = Fault.ESTOP
        self.estopped = True

    def operator_reset(self, now: float) -> None:
        """The operator's reset: clear an e-stop, a latched fault or a refused start, then ramp from the
        measured pose (start check permitting) and hold until the next `start`. Nothing to clear: no-op."""
        if not (self.estopped or self.fault is not None or self.start_blocked or self.refusal):
            return
        self.estopped = False
        self.policy_requested = False
        self.refusal = ""
        if self.fault is not None:
            self.fault = Fault.DAMP  # acknowledged: damping until the ramp below (or a later start) succeeds
        self._resume(now)

    def stop(self, now: float) -> None:
        """Back to holding the default pose."""
        self.policy_requested = False
        if self.mode is Mode.POLICY:
            self._go(now, Mode.HOLD)

    def reset(self, now: float, *, skip_ramp: bool = False) -> None:
        """Clear a latched fault (new episode / operator). ``skip_ramp`` goes straight to POLICY if
        requested (lockstep episodes start from a consistent sim reset). An e-stop is not cleared."""
        if self.estopped:
            return
        self.fault = None
        if self.last_state_time is None:
            self._go(now, Mode.WAIT)
            return
        if skip_ramp:
            self._go(now, Mode.POLICY if self.policy_requested else Mode.HOLD)
        else:
            self._start_ramp(now)

    def targets(self, now: float, policy: MotorTargets | None = None) -> MotorTargets | None:
        """Motor targets for the current mode (None in WAIT: send nothing). In POLICY the policy's
        targets pass through with each joint target clamped to its limit."""
        if self.mode is Mode.WAIT:
            return None
        if self.mode is Mode.DAMPING:
            return MotorTargets.damping(self.cfg.damping_kd)
        if self.mode is Mode.RAMP:
            alpha = min(1.0, (now - self.ramp_start_time) / max(self.cfg.ramp_time, 1e-9))
            start = g1.DEFAULT_POSE if self.ramp_from is None else self.ramp_from
            return MotorTargets.pose((1.0 - alpha) * start + alpha * g1.DEFAULT_POSE)
        if self.mode is Mode.POLICY and policy is not None:
            return MotorTargets(q=clamp_to_limits(policy.q), dq=policy.dq, kp=policy.kp, kd=policy.kd, tau=policy.tau,
                                enable=policy.enable)
        return MotorTargets.pose(g1.DEFAULT_POSE)
