"""Configuration of the motion set: how clips are designed and checked (`GeneratorCfg`) and what a build
makes and where (`MotionsCfg`, the ``ddc motions build`` options)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any

from ddc import verbs

GENERATOR_VERSION = 2
"""Bumped whenever the generator's output for a given seed changes; part of the cache path."""


@dataclass(frozen=True, kw_only=True)
class GeneratorCfg:
    """How one clip is designed, solved and judged valid. Part of the config hash."""

    num_frames: int = 249
    """Frames per clip (4.98 s at 50 Hz)."""
    fps: float = 50.0
    """Frame rate of the clips (Hz)."""
    ss_start: tuple[int, ...] = (38, 42)
    """Range (inclusive) of the first single-support frame."""
    ss_frames: tuple[int, ...] = (164, 170)
    """Range (inclusive) of the single-support window length in frames (≈ 3.3 s)."""
    target_pelvis_range: tuple[float, ...] = (0.45, 0.78)
    """Per-clip pelvis-height targets are drawn uniformly in the class bin ∩ this range (m). The bins'
    outer edges are 0.38 / 0.78; the deep end starts at 0.45 for every class because the deep-squat /
    high-foot corner is only feasible from about there, and a class whose feasible range is narrower
    than its row's or column's would correlate the two axes (the card checks |r| < 0.1)."""
    target_swing_range: tuple[float, ...] = (0.09, 0.56)
    """Per-clip swing-foot-height targets are drawn uniformly in the class bin ∩ this range (m): the high
    bin (0.48–0.67) is capped at 0.56 in every pelvis class, since a deep squat can hold the foot only
    up to ≈ 0.53 m on average — the same reason as above."""
    stance_width: tuple[float, ...] = (0.20, 0.27)
    """Range of the lateral distance between the two ankle-roll origins in double support (m)."""
    lift_frames: tuple[int, ...] = (16, 22)
    """Range of the frames over which the swing foot blends from the floor to its first pose (and back)."""
    lift_clearance: tuple[float, ...] = (0.03, 0.06)
    """Range of the vertical clearance the swing foot first rises by, flat, before it moves (m)."""
    com_margin_ss: float = 0.015
    """Validity: min distance (m) of the CoM's ground projection inside the support foot's polygon in
    single support."""
    com_margin_ds: float = 0.015
    """Validity: min distance (m) of the CoM projection inside the two-foot convex hull in double support."""
    min_body_clearance: float = 0.01
    """Validity: min height (m) above the floor of every link other than the two feet."""
    max_joint_vel_fraction: float = 0.6
    """Validity: max |joint velocity| (central differences) as a fraction of each motor's velocity limit
    (`g1.VELOCITY_LIMIT`: 20–37 rad/s)."""
    max_joint_acc: float = 400.0
    """Validity: max |joint acceleration| (rad/s², second differences)."""
    self_collision_margin: float = 0.0
    """Validity: meshes closer than this (m) count as colliding (0: only interpenetration)."""
    contact_tol: float = 1e-6
    """Validity: tolerance (m / rad) of "flat and fixed on the floor" for a foot in contact."""
    max_attempts: int = 400
    """Give up on a clip (and fail the build) after this many rejected designs."""

    def digest(self) -> str:
        """sha256 of the canonical JSON of this config."""
        return _digest(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> GeneratorCfg:
        """The config a manifest recorded (JSON lists back to tuples; unknown keys ignored)."""
        names = {f.name for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items() if k in names}
        return cls(**kwargs)


def _digest(obj: object) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def project_root() -> pathlib.Path:
    """The checkout the `ddc` package lives in (parent of ``ddc/``)."""
    return pathlib.Path(__file__).resolve().parents[2]


def cache_root() -> pathlib.Path:
    """``$DDC_CACHE`` if set, else ``<project root>/cache``."""
    env = os.environ.get("DDC_CACHE")
    return pathlib.Path(env) if env else project_root() / "cache"


@dataclass(frozen=True, kw_only=True)
class MotionsCfg:
    """Build the stratified single-leg motion set (``ddc motions build``)."""

    seed: int = 0
    """Generator seed; clip (class c, index i) draws from SeedSequence((seed, c, i))."""
    per_class: int = 100
    """Clips per class (even: half left, half right support); 100 gives the 900-clip set."""
    split_seed: int = 42
    """Seed of the train / validation / test split."""
    classes: Annotated[tuple[str, ...], verbs.DOC_DEFAULT] = ()
    """Build only these classes (e.g. P2F0 P2F1 for a quick pipeline check); empty: all nine."""
    out: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """Output directory; default ``<cache>/motions/v{VERSION}-seed{SEED}[-n{PER_CLASS}]`` where <cache> is
    $DDC_CACHE or <project>/cache."""
    workers: int = 2
    """Worker processes (the result does not depend on this)."""
    force: bool = False
    """Rebuild even when a complete build with the same config hash exists."""
    progress: bool = True
    """Show a tqdm progress bar."""

    def __post_init__(self) -> None:
        if self.per_class < 2 or self.per_class % 2:
            raise ValueError(f"MotionsCfg.per_class must be even and ≥ 2, got {self.per_class}")
        if self.workers < 1:
            raise ValueError(f"MotionsCfg.workers must be ≥ 1, got {self.workers}")
        from ddc.motions.classes import CLASS_NAMES

        unknown = [c for c in self.classes if c not in CLASS_NAMES]
        if unknown:
            raise ValueError(f"MotionsCfg.classes: unknown {unknown}; classes are {list(CLASS_NAMES)}")

    def out_dir(self) -> pathlib.Path:
        """Where this build lives."""
        if self.out is not None:
            return pathlib.Path(self.out)
        base = default_dir(self.seed, self.per_class)
        return base.with_name(base.name + "-" + "-".join(self.classes)) if self.classes else base

    def config_hash(self, generator: GeneratorCfg | None = None) -> str:
        """Hash of everything that determines the build's bytes."""
        gen = generator or GeneratorCfg()
        return _digest(
            {
                "version": GENERATOR_VERSION,
                "seed": self.seed,
                "per_class": self.per_class,
                "split_seed": self.split_seed,
                "classes": list(self.classes),
                "generator": dataclasses.asdict(gen),
            }
        )


def default_dir(seed: int = 0, per_class: int = 100) -> pathlib.Path:
    """Default directory of the build with this seed and size."""
    name = f"v{GENERATOR_VERSION}-seed{seed}" + ("" if per_class == 100 else f"-n{per_class}")
    return cache_root() / "motions" / name
