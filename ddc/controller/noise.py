"""Observation corruption for the benchmark's noisy protocol (docs/metrics.md §7) — observations only.

What a real G1's sensors add, applied to the proprioception the *policy* sees (the scorer grades the
true state; the safety machine sees the measured state as on the robot):

- IMU orientation error, temporally correlated (Ornstein–Uhlenbeck): a small rotation ``e`` (rad, 3-d)
  that tilts the IMU attitude — hence projected gravity, the heading-frame projection of the dynamic CoM
  and the reference orientation term — and an independent OU error on the gyro (bias wander);
- joint velocities: white noise per control step, delivered one step late (``dq_obs(t) = dq(t−1) + n``),
  as a filtered encoder derivative would be.

The paper gives no magnitudes for this protocol; the defaults are typical of MEMS IMUs on humanoids
(≈ 1–2° attitude wander with a 0.5 s correlation time, 0.05 rad/s gyro bias wander) and of
differentiated 14-bit encoders at 50 Hz (0.2 rad/s). Each episode's noise is seeded from its seed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ddc.controller.obs import Proprio
from ddc.robot import g1


@dataclass(frozen=True, kw_only=True)
class NoiseCfg:
    """Magnitudes of the noisy protocol."""

    dt: float = g1.CONTROL_PERIOD
    """Control period (s) the processes are stepped at."""
    orientation_std: float = 0.025
    """Stationary standard deviation of the OU IMU-orientation error, per axis (rad)."""
    orientation_tau: float = 0.5
    """Correlation time of the orientation error (s)."""
    gyro_bias_std: float = 0.05
    """Stationary standard deviation of the OU gyro bias, per axis (rad/s)."""
    gyro_bias_tau: float = 1.0
    """Correlation time of the gyro bias (s)."""
    dof_vel_std: float = 0.2
    """Per-step joint-velocity noise (rad/s), applied with a one-step delay."""

    def __post_init__(self) -> None:
        if min(self.dt, self.orientation_tau, self.gyro_bias_tau) <= 0:
            raise ValueError("NoiseCfg: dt and correlation times must be positive")
        if min(self.orientation_std, self.gyro_bias_std, self.dof_vel_std) < 0:
            raise ValueError("NoiseCfg: standard deviations must be ≥ 0")


def noise_cfg(overrides: Sequence[str] = ()) -> NoiseCfg:
    """The noisy protocol's `NoiseCfg` with ``NAME=VALUE`` overrides, e.g. ``("orientation_std=0",)`` for an
    ablation without the IMU attitude error; raises ValueError naming a bad override."""
    fields = {f.name for f in dataclasses.fields(NoiseCfg)}
    changes: dict[str, float] = {}
    for item in overrides:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in fields:
            raise ValueError(f"noise override {item!r}: expected NAME=VALUE with NAME one of {sorted(fields)}")
        try:
            changes[name] = float(value)
        except ValueError:
            raise ValueError(f"noise override {item!r}: {value!r} is not a number") from None
    return NoiseCfg(**changes)


def noise_overrides(cfg: NoiseCfg) -> tuple[str, ...]:
    """The ``NAME=VALUE`` overrides that turn the default `NoiseCfg` into ``cfg`` (inverse of `noise_cfg`):
    what scoring jobs carry and the config hash covers."""
    base = NoiseCfg()
    return tuple(f"{f.name}={getattr(cfg, f.name)!r}" for f in dataclasses.fields(NoiseCfg)
                 if getattr(cfg, f.name) != getattr(base, f.name))


def expand_noise_flags(argv: Sequence[str]) -> list[str]:
    """Rewrite the old ``--noise NAME=VALUE`` / ``--noise=NAME=VALUE`` spelling into the nested flags
    ``--noise.name VALUE`` (``NAME`` a `NoiseCfg` field); other arguments pass unchanged. A bad
    ``NAME=VALUE`` raises ValueError naming it."""
    fields = {f.name for f in dataclasses.fields(NoiseCfg)}
    out: list[str] = []
    args = list(argv)
    i = 0
    while i < len(args):
        arg = args[i]
        if arg == "--noise" or arg.startswith("--noise="):
            if arg == "--noise":
                if i + 1 >= len(args):
                    raise ValueError("--noise needs NAME=VALUE (or use --noise.NAME VALUE)")
                item, i = args[i + 1], i + 2
            else:
                item, i = arg.partition("=")[2], i + 1
            name, sep, value = item.partition("=")
            name = name.strip()
            if not sep or name not in fields:
                raise ValueError(f"noise override {item!r}: expected NAME=VALUE with NAME one of {sorted(fields)}")
            out += [f"--noise.{name.replace('_', '-')}", value.strip()]
            continue
        out.append(arg)
        i += 1
    return out


def check_overrides(protocol: str, overrides: Sequence[str]) -> None:
    """Refuse noise overrides outside the noisy protocol, or ones `noise_cfg` cannot apply (ValueError)."""
    if overrides:
        if protocol != "noisy":
            raise ValueError("--noise overrides need --protocol noisy")
        noise_cfg(overrides)


def _ou_step(x: np.ndarray, rng: np.random.Generator, std: float, tau: float, dt: float) -> np.ndarray:
    """Exact discretisation of dx = −x/τ dt + σ√(2/τ) dW (stationary std σ)."""
    a, scale = _ou_coefficients(std, tau, dt)
    return a * x + scale * rng.standard_normal(x.shape)


@functools.cache
def _ou_coefficients(std: float, tau: float, dt: float) -> tuple[np.float64, np.float64]:
    """``(a, σ √(1 − a²))`` of `_ou_step` with ``a = e^{−dt/τ}`` (cached: the same per config)."""
    a = np.exp(-dt / tau)
    return a, std * np.sqrt(1.0 - a * a)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a.tolist()  # plain floats: the same arithmetic as numpy scalars, faster
    w2, x2, y2, z2 = b.tolist()
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def _quat_exp(rotvec: np.ndarray) -> np.ndarray:
    angle = math.sqrt(rotvec.dot(rotvec))  # np.linalg.norm's own formula
    r0, r1, r2 = rotvec.tolist()  # plain floats: the same IEEE operations as on the arrays
    if angle < 1e-12:
        return np.array([1.0, 0.5 * r0, 0.5 * r1, 0.5 * r2])
    sin = float(np.sin(angle / 2))  # numpy's own sin and cos, as before
    return np.array([np.cos(angle / 2), sin * (r0 / angle), sin * (r1 / angle), sin * (r2 / angle)])


class ObservationNoise:
    """The noisy protocol's corruption for one env; `reset` with the episode seed."""

    def __init__(self, cfg: NoiseCfg | None = None, seed: int = 0) -> None:
        self.cfg = cfg or NoiseCfg()
        self.reset(seed)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0xDDC]))
        c = self.cfg
        self.orientation = c.orientation_std * self.rng.standard_normal(3)
        self.gyro_bias = c.gyro_bias_std * self.rng.standard_normal(3)
        self.prev_dq: np.ndarray | None = None

    def __call__(self, p: Proprio) -> Proprio:
        c = self.cfg
        self.orientation = _ou_step(self.orientation, self.rng, c.orientation_std, c.orientation_tau, c.dt)
        self.gyro_bias = _ou_step(self.gyro_bias, self.rng, c.gyro_bias_std, c.gyro_bias_tau, c.dt)
        quat = _quat_mul(p.quat, _quat_exp(self.orientation))  # error in the body frame
        gyro = p.gyro + self.gyro_bias
        delayed = p.dq if self.prev_dq is None else self.prev_dq
        self.prev_dq = p.dq.copy()
        dq = delayed + c.dof_vel_std * self.rng.standard_normal(p.dq.shape)
        return Proprio(q=p.q, dq=dq, gyro=gyro, quat=quat / math.sqrt(quat.dot(quat)))  # dataclasses.replace's
