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
    velocity_residual_floor: float = 0.1
    """Joint-median residual (rad/s) between exact reported velocities and the encoder difference that is
    not counted as noise (fast motion within a period; measured ≤ 0.04 on the stand and clips, against
    ≈ 0.22 in the noisy protocol)."""
    noise_window: int = 25
    """Control ticks over which the sensor-noise statistics take their median (0.5 s at 50 Hz)."""
    noise_warmup: int = 2
    """Ticks at the start of an episode whose residuals are not used (the motors take over from the boot
    damping); until then, and until a residual is measured, the sensors are taken as exact (the estimator
    passes them through)."""
    imu_tilt_std: float = 0.025
    """Stationary std (rad) of the IMU attitude error (the noisy protocol's `NoiseCfg.orientation_std`)."""
    imu_tilt_tau: float = 0.5
    """Correlation time (s) of the IMU attitude error."""
    gyro_bias_std: float = 0.05
    """Stationary std (rad/s) of the gyro bias."""
    gyro_bias_tau: float = 1.0
    """Correlation time (s) of the gyro bias."""
    imu_increment_floor: float = 0.003
    """Rotation (rad) per tick between the IMU attitude and the gyro's trapezoid that is not counted as
    IMU error: fast motion between the two gyro samples (measured with an exact IMU: the windowed median
    stays below 0.002 rad; the noisy protocol's IMU gives ≈ 0.011)."""
    rate_std: float = 0.2
    """Unmodelled base rate (rad/s) per step: the gyro is sampled once per period while the base turns in
    between (vibration, impacts)."""
    imu_std: float = 1e-4
    """White measurement noise (rad) of the IMU attitude on top of its correlated error."""
    sole_tilt_std_double: float = 0.001
    """Tilt (rad) of the soles in double support, as white noise on their normal."""
    sole_tilt_std_single: float = 0.001
    """Tilt (rad) of the stance sole in single support: the sole rocks by ≈ 0.5–1° (up to 4° at lift-off)
    under edge CoPs."""
    offset_std: float = 0.0
    """Stationary std (m) of the capture point's measurement offset at the prior IMU error level
    (`imu_tilt_std`); it scales with the measured level (0 with an exact IMU)."""
    offset_tau: float = 0.5
    """Correlation time (s) of that offset (the IMU error's)."""
    capture_noise_std: float = 0.01
    """White noise std (m) of the measured capture point when the joint velocities are the encoder
    difference (velocity trust 0); it scales with ``1 − trust``."""
    cmp_error_std: float = 0.02
    """How far (m) the realized CMP may be from the commanded one in single support (model error), as
    process noise."""
    cmp_error_std_double: float = 0.05
    """The same in double support, where the legs' PD, not the commanded wrench, holds much of the load."""
    sole_gate: float = 9.0
    """Normalized squared innovation of the soles' normal beyond which it is not used (a sole rocking or
    rolling on its edge, rather than a wandering IMU)."""
    loaded_share: float = 0.25
    """Share of the commanded vertical load below which a support sole's normal is not used: a foot about
    to lift, or just landed, tilts freely (measured: up to 5° at the end of a weight shift)."""
    sole_edge: float = 0.004
    """Distance (m) inside the (inset) sole polygon the commanded CoP must keep for the sole to count as
    flat: a CoP on the edge rolls the foot."""
    sole_trust: float = 0.25
    """Angle (rad) between the soles' and the filter's up axis beyond which the soles are not used (a foot
    rolling onto its edge, a fall)."""

    def __post_init__(self) -> None:
        if self.noise_window < 1 or self.noise_warmup < 0:
            raise ValueError("EstimatorCfg: noise_window must be ≥ 1 and noise_warmup ≥ 0")
        positive = ("dt", "fd_velocity_std", "velocity_residual_floor", "sole_gate", "offset_tau", "imu_tilt_tau", "gyro_bias_tau", "imu_std",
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
        self._var_floor = cfg.velocity_residual_floor**2
        self._residual = RunningMedian(cfg.noise_window)
        self.reset()

    def reset(self) -> None:
        self._q_prev: Array | None = None
        self._ticks = 0
        self._residual.reset()
        self.reported_variance = 0.0
        """Measured variance (rad²/s²) of the reported joint velocities beyond the encoder difference's."""
        self.trust = 1.0
        """Weight (0–1) of the reported velocity in the estimate: ``σ²_fd / (σ²_fd + σ̂²_obs)`` (1 until the
        first residual is measured: the first tick of an episode has nothing else)."""

    def update(self, q: Array, dq_obs: Array) -> Array:
        """The joint velocity estimate (29,) at this tick."""
        if self._q_prev is None:
            self._q_prev = q.copy()
            return dq_obs.copy()  # no difference yet; the first tick of an episode starts at rest anyway
        fd = (q - self._q_prev) / self.cfg.dt
        self._q_prev = q.copy()
        self._ticks += 1
        if self._ticks > self.cfg.noise_warmup:
            # medians over joints and over ticks: robust to the few joints and moments where a fast motion
            # makes the current and the mean velocity disagree honestly
            med = self._residual.push(float(np.median((dq_obs - fd) ** 2)))
            self.reported_variance = max(med / _CHI2_MEDIAN_1 - self._var_floor, 0.0)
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
        self.imu_tilt_std = 0.0
        """Measured stationary std (rad) of the IMU attitude error (0 until measured)."""
        self._increments.reset()
        self._ticks = 0
        self._prev: tuple[Array, Array] | None = None

    @property
    def bias(self) -> Array:
        return np.zeros(3) if self.x is None else np.asarray(self.x[3:6])

    @property
    def level(self) -> float:
        """The measured IMU error relative to the prior `EstimatorCfg.imu_tilt_std`, at most 1."""
        return min(self.imu_tilt_std / self.cfg.imu_tilt_std, 1.0)

    def _measure_imu_noise(self, R_imu: Array, gyro: Array) -> None:
        if self._prev is not None:
            R0, g0 = self._prev
            d = rotation_log(R0.T @ R_imu) - 0.5 * self.cfg.dt * (g0 + gyro)
            self._ticks += 1
            if self._ticks > self.cfg.noise_warmup:
                med = self._increments.push(float(d @ d))
                per_step = max(med - self.cfg.imu_increment_floor**2, 0.0) / _CHI2_MEDIAN_3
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
        level = self.level
        P[np.diag_indices(9)] += np.r_[np.full(3, self._q_rate), np.full(3, self._q_bias * level**2),
                                       np.full(3, q_e)]
        # the measured error level bounds the IMU error's and the gyro bias's variances (their stationary
        # values): an IMU found exact has an unbiased gyro
        bound = np.r_[np.full(3, cfg.gyro_bias_std * level), np.full(3, self.imu_tilt_std)]
        sd = np.sqrt(np.maximum(P.diagonal()[3:9], 1e-30))
        scale = np.minimum(1.0, bound / sd)
        if np.any(scale < 1.0):
            D = np.r_[np.ones(3), scale]
            P = P * D[:, None] * D[None, :]
            b = b * scale[:3]  # a mean beyond what its variance allows shrinks with it
            e = e * scale[3:]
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


class CapturePointObserver:
    """Kalman filter on the capture point ``ξ`` and a slowly wandering offset ``δ`` of its measurement, per
    horizontal axis, with the capture point's own dynamics ``ξ̇ = ω (ξ − cmp)`` and the commanded CMP as
    the input.

    A tilted attitude estimate shifts the measured CoM by ``h θ``, a gyro bias its velocity by ``h b`` — an
    offset of the measured capture point that a balance law would otherwise hold as if it were the truth,
    standing the true capture point ``(1 + k) / k`` times the offset away from its target. The offset is
    observable through the dynamics: a capture point measured off by ``δ`` drifts at ``ω δ`` more than the
    commanded CMP explains. States are relative to the support centre; a change of support shifts them.
    """

    def __init__(self, cfg: EstimatorCfg) -> None:
        self.cfg = cfg
        self._a_offset = math.exp(-cfg.dt / cfg.offset_tau)
        self.reset()

    def reset(self) -> None:
        self.x: Array | None = None
        """(2, 2): per axis (rows x, y) the state ``[ξ, δ]`` (m)."""
        self.P = np.zeros((2, 2, 2))
        self._cmp: Array | None = None

    @property
    def offset(self) -> Array:
        return np.zeros(2) if self.x is None else np.asarray(self.x[:, 1])

    def command(self, cmp: Array) -> None:
        """The CMP (2,) commanded for the coming period, relative to the current support centre."""
        self._cmp = cmp.copy()

    def update(self, xi_meas: Array, omega: float, shift: Array, offset_std: float, noise_std: float,
               double: bool = False) -> Array:
        """The filtered capture point (2,) relative to the support centre.

        Args:
            xi_meas: (2,) capture point from the state estimate.
            omega: pendulum frequency (rad/s).
            shift: (2,) how far the support centre moved since the last tick (a change of support).
            offset_std: stationary std (m) of the measurement's offset (0: no offset is estimated).
            noise_std: white noise std (m) of the measured capture point (0: it is taken as exact).
            double: double support (the commanded CMP is realized less exactly).
        """
        cfg = self.cfg
        if self.x is None or self._cmp is None:
            self.x = np.stack([xi_meas, np.zeros(2)], axis=1)
            self.P = np.zeros((2, 2, 2))
            self.P[:, 0, 0] = noise_std**2 + cfg.cmp_error_std**2
            self.P[:, 1, 1] = offset_std**2
            return xi_meas.copy()
        A = math.exp(omega * cfg.dt)
        cmp = self._cmp - shift
        x = self.x.copy()
        x[:, 0] = cmp + A * (x[:, 0] - shift - cmp)
        x[:, 1] *= self._a_offset
        # the offset's stationary std bounds its variance and mean (an exact IMU leaves no offset)
        for ax in range(2):
            sd = math.sqrt(max(self.P[ax, 1, 1], 1e-30))
            if sd > offset_std:
                scale = offset_std / sd
                self.P[ax, 1, :] *= scale
                self.P[ax, :, 1] *= scale
                x[ax, 1] *= scale
        F = np.array(((A, 0.0), (0.0, self._a_offset)))
        cmp_error = cfg.cmp_error_std_double if double else cfg.cmp_error_std
        q = np.array(((cmp_error * (A - 1.0)) ** 2, offset_std**2 * (1.0 - self._a_offset**2)))
        out = np.empty(2)
        P = np.empty_like(self.P)
        for ax in range(2):
            Pa = F @ self.P[ax] @ F.T + np.diag(q)
            # y = ξ + δ + v
            S = Pa[0, 0] + 2.0 * Pa[0, 1] + Pa[1, 1] + noise_std**2
            if S <= 1e-18:
                x[ax] = (xi_meas[ax], 0.0)
                P[ax] = 0.0
                out[ax] = xi_meas[ax]
                continue
            K = (Pa[:, 0] + Pa[:, 1]) / S
            x[ax] += K * (xi_meas[ax] - x[ax, 0] - x[ax, 1])
            HP = Pa[0] + Pa[1]
            P[ax] = Pa - np.outer(K, HP)
            out[ax] = x[ax, 0]
        self.x, self.P = x, P
        return out


class ProprioEstimator:
    """The per-env estimator of `controller.balance` (module doc): joint velocities, then tilt and bias."""

    def __init__(self, cfg: EstimatorCfg | None = None) -> None:
        self.cfg = cfg or EstimatorCfg()
        self.velocity = JointVelocityFilter(self.cfg)
        self.tilt = TiltFilter(self.cfg)
        self.capture = CapturePointObserver(self.cfg)
        self.support_weights: Array | None = None
        """(2,) the support weights of the last tick (their change shifts the support centre)."""
        self.sole_load = np.ones(2)
        """(2,) vertical force (N) the controller commanded on each sole last tick (equal before the first)."""
        self.sole_flat = np.ones(2, dtype=bool)
        """(2,) whether each sole's commanded CoP was inside its polygon by `EstimatorCfg.sole_edge`."""

    def reset(self) -> None:
        self.velocity.reset()
        self.tilt.reset()
        self.capture.reset()
        self.support_weights = None
        self.sole_load = np.ones(2)
        self.sole_flat = np.ones(2, dtype=bool)

    def joint_velocity(self, q: Array, dq_obs: Array) -> Array:
        """Step 1: the joint velocity estimate (call once per tick, before `attitude`)."""
        return self.velocity.update(q, dq_obs)

    def attitude(self, R_imu: Array, gyro: Array, up_soles: Array | None, single: bool) -> tuple[Array, Array]:
        """Step 2: (attitude, bias-corrected angular velocity) given the support soles' normal."""
        u = self.tilt.update(gyro, R_imu, up_soles, single)
        R = R_imu @ align_rotation(R_imu[2], u).T  # rows turned so that the up row is u
        return R, gyro - self.tilt.bias
