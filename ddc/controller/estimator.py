"""Per-env proprioceptive state estimation for the model-based balance controller (`controller.balance`).

What a balance law needs from proprioception — the gravity direction in the base frame, the base angular
velocity and the joint velocities — comes from sensors of very different quality on a real robot, and in
the benchmark's noisy protocol (`controller.noise`):

- **encoder positions** ``q`` are nearly exact;
- **joint velocities** ``q̇`` may be a delayed, noisy derivative (the noisy protocol: one step late plus
  0.2 rad/s white noise), while the difference of two encoder samples is noise-free but is the *mean*
  velocity of the last control period, not the current one;
- the **IMU attitude** wanders (a correlated ≈ 1.4° error) and the **gyro** has a wandering bias;
- a **support sole** standing flat on the floor gives the gravity direction in the base frame through
  the leg's kinematics alone, up to how far the sole rocks on its edge.

`ProprioEstimator` (one per env, `reset` at each episode) fuses them:

1. **Joint velocities** (`JointVelocityFilter`): a per-tick blend of the reported ``q̇`` and the encoder
   difference, weighted by how noisy the reported ``q̇`` is. That noise is *measured*: the median over the
   29 joints of the squared residual ``q̇_obs − Δq/Δt``, averaged over a short window, is the variance of the
   reported velocity plus that of the difference (which the configuration states, `fd_velocity_std`);
   with exact velocities (the clean protocol, an ideal robot) the weight goes to the reported ``q̇``, with
   the noisy protocol's to the encoder difference. This is the innovation-based noise adaptation of
   adaptive Kalman filtering, one scalar for the whole joint set; its value, `trust`, also tells the
   balance law how much to trust its velocity feedback.
2. **Gravity direction and gyro bias** (`TiltFilter`): an extended Kalman filter on the state
   ``[u, b, e]`` — ``u`` the world's up axis in base coordinates, ``b`` the gyro bias, ``e`` the IMU's
   attitude error (both Ornstein–Uhlenbeck) — propagated with the bias-corrected gyro (``u̇ = u × ω``) and
   updated with two measurements of ``u``: the IMU's (``u + u × e``, its error a state), and the support
   soles' normal in base coordinates (their own tilt as white noise: small in double support, larger in
   single support, where the sole rocks; ignored beyond `sole_trust`). The output attitude is the IMU's,
   turned by the smallest rotation that takes its up axis to ``u`` (the heading does not matter to balance).

Everything here is a function of what a real controller has — the `Proprio` the policy sees, the support
state the controller decided, and the filter's own memory — never of simulator truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class EstimatorCfg:
    """Models and tuning of `ProprioEstimator` (SI units, per-axis standard deviations)."""

    dt: float = 0.02
    """Control period (s)."""
    fd_velocity_std: float = 0.05
    """Error (rad/s) of the encoder difference ``Δq/Δt`` taken as the current joint velocity (it is the mean
    over the last period): the scale against which the reported velocity's noise is weighed. Measured: the
    joint-median residual of exact velocities against it is 0.003–0.04 rad/s on the stand and clips."""
    noise_window: int = 25
    """Control ticks over which the sensor-noise statistics take their median (0.5 s at 50 Hz)."""
    noise_min_samples: int = 5
    """Ticks of an episode before a noise statistic replaces the prior."""
    imu_tilt_std: float = 0.025
    """Stationary std (rad) of the IMU attitude error (the noisy protocol's `NoiseCfg.orientation_std`)."""
    imu_tilt_tau: float = 0.5
    """Correlation time (s) of the IMU attitude error."""
    gyro_bias_std: float = 0.05
    """Stationary std (rad/s) of the gyro bias."""
    gyro_bias_tau: float = 1.0
    """Correlation time (s) of the gyro bias."""
    rate_std: float = 0.2
    """Unmodelled base rate (rad/s) per step: the gyro is sampled once per period while the base turns in
    between (vibration, impacts)."""
    imu_std: float = 1e-4
    """White measurement noise (rad) of the IMU attitude on top of its correlated error."""
    sole_tilt_std_double: float = 0.003
    """Tilt (rad) of the soles in double support, as white noise on their normal."""
    sole_tilt_std_single: float = 0.015
    """Tilt (rad) of the stance sole in single support: the sole rocks by ≈ 0.5–1° (up to 4° at lift-off)
    under edge CoPs."""
    sole_gate: float = 9.0
    """Normalized squared innovation of the soles' normal beyond which it is not used (a sole rocking or
    rolling on its edge, rather than a wandering IMU)."""
    sole_trust: float = 0.25
    """Angle (rad) between the soles' and the filter's up axis beyond which the soles are not used (a foot
    rolling onto its edge, a fall)."""

    def __post_init__(self) -> None:
        if self.noise_window < 1 or self.noise_min_samples < 1:
            raise ValueError("EstimatorCfg: noise_window and noise_min_samples must be ≥ 1")
        positive = ("dt", "fd_velocity_std", "sole_gate", "imu_tilt_tau", "gyro_bias_tau", "imu_std",
                    "sole_tilt_std_double", "sole_tilt_std_single", "sole_trust")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"EstimatorCfg.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("imu_tilt_std", "gyro_bias_std", "rate_std"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"EstimatorCfg.{name} must be ≥ 0, got {getattr(self, name)!r}")


def _skew(a: Array) -> Array:
    return np.array(((0.0, -a[2], a[1]), (a[2], 0.0, -a[0]), (-a[1], a[0], 0.0)))


def _cross(a: Array, b: Array) -> Array:
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]))


def align_rotation(a: Array, b: Array) -> Array:
    """The smallest rotation matrix that takes unit vector ``a`` to unit vector ``b``."""
    v = _cross(a, b)
    c = float(a @ b)
    if c < -1.0 + 1e-9:
        raise ValueError("align_rotation: opposite vectors have no unique smallest rotation")
    K = _skew(v)
    return np.eye(3) + K + (K @ K) / (1.0 + c)


def rotation_log(R: Array) -> Array:
    """The rotation vector (3,) of a rotation matrix (angle < π)."""
    c = min(max(0.5 * (float(np.trace(R)) - 1.0), -1.0), 1.0)
    angle = math.acos(c)
    w = np.array((R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]))
    s = math.sin(angle)
    return w * (0.5 if s < 1e-9 else 0.5 * angle / s)


class RunningMedian:
    """The median of the last ``n`` samples of a scalar (fewer at the start)."""

    def __init__(self, n: int) -> None:
        self._buf = np.zeros(n)
        self.count = 0

    def reset(self) -> None:
        self.count = 0

    def push(self, value: float) -> float:
        n = len(self._buf)
        self._buf[self.count % n] = value
        self.count += 1
        return float(np.median(self._buf[: min(self.count, n)]))


# median of a χ² variable with 1 and 3 degrees of freedom: the median of a squared Gaussian residual over
# one axis, resp. the squared norm over three, in units of the per-axis variance
_CHI2_MEDIAN_1 = 0.4549
_CHI2_MEDIAN_3 = 2.3660


class JointVelocityFilter:
    """Joint velocities from the reported ``q̇`` and the encoder difference, weighted by measured noise."""

    def __init__(self, cfg: EstimatorCfg) -> None:
        self.cfg = cfg
        self._var_fd = cfg.fd_velocity_std**2
        self._residual = RunningMedian(cfg.noise_window)
        self.reset()

    def reset(self) -> None:
        self._q_prev: Array | None = None
        self._residual.reset()
        self.reported_variance = 0.0
        """Measured variance (rad²/s²) of the reported joint velocities beyond the encoder difference's."""
        self.trust = 1.0
        """Weight (0–1) of the reported velocity in the estimate: ``σ²_fd / (σ²_fd + σ̂²_obs)``."""

    def update(self, q: Array, dq_obs: Array) -> Array:
        """The joint velocity estimate (29,) at this tick."""
        if self._q_prev is None:
            self._q_prev = q.copy()
            return dq_obs.copy()  # no difference yet; the first tick of an episode starts at rest anyway
        fd = (q - self._q_prev) / self.cfg.dt
        self._q_prev = q.copy()
        # medians over joints and over ticks: robust to the few joints and moments where a fast motion
        # makes the current and the mean velocity disagree honestly
        med = self._residual.push(float(np.median((dq_obs - fd) ** 2)))
        if self._residual.count >= self.cfg.noise_min_samples:
            self.reported_variance = max(med / _CHI2_MEDIAN_1 - self._var_fd, 0.0)
            self.trust = self._var_fd / (self._var_fd + self.reported_variance)
        return np.asarray(fd + self.trust * (dq_obs - fd))


class TiltFilter:
    """EKF on ``[u, b, e]``: up axis in base coordinates, gyro bias, IMU attitude error (module doc).

    The IMU error's magnitude is measured, not assumed: its increments over one tick are white (an
    Ornstein–Uhlenbeck process), and the rotation between two IMU attitudes minus the gyro's over the tick
    is that increment (plus motion the two gyro samples miss, which the median over `noise_window` ticks
    rejects). An exact IMU thereby gets (nearly) all the weight, a wandering one its due share.
    """

    def __init__(self, cfg: EstimatorCfg) -> None:
        self.cfg = cfg
        dt = cfg.dt
        self._ab = math.exp(-dt / cfg.gyro_bias_tau)
        self._ae = math.exp(-dt / cfg.imu_tilt_tau)
        self._q_rate = (cfg.rate_std * dt) ** 2
        self._q_bias = cfg.gyro_bias_std**2 * (1.0 - self._ab**2)
        self._cos_trust = math.cos(cfg.sole_trust)
        self._increments = RunningMedian(cfg.noise_window)
        self.reset()

    def reset(self) -> None:
        cfg = self.cfg
        self.x: Array | None = None
        """State ``[u (3), b (3), e (3)]``; None until the first update."""
        self.P = np.diag(np.r_[np.full(3, cfg.imu_tilt_std**2), np.full(3, cfg.gyro_bias_std**2),
                               np.full(3, cfg.imu_tilt_std**2)])
        self.imu_tilt_std = cfg.imu_tilt_std
        """Measured stationary std (rad) of the IMU attitude error (the prior until enough ticks)."""
        self._increments.reset()
        self._prev: tuple[Array, Array] | None = None

    @property
    def bias(self) -> Array:
        return np.zeros(3) if self.x is None else np.asarray(self.x[3:6])

    def _measure_imu_noise(self, R_imu: Array, gyro: Array) -> None:
        if self._prev is not None:
            R0, g0 = self._prev
            d = rotation_log(R0.T @ R_imu) - 0.5 * self.cfg.dt * (g0 + gyro)
            med = self._increments.push(float(d @ d))
            if self._increments.count >= self.cfg.noise_min_samples:
                per_step = med / _CHI2_MEDIAN_3
                self.imu_tilt_std = math.sqrt(per_step / (1.0 - self._ae**2))
        self._prev = (R_imu, gyro)

    def update(self, gyro: Array, R_imu: Array, up_soles: Array | None, single: bool) -> Array:
        """One step: propagate with ``gyro``, update with the IMU's and the soles' up axes; the new ``u``.

        Args:
            gyro: (3,) measured base angular velocity (base frame, rad/s).
            R_imu: (3, 3) the IMU attitude, base → world (its last row: the world's up in base coordinates).
            up_soles: (3,) the support soles' mean normal in base coordinates, or None (no support).
            single: single support (the sole's tilt is less certain).
        """
        cfg = self.cfg
        self._measure_imu_noise(R_imu, gyro)
        up_imu = R_imu[2]
        if self.x is None:
            self.x = np.concatenate([up_imu, np.zeros(6)])
        dt = cfg.dt
        u, b, e = self.x[:3], self.x[3:6], self.x[6:9]
        w = gyro - b
        F = np.eye(9)
        F[:3, :3] -= dt * _skew(w)
        F[:3, 3:6] = -dt * _skew(u)
        F[3:6, 3:6] *= self._ab
        F[6:9, 6:9] *= self._ae
        u = u + dt * _cross(u, w)
        b = self._ab * b
        e = self._ae * e
        P = F @ self.P @ F.T
        q_e = self.imu_tilt_std**2 * (1.0 - self._ae**2)
        P[np.diag_indices(9)] += np.r_[np.full(3, self._q_rate), np.full(3, self._q_bias), np.full(3, q_e)]
        # the measured error level bounds the IMU error's variance (its stationary value)
        pe = np.sqrt(np.maximum(P[6:9, 6:9].diagonal(), 1e-30))
        scale = np.minimum(1.0, self.imu_tilt_std / pe)
        if np.any(scale < 1.0):
            D = np.r_[np.ones(6), scale]
            P = P * D[:, None] * D[None, :]
        x = np.concatenate([u, b, e])
        # IMU: up_imu = u + u × e (+ white noise)
        H = np.zeros((3, 9))
        H[:, :3] = np.eye(3)
        H[:, 6:9] = _skew(u)
        x, P = self._correct(x, P, H, up_imu - (u + _cross(u, e)), cfg.imu_std**2, gate=None)
        # soles: up_soles = u (+ their tilt); an outlier (a rocking or rolling sole) is de-weighted
        if up_soles is not None and float(up_soles @ x[:3]) >= self._cos_trust * float(np.linalg.norm(x[:3])):
            H = np.zeros((3, 9))
            H[:, :3] = np.eye(3)
            sigma = cfg.sole_tilt_std_single if single else cfg.sole_tilt_std_double
            x, P = self._correct(x, P, H, up_soles - x[:3], sigma**2, gate=cfg.sole_gate)
        x[:3] /= np.linalg.norm(x[:3])
        self.x = x
        self.P = 0.5 * (P + P.T)
        return np.asarray(x[:3])

    @staticmethod
    def _correct(x: Array, P: Array, H: Array, z: Array, var: float, gate: float | None) -> tuple[Array, Array]:
        """Kalman correction with innovation ``z`` of a measurement with isotropic noise ``var``, skipped where
        the normalized squared innovation exceeds ``gate``."""
        HP = H @ P
        S = HP @ H.T
        S[np.diag_indices(3)] += var
        if gate is not None:
            d2 = float(z @ np.linalg.solve(S, z))
            if d2 > gate:
                return x, P
        K = np.linalg.solve(S, HP).T
        return x + K @ z, P - K @ HP


@dataclass(frozen=True)
class Estimate:
    """What `ProprioEstimator.update` returns for one tick."""

    attitude: Array
    """(3, 3) base → world rotation (rows: world axes in base coordinates), heading as the IMU's."""
    angular_velocity: Array
    """(3,) base angular velocity, base frame, gyro bias removed (rad/s)."""
    joint_velocity: Array
    """(29,) joint velocity estimate (rad/s)."""
    velocity_trust: float
    """Weight (0–1) the estimate gives the reported joint velocities (1: they were found exact)."""


class ProprioEstimator:
    """The per-env estimator of `controller.balance` (module doc): joint velocities, then tilt and bias."""

    def __init__(self, cfg: EstimatorCfg | None = None) -> None:
        self.cfg = cfg or EstimatorCfg()
        self.velocity = JointVelocityFilter(self.cfg)
        self.tilt = TiltFilter(self.cfg)

    def reset(self) -> None:
        self.velocity.reset()
        self.tilt.reset()

    def joint_velocity(self, q: Array, dq_obs: Array) -> Array:
        """Step 1: the joint velocity estimate (call once per tick, before `attitude`)."""
        return self.velocity.update(q, dq_obs)

    def attitude(self, R_imu: Array, gyro: Array, up_soles: Array | None, single: bool) -> tuple[Array, Array]:
        """Step 2: (attitude, bias-corrected angular velocity) given the support soles' normal."""
        u = self.tilt.update(gyro, R_imu, up_soles, single)
        R = R_imu @ align_rotation(R_imu[2], u).T  # rows turned so that the up row is u
        return R, gyro - self.tilt.bias
