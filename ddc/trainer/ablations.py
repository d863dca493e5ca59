"""The paper's ablations (Table 2), one switch each: a named factory returning the `EnvTrainCfg` of that row.

Reward ablations set one term's weight to 0. Observation ablations pick an actor-observation variant
(`ddc.controller.obs.OBS_VARIANTS`): the layout stays 463-d and the variant zeroes a block, so networks,
replay buffers and the ONNX contract are unchanged; the exported policy reproduces the variant by
multiplying its input by `ddc.controller.obs.actor_mask(variant)` inside the graph (the exporter reads it
from ``EnvTrainCfg.obs_variant``), so the controller runs it as any other policy.

==================  ======================================================
name                what changes
==================  ======================================================
``full``            nothing (the DDC policy)
``no_future``       actor: the future window (command 5 × 58, support 5 × 2) zeroed
``no_ankle_rate``   reward: ``stance_ankle_rate`` weight 0
``no_knee_rate``    reward: ``stance_knee_rate`` weight 0
``no_mos``          reward: ``mos`` (the polygon / Margin-of-Stability term) weight 0
``no_jerk``         reward: ``jerk`` weight 0
``no_ttb``          reward: ``ttb`` weight 0
``static_com``      actor: the dynamic-CoM velocity ṙᴮ zeroed (position rᴮ kept)
``no_com``          actor: the whole dynamic-CoM block zeroed
==================  ======================================================
"""

from __future__ import annotations

import dataclasses

from ddc.trainer.env import EnvTrainCfg

ABLATIONS: dict[str, tuple[str, str]] = {
    "full": ("", ""),
    "no_future": ("obs", "no_future"),
    "no_ankle_rate": ("reward", "stance_ankle_rate"),
    "no_knee_rate": ("reward", "stance_knee_rate"),
    "no_mos": ("reward", "mos"),
    "no_jerk": ("reward", "jerk"),
    "no_ttb": ("reward", "ttb"),
    "static_com": ("obs", "static_com"),
    "no_com": ("obs", "no_com"),
}
"""Ablation name → (what it touches, the reward term or observation variant)."""


def apply_ablation(cfg: EnvTrainCfg, name: str) -> EnvTrainCfg:
    """``cfg`` with one ablation applied (``full``: unchanged)."""
    if name not in ABLATIONS:
        raise ValueError(f"unknown ablation {name!r}; ablations are {list(ABLATIONS)}")
    kind, what = ABLATIONS[name]
    if kind == "reward":
        return dataclasses.replace(cfg, rewards=cfg.rewards.without(what))
    if kind == "obs":
        return dataclasses.replace(cfg, obs_variant=what)
    return cfg


def ablation(name: str, base: EnvTrainCfg | None = None) -> EnvTrainCfg:
    """The `EnvTrainCfg` of an ablation row (of ``base``, default `EnvTrainCfg`)."""
    return apply_ablation(base or EnvTrainCfg(), name)


def no_future(base: EnvTrainCfg | None = None) -> EnvTrainCfg:
    """w/o future-reference observation."""
    return ablation("no_future", base)


def no_ankle_rate(base: EnvTrainCfg | None = None) -> EnvTrainCfg:
    """w/o ankle action-rate penalty."""
    return ablation("no_ankle_rate", base)


def no_knee_rate(base: EnvTrainCfg | None = None) -> EnvTrainCfg:
    """w/o knee action-rate penalty."""
    return ablation("no_knee_rate", base)


def no_mos(base: EnvTrainCfg | None = None) -> EnvTrainCfg:
    """w/o polygon (MoS) penalty."""
    return ablation("no_mos", base)


def no_jerk(base: EnvTrainCfg | None = None) -> EnvTrainCfg:
    """w/o jerk penalty."""
    return ablation("no_jerk", base)


def no_ttb(base: EnvTrainCfg | None = None) -> EnvTrainCfg:
    """w/o TTB penalty."""
    return ablation("no_ttb", base)


def static_com(base: EnvTrainCfg | None = None) -> EnvTrainCfg:
    """dynamic → static-CoM observation."""
    return ablation("static_com", base)


def no_com(base: EnvTrainCfg | None = None) -> EnvTrainCfg:
    """w/o CoM observation."""
    return ablation("no_com", base)
