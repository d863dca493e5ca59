"""Domain randomization, pushes and observation noise: every range sampled many times stays within its
bounds and covers most of it; seeded draws repeat."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ddc.controller.obs import ACTOR_LAYOUT
from ddc.trainer.randomization import (
    DomainRandCfg,
    ObsNoiseCfg,
    PushCfg,
    noise_amplitude,
    push_delay_ticks,
    restitution_dampratio,
    sample_domain,
    sample_push,
)

N = 4000


def covers(values: np.ndarray, lo: float, hi: float, fraction: float = 0.95) -> None:
    """All values in [lo, hi] and their spread covers ``fraction`` of the range."""
    values = np.asarray(values, dtype=np.float64)
    assert values.min() >= lo - 1e-12 and values.max() <= hi + 1e-12, (values.min(), values.max(), lo, hi)
    assert values.max() - values.min() >= fraction * (hi - lo), (values.min(), values.max(), lo, hi)


def test_domain_ranges_are_the_paper_s() -> None:
    cfg = DomainRandCfg()
    rng = np.random.default_rng(0)
    draws = [sample_domain(rng, cfg, n_links=30, n_joints=29) for _ in range(N)]
    covers(np.array([d.static_friction for d in draws]), 0.3, 1.6)
    covers(np.array([d.dynamic_friction for d in draws]), 0.3, 1.2)
    covers(np.array([d.restitution for d in draws]), 0.0, 0.5)
    covers(np.concatenate([d.link_mass_scale for d in draws]), 0.9, 1.1)
    offsets = np.stack([d.base_com_offset for d in draws])
    for axis, half in enumerate((0.025, 0.05, 0.05)):
        covers(offsets[:, axis], -half, half)
    covers(np.concatenate([d.joint_bias for d in draws]), -0.01, 0.01)
    # MuJoCo's single coefficient is the dynamic one by default; the damping ratio follows the restitution
    assert all(d.friction == d.dynamic_friction for d in draws)
    assert all(d.dampratio == pytest.approx(restitution_dampratio(d.restitution)) for d in draws[:50])
    assert draws[0].link_mass_scale.shape == (30,) and draws[0].joint_bias.shape == (29,)


def test_domain_draws_repeat_under_a_seed_and_differ_across_seeds() -> None:
    cfg = DomainRandCfg()
    a = sample_domain(np.random.default_rng(7), cfg, 30, 29)
    b = sample_domain(np.random.default_rng(7), cfg, 30, 29)
    c = sample_domain(np.random.default_rng(8), cfg, 30, 29)
    np.testing.assert_array_equal(a.link_mass_scale, b.link_mass_scale)
    assert a.friction == b.friction and a.friction != c.friction


def test_friction_models_and_disabled_randomization() -> None:
    rng = np.random.default_rng(1)
    d = sample_domain(rng, DomainRandCfg(friction_model="static"), 3, 29)
    assert d.friction == d.static_friction
    d = sample_domain(rng, DomainRandCfg(friction_model="mean"), 3, 29)
    assert d.friction == pytest.approx(0.5 * (d.static_friction + d.dynamic_friction))
    off = sample_domain(rng, DomainRandCfg(enabled=False), 3, 29)
    assert off.friction == 1.0 and off.dampratio == 1.0 and not off.joint_bias.any()
    np.testing.assert_array_equal(off.link_mass_scale, 1.0)


def test_restitution_maps_to_the_damping_ratio_of_a_spring_damper_bounce() -> None:
    assert restitution_dampratio(0.0) == 1.0  # MuJoCo's default: critically damped, no bounce
    for e in (0.05, 0.25, 0.5, 0.9):
        zeta = restitution_dampratio(e)
        assert 0.0 < zeta < 1.0
        assert math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2)) == pytest.approx(e)
    with pytest.raises(ValueError):
        restitution_dampratio(1.0)


def test_push_intervals_and_velocities() -> None:
    cfg = PushCfg()
    rng = np.random.default_rng(2)
    delays = np.array([push_delay_ticks(rng, cfg, 0.02) for _ in range(N)])
    covers(delays * 0.02, 1.0, 3.0)
    pushes = [sample_push(rng, cfg) for _ in range(N)]
    lin = np.stack([p[0] for p in pushes])
    ang = np.stack([p[1] for p in pushes])
    for axis, bound in enumerate((0.5, 0.5, 0.2)):
        covers(lin[:, axis], -bound, bound)
    for axis, bound in enumerate((0.52, 0.52, 0.78)):
        covers(ang[:, axis], -bound, bound)


def test_observation_noise_amplitudes_per_term() -> None:
    amp = noise_amplitude(ObsNoiseCfg(), ACTOR_LAYOUT)
    sl = ACTOR_LAYOUT.slices()
    expected = {"joint_vel": 0.5, "base_ang_vel": 0.2, "projected_gravity": 0.03, "joint_pos": 0.01,
                "ref_orientation": 0.05, "dyn_com": 0.015}
    for term, value in expected.items():
        np.testing.assert_allclose(amp[sl[term]], value)
    noisy = np.zeros(ACTOR_LAYOUT.dim, bool)
    for term in expected:
        noisy[sl[term]] = True
    assert not amp[~noisy].any()  # the command, previous action and future window are clean
    rng = np.random.default_rng(3)
    samples = rng.uniform(-1, 1, (N, ACTOR_LAYOUT.dim)) * amp
    covers(samples[:, sl["joint_vel"]].ravel(), -0.5, 0.5)
    covers(samples[:, sl["dyn_com"]].ravel(), -0.015, 0.015)
    assert not noise_amplitude(ObsNoiseCfg(enabled=False), ACTOR_LAYOUT).any()


def test_bad_ranges_are_refused() -> None:
    with pytest.raises(ValueError, match="static_friction"):
        DomainRandCfg(static_friction=(1.0, 0.5))
    with pytest.raises(ValueError, match="restitution"):
        DomainRandCfg(restitution=(0.0, 1.0))
    with pytest.raises(ValueError, match="interval_s"):
        PushCfg(interval_s=(0.0, 1.0))
    with pytest.raises(ValueError, match="joint_vel"):
        ObsNoiseCfg(joint_vel=-1.0)
