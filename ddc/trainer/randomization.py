"""Domain randomization, pushes and training observation noise (docs/training.md §4, paper Appendix "Training
Hyperparameters"), as configs and pure, seeded samplers.

Every sampler draws from a `numpy.random.Generator` the caller owns (one per env), so an env's
randomization is a function of its seed alone.

Where MuJoCo's model differs from the paper's simulator (IsaacSim / PhysX):

- **Friction.** PhysX has a static and a dynamic coefficient; a MuJoCo contact has one Coulomb
  coefficient (the larger of the two geoms'), and its soft contacts let a loaded contact creep at any
  tangential force, so there is no stiction to give a static coefficient a meaning. Both coefficients are
  drawn from the paper's ranges (static [0.3, 1.6], dynamic [0.3, 1.2], independently); MuJoCo gets the
  *dynamic* one by default (the force a slipping foot can still bear: the conservative choice for a
  balance policy), or the static one or their mean (`DomainRandCfg.friction_model`). It is written to the
  floor and to the foot contact spheres alike, so the pair's larger value is the drawn one.
- **Restitution.** MuJoCo contacts have no restitution coefficient; they are a spring-damper set by
  ``solref = (timeconst, dampratio)``. A linear spring-damper with damping ratio ζ < 1 bounces back with
  ``e = exp(−ζπ / √(1 − ζ²))``, so a drawn restitution e maps to ``ζ = −ln e / √(π² + ln² e)`` (e = 0 →
  ζ = 1, MuJoCo's default, critically damped: no bounce; e = 0.5 → ζ ≈ 0.215), with MuJoCo's default
  time constant (0.02 s), on the floor and the foot spheres. MuJoCo's contact impedance makes the bounce
  approximate, not exact.
- **Link masses** are scaled per body (the pelvis kept), with each body's inertia scaled by the same
  factor (the same shape, a denser material); the **base CoM offset** moves the pelvis' inertial frame.
- **Joint startup bias** is an encoder calibration offset per joint for the episode: the robot reports
  ``q + b`` and its joint PD servos on that reading, so the joint settles at ``q* − b`` for a target
  ``q*`` — what a mis-zeroed encoder does (BeyondMimic's default-joint-position randomization).
- **Pushes** add a uniform random velocity (world frame, per axis within the bounds) to the pelvis' linear
  and angular velocity, every 1–3 s (uniform), as IsaacLab's ``push_by_setting_velocity``.
- **Observation noise** is additive uniform on the actor observation's terms (the critic sees clean
  values): joint velocities, gyro, projected gravity, joint positions, reference orientation (6-d) and the
  dynamic-CoM block ("capture point (CoM rel. support)").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from ddc.controller.obs import ObsLayout

Array = npt.NDArray[np.float64]


def _check_range(name: str, lo: float, hi: float, *, minimum: float = -math.inf) -> None:
    if not (math.isfinite(lo) and math.isfinite(hi) and minimum <= lo <= hi):
        floor = minimum if math.isfinite(minimum) else "-inf"
        raise ValueError(f"{name}: expected {floor} ≤ lo ≤ hi, got ({lo}, {hi})")


@dataclass(frozen=True, kw_only=True)
class DomainRandCfg:
    """Per-episode physics randomization (the paper's ranges)."""

    enabled: bool = True
    """Randomize at all (off: the nominal plant every episode)."""
    static_friction: tuple[float, float] = (0.3, 1.6)
    """Static friction coefficient range (drawn; see the module docstring for MuJoCo's one coefficient)."""
    dynamic_friction: tuple[float, float] = (0.3, 1.2)
    """Dynamic friction coefficient range."""
    friction_model: Literal["dynamic", "static", "mean"] = "dynamic"
    """Which drawn coefficient MuJoCo's single Coulomb coefficient gets."""
    restitution: tuple[float, float] = (0.0, 0.5)
    """Restitution range, mapped to the contacts' damping ratio."""
    link_mass_scale: tuple[float, float] = (0.9, 1.1)
    """Per-link mass (and inertia) scale range; the base (pelvis) is not scaled."""
    base_com_offset: tuple[float, float, float] = (0.025, 0.05, 0.05)
    """Half-widths (x, y, z) of the uniform offset of the pelvis' centre of mass (m)."""
    joint_bias: float = 0.01
    """Half-width of the uniform per-joint encoder offset (rad)."""

    def __post_init__(self) -> None:
        _check_range("DomainRandCfg.static_friction", *self.static_friction, minimum=1e-6)
        _check_range("DomainRandCfg.dynamic_friction", *self.dynamic_friction, minimum=1e-6)
        _check_range("DomainRandCfg.restitution", *self.restitution, minimum=0.0)
        if self.restitution[1] >= 1.0:
            raise ValueError("DomainRandCfg.restitution must stay below 1")
        _check_range("DomainRandCfg.link_mass_scale", *self.link_mass_scale, minimum=1e-6)
        if len(self.base_com_offset) != 3 or min(self.base_com_offset) < 0:
            raise ValueError("DomainRandCfg.base_com_offset: three non-negative half-widths (m)")
        if self.joint_bias < 0:
            raise ValueError("DomainRandCfg.joint_bias must be ≥ 0")


@dataclass(frozen=True)
class DomainSample:
    """One episode's draw."""

    static_friction: float
    dynamic_friction: float
    friction: float
    """The coefficient MuJoCo gets (`DomainRandCfg.friction_model`)."""
    restitution: float
    dampratio: float
    """The contact damping ratio the restitution maps to."""
    link_mass_scale: Array
    """(n_links,) mass scale of each randomized body."""
    base_com_offset: Array
    """(3,) pelvis CoM offset (m)."""
    joint_bias: Array
    """(29,) encoder offsets (rad)."""


def restitution_dampratio(e: float) -> float:
    """The damping ratio ζ of a linear spring-damper that bounces back with restitution ``e`` in [0, 1)."""
    if not 0.0 <= e < 1.0:
        raise ValueError(f"restitution must be in [0, 1), got {e}")
    if e == 0.0:
        return 1.0
    log_e = math.log(e)
    return -log_e / math.sqrt(math.pi**2 + log_e**2)


def nominal_sample(n_links: int, n_joints: int) -> DomainSample:
    """The draw that leaves the plant as built (friction / damping as the plant's defaults: 1.0 / 1.0)."""
    return DomainSample(static_friction=1.0, dynamic_friction=1.0, friction=1.0, restitution=0.0, dampratio=1.0,
                        link_mass_scale=np.ones(n_links), base_com_offset=np.zeros(3), joint_bias=np.zeros(n_joints))


def sample_domain(rng: np.random.Generator, cfg: DomainRandCfg, n_links: int, n_joints: int) -> DomainSample:
    """One episode's physics draw (``cfg.enabled`` False: `nominal_sample`; no random numbers are used)."""
    if not cfg.enabled:
        return nominal_sample(n_links, n_joints)
    mu_s = float(rng.uniform(*cfg.static_friction))
    mu_d = float(rng.uniform(*cfg.dynamic_friction))
    friction = {"dynamic": mu_d, "static": mu_s, "mean": 0.5 * (mu_s + mu_d)}[cfg.friction_model]
    e = float(rng.uniform(*cfg.restitution))
    scale = rng.uniform(*cfg.link_mass_scale, size=n_links)
    half = np.asarray(cfg.base_com_offset, dtype=np.float64)
    offset = rng.uniform(-half, half)
    bias = rng.uniform(-cfg.joint_bias, cfg.joint_bias, size=n_joints)
    return DomainSample(static_friction=mu_s, dynamic_friction=mu_d, friction=friction, restitution=e,
                        dampratio=restitution_dampratio(e), link_mass_scale=scale, base_com_offset=offset,
                        joint_bias=bias)


@dataclass(frozen=True, kw_only=True)
class PushCfg:
    """Random pushes: a velocity kick of the pelvis every few seconds."""

    enabled: bool = True
    """Push at all."""
    interval_s: tuple[float, float] = (1.0, 3.0)
    """Range of the time between pushes (s), drawn uniformly after each push (and at the episode start)."""
    lin_vel: tuple[float, float, float] = (0.5, 0.5, 0.2)
    """Bounds (x, y, z) of the uniform linear-velocity kick, world frame (m/s)."""
    ang_vel: tuple[float, float, float] = (0.52, 0.52, 0.78)
    """Bounds (roll, pitch, yaw axes) of the uniform angular-velocity kick, world frame (rad/s)."""

    def __post_init__(self) -> None:
        _check_range("PushCfg.interval_s", *self.interval_s, minimum=1e-3)
        if len(self.lin_vel) != 3 or len(self.ang_vel) != 3 or min(*self.lin_vel, *self.ang_vel) < 0:
            raise ValueError("PushCfg.lin_vel / ang_vel: three non-negative bounds each")


def push_delay_ticks(rng: np.random.Generator, cfg: PushCfg, dt: float) -> int:
    """Control ticks until the next push (≥ 1)."""
    return max(1, int(round(float(rng.uniform(*cfg.interval_s)) / dt)))


def sample_push(rng: np.random.Generator, cfg: PushCfg) -> tuple[Array, Array]:
    """One push: (linear, angular) velocity kicks, world frame."""
    lin = np.asarray(cfg.lin_vel, dtype=np.float64)
    ang = np.asarray(cfg.ang_vel, dtype=np.float64)
    return rng.uniform(-lin, lin), rng.uniform(-ang, ang)


@dataclass(frozen=True, kw_only=True)
class ObsNoiseCfg:
    """Training observation noise on the actor observation: additive uniform ± these amplitudes."""

    enabled: bool = True
    """Add noise at all."""
    joint_vel: float = 0.5
    """Joint velocities (rad/s)."""
    base_ang_vel: float = 0.2
    """Gyro (rad/s)."""
    projected_gravity: float = 0.03
    """Projected gravity (unit vector components)."""
    joint_pos: float = 0.01
    """Joint positions (rad)."""
    ref_orientation: float = 0.05
    """Motion-reference orientation (6-d rotation components)."""
    dyn_com: float = 0.015
    """The dynamic-CoM block (CoM relative to support, position m and velocity m/s)."""

    def __post_init__(self) -> None:
        for name in ("joint_vel", "base_ang_vel", "projected_gravity", "joint_pos", "ref_orientation", "dyn_com"):
            if getattr(self, name) < 0:
                raise ValueError(f"ObsNoiseCfg.{name} must be ≥ 0")

    def terms(self) -> dict[str, float]:
        """Observation term → amplitude."""
        return {name: float(getattr(self, name)) for name in
                ("joint_vel", "base_ang_vel", "projected_gravity", "joint_pos", "ref_orientation", "dyn_com")}


def noise_amplitude(cfg: ObsNoiseCfg, layout: ObsLayout) -> npt.NDArray[np.float32]:
    """(layout.dim,) per-dimension amplitude of the uniform noise (0 where no noise or not ``enabled``)."""
    amp = np.zeros(layout.dim, np.float32)
    if not cfg.enabled:
        return amp
    slices = layout.slices()
    for term, value in cfg.terms().items():
        if term not in slices:
            raise ValueError(f"observation layout {layout.name} has no term {term!r}")
        amp[slices[term]] = value
    return amp
