"""The stratified single-leg motion set: generator, classes, splits, clip format and loaders.

- `clip`: the clip format (npz, v1), `load_clip`, derived quantities by forward kinematics;
- `dataset`: `build` (cached), `MotionSet` / `open_motion_set`, `reference_for_clip`, `episode_data`;
- `ams`: `load_ams` for AMS-format pickles (resampled to 50 Hz);
- `splits`: the leak-free 720 / 90 / 90 split;
- `generator`, `design`, `ik`, `validity`, `collision`: how clips are made and checked.

Importing does nothing; the functions below import their modules on first use.
"""

from __future__ import annotations

from typing import Any


def open_motion_set(path: Any = None, **kwargs: Any) -> Any:
    from ddc.motions.dataset import open_motion_set as _open

    return _open(path, **kwargs)


def reference_for_clip(clip_id: str, motions_dir: str | None = None) -> Any:
    from ddc.motions.dataset import reference_for_clip as _ref

    return _ref(clip_id, motions_dir)


def episode_for_clip(clip_id: str, motions_dir: str | None = None) -> Any:
    from ddc.motions.dataset import episode_data

    return episode_data(clip_id, motions_dir)


def load_clip(path: Any) -> Any:
    from ddc.motions.clip import load_clip as _load

    return _load(path)


def load_ams(path: Any, **kwargs: Any) -> Any:
    from ddc.motions.ams import load_ams as _load

    return _load(path, **kwargs)
