"""Configuration of a scoring run (`ddc score`)."""

from __future__ import annotations

import dataclasses
import pathlib
from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True, kw_only=True)
class ScoreCfg:
    """Score policies on the benchmark under one protocol."""

    policy: tuple[str, ...] = ("playback",)
    """Policies to score: built-ins (playback, balance, hold), exported .onnx actors, and/or other methods'
    adapters ``MODULE:FACTORY`` / ``PATH.py:FACTORY`` (ddc.controller.adapters)."""
    split: Literal["train", "val", "test"] = "test"
    """Motion-set split: val for checkpoint selection, test for reports."""
    protocol: Literal["clean", "noisy"] = "clean"
    """clean: one deterministic run per clip; noisy: seeds 0–9 with observation noise."""
    noise: tuple[str, ...] = ()
    """Noisy protocol: overrides of its magnitudes, NAME=VALUE (ddc.controller.noise.NoiseCfg), e.g.
    ``--noise orientation_std=0 --noise gyro_bias_std=0`` to see which sensor error a policy is sensitive to;
    covered by the config hash, so such results never mix with the standard protocol's."""
    out: pathlib.Path = pathlib.Path("runs/score")
    """Output folder: results.json, results.csv, report.md, PNGs, and the per-trial result store."""
    envs: int = 24
    """Envs per lockstep sim worker (one batched message per tick for all of them). On this 2-core machine
    `ddc bench score` (90 clips, 2 workers) measured 25.2 / 20.6 / 26.1 s at 8 / 23 / 45 envs."""
    workers: int = 2
    """Local scoring workers (each a sim worker + controller pair); 2 uses both cores of this machine (3, 4
    and 6 workers measured slower: each adds two processes' start-up); 0
    starts none and waits for workers on other machines (`ddc score worker`, see --listen)."""
    listen: str = ""
    """Zenoh endpoint of this run's router (default: a free loopback port); e.g. tcp/0.0.0.0:7447 so that
    workers on other machines can join with --zenoh-connect tcp/<this-host>:7447."""
    motions: str = ""
    """Motion-set folder (default: the built default set, built on first use)."""
    limit: int = 0
    """Score only the first N clips of the split (0: all) — for quick looks, never for reports."""
    rrd: pathlib.Path | None = None
    """Stream per-trial metrics and env 0's robot to this .rrd file while scoring."""
    serve: bool = False
    """Also host a Rerun gRPC server for a live viewer while scoring."""
    resume: bool = True
    """Reuse results already in the output folder's store (same policy hash, clip, seed, config hash)."""

    def __post_init__(self) -> None:
        if not self.policy:
            raise ValueError("give at least one --policy")
        if self.envs < 1 or self.workers < 0 or self.limit < 0:
            raise ValueError("--envs must be ≥ 1, --workers and --limit ≥ 0")
        if self.noise:  # imported only when needed: a config stays cheap to build
            from ddc.controller.noise import check_overrides

            check_overrides(self.protocol, self.noise)


def score_cfg(**changes: object) -> ScoreCfg:
    """A variant of the default config, e.g. ``score_cfg(protocol="noisy")``."""
    return dataclasses.replace(ScoreCfg(), **changes)  # type: ignore[arg-type]
