"""The noisy protocol's observation corruption."""

from __future__ import annotations

import numpy as np
import pytest

from ddc.controller.noise import NoiseCfg, ObservationNoise
from ddc.controller.obs import Proprio, projected_gravity
from ddc.robot import g1
from ddc.robot.rotations import quat_wxyz_to_matrix


def proprio(dq: float = 0.0) -> Proprio:
    return Proprio(q=g1.DEFAULT_POSE.copy(), dq=np.full(29, dq), gyro=np.zeros(3), quat=np.array([1.0, 0, 0, 0]))


def test_same_seed_same_noise_other_seed_other_noise() -> None:
    a, b, c = ObservationNoise(seed=3), ObservationNoise(seed=3), ObservationNoise(seed=4)
    pa, pb, pc = a(proprio()), b(proprio()), c(proprio())
    np.testing.assert_array_equal(pa.quat, pb.quat)
    np.testing.assert_array_equal(pa.dq, pb.dq)
    assert not np.allclose(pa.quat, pc.quat)


def test_joint_velocity_arrives_one_step_late() -> None:
    n = ObservationNoise(NoiseCfg(dof_vel_std=0.0), seed=0)
    assert np.all(n(proprio(1.0)).dq == 1.0)  # first step: nothing older to deliver
    assert np.all(n(proprio(2.0)).dq == 1.0)
    assert np.all(n(proprio(3.0)).dq == 2.0)


def test_orientation_error_is_correlated_with_the_stated_spread() -> None:
    cfg = NoiseCfg(orientation_std=0.03, orientation_tau=0.5, gyro_bias_std=0.0, dof_vel_std=0.0)
    n = ObservationNoise(cfg, seed=1)
    tilts, gravities = [], []
    for _ in range(20000):
        p = n(proprio())
        R = quat_wxyz_to_matrix(p.quat)
        gravities.append(projected_gravity(R))
        tilts.append(n.orientation.copy())
    e = np.asarray(tilts)
    assert e.std(axis=0) == pytest.approx([0.03] * 3, rel=0.15)
    lag = round(0.5 / 0.02)  # one correlation time: autocorrelation e^-1
    rho = np.corrcoef(e[:-lag, 0], e[lag:, 0])[0, 1]
    assert rho == pytest.approx(np.exp(-1.0), abs=0.1)
    g = np.asarray(gravities)
    assert np.abs(g[:, :2]).mean() > 0.01  # projected gravity sees the tilt
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0)


def test_measured_state_is_not_modified() -> None:
    n = ObservationNoise(seed=0)
    p = proprio(0.5)
    n(p)
    assert np.all(p.dq == 0.5) and np.all(p.quat == [1.0, 0, 0, 0])


def test_overrides_make_the_ablation_configs_and_bad_ones_are_named() -> None:
    from ddc.controller.config import ControlCfg
    from ddc.controller.loops import make_core
    from ddc.controller.noise import noise_cfg

    assert noise_cfg(()) == NoiseCfg()
    cfg = noise_cfg(("orientation_std=0", "gyro_bias_std = 0.01"))
    assert cfg.orientation_std == 0.0 and cfg.gyro_bias_std == 0.01 and cfg.dof_vel_std == NoiseCfg().dof_vel_std
    with pytest.raises(ValueError, match="NAME one of"):
        noise_cfg(("orientation=0",))
    with pytest.raises(ValueError, match="not a number"):
        noise_cfg(("orientation_std=big",))
    with pytest.raises(ValueError, match="≥ 0"):
        noise_cfg(("dof_vel_std=-1",))
    with pytest.raises(ValueError, match="need --protocol noisy"):
        ControlCfg(noise=NoiseCfg(orientation_std=0.0))
    core = make_core(ControlCfg(mode="lockstep", protocol="noisy", noise=NoiseCfg(orientation_std=0.0)), 2)
    assert all(slot.noise is not None and slot.noise.cfg.orientation_std == 0.0 for slot in core.slots)
    # without the IMU attitude error the attitude passes untouched; the joint velocities are still late
    noise = ObservationNoise(cfg, seed=1)
    p = Proprio(q=g1.DEFAULT_POSE.copy(), dq=np.ones(g1.NUM_DOF), gyro=np.zeros(3), quat=np.array([1.0, 0, 0, 0]))
    np.testing.assert_array_equal(noise(p).quat, p.quat)
