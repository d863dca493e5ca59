"""Re-checking built clips from their files: content hash and every validity rule (`validity`)."""

from __future__ import annotations

import hashlib

from ddc.motions.clip import Clip
from ddc.motions.config import GeneratorCfg
from ddc.motions.dataset import MotionSet
from ddc.motions.validity import ClipMeasures, measure_arrays, violations


def measure_clip(clip: Clip, cfg: GeneratorCfg | None = None) -> ClipMeasures:
    """Every validity measure of a clip as loaded from disk (self-collision of every frame included)."""
    return measure_arrays(clip.root_pos, clip.root_quat, clip.joint_pos, clip.support.astype(bool), clip.ss_window,
                          0 if clip.side == "left" else 1, clip.fps, cfg, collisions="all")


def check_set(ms: MotionSet, cfg: GeneratorCfg | None = None) -> list[str]:
    """One line per problem (empty: every clip valid)."""
    cfg = cfg if cfg is not None else GeneratorCfg.from_dict(ms.manifest.get("generator", {}))
    problems = []
    for e in ms.entries:
        path = ms.root / e.file
        if hashlib.sha256(path.read_bytes()).hexdigest() != e.sha256:
            problems.append(f"{e.clip_id}: file does not match the manifest hash")
            continue
        bad = violations(measure_clip(ms.clip(e.clip_id), cfg), cfg)
        if bad:
            problems.append(f"{e.clip_id}: {', '.join(bad)}")
    return problems
