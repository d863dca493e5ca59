"""Configs: presets build, round-trip through the run folder's JSON, and bad values are clear errors."""

from __future__ import annotations

import pathlib

import pytest

from ddc.trainer.cli import main
from ddc.trainer.config import PRESETS, RolloutCfg, SacCfg, TrainCfg, cpu_cfg, load_cfg, paper_cfg, save_cfg


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_round_trip_through_json(name: str, tmp_path: pathlib.Path) -> None:
    cfg = PRESETS[name]()
    save_cfg(cfg, tmp_path / "c.json")
    assert load_cfg(tmp_path / "c.json") == cfg


def test_paper_preset_has_the_papers_numbers() -> None:
    p = paper_cfg()
    assert (p.rollout.num_envs, p.sac.batch_size, p.sac.updates_per_step) == (8192, 8192, 4.0)
    net = p.net
    assert (net.actor_width, net.critic_width, net.num_atoms, net.v_min, net.v_max) == (512, 768, 501, -20, 20)
    assert (p.sac.gamma, p.sac.tau, p.sac.lr_actor, p.sac.target_entropy_ratio) == (0.99, 0.05, 3e-4, 0.5)
    assert p.sac.buffer_size == 8192 * 384 and p.total_updates == 400_000
    assert p.rollout.env == "ddc.trainer.env:make_env" and p.device == "cuda"
    assert cpu_cfg().net.actor_width < p.net.actor_width


@pytest.mark.parametrize("bad", [lambda: SacCfg(action_bound="wide"), lambda: SacCfg(action_bound="-1"),
                                 lambda: SacCfg(batch_size=10, buffer_size=5), lambda: RolloutCfg(env="nocolon"),
                                 lambda: TrainCfg(name="a/b")])
def test_bad_values_are_errors(bad) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError):
        bad()


def test_cli_reports_a_bad_env_factory(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--runs-dir", str(tmp_path), "--rollout.env", "no.such.module:make", "--no-progress"]) == 2
    assert "cannot load env factory" in capsys.readouterr().err
