"""The stratified single-leg motion set: generator, classes, splits, clip format and loaders.

- `clip`: the clip format (npz, v1), `load_clip`, `Clip` (derived quantities by forward kinematics),
  `MotionError`;
- `dataset`: `build` (cached), `MotionSet` / `open_motion_set`, `reference_for_clip`, `episode_data` (the one
  episode type, `ClipEpisode`);
- `reference`: `Reference`, what a controller tracks (`Clip.reference()`), and `resolve_reference`;
- `ams`: `load_ams` for AMS-format pickles (resampled to 50 Hz);
- `splits`: the leak-free 720 / 90 / 90 split;
- `classes`: the 3 × 3 pose classes and their bin edges;
- `generator`, `design`, `ik`, `validity`, `collision`: how clips are made and checked.

Importing does nothing: the names below are resolved from their modules on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the real names for the type checker; at run time `__getattr__` imports them lazily
    from ddc.motions.ams import load_ams
    from ddc.motions.classes import CLASS_NAMES, classify
    from ddc.motions.clip import Clip, Derived, FrameReference, MotionError, load_clip
    from ddc.motions.config import GeneratorCfg, MotionsCfg
    from ddc.motions.dataset import (
        ClipEntry,
        ClipEpisode,
        MotionSet,
        build,
        episode_data,
        open_motion_set,
        reference_for_clip,
    )
    from ddc.motions.generator import generate_clip
    from ddc.motions.reference import Reference, resolve_reference
    from ddc.motions.splits import assign_splits

_EXPORTS = {
    "Clip": "ddc.motions.clip",
    "Derived": "ddc.motions.clip",
    "FrameReference": "ddc.motions.clip",
    "MotionError": "ddc.motions.clip",
    "load_clip": "ddc.motions.clip",
    "ClipEntry": "ddc.motions.dataset",
    "ClipEpisode": "ddc.motions.dataset",
    "Reference": "ddc.motions.reference",
    "resolve_reference": "ddc.motions.reference",
    "MotionSet": "ddc.motions.dataset",
    "build": "ddc.motions.dataset",
    "open_motion_set": "ddc.motions.dataset",
    "reference_for_clip": "ddc.motions.dataset",
    "episode_data": "ddc.motions.dataset",
    "load_ams": "ddc.motions.ams",
    "assign_splits": "ddc.motions.splits",
    "CLASS_NAMES": "ddc.motions.classes",
    "classify": "ddc.motions.classes",
    "GeneratorCfg": "ddc.motions.config",
    "MotionsCfg": "ddc.motions.config",
    "generate_clip": "ddc.motions.generator",
}

__all__ = [
    "CLASS_NAMES",
    "Clip",
    "ClipEntry",
    "ClipEpisode",
    "Derived",
    "FrameReference",
    "GeneratorCfg",
    "MotionError",
    "MotionSet",
    "MotionsCfg",
    "Reference",
    "assign_splits",
    "build",
    "classify",
    "episode_data",
    "generate_clip",
    "load_ams",
    "load_clip",
    "open_motion_set",
    "reference_for_clip",
    "resolve_reference",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'ddc.motions' has no attribute {name!r}")
