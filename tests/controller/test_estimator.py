"""The balance controller's proprioceptive estimator, on synthetic sensor streams (no simulator).

A slowly swaying, moving robot is described exactly (joint angles and velocities, a base rotating about a
fixed axis); the noisy protocol's `ObservationNoise` corrupts it. Exact sensors must pass through the
estimator untouched; noisy ones must come out measurably better than they went in.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ddc.controller.estimator import (
    CapturePointFilter,
    EstimatorCfg,
    JointVelocityFilter,
    ProprioEstimator,
    RunningMedian,
    TiltFilter,
    align_rotation,
    rotation_log,
    tilt_update_batch,
)
from ddc.controller.noise import NoiseCfg, ObservationNoise
from ddc.controller.obs import Proprio
from ddc.robot import g1
from ddc.robot.rotations import quat_wxyz_to_matrix

DT = 0.02
AXIS = np.array([0.6, 0.8, 0.0])  # the base sways about this horizontal axis


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _quat(R: np.ndarray) -> np.ndarray:
    w = math.sqrt(max(1.0 + np.trace(R), 1e-12)) / 2.0
    return np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)])


def motion(ticks: int) -> list[tuple[Proprio, np.ndarray]]:
    """Exact proprioception of a swaying robot, and the base attitude (base → world) at each tick."""
    rng = np.random.default_rng(7)
    amp, freq, phase = rng.uniform(0.05, 0.3, 29), rng.uniform(0.2, 1.0, 29), rng.uniform(0, 2 * np.pi, 29)
    out = []
    for k in range(ticks):
        t = k * DT
        q = g1.DEFAULT_POSE + amp * np.sin(2 * np.pi * freq * t + phase)
        dq = amp * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t + phase)
        w = 2 * math.pi * 0.4
        theta, theta_dot = 0.04 * math.sin(w * t), 0.04 * w * math.cos(w * t)
        R = _rotation(AXIS, theta)
        out.append((Proprio(q=q, dq=dq, gyro=AXIS * theta_dot, quat=_quat(R)), R))
    return out


def test_helpers() -> None:
    a, b = np.array([0.0, 0.0, 1.0]), np.array([0.1, -0.2, 0.97])
    b /= np.linalg.norm(b)
    R = align_rotation(a, b)
    np.testing.assert_allclose(R @ a, b, atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rotation_log(_rotation(AXIS, 0.3)), 0.3 * AXIS, atol=1e-12)
    m = RunningMedian(3)
    assert [m.push(v) for v in (5.0, 1.0, 3.0, 100.0)] == [5.0, 5.0, 3.0, 3.0]
    quat = np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])
    np.testing.assert_allclose(_quat(quat_wxyz_to_matrix(quat)), quat, atol=1e-12)
    with pytest.raises(ValueError):
        EstimatorCfg(sole_tilt_std=0.0)
    with pytest.raises(ValueError):
        EstimatorCfg(noise_window=0)
    with pytest.raises(ValueError):
        EstimatorCfg(velocity_lag_window=0)


def test_exact_sensors_pass_through_unchanged() -> None:
    """The clean protocol: every step of the estimator is the identity, bit for bit."""
    est = ProprioEstimator()
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    for p, _ in motion(150):
        dq = est.joint_velocity(p.q, p.dq)
        R_imu = quat_wxyz_to_matrix(p.quat)
        R, gyro = est.attitude(R_imu, p.gyro, (True, True), normals)
        xi = est.capture_point(np.array([0.01, -0.02]), 3.8, np.array([0.5, 0.5]), np.zeros((2, 2)), double=True)
        est.command(np.array([0.0, 0.0]), np.array([160.0, 160.0]), np.array([True, True]))
        assert np.array_equal(dq, p.dq) and np.array_equal(R, R_imu) and np.array_equal(gyro, p.gyro)
        assert np.array_equal(xi, [0.01, -0.02])
    assert est.velocity.trust == 1.0 and est.tilt.level == 0.0


def test_noisy_joint_velocities_come_from_the_encoders() -> None:
    """Delayed, noisy velocities are found noisy and replaced by the (noise-free) encoder difference."""
    noise = ObservationNoise(NoiseCfg(orientation_std=0.0, gyro_bias_std=0.0), seed=2)
    f = JointVelocityFilter(EstimatorCfg())
    raw, est = [], []
    for p, _ in motion(300):
        seen = noise(p)
        v = f.update(seen.q, seen.dq)
        raw.append(seen.dq - p.dq)
        est.append(v - p.dq)
    raw_rms = float(np.sqrt(np.mean(np.square(raw[50:]))))
    est_rms = float(np.sqrt(np.mean(np.square(est[50:]))))
    assert f.trust < 0.1
    assert f.reported_variance == pytest.approx(0.2**2, rel=0.5)
    assert est_rms < 0.3 * raw_rms


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_the_age_of_the_reported_velocities_is_measured(delay: int) -> None:
    """Exact but late velocities (a filtered derivative, a slow bus): their age is measured from the encoders
    alone, and velocities older than the encoder difference are not used."""
    f = JointVelocityFilter(EstimatorCfg())
    stream = motion(300)
    errors = []
    for k, (p, _) in enumerate(stream):
        late = stream[max(k - delay, 0)][0].dq
        v = f.update(p.q, late)
        errors.append(v - p.dq)
    assert f.lag == pytest.approx(delay, abs=0.25)
    assert f.trust == (1.0 if delay == 0 else 0.0)
    if delay:  # the encoder difference (half a tick old) is closer to the current velocity than the late one
        late_rms = float(np.sqrt(np.mean(np.square([stream[k - delay][0].dq - stream[k][0].dq
                                                    for k in range(100, 300)]))))
        assert float(np.sqrt(np.mean(np.square(errors[100:])))) < 0.75 * late_rms


@pytest.mark.parametrize(("orientation_std", "level"), [(0.025, 1.0), (0.0125, 0.5), (0.0, 0.0)])
def test_imu_noise_level_is_measured(orientation_std: float, level: float) -> None:
    noise = ObservationNoise(NoiseCfg(orientation_std=orientation_std, gyro_bias_std=0.0, dof_vel_std=0.0), seed=4)
    f = TiltFilter(EstimatorCfg())
    levels = []
    for p, _ in motion(400):
        seen = noise(p)
        f.update(seen.gyro, quat_wxyz_to_matrix(seen.quat), None)
        levels.append(f.level)
    assert np.mean(levels[100:]) == pytest.approx(level, abs=0.2)


def test_a_flat_sole_corrects_the_wandering_imu_and_the_gyro_bias() -> None:
    """With the noisy protocol's IMU and gyro and a flat support sole, the gravity direction is ten times
    better than the IMU's (measured: 30–100 times), and the bias-corrected gyro better than the raw one."""
    noise = ObservationNoise(NoiseCfg(dof_vel_std=0.0), seed=5)
    f = TiltFilter(EstimatorCfg())
    imu_err, est_err, raw_bias, est_bias = [], [], [], []
    for p, R in motion(600):
        seen = noise(p)
        up_true = R[2]
        u = f.update(seen.gyro, quat_wxyz_to_matrix(seen.quat), up_true.copy())
        imu_err.append(np.linalg.norm(np.cross(quat_wxyz_to_matrix(seen.quat)[2], up_true)))
        est_err.append(np.linalg.norm(np.cross(u, up_true)))
        perp = np.eye(3) - np.outer(up_true, up_true)  # the bias about the vertical does not tilt
        raw_bias.append(perp @ (seen.gyro - p.gyro))
        est_bias.append(perp @ (seen.gyro - f.bias - p.gyro))
    rms = lambda x: float(np.sqrt(np.mean(np.square(x[100:]))))  # noqa: E731
    assert rms(est_err) < 0.1 * rms(imu_err)
    assert rms(est_bias) < 0.8 * rms(raw_bias)  # the bias's own white increments keep it from more


def test_the_batched_tilt_filter_is_each_filter_bit_for_bit() -> None:
    """Filters updated together (`tilt_update_batch`) end where each updated alone does, bit for bit, whatever
    branch each takes: an exact IMU (passed through), a noisy one without soles, one with a flat sole (and
    one whose sole is tilted past the gate, so its correction is skipped)."""
    stds = (0.0, 0.025, 0.025, 0.0125, 0.025)
    noises = [ObservationNoise(NoiseCfg(orientation_std=s, dof_vel_std=0.0), seed=10 + i) for i, s in enumerate(stds)]
    twins = [ObservationNoise(NoiseCfg(orientation_std=s, dof_vel_std=0.0), seed=10 + i) for i, s in enumerate(stds)]
    together, alone = [TiltFilter(EstimatorCfg()) for _ in stds], [TiltFilter(EstimatorCfg()) for _ in stds]
    tilted = _rotation(np.array([1.0, 0.0, 0.0]), 0.2)
    for p, R in motion(300):
        seen = [n(p) for n in noises]
        assert all(np.array_equal(a.quat, n(p).quat) for a, n in zip(seen, twins))  # the same corrupted inputs
        ups = [None, None, R[2].copy(), R[2].copy(), tilted @ R[2]]
        Rs = [quat_wxyz_to_matrix(s.quat) for s in seen]
        got = tilt_update_batch(together, [s.gyro for s in seen], Rs, ups)
        want = [f.update(s.gyro, Ri, up) for f, s, Ri, up in zip(alone, seen, Rs, ups)]
        for a, b in zip(got, want):
            assert a.tobytes() == b.tobytes()
    for a, b in zip(together, alone):
        assert a.x is not None and b.x is not None
        assert a.x.tobytes() == b.x.tobytes() and a.P.tobytes() == b.P.tobytes()
    assert together[0].imu_tilt_std == 0.0 and together[1].imu_tilt_std > 0.0  # both branches ran


def test_capture_point_filter_smooths_along_its_dynamics() -> None:
    """A capture point moving by ``ξ̇ = ω (ξ − cmp)`` under a known CMP, measured with 1 cm white noise: the
    filter's error is well under the measurement's; a change of support shifts its state, not its output."""
    rng = np.random.default_rng(0)
    omega, A = 3.8, math.exp(3.8 * DT)
    f = CapturePointFilter(EstimatorCfg())
    xi = np.array([0.0, 0.01])
    meas_err, est_err = [], []
    for k in range(300):
        cmp = xi + 2.5 * (xi - np.array([0.0, 0.02 * math.sin(0.02 * k)]))  # a stabilizing law on the truth
        y = xi + rng.normal(0.0, 0.01, 2)
        out = f.update(y, omega, np.zeros(2), 0.01, double=False)
        f.command(cmp)
        meas_err.append(y - xi)
        est_err.append(out - xi)
        xi = cmp + A * (xi - cmp)
    assert np.sqrt(np.mean(np.square(est_err[20:]))) < 0.6 * np.sqrt(np.mean(np.square(meas_err[20:])))
    assert f.xi is not None
    before = f.xi.copy()
    shift = np.array([0.0, 0.12])  # the support centre moves to the stance sole
    out = f.update(before - shift, omega, shift, 1e-6, double=False)
    np.testing.assert_allclose(out, before - shift, atol=1e-3)


def test_reset_forgets_the_episode() -> None:
    est = ProprioEstimator()
    noise = ObservationNoise(seed=1)
    for p, _ in motion(60):
        seen = noise(p)
        est.joint_velocity(seen.q, seen.dq)
        est.attitude(quat_wxyz_to_matrix(seen.quat), seen.gyro, (True, True), np.tile([0.0, 0, 1], (2, 1)))
    assert est.velocity.trust < 0.5 and est.tilt.level > 0.5
    est.reset()
    fresh = ProprioEstimator()
    assert est.velocity.trust == fresh.velocity.trust and est.tilt.level == fresh.tilt.level
    assert est.tilt.x is None and dataclasses.asdict(est.cfg) == dataclasses.asdict(fresh.cfg)


def test_rotation_log_matches_its_array_formulation() -> None:
    """`rotation_log` in plain floats gives the bits of its numpy formulation (``np.trace``, the array
    product), on random rotations of every size up to near π and near the identity."""
    from ddc.controller.estimator import rotation_log

    rng = np.random.default_rng(4)
    for k in range(2000):
        axis = rng.normal(size=3)
        angle = rng.uniform(0.0, 3.1) * (1e-7 if k % 5 == 0 else 1.0)
        R = quat_wxyz_to_matrix(np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis / np.linalg.norm(axis)])
        c = min(max(0.5 * (float(np.trace(R)) - 1.0), -1.0), 1.0)
        a = math.acos(c)
        w = np.array((R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]))
        s = math.sin(a)
        ref = w * (0.5 if s < 1e-9 else 0.5 * a / s)
        assert rotation_log(R).tobytes() == ref.tobytes()
