"""What identifies a scoring configuration: noise overrides change the config hash and reach the controller
process's command line; the standard protocols keep their hashes."""

from __future__ import annotations

import pathlib

import pytest

from ddc.controller.noise import NoiseCfg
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
        ScoreCfg(noise=NoiseCfg(orientation_std=0.0))
    cfg = ScoreCfg(protocol="noisy", noise=NoiseCfg(orientation_std=0.0))
    assert cfg.noise_overrides == ("orientation_std=0.0",)
    assert ScoreCfg(protocol="noisy").noise_overrides == ()
    # the overrides the jobs carry give the same config hash as the old NAME=VALUE spelling
    assert config_hash("noisy", 8, noise=cfg.noise_overrides) == config_hash("noisy", 8, noise=("orientation_std=0",))


def test_score_command_line_maps_noise_onto_the_nested_fields() -> None:
    from ddc.scorer.cli import parse
    from ddc.verbs import UsageError

    nested = parse(["--protocol", "noisy", "--noise.orientation-std", "0", "--noise.gyro-bias-std", "0"])
    old = parse(["--protocol", "noisy", "--noise", "orientation_std=0", "--noise=gyro_bias_std=0"])
    assert nested == old == ("run", ScoreCfg(protocol="noisy", noise=NoiseCfg(orientation_std=0.0, gyro_bias_std=0.0)))
    with pytest.raises(UsageError, match="NAME one of"):
        parse(["--protocol", "noisy", "--noise", "nope=1"])


def test_pacing_reaches_the_sim_worker_and_is_not_in_the_config_hash() -> None:
    from ddc.sim_worker.config import SimCfg

    sim, _ = TrialRunner("playback", pace=1.0).role_argvs()
    assert sim[-2:] == ["--pace", "1.0"]
    assert "--pace" not in TrialRunner("playback").role_argvs()[0]
    assert SimCfg(mode="lockstep", pace=1.0).pace == 1.0
    with pytest.raises(ValueError, match="--pace"):
        SimCfg(mode="lockstep", pace=-1.0)


def test_watch_names_a_clip_of_the_motion_set(tmp_path: pathlib.Path) -> None:
    import subprocess
    import sys

    from ddc.scorer.cli import parse

    what, cfg = parse(["--watch", "P2F0-001", "--policy", "balance"])
    assert (what, cfg.watch, cfg.policy) == ("run", "P2F0-001", ("balance",))
    # an unknown clip is a usage error before anything starts (an empty folder is no motion set at all)
    proc = subprocess.run([sys.executable, "-m", "ddc", "score", "--watch", "P9F9-999", "--motions", str(tmp_path),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "motion set" in proc.stderr, proc.stderr


def test_the_key_carries_the_clip_data_and_a_worker_refuses_another_sets_clip() -> None:
    from ddc.schemas.score import ScoreJob
    from ddc.scorer.clips import trial_config_hash
    from ddc.scorer.runner import TrialExecutor

    assert trial_config_hash("cfg", "a" * 64) != trial_config_hash("cfg", "b" * 64)
    assert trial_config_hash("cfg", "a" * 64) == trial_config_hash("cfg", "a" * 64)
    ex = TrialExecutor(num_envs=1)
    ex._hashes["P0F0-000"] = "a" * 64  # what this worker's clip file hashes to
    mine = ScoreJob.create(policy_hash="p", clip_id="P0F0-000", seed=0, config_hash="k",
                           payload={"clip_sha256": "a" * 64})
    theirs = ScoreJob.create(policy_hash="p", clip_id="P0F0-000", seed=0, config_hash="k",
                             payload={"clip_sha256": "b" * 64})
    ex._check_clip(mine)
    with pytest.raises(ValueError, match="another motion set"):
        ex._check_clip(theirs)
    with pytest.raises(ValueError, match="another motion set"):
        ex([theirs])  # refused before any sim starts
