"""Per-env proprioceptive state estimation for the model-based balance controller (`controller.balance`).

What a balance law needs from proprioception — the gravity direction in the base frame, the base angular
velocity, the joint velocities and, from them, the capture point — comes from sensors of very different
quality on a real robot, and in the benchmark's noisy protocol (`controller.noise`):

- **encoder positions** ``q`` are nearly exact;
- **joint velocities** ``q̇`` may be a delayed, noisy derivative (the noisy protocol: one step late plus
  0.2 rad/s white noise), while the difference of two encoder samples is noise-free but is the *mean*
  velocity of the last control period, not the current one;
- the **IMU attitude** may wander (a correlated ≈ 1.4° error; a 1° tilt moves the apparent CoM by 1.2 cm,
  half the sole's half-width) and the **gyro** may have a wandering bias;
- a **support sole standing flat** gives the gravity direction in base coordinates — and, with the
  encoder difference, the base's rotation over the period — through the leg's kinematics alone, as long
  as its centre of pressure stays inside it (a CoP on the edge rolls the foot).

`ProprioEstimator` (one per env, `reset` at each episode) fuses them in three steps:

1. **Joint velocities** (`JointVelocityFilter`): the reported ``q̇`` blended with the encoder difference,
   weighted by how noisy the reported ``q̇`` is. That noise is *measured*, not assumed: the median over the
   joints and over the last `EstimatorCfg.noise_window` ticks of the squared residual ``q̇_obs − Δq/Δt``,
   beyond what fast motion within a period explains (`velocity_residual_floor`) — the innovation-based
   noise adaptation of adaptive Kalman filtering, one scalar for the whole joint set. Its weight,
   `JointVelocityFilter.trust`, also sets how much the balance law trusts its velocity feedback.
2. **Gravity direction and gyro bias** (`TiltFilter`): an extended Kalman filter on ``[u, b, e]`` — ``u``
   the world's up axis in base coordinates, ``b`` the gyro bias, ``e`` the IMU's attitude error (both
   Ornstein–Uhlenbeck) — propagated with the bias-corrected gyro (``u̇ = u × ω``) and corrected with the
   IMU's up axis (``u + u × e``) and with the normal of the soles that carried the load with their CoP
   inside last tick (``u`` plus a small white tilt; outliers gated). The IMU error's magnitude is
   measured too, from the IMU attitude's increments against the gyro's (white for an OU error), and bounds
   the variances of ``e`` and ``b``: an IMU found exact is passed through unchanged.
3. **Capture point** (`CapturePointFilter`): a per-axis Kalman filter on ``ξ`` with its own dynamics
   ``ξ̇ = ω (ξ − cmp)`` and the CMP the controller commanded as the input; the measurement is the capture
   point of steps 1–2, its noise scaled by ``1 − trust``. The encoder-difference velocities are noise-free
   but jittery against the true current velocity (and the noisy IMU's increments shake the attitude); the
   model smooths the capture point — and thereby the commanded CoP, whose jitter would rock the foot and
   spoil step 2's flat-sole measurement — without the lag of a low-pass filter.

With exact sensors (the clean protocol, an ideal robot) every step is the identity, so the balance law
sees exactly the measured state. Everything here is a function of what a real controller has — the
`Proprio` the policy sees, the support state and the commands the controller decided, and the filters' own
memory — never of simulator truth.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ddc.controller.dyncom import cross_rows
from ddc.robot import g1

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class EstimatorCfg:
    """Models and tuning of `ProprioEstimator` (SI units, per-axis standard deviations)."""

    dt: float = g1.CONTROL_PERIOD
    """Control period (s)."""
    fd_velocity_std: float = 0.05
    """Error (rad/s) of the encoder difference ``Δq/Δt`` taken as the current joint velocity (it is the mean
    over the last period): the scale against which the reported velocity's measured noise is weighed."""
    velocity_residual_floor: float = 0.1
    """Joint-median residual (rad/s) between reported velocities and the encoder difference that is not
    counted as noise: fast motion within a period (measured with exact velocities: ≤ 0.04 on the stand and
    on clips; the noisy protocol's give ≈ 0.22)."""
    velocity_lag_limit: float = 0.8
    """Measured age (control ticks) of the reported joint velocities beyond which they are not used: older
    than the encoder difference, which is the mean velocity of the last period (half a tick old) and
    noise-free. The noisy protocol's one-step delay measures 1.1–1.4 on clips; exact velocities 0.2–0.6
    (the motors' 200 Hz PD makes the motion within a period more than constant acceleration)."""
    velocity_lag_window: int = 50
    """Control ticks (the forgetting horizon) over which the lag is estimated (1 s at 50 Hz): lift-off and
    touchdown transients move a shorter estimate of exact velocities up to ≈ 1 tick."""
    velocity_lag_prior: float = 0.3
    """Weight (rad/s, as a root of summed squared velocity change) of the prior "the reported velocities
    are current" in the lag estimate: a stance with joints barely accelerating keeps the prior."""
    noise_window: int = 25
    """Control ticks over which the sensor-noise statistics take their median (0.5 s at 50 Hz)."""
    noise_warmup: int = 2
    """Ticks at the start of an episode whose residuals are not used (the motors take over from the boot
    damping). Until a residual is measured the sensors are taken as exact."""
    imu_tilt_std: float = 0.025
    """Reference std (rad) of the IMU attitude error: the measured error relative to it is the IMU's noise
    `TiltFilter.level` (1 for the noisy protocol's `NoiseCfg.orientation_std`)."""
    imu_tilt_tau: float = 0.5
    """Correlation time (s) of the IMU attitude error."""
    gyro_bias_std: float = 0.05
    """Stationary std (rad/s) of the gyro bias at IMU noise level 1 (it scales with the level: an IMU whose
    attitude is exact has an unbiased gyro)."""
    gyro_bias_tau: float = 1.0
    """Correlation time (s) of the gyro bias."""
    imu_increment_floor: float = 0.003
    """Rotation (rad) per tick between the IMU attitude and the gyro's trapezoid that is not counted as IMU
    error: fast motion between two gyro samples (with an exact IMU the windowed median stays below
    0.002 rad; the noisy protocol's gives ≈ 0.011)."""
    rate_std: float = 0.2
    """Unmodelled base rate (rad/s) per tick in the attitude propagation: the gyro is sampled once per
    period while the base turns in between (vibration, impacts)."""
    imu_std: float = 1e-4
    """White measurement noise (rad) of the IMU attitude on top of its correlated error."""
    sole_tilt_std: float = 0.001
    """Tilt (rad) of a loaded sole with its CoP inside, as white noise on its normal. Small: a flat sole is
    the best tilt reference there is; the edge rule (`sole_edge`) and the gate keep out a rocking one."""
    sole_gate: float = 9.0
    """Normalized squared innovation of the soles' normal beyond which it is not used this tick."""
    loaded_share: float = 0.25
    """Share of the commanded vertical load below which a support sole is not used: a foot about to lift,
    or just landed, tilts freely (measured: up to 5° at the end of a weight shift)."""
    sole_edge: float = 0.004
    """Distance (m) inside the (inset) sole polygon the commanded CoP must keep for the sole to count as
    flat."""
    sole_trust: float = 0.25
    """Angle (rad) between the soles' and the filter's up axis beyond which the soles are not used (a foot
    rolling over, a fall)."""
    capture_noise_std: float = 0.01
    """White noise std (m) of the measured capture point when the joint velocities are the encoder
    difference (velocity trust 0); it scales with ``1 − trust`` (0: the measurement passes through)."""
    cmp_error_std: float = 0.02
    """How far (m) the realized CMP may be from the commanded one in single support (model error): the
    capture-point filter's process noise."""
    cmp_error_std_double: float = 0.05
    """The same in double support, where the legs' PD, not the commanded wrench, holds much of the load."""

    def __post_init__(self) -> None:
        if self.noise_window < 1 or self.velocity_lag_window < 1 or self.noise_warmup < 0:
            raise ValueError("EstimatorCfg: noise_window and velocity_lag_window must be ≥ 1, noise_warmup ≥ 0")
        positive = ("dt", "fd_velocity_std", "velocity_residual_floor", "imu_tilt_std", "imu_tilt_tau",
                    "gyro_bias_tau", "imu_std", "sole_tilt_std", "sole_gate", "sole_trust", "cmp_error_std",
                    "cmp_error_std_double")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"EstimatorCfg.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("gyro_bias_std", "imu_increment_floor", "rate_std", "loaded_share", "sole_edge",
                     "capture_noise_std"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"EstimatorCfg.{name} must be ≥ 0, got {getattr(self, name)!r}")


_I3 = np.eye(3)
_I3.flags.writeable = False


def norm3(a: Array) -> float:
    """``np.linalg.norm`` of a 1-d float array, bit for bit (it is ``sqrt(a.dot(a))``), without its ≈ 5 µs
    of argument handling."""
    return math.sqrt(a.dot(a))


def _skew(a: Array) -> Array:
    a0, a1, a2 = a.tolist()  # plain floats: numpy scalars cost ~10× more per operation, same bits
    return np.array(((0.0, -a2, a1), (a2, 0.0, -a0), (-a1, a0, 0.0)))


def cross3(a: Array, b: Array) -> Array:
    """3-d cross product (``np.cross`` costs ~10 µs of argument handling per call)."""
    a0, a1, a2 = a.tolist()  # plain floats (float64 arrays): the same IEEE operations, faster
    b0, b1, b2 = b.tolist()
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def align_rotation(a: Array, b: Array) -> Array:
    """The smallest rotation matrix that takes unit vector ``a`` to unit vector ``b``."""
    c = float(a @ b)
    if c < -1.0 + 1e-9:
        raise ValueError("align_rotation: opposite vectors have no unique smallest rotation")
    K = _skew(cross3(a, b))
    return np.asarray(_I3 + K + (K @ K) / (1.0 + c))


def rotation_log(R: Array) -> Array:
    """The rotation vector (3,) of a rotation matrix (angle < π)."""
    return np.array(_rotation_log_floats(R))


def _rotation_log_floats(R: Array) -> tuple[float, float, float]:
    """`rotation_log` in plain floats: the trace as ``np.trace`` sums it (left to right), then the same
    operations (the same bits, without numpy's per-call cost on 3 elements)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    c = min(max(0.5 * (r00 + r11 + r22 - 1.0), -1.0), 1.0)
    angle = math.acos(c)
    s = math.sin(angle)
    k = 0.5 if s < 1e-9 else 0.5 * angle / s
    return (r21 - r12) * k, (r02 - r20) * k, (r10 - r01) * k


class RunningMedian:
    """The median of the last ``n`` samples of a scalar (of all of them while fewer)."""

    def __init__(self, n: int) -> None:
        self._buf = np.zeros(n)
        self.count = 0

    def reset(self) -> None:
        self.count = 0

    def push(self, value: float) -> float:
        """Add a sample; the median of the window (the upper of the two middle samples of an even count)."""
        n = len(self._buf)
        self._buf[self.count % n] = value
        self.count += 1
        m = min(self.count, n)
        return _median(self._buf[:m])


def _median(a: Array) -> float:
    """Median of a 1-d array (upper middle for an even length): ``np.partition``, without ``np.median``'s
    overhead."""
    k = len(a) // 2
    return float(np.partition(a, k)[k])


# medians of χ² variables with 1 and 3 degrees of freedom: the median of a squared Gaussian residual on one
# axis, and of its squared norm over three, in units of the per-axis variance
_CHI2_MEDIAN_1 = 0.4549
_CHI2_MEDIAN_3 = 2.3660


class JointVelocityFilter:
    """Joint velocities from the reported ``q̇`` and the encoder difference, weighted by measured noise."""

    def __init__(self, cfg: EstimatorCfg) -> None:
        self.cfg = cfg
        self._var_fd = cfg.fd_velocity_std**2
        self._var_floor = cfg.velocity_residual_floor**2
        self._residual = RunningMedian(cfg.noise_window)
        self.reset()

    def reset(self) -> None:
        self._q_prev: Array | None = None
        self._fd_prev: Array | None = None
        self._ticks = 0
        self._residual.reset()
        self._srd = 0.0
        self._sdd = 0.0
        self.reported_variance = 0.0
        """Measured variance (rad²/s²) of the reported joint velocities (0: found exact)."""
        self.lag = 0.0
        """Measured age (control ticks) of the reported joint velocities (0: current)."""
        self.trust = 1.0
        """Weight (0–1) of the reported velocity in the estimate: ``σ²_fd / (σ²_fd + σ̂²_obs)``, and 0 when the
        reported velocity is found older than the encoder difference (`lag` above `velocity_lag_limit`)."""

    def update(self, q: Array, dq_obs: Array) -> Array:
        """The joint velocity estimate (29,) at this tick."""
        if self._q_prev is None:
            self._q_prev = q.copy()
            return dq_obs.copy()  # nothing to compare with yet
        fd = (q - self._q_prev) / self.cfg.dt
        self._q_prev = q.copy()
        self._ticks += 1
        if self._ticks > self.cfg.noise_warmup:
            # medians over joints and over ticks: robust to the few joints and moments where a fast motion
            # makes the current and the mean velocity disagree honestly
            med = self._residual.push(_median((dq_obs - fd) ** 2))
            self.reported_variance = max(med / _CHI2_MEDIAN_1 - self._var_floor, 0.0)
            if self._fd_prev is not None:
                self.lag = self._update_lag(dq_obs - fd, fd - self._fd_prev)
            noise_trust = self._var_fd / (self._var_fd + self.reported_variance)
            self.trust = noise_trust if self.lag <= self.cfg.velocity_lag_limit else 0.0
        self._fd_prev = fd
        if self.trust >= 1.0:
            return dq_obs.copy()
        return np.asarray(fd + self.trust * (dq_obs - fd))

    def _update_lag(self, residual: Array, change: Array) -> float:
        """Age (ticks) of the reported velocity, by least squares over joints and a forgetting window.

        The encoder difference ``fd_t`` is the velocity half a tick ago; a velocity ``λ`` ticks old is, to
        first order, ``fd_t + (½ − λ)(fd_t − fd_{t−1})``. So the residual ``q̇_obs − fd_t`` regressed on the
        change ``fd_t − fd_{t−1}`` has slope ``½ − λ``; white noise on ``q̇_obs`` is uncorrelated with the
        encoders and only widens the estimate. A prior of ``λ = 0`` worth `velocity_lag_prior` of squared
        change keeps a quasi-static stance (no change to regress on) at the current-velocity assumption."""
        keep = 1.0 - 1.0 / self.cfg.velocity_lag_window
        self._srd = keep * self._srd + float(residual @ change)
        self._sdd = keep * self._sdd + float(change @ change)
        prior = self.cfg.velocity_lag_prior**2
        slope = (self._srd + 0.5 * prior) / (self._sdd + prior)
        return max(0.5 - slope, 0.0)


class TiltFilter:
    """EKF on ``[u, b, e]``: up axis in base coordinates, gyro bias, IMU attitude error (module doc)."""

    def __init__(self, cfg: EstimatorCfg) -> None:
        self.cfg = cfg
        dt = cfg.dt
        self._ab = math.exp(-dt / cfg.gyro_bias_tau)
        self._ae = math.exp(-dt / cfg.imu_tilt_tau)
        self._q_rate = (cfg.rate_std * dt) ** 2
        self._q_bias = cfg.gyro_bias_std**2 * (1.0 - self._ab**2)
        self._cos_trust = math.cos(cfg.sole_trust)
        self._increments = RunningMedian(cfg.noise_window)
        self._F = np.eye(9)
        self._F[3:6, 3:6] = self._ab * np.eye(3)  # constant blocks; `update` writes the others
        self._F[6:9, 6:9] = self._ae * np.eye(3)
        self._H_imu = np.zeros((3, 9))
        self._H_imu[:, :3] = np.eye(3)
        self._H_sole = np.zeros((3, 9))
        self._H_sole[:, :3] = np.eye(3)
        self._qdiag = np.zeros(9)
        self._bound = np.zeros(6)
        self._D = np.ones(9)
        self._diag = np.diag_indices(9)
        self.reset()

    def reset(self) -> None:
        cfg = self.cfg
        self.x: Array | None = None
        """State ``[u (3), b (3), e (3)]``; None until the first update."""
        self.P = np.diag(np.r_[np.full(3, cfg.imu_tilt_std**2), np.full(3, cfg.gyro_bias_std**2),
                               np.full(3, cfg.imu_tilt_std**2)])
        self.imu_tilt_std = 0.0
        """Measured stationary std (rad) of the IMU attitude error (0 until measured)."""
        self._increments.reset()
        self._ticks = 0
        self._prev: tuple[Array, Array] | None = None

    @property
    def bias(self) -> Array:
        """(3,) estimated gyro bias (rad/s)."""
        return np.zeros(3) if self.x is None else np.asarray(self.x[3:6])

    @property
    def level(self) -> float:
        """The measured IMU error relative to `EstimatorCfg.imu_tilt_std`, at most 1 (0: exact)."""
        return min(self.imu_tilt_std / self.cfg.imu_tilt_std, 1.0)

    def _measure_imu_noise(self, R_imu: Array, gyro: Array) -> None:
        """The OU error's increments are white: the IMU's rotation over a tick minus the gyro's shows them."""
        if self._prev is not None:
            R0, g0 = self._prev
            self._ticks += 1
            if self._ticks > self.cfg.noise_warmup:
                # d = log(R0ᵀ R) − ½ dt (g0 + g) and d·d in plain floats (the same operations, the same bits)
                r0, r1, r2 = _rotation_log_floats(R0.T @ R_imu)
                (a0, a1, a2), (b0, b1, b2) = g0.tolist(), gyro.tolist()
                k = 0.5 * self.cfg.dt
                d0, d1, d2 = r0 - k * (a0 + b0), r1 - k * (a1 + b1), r2 - k * (a2 + b2)
                med = self._increments.push(d0 * d0 + d1 * d1 + d2 * d2)
                per_tick = max(med - self.cfg.imu_increment_floor**2, 0.0) / _CHI2_MEDIAN_3
                self.imu_tilt_std = math.sqrt(per_tick / (1.0 - self._ae**2))
        self._prev = (R_imu, gyro)

    def update(self, gyro: Array, R_imu: Array, up_soles: Array | None) -> Array:
        """One tick: propagate with ``gyro``, correct with the IMU's and the soles' up axes; the new ``u``
        (`tilt_update_batch` of this filter alone).

        Args:
            gyro: (3,) measured base angular velocity (base frame, rad/s).
            R_imu: (3, 3) the IMU attitude, base → world (its last row: the world's up in base coordinates).
            up_soles: (3,) the flat support soles' mean normal in base coordinates, or None.
        """
        return tilt_update_batch([self], [gyro], [R_imu], [up_soles])[0]


def tilt_update_batch(filters: Sequence[TiltFilter], gyro: Sequence[Array], R_imu: Sequence[Array],
                      up_soles: Sequence[Array | None]) -> list[Array]:
    """`TiltFilter.update` of several filters at once (the K envs of a controller, one tick): each filter's
    new ``u``, bit for bit what its own update gives — the EKF's arithmetic on (K, 9) states and (K, 9, 9)
    covariances, stacked ``np.matmul`` calling the same BLAS kernel per env as the 2-d products do, the
    branches per env as masks — in one pass of numpy calls instead of one per env.

    Args:
        filters: the filters (each updated in place; filters of different configs are run group by group).
        gyro: per filter, (3,) measured base angular velocity (base frame, rad/s).
        R_imu: per filter, (3, 3) the IMU attitude, base → world.
        up_soles: per filter, (3,) the flat support soles' mean normal in base coordinates, or None.
    """
    out: list[Array] = [_I3[2]] * len(filters)
    groups: dict[int, list[int]] = {}
    for i, f in enumerate(filters):
        f._measure_imu_noise(R_imu[i], gyro[i])
        if f.x is None or f.imu_tilt_std == 0.0:
            # an exact IMU (or none measured yet): its attitude is the estimate, the gyro is unbiased
            up_imu = R_imu[i][2]
            f.x = np.concatenate([up_imu, np.zeros(6)])
            f.P[3:9, :] = 0.0
            f.P[:, 3:9] = 0.0
            out[i] = np.asarray(up_imu.copy())
        else:
            groups.setdefault(id(f.cfg), []).append(i)
    for idx in groups.values():
        _tilt_ekf([filters[i] for i in idx], np.array([gyro[i] for i in idx]),
                  np.array([R_imu[i][2] for i in idx]), [up_soles[i] for i in idx])
        for i in idx:
            out[i] = np.asarray(filters[i].x[:3])  # type: ignore[index]
    return out


def _tilt_ekf(filters: list[TiltFilter], gyro: Array, up_imu: Array, up_soles: list[Array | None]) -> None:
    """The EKF step of `tilt_update_batch` for m filters of one config that have a state (module doc)."""
    f0 = filters[0]
    cfg, dt, m = f0.cfg, f0.cfg.dt, len(filters)
    x = np.array([f.x for f in filters])
    u, b, e = x[:, :3], x[:, 3:6], x[:, 6:9]
    w = gyro - b
    F = np.repeat(f0._F[None], m, axis=0)  # the constant blocks; the others written here
    F[:, :3, :3] = _I3 - dt * _skew_rows(w)
    F[:, :3, 3:6] = -dt * _skew_rows(u)
    u = u + dt * cross_rows(u, w)
    b = f0._ab * b
    e = f0._ae * e
    P = F @ np.array([f.P for f in filters]) @ F.transpose(0, 2, 1)
    q_rate, q_bias, q_imu = f0._q_rate, f0._q_bias, 1.0 - f0._ae**2
    qs, bounds = [], []
    for f in filters:  # plain floats per filter, as its own update computes them
        level, std = f.level, f.imu_tilt_std
        qb, qe, bb = q_bias * level**2, std**2 * q_imu, cfg.gyro_bias_std * level
        qs.append((q_rate, q_rate, q_rate, qb, qb, qb, qe, qe, qe))
        bounds.append((bb, bb, bb, std, std, std))
    diag = np.arange(9)
    P[:, diag, diag] += np.array(qs)
    # the measured level bounds the bias's and the IMU error's variances (their stationary values), and
    # a mean beyond what its variance allows shrinks with it
    scale = np.minimum(1.0, np.array(bounds) / np.sqrt(np.maximum(P[:, diag[3:], diag[3:]], 1e-30)))
    shrink = scale.min(axis=1) < 1.0
    if shrink.any():
        D = np.ones((m, 9))
        D[:, 3:] = scale
        P = np.where(shrink[:, None, None], P * D[:, :, None] * D[:, None, :], P)
        b = np.where(shrink[:, None], b * scale[:, :3], b)
        e = np.where(shrink[:, None], e * scale[:, 3:], e)
    x = np.concatenate([u, b, e], axis=1)
    H = np.repeat(f0._H_imu[None], m, axis=0)
    H[:, :, 6:9] = _skew_rows(u)
    x, P = _correct_rows(x, P, H, up_imu - (u + cross_rows(u, e)), cfg.imu_std**2, gate=None)
    sole = [j for j, up in enumerate(up_soles)
            if up is not None and float(up @ x[j, :3]) >= f0._cos_trust * norm3(x[j, :3])]
    if sole:
        ups = np.array([up_soles[j] for j in sole])
        xs, Ps = _correct_rows(x[sole], P[sole], np.repeat(f0._H_sole[None], len(sole), axis=0), ups - x[sole, :3],
                               cfg.sole_tilt_std**2, gate=cfg.sole_gate)
        x[sole] = xs
        P[sole] = Ps
    u = np.ascontiguousarray(x[:, :3])
    x[:, :3] /= np.sqrt((u[:, None, :] @ u[:, :, None])[:, 0, 0])[:, None]  # norm3 per row, the same dot
    P = 0.5 * (P + P.transpose(0, 2, 1))
    for j, f in enumerate(filters):
        f.x = x[j]
        f.P = P[j]


def _skew_rows(a: Array) -> Array:
    """`_skew` of each row of an (m, 3) array: (m, 3, 3)."""
    S = np.zeros((len(a), 3, 3))
    S[:, 0, 1] = -a[:, 2]
    S[:, 0, 2] = a[:, 1]
    S[:, 1, 0] = a[:, 2]
    S[:, 1, 2] = -a[:, 0]
    S[:, 2, 0] = -a[:, 1]
    S[:, 2, 1] = a[:, 0]
    return S


def _correct_rows(x: Array, P: Array, H: Array, z: Array, var: float, gate: float | None) -> tuple[Array, Array]:
    """Kalman correction of m states (m, n) and covariances (m, n, n) with innovations ``z`` (m, 3) of
    measurements with isotropic noise ``var``; a state whose normalized squared innovation exceeds ``gate``
    is left as it was."""
    HP = H @ P
    S = HP @ H.transpose(0, 2, 1)
    S[:, 0, 0] += var
    S[:, 1, 1] += var
    S[:, 2, 2] += var
    S_inv = _inv3_rows(S)
    K = HP.transpose(0, 2, 1) @ S_inv
    x_new = x + (K @ z[:, :, None])[:, :, 0]
    P_new = P - K @ HP
    if gate is not None:
        out = (z[:, None, :] @ S_inv @ z[:, :, None])[:, 0, 0] > gate
        if out.any():
            x_new = np.where(out[:, None], x, x_new)
            P_new = np.where(out[:, None, None], P, P_new)
    return x_new, P_new


def _inv3_rows(S: Array) -> Array:
    """Inverses of (m, 3, 3) matrices by their adjugates (``np.linalg.inv`` costs ~20 µs of overhead per call;
    these are the same few products for all m at once)."""
    a, b, c = S[:, 0, 0], S[:, 0, 1], S[:, 0, 2]
    d, e, f = S[:, 1, 0], S[:, 1, 1], S[:, 1, 2]
    g, h, i = S[:, 2, 0], S[:, 2, 1], S[:, 2, 2]
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    adj = np.stack([A, c * h - b * i, b * f - c * e, B, a * i - c * g, c * d - a * f,
                    C, b * g - a * h, a * e - b * d], axis=1).reshape(len(S), 3, 3)
    return np.asarray(adj / det[:, None, None])


class CapturePointFilter:
    """Per-axis Kalman filter on the capture point with its dynamics ``ξ̇ = ω (ξ − cmp)`` (module doc).

    States are relative to the support centre; a change of support (its centre moves from the middle of
    the soles to the stance sole) shifts them.
    """

    def __init__(self, cfg: EstimatorCfg) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self.xi: Array | None = None
        """(2,) filtered capture point (m); None until the first update."""
        self.P = np.zeros(2)
        self._cmp: Array | None = None

    def command(self, cmp: Array) -> None:
        """The CMP (2,) commanded for the coming period, relative to the current support centre."""
        self._cmp = cmp.copy()

    def update(self, xi_meas: Array, omega: float, shift: Array, noise_std: float, double: bool) -> Array:
        """The filtered capture point (2,) relative to the support centre.

        Args:
            xi_meas: (2,) capture point from the state estimate.
            omega: pendulum frequency (rad/s).
            shift: (2,) how far the support centre moved since the last tick (a change of support).
            noise_std: white-noise std (m) of the measurement (0: it is taken as exact).
            double: double support (the commanded CMP is realized less exactly).
        """
        if self.xi is None or self._cmp is None or noise_std <= 0.0:
            self.xi = xi_meas.copy()
            self.P = np.full(2, noise_std**2)
            return xi_meas.copy()
        A = math.exp(omega * self.cfg.dt)
        cmp_error = self.cfg.cmp_error_std_double if double else self.cfg.cmp_error_std
        q, var = (cmp_error * (A - 1.0)) ** 2, noise_std**2
        xi_new, P_new = [], []
        # per axis in plain floats: the array formulas' operations in their order (the same bits)
        for c_i, s_i, x_i, p_i, m_i in zip(self._cmp.tolist(), shift.tolist(), self.xi.tolist(), self.P.tolist(),
                                           xi_meas.tolist()):
            cmp = c_i - s_i
            xi = cmp + A * (x_i - s_i - cmp)
            P = A * A * p_i + q
            K = P / (P + var)
            xi_new.append(xi + K * (m_i - xi))
            P_new.append((1.0 - K) * P)
        self.xi = np.array(xi_new)
        self.P = np.array(P_new)
        return self.xi.copy()


class ProprioEstimator:
    """The per-env estimator of `controller.balance` (module doc), with what it remembers of the
    controller's last command: the support, the soles' loads and whether their CoPs kept inside."""

    def __init__(self, cfg: EstimatorCfg | None = None) -> None:
        self.cfg = cfg or EstimatorCfg()
        self.velocity = JointVelocityFilter(self.cfg)
        self.tilt = TiltFilter(self.cfg)
        self.capture = CapturePointFilter(self.cfg)
        self.reset()

    def reset(self) -> None:
        self.velocity.reset()
        self.tilt.reset()
        self.capture.reset()
        self.support_weights: Array | None = None
        """(2,) the support weights of the last tick (their change shifts the support centre)."""
        self.sole_load = np.ones(2)
        """(2,) vertical force (N) commanded on each sole last tick (equal before the first)."""
        self.sole_inside = np.ones(2, dtype=bool)
        """(2,) whether each sole's commanded CoP kept `EstimatorCfg.sole_edge` inside its polygon."""
        self.flat = np.zeros(2, dtype=bool)
        """(2,) the soles this tick's tilt estimate took as flat (support, loaded, CoP inside)."""
        self.flat_share = np.zeros(2)
        """(2,) their load shares (sum 1 over the flat soles)."""

    def joint_velocity(self, q: Array, dq_obs: Array) -> Array:
        """Step 1: the joint velocity estimate (call once per tick, first)."""
        return self.velocity.update(q, dq_obs)

    def up_prediction(self, R_imu: Array, gyro: Array) -> Array:
        """The world's up axis in base coordinates before this tick's correction — the last estimate turned
        by the bias-corrected gyro — for decisions that precede it (which soles are down); the IMU's own
        where it is found exact."""
        x = self.tilt.x
        if x is None or self.tilt.imu_tilt_std == 0.0:
            return np.asarray(R_imu[2])
        a0, a1, a2, b0, b1, b2 = x[:6].tolist()  # plain floats, the array formulas' operations in order
        g0, g1, g2 = gyro.tolist()
        w0, w1, w2 = g0 - b0, g1 - b1, g2 - b2
        dt = self.cfg.dt
        u0, u1, u2 = a0 + dt * (a1 * w2 - a2 * w1), a1 + dt * (a2 * w0 - a0 * w2), a2 + dt * (a0 * w1 - a1 * w0)
        n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        return np.array((u0 / n, u1 / n, u2 / n))

    def attitude(self, R_imu: Array, gyro: Array, stance: tuple[bool, bool],
                 sole_normals: Array) -> tuple[Array, Array]:
        """Step 2: (attitude base → world, bias-corrected angular velocity) (`attitude_batch` of this
        estimator alone).

        Args:
            R_imu: (3, 3) IMU attitude, base → world.
            gyro: (3,) measured base angular velocity (base frame).
            stance: the controller's support feet (left, right).
            sole_normals: (2, 3) the soles' normals in base coordinates (encoder kinematics).
        """
        return attitude_batch([self], [R_imu], [gyro], [stance], [sole_normals])[0]

    def _sole_up(self, stance: tuple[bool, bool], sole_normals: Array) -> Array | None:
        """The flat soles of this tick (`flat`, `flat_share`) and their mean normal (None: no flat sole)."""
        # plain floats: the array formulas' operations in their order (a 2-element sum is its one addition,
        # the (2,) @ (2, 3) product and the norm's dot the same sums of products), so the same bits
        l0, l1 = self.sole_load.tolist()
        a0, a1 = (1.0 if stance[0] else 0.0) * l0, (1.0 if stance[1] else 0.0) * l1
        total = max(a0 + a1, 1e-9)
        a0, a1 = a0 / total, a1 / total
        in0, in1 = self.sole_inside.tolist()
        flat0, flat1 = a0 >= self.cfg.loaded_share and in0, a1 >= self.cfg.loaded_share and in1
        self.flat = np.array((flat0, flat1))
        if flat0 or flat1:
            norm = a0 + a1 if flat0 and flat1 else (a0 if flat0 else a1)
            f0, f1 = (a0 if flat0 else 0.0) / norm, (a1 if flat1 else 0.0) / norm
            self.flat_share = np.array((f0, f1))
            (x0, y0, z0), (x1, y1, z1) = sole_normals.tolist()
            u0, u1, u2 = f0 * x0 + f1 * x1, f0 * y0 + f1 * y1, f0 * z0 + f1 * z1
            n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            return np.array((u0 / n, u1 / n, u2 / n))
        self.flat_share = np.zeros(2)
        return None

    def capture_point(self, xi_meas: Array, omega: float, weights: Array, soles_xy: Array,
                      double: bool) -> Array:
        """Step 3: the filtered capture point relative to the support centre ``weights @ soles_xy``."""
        prev = self.support_weights
        shift = np.zeros(2) if prev is None else (weights - prev) @ soles_xy
        self.support_weights = weights.copy()
        noise = self.cfg.capture_noise_std * (1.0 - self.velocity.trust)
        return self.capture.update(xi_meas, omega, shift, noise, double)

    def command(self, cmp: Array, sole_load: Array, sole_inside: npt.NDArray[np.bool_]) -> None:
        """What the controller commanded this tick: the CMP (relative to the support centre), the soles'
        vertical forces and whether their CoPs kept inside."""
        self.capture.command(cmp)
        self.sole_load = np.maximum(sole_load, 0.0)
        self.sole_inside = sole_inside.copy()


def attitude_batch(estimators: Sequence[ProprioEstimator], R_imu: Sequence[Array], gyro: Sequence[Array],
                   stance: Sequence[tuple[bool, bool]], sole_normals: Sequence[Array]) -> list[tuple[Array, Array]]:
    """`ProprioEstimator.attitude` of several estimators (the K envs of a controller) at once, bit for bit:
    the soles per env, the tilt filters' EKF in one `tilt_update_batch`."""
    ups = [est._sole_up(stance[i], sole_normals[i]) for i, est in enumerate(estimators)]
    us = tilt_update_batch([est.tilt for est in estimators], gyro, R_imu, ups)
    out = []
    for i, est in enumerate(estimators):
        if est.tilt.imu_tilt_std == 0.0:
            out.append((R_imu[i], gyro[i]))  # an exact IMU passes through
        else:  # turned so the up row is u
            out.append((R_imu[i] @ align_rotation(R_imu[i][2], us[i]).T, gyro[i] - est.tilt.bias))
    return out
