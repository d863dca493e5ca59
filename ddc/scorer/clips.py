"""What the scorer needs of the motion set: which clips form a split, and each clip's class and side.

One thin seam over `ddc.motions` (the one loader every role uses), so the scorer's code never depends on
the clip file format.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ClipInfo:
    clip_id: str
    clip_class: str
    """``P{p}F{f}``: pelvis-height bin p, swing-foot-height bin f (0 low, 1 mid, 2 high)."""
    support_side: str
    sha256: str = ""
    """SHA-256 of the clip file's content (read from the file, not the manifest): part of the result key."""


def split_clips(split: str, motions_dir: str | None = None) -> list[ClipInfo]:
    """The clips of a split (``train``, ``val``, ``test``), in manifest order, each with its file's hash."""
    from ddc.motions import open_motion_set

    ms = open_motion_set(motions_dir or None)
    return [_info(ms, e) for e in ms.split(split)]


def _file_sha256(ms: Any, entry: Any) -> str:
    """SHA-256 of one manifest entry's clip file, read from disk (not the manifest's record of it)."""
    return hashlib.sha256((ms.root / entry.file).read_bytes()).hexdigest()


def _info(ms: Any, entry: Any) -> ClipInfo:
    return ClipInfo(clip_id=entry.clip_id, clip_class=entry.clip_class, support_side=entry.side,
                    sha256=_file_sha256(ms, entry))


def clip_file_hash(clip_id: str, motions_dir: str | None = None) -> str:
    """SHA-256 of a clip file's content in the motion set at ``motions_dir`` (default: the built set)."""
    from ddc.motions import open_motion_set

    ms = open_motion_set(motions_dir or None)
    ms.clip(clip_id)  # a clear MotionError for an unknown id
    return _file_sha256(ms, ms.by_id[clip_id])


def trial_config_hash(config_hash: str, clip_sha256: str) -> str:
    """The result key's config hash of one trial: the run's config hash (protocol, metrics, fall rule,
    motion-set identity, ...) together with the clip file's content hash, so a key names the data too."""
    text = f"{config_hash}:{clip_sha256}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def clip_info(clip_id: str, motions_dir: str | None = None) -> ClipInfo:
    """One clip of the motion set, whatever its split; a `ValueError` naming the set if it is not there."""
    from ddc.motions import open_motion_set

    ms = open_motion_set(motions_dir or None)
    entry = ms.by_id.get(clip_id)
    if entry is not None:
        return _info(ms, entry)
    raise ValueError(f"no clip {clip_id!r} in the motion set at {ms.root}")


def motion_set_id(motions_dir: str | None = None) -> str:
    """Identity of the motion set (its build's config hash, which carries the generator version): part
    of the scorer's config hash, so results on one set never mix with results on another whose clips
    share the same ids."""
    from ddc.motions import open_motion_set

    ms = open_motion_set(motions_dir or None)
    return str(ms.manifest.get("config_hash") or ms.manifest.get("generator_version", "unknown"))


def class_bins(clip_class: str) -> tuple[int, int]:
    """(pelvis bin, foot bin) of a ``P{p}F{f}`` class name."""
    if len(clip_class) != 4 or clip_class[0] != "P" or clip_class[2] != "F":
        raise ValueError(f"not a clip class name: {clip_class!r} (expected P<0-2>F<0-2>)")
    return int(clip_class[1]), int(clip_class[3])
