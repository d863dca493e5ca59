"""The leak-free train / validation / test split (paper appendix "Dataset Details").

Per class: 80 % train, 20 % held out, each balanced between left and right support; the held-out 20 %
is halved into validation and test, again balanced by side. With 100 clips per class (50 left, 50
right) that is 80 train (40 + 40), 10 validation (5 + 5) and 10 test (5 + 5): 720 / 90 / 90 over the
nine classes. Smaller builds scale the same rule, per class and side of n clips: 2·max(1, round(0.1 n))
are held out when n ≥ 3 (half validation, half test); n = 2 gives one validation and one test clip (no
training clip: a tiny set is for checking the pipeline); n = 1 (``--per-class 2``) holds the clip out
too, and the class's two sides split between validation and test (a seeded coin per class decides
which side is which). So every class of every build has at least one validation and one test clip. The
draw is a permutation from ``default_rng(seed)`` (seed 42) per (class, side), so the split is
reproducible and independent of clip order in the manifest.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

SPLITS = ("train", "val", "test")


def _held_out(n: int) -> int:
    if n < 2:
        return n
    return 2 * max(1, round(0.1 * n))


def assign_splits(clip_ids: Sequence[str], classes: Sequence[str], sides: Sequence[str], *,
                  seed: int = 42) -> dict[str, str]:
    """Clip id → ``train`` / ``val`` / ``test``, balanced per class and support side."""
    if not len(clip_ids) == len(classes) == len(sides):
        raise ValueError("clip_ids, classes and sides must have the same length")
    if len(set(clip_ids)) != len(clip_ids):
        raise ValueError("clip ids must be unique")
    groups: dict[tuple[str, str], list[str]] = {}
    for cid, cls, side in zip(clip_ids, classes, sides):
        groups.setdefault((cls, side), []).append(cid)
    out: dict[str, str] = {}
    for (cls, side), ids in sorted(groups.items()):
        ids = sorted(ids)
        # one stream per group, derived from the seed and the group's name: adding a class changes nothing else
        rng = np.random.default_rng([seed, zlib.crc32(f"{cls}/{side}".encode())])
        order = [ids[i] for i in rng.permutation(len(ids))]
        k = _held_out(len(ids))
        held = order[:k]
        if len(ids) == 1:  # one clip per side: the class's sides split between validation and test
            coin = int(np.random.default_rng([seed, zlib.crc32(cls.encode())]).integers(2))
            out[held[0]] = "val" if (side == "left") == (coin == 0) else "test"
            continue
        for i, cid in enumerate(held):
            out[cid] = "val" if i % 2 == 0 else "test"
        for cid in order[k:]:
            out[cid] = "train"
    return out
