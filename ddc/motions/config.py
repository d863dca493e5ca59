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

GENERATOR_VERSION = 6
"""Bumped whenever the generator's output for a given seed changes; part of the cache path."""


CLASS_LIMITS: tuple[tuple[str, str], ...] = (
    ("P0", "pelvis ≥ ≈ 0.40 m: the double-support crouch hits the waist / ankle-pitch limits (joint limits)"),
    ("P0F2", "swing targets ≤ 0.515 m, pelvis targets ≥ 0.44 m: the raised leg's reach in a deep squat "
             "(hip-pitch limit, joint-rate bounds, self-collision of thigh and torso); deeper or higher is < 1 % of "
             "designs"),
    ("P1F2", "swing targets ≤ 0.60 m: kept below the bin top so that |r| < 0.1 with P0F2 capped"),
    ("P2F0", "swing targets ≤ 0.20 m (the achieved means reach ≈ 0.28 m): balances the row / column means "
             "for |r| < 0.1"),
    ("P2F2", "pelvis targets ≤ 0.72 m, swing targets ≤ 0.60 m: balances the row / column means for "
             "|r| < 0.1"),
)
"""Why a class does not span its whole bin (`GeneratorCfg.class_targets`; printed on the card; ``P0``
applies to the whole row). The limits bound the per-clip *targets*; a clip's achieved means can lie a
little beyond them (the card's coverage table gives what the clips reach)."""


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
    target_pelvis_range: tuple[float, ...] = (0.39, 0.78)
    """Per-clip pelvis-height targets are drawn uniformly in the class bin ∩ this range ∩ the class's
    `class_targets` entry (m). The achieved means come out ≈ 0.01–0.02 m above deep targets (balance and
    the knee / ankle-pitch barriers resist the last centimetre), so 0.39 reaches ≈ 0.40–0.41 m; lower,
    the double-support crouch (`design.MIN_STANCE_PELVIS`, 0.40 m) runs the waist and ankle pitch into
    their limits (rule: joint limits)."""
    target_swing_range: tuple[float, ...] = (0.09, 0.66)
    """Per-clip swing-foot-height targets are drawn uniformly in the class bin ∩ this range ∩ the class's
    `class_targets` entry (m)."""
    class_targets: tuple[tuple[str | float, ...], ...] = (
        ("P0F2", 0.44, 0.51, 0.48, 0.515),
        ("P1F2", 0.51, 0.65, 0.48, 0.60),
        ("P2F0", 0.65, 0.78, 0.09, 0.20),
        ("P2F2", 0.65, 0.72, 0.48, 0.60),
    )
    """Per-class target boxes (class, pelvis lo, hi, swing lo, hi), m, where a class does not span its
    whole bin. P0F2 (deep squat, high foot): with the pelvis at 0.49–0.50 m a per-clip mean swing
    height of 0.52 m already takes ~500 designs and 36 IK attempts per clip (measured: 60 CPU-s), the
    rejections being the leg's reach (the raised thigh meets the torso's hip-pitch range: joint
    limits), the joint-rate bounds and self-collision; deeper or higher is out of reach of the
    generator's leg-key families. The other entries keep the two axes uncorrelated (|r| < 0.1,
    docs/metrics.md §10): with P0F2 capped, the deep row's foot and the high-foot column's pelvis means would
    correlate the axes; P1F2 / P2F2 stop below the 0.67 edge, P2F2 below 0.78 and P2F0 below 0.28 so
    that the row and column means balance again. The card reports each class's covered range and
    quartiles against its bin."""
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
        def tup(v: Any) -> Any:
            return tuple(tup(x) for x in v) if isinstance(v, list | tuple) else v

        kwargs: dict[str, Any] = {k: tup(v) for k, v in values.items() if k in names}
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
        """Hash of everything that determines the build's bytes (with the generator's module-level
        constants: `solver_constants`)."""
        gen = generator or GeneratorCfg()
        return _digest(
            {
                "version": GENERATOR_VERSION,
                "constants": solver_constants(),
                "seed": self.seed,
                "per_class": self.per_class,
                "split_seed": self.split_seed,
                "classes": list(self.classes),
                "generator": dataclasses.asdict(gen),
            }
        )


def solver_constants() -> dict[str, Any]:
    """The module-level numeric constants of the generator's modules (pre-check, knot and solve
    settings, task weights, leg-key ranges, ...) and the IK settings, by qualified name: whatever
    changes a clip without being a `GeneratorCfg` field still changes the config hash. (`jit_ik` takes
    its numbers from `batch_ik` and `ik.IKSettings`; its own constants are array layout.)"""
    import numpy as np

    from ddc.motions import batch_ik, design, generator, ik

    out: dict[str, Any] = {}
    for mod in (generator, design, batch_ik, ik):
        for name, value in sorted(vars(mod).items()):
            if not name.lstrip("_").isupper() or isinstance(value, type) or callable(value):
                continue
            if isinstance(value, np.ndarray):
                value = value.tolist()
            elif isinstance(value, tuple) and any(isinstance(v, np.ndarray) for v in value):
                value = [np.asarray(v).tolist() for v in value]
            if isinstance(value, int | float | str | bool | list | tuple | dict):
                out[f"{mod.__name__}.{name}"] = value
            elif dataclasses.is_dataclass(value):
                out[f"{mod.__name__}.{name}"] = dataclasses.asdict(value)  # type: ignore[arg-type]
    out["ik.IKSettings"] = dataclasses.asdict(ik.IKSettings())
    return out


def default_dir(seed: int = 0, per_class: int = 100) -> pathlib.Path:
    """Default directory of the build with this seed and size."""
    name = f"v{GENERATOR_VERSION}-seed{seed}" + ("" if per_class == 100 else f"-n{per_class}")
    return cache_root() / "motions" / name
