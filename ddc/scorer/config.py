"""Configuration of a scoring run (`ddc score`)."""

from __future__ import annotations

import dataclasses
import pathlib
from dataclasses import dataclass
from typing import Annotated, Literal

from ddc import verbs
from ddc.controller.noise import NoiseCfg, noise_overrides

DEFAULT_ENVS = 24
"""Envs per lockstep sim worker, the same for ``ddc score``, ``ddc score sweep`` and ``ddc bench score``."""
DEFAULT_WORKERS = 2
"""Local scoring workers, the same for ``ddc score``, ``ddc score sweep`` and ``ddc bench score``."""
DEFAULT_OUT = pathlib.Path("runs/score")
"""Output folder of ``ddc score``; its store, ``runs/score/store``, is ``ddc score coordinator``'s default."""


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
    noise: NoiseCfg = dataclasses.field(default_factory=NoiseCfg)
    """Noisy protocol: its magnitudes, e.g. ``--noise.orientation-std 0 --noise.gyro-bias-std 0`` to see which
    sensor error a policy is sensitive to (the old ``--noise orientation_std=0`` spelling works too); covered
    by the config hash, so such results never mix with the standard protocol's."""
    out: pathlib.Path = DEFAULT_OUT
    """Output folder: results.json, results.csv, report.md, PNGs, and the per-trial result store."""
    envs: int = DEFAULT_ENVS
    """Envs per lockstep sim worker, at most (one batched message per tick for all of them); a run with
    fewer jobs spreads them evenly over the workers with fewer envs each (`scorer.cli.split_jobs`)."""
    workers: int = DEFAULT_WORKERS
    """Local scoring workers, at most (each a sim worker + controller pair, about one CPU core each; never
    more than jobs); 0 starts none and waits for workers on other machines (`ddc score worker`, see --listen)."""
    listen: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Zenoh endpoint of this run's router (default: a free loopback port); e.g. tcp/0.0.0.0:7447 so that
    workers on other machines can join with --zenoh.connect tcp/<this-host>:7447."""
    motions: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Motion-set folder (default: the 900-clip set that `ddc motions build` makes; nothing builds it
    implicitly)."""
    limit: int = 0
    """Score only the first N clips of the split (0: all) — for quick looks, never for reports."""
    rrd: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """Stream the robot of env 0 of the newest scoring pair (with its reference ghost, CoM, capture point,
    support polygon) and every trial's tier and metrics to this .rrd file (its folder is created)."""
    serve: bool = False
    """Also host a Rerun gRPC server for a live viewer while scoring (the same stream as --rrd)."""
    watch: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Score only this clip id (of any split) with one worker and one env, paced to real time, its robot
    streamed for a person to watch (to --rrd; without --rrd, to a --serve server); default: the split."""
    resume: bool = True
    """Reuse results already in the output folder's store (same policy hash, clip, seed, config hash)."""

    def __post_init__(self) -> None:
        if not self.policy:
            raise ValueError("give at least one --policy")
        if self.envs < 1 or self.workers < 0 or self.limit < 0:
            raise ValueError("--envs must be ≥ 1, --workers and --limit ≥ 0")
        if self.protocol != "noisy" and self.noise != NoiseCfg():
            raise ValueError("--noise.* magnitudes need --protocol noisy")

    @property
    def noise_overrides(self) -> tuple[str, ...]:
        """The noise magnitudes that differ from the protocol's, as ``NAME=VALUE`` (what jobs carry)."""
        return noise_overrides(self.noise) if self.protocol == "noisy" else ()


def score_cfg(**changes: object) -> ScoreCfg:
    """A variant of the default config, e.g. ``score_cfg(protocol="noisy")``."""
    return dataclasses.replace(ScoreCfg(), **changes)  # type: ignore[arg-type]
