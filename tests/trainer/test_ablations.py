"""Every ablation of the paper's Table 2 is one switch that changes exactly what it names."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ddc.controller.obs import ACTOR_LAYOUT, actor_mask
from ddc.trainer import ablations as A
from ddc.trainer.env import EnvTrainCfg

ROWS = ["no_future", "no_ankle_rate", "no_knee_rate", "no_mos", "no_jerk", "no_ttb", "static_com", "no_com"]


def diff(a: object, b: object, prefix: str = "") -> list[str]:
    """Names of the leaf fields of two config dataclasses that differ."""
    out = []
    for f in dataclasses.fields(a):  # type: ignore[arg-type]
        x, y = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(x):
            out += diff(x, y, f"{prefix}{f.name}.")
        elif x != y:
            out.append(prefix + f.name)
    return out


def test_the_table_has_one_switch_per_row() -> None:
    assert list(A.ABLATIONS) == ["full", *ROWS]
    for name in ROWS:
        assert getattr(A, name)() == A.ablation(name)  # a named factory per row


@pytest.mark.parametrize("name, changed", [
    ("no_ankle_rate", "rewards.stance_ankle_rate"), ("no_knee_rate", "rewards.stance_knee_rate"),
    ("no_mos", "rewards.mos"), ("no_jerk", "rewards.jerk"), ("no_ttb", "rewards.ttb")])
def test_reward_ablations_zero_exactly_one_weight(name: str, changed: str) -> None:
    base = EnvTrainCfg()
    cfg = A.ablation(name, base)
    assert diff(base, cfg) == [changed]
    assert getattr(cfg.rewards, changed.split(".")[1]) == 0.0
    assert changed.split(".")[1] not in cfg.rewards.enabled()


@pytest.mark.parametrize("name, zeroed", [
    ("no_future", {"future_command": slice(None), "future_support": slice(None)}),
    ("static_com", {"dyn_com": slice(2, 4)}),
    ("no_com", {"dyn_com": slice(None)})])
def test_observation_ablations_zero_exactly_their_block(name: str, zeroed: dict[str, slice]) -> None:
    base = EnvTrainCfg()
    cfg = A.ablation(name, base)
    assert diff(base, cfg) == ["obs_variant"] and cfg.obs_variant == name
    want = np.ones(ACTOR_LAYOUT.dim, np.float32)
    sl = ACTOR_LAYOUT.slices()
    for term, part in zeroed.items():
        want[sl[term]][part] = 0.0
    np.testing.assert_array_equal(actor_mask(cfg.obs_variant), want)


def test_ablations_apply_to_any_base_and_full_changes_nothing() -> None:
    base = EnvTrainCfg(num_envs=3, classes=("P2F0",))
    assert A.ablation("full", base) == base
    assert A.no_ttb(base).num_envs == 3 and A.no_ttb(base).classes == ("P2F0",)
    with pytest.raises(ValueError, match="unknown ablation"):
        A.ablation("no_everything")
