"""What identifies a scoring configuration: noise overrides change the config hash and reach the controller
process's command line; the standard protocols keep their hashes."""

from __future__ import annotations

import pytest

from ddc.scorer.config import ScoreCfg
from ddc.scorer.runner import TrialRunner, config_hash


def test_noise_overrides_change_the_config_hash_only_when_given() -> None:
    noisy = config_hash("noisy", 8)
    assert config_hash("noisy", 24, noise=()) == noisy  # the batch size never matters
    assert config_hash("noisy", 8, noise=("orientation_std=0",)) != noisy
    assert config_hash("noisy", 8, noise=("orientation_std=0.025",)) == noisy  # the default value, spelled out
    assert config_hash("clean", 8) != noisy


def test_noise_overrides_reach_the_controller_argv() -> None:
    runner = TrialRunner("balance", "noisy", num_envs=3, noise=("orientation_std=0", "gyro_bias_std=0"))
    sim, control = runner.role_argvs()
    assert sim[:3] == ["sim", "--mode", "lockstep"] and "--num-envs" in sim and "3" in sim
    assert "--noise=orientation_std=0" in control and "--noise=gyro_bias_std=0" in control
    assert control[control.index("--protocol") + 1] == "noisy"
    assert not any(a.startswith("--noise") for a in TrialRunner("balance", "noisy").role_argvs()[1])


def test_score_cfg_refuses_overrides_without_the_noisy_protocol() -> None:
    with pytest.raises(ValueError, match="need --protocol noisy"):
        ScoreCfg(noise=("orientation_std=0",))
    with pytest.raises(ValueError, match="NAME one of"):
        ScoreCfg(protocol="noisy", noise=("nope=1",))
    assert ScoreCfg(protocol="noisy", noise=("orientation_std=0",)).noise == ("orientation_std=0",)
