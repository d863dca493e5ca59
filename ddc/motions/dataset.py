"""Building, caching and opening the stratified single-leg motion set.

``build(cfg)`` generates every clip (``per_class`` × 9 classes; per-clip seeds from (seed, class, index),
so the result does not depend on the number of worker processes), writes ``clips/<id>.npz`` plus a
``<id>.json`` summary per clip, assigns the split, and writes ``manifest.json`` (per clip: class, side,
both axis values, split, sha256 of the file, validity measures, what it took to generate). A build is
reused when its manifest carries the same config hash; an interrupted build resumes clip by clip.

`open_motion_set` opens a build; `reference_for_clip` / `episode_data` are what the controller and the
scorer load from it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import multiprocessing
import pathlib
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from ddc.motions import classes
from ddc.motions.clip import Clip, MotionError, clip_from_pinocchio, derive_keypoints, load_clip
from ddc.motions.config import GENERATOR_VERSION, GeneratorCfg, MotionsCfg
from ddc.motions.reference import Reference
from ddc.motions.splits import assign_splits

MANIFEST = "manifest.json"
FRAME_FIELDS = ("joint_pos", "joint_vel", "root_quat", "root_pos", "support")
"""Default fields of `MotionSet.frames`."""


def clip_id_of(cls: str, index: int) -> str:
    return f"{cls}-{index:03d}"


def _generate(task: tuple[int, str, int, str, dict[str, Any]]) -> dict[str, Any]:
    """Worker: make one clip, save it, return its summary (skips clips already on disk)."""
    from ddc.motions.generator import generate_clip

    seed, cls, index, out, gen_kwargs = task
    gen = GeneratorCfg(**gen_kwargs)
    cid = clip_id_of(cls, index)
    npz = pathlib.Path(out) / "clips" / f"{cid}.npz"
    summary_path = npz.with_suffix(".json")
    if npz.is_file() and summary_path.is_file():
        return json.loads(summary_path.read_text())  # type: ignore[no-any-return]
    outcome = generate_clip(seed, cls, index, gen)
    d = outcome.design
    T = outcome.q.shape[0]
    support = np.ones((T, 2), np.uint8)
    support[d.ss_start : d.ss_end, 1 - d.support] = 0
    m = outcome.measures
    side = classes.SIDES[d.support]
    meta = {"clip_id": cid, "class": cls, "side": side, "pelvis_height": round(float(m.pelvis_height), 9),
            "swing_height": round(float(m.swing_height), 9), "generator_version": GENERATOR_VERSION,
            "seed": seed, "index": index, "generator_hash": gen.digest()[:16], "source": "ddc-generator"}
    clip = clip_from_pinocchio(outcome.q, support=support, ss_window=(d.ss_start, d.ss_end), meta=meta)
    clip.save(npz)
    summary = {
        "clip_id": cid, "class": cls, "side": side, "pelvis_height": float(m.pelvis_height),
        "swing_height": float(m.swing_height), "file": f"clips/{cid}.npz",
        "sha256": hashlib.sha256(npz.read_bytes()).hexdigest(), "attempts": outcome.attempts,
        "draws": outcome.draws, "rejections": dict(outcome.rejections), "seconds": outcome.seconds,
        "cpu_seconds": outcome.cpu_seconds,
        "measures": {k: v for k, v in dataclasses.asdict(m).items()},
    }
    summary_path.write_text(json.dumps(summary, sort_keys=True, indent=1))
    return summary


def build(cfg: MotionsCfg | None = None, gen: GeneratorCfg | None = None) -> pathlib.Path:
    """Build (or reuse) the motion set; returns its folder."""
    from tqdm import tqdm

    cfg = cfg or MotionsCfg()
    gen = gen or GeneratorCfg()
    out = cfg.out_dir()
    config_hash = cfg.config_hash(gen)
    manifest_path = out / MANIFEST
    if manifest_path.is_file() and not cfg.force:
        manifest = json.loads(manifest_path.read_text())
        if manifest.get("config_hash") == config_hash:
            return out
    (out / "clips").mkdir(parents=True, exist_ok=True)
    stamp = out / "build.json"
    if cfg.force or not stamp.is_file() or json.loads(stamp.read_text()).get("config_hash") != config_hash:
        for f in (out / "clips").glob("*"):  # another config's clips must not be resumed from
            f.unlink()
        manifest_path.unlink(missing_ok=True)
    stamp.write_text(json.dumps({"config_hash": config_hash}))
    wanted = cfg.classes or classes.CLASS_NAMES
    tasks = [(cfg.seed, cls, i, str(out), dataclasses.asdict(gen)) for cls in classes.CLASS_NAMES
             if cls in wanted for i in range(cfg.per_class)]
    t0 = time.perf_counter()
    summaries: list[dict[str, Any]] = []
    bar = tqdm(total=len(tasks), desc="motions", unit="clip", disable=not cfg.progress, dynamic_ncols=True)
    if cfg.workers > 1:
        # compile the IK kernels here once (or load them from numba's cache), so that the workers
        # all load the cached machine code instead of each compiling it
        from ddc.motions.jit_ik import warm_up

        warm_up()
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(cfg.workers) as pool:
            for s in pool.imap(_generate, tasks, chunksize=1):
                summaries.append(s)
                bar.update()
    else:
        for task in tasks:
            summaries.append(_generate(task))
            bar.update()
    bar.close()
    splits = assign_splits([s["clip_id"] for s in summaries], [s["class"] for s in summaries],
                           [s["side"] for s in summaries], seed=cfg.split_seed)
    for s in summaries:
        s["split"] = splits[s["clip_id"]]
    manifest = {
        "format": "ddc.motions", "generator_version": GENERATOR_VERSION, "config_hash": config_hash,
        "seed": cfg.seed, "per_class": cfg.per_class, "split_seed": cfg.split_seed,
        "generator": dataclasses.asdict(gen), "build_seconds": round(time.perf_counter() - t0, 2),
        "clips": summaries,
    }
    manifest_path.write_text(json.dumps(manifest, indent=1, sort_keys=True))
    return out


@dataclass(frozen=True)
class ClipEntry:
    """One clip of a built set, as the manifest lists it."""

    clip_id: str
    clip_class: str
    side: str
    split: str
    pelvis_height: float
    swing_height: float
    sha256: str
    file: str
    summary: dict[str, Any]


class MotionSet:
    """A built motion set: the manifest plus lazily loaded clips."""

    def __init__(self, root: str | pathlib.Path) -> None:
        self.root = pathlib.Path(root)
        path = self.root / MANIFEST
        if not path.is_file():
            raise MotionError(f"{self.root}: no motion set here (no {MANIFEST}); build it with "
                              f"`ddc motions build --out {self.root}` (add the options it was meant to have, "
                              "e.g. --per-class N)")
        self.manifest = json.loads(path.read_text())
        self.entries = [ClipEntry(clip_id=c["clip_id"], clip_class=c["class"], side=c["side"], split=c["split"],
                                  pelvis_height=c["pelvis_height"], swing_height=c["swing_height"],
                                  sha256=c["sha256"], file=c["file"], summary=c) for c in self.manifest["clips"]]
        self.by_id = {e.clip_id: e for e in self.entries}
        self._clips: dict[str, Clip] = {}

    def __len__(self) -> int:
        return len(self.entries)

    def __iter__(self) -> Iterator[ClipEntry]:
        return iter(self.entries)

    @classmethod
    def default(cls, *, build_missing: bool = False) -> MotionSet:
        """The default 900-clip set (`open_motion_set` with no path); a clear error when not built."""
        return open_motion_set(None, build_missing=build_missing)

    def split(self, name: str) -> list[ClipEntry]:
        """The entries of a split (``train``, ``val`` or ``test``), in manifest order."""
        if name not in ("train", "val", "test"):
            raise ValueError(f"unknown split {name!r}: expected train, val or test")
        return [e for e in self.entries if e.split == name]

    def ids(self, split: str | None = None, *, clip_class: str | None = None, side: str | None = None) -> list[str]:
        """Clip ids, optionally of one split, class and / or support side, in manifest order."""
        pool = self.entries if split is None else self.split(split)
        return [e.clip_id for e in pool
                if (clip_class is None or e.clip_class == clip_class) and (side is None or e.side == side)]

    def clips(self, split: str | None = None) -> Iterator[Clip]:
        """The clips of a split (all with None), loaded lazily."""
        for cid in self.ids(split):
            yield self.clip(cid)

    def frames(self, split: str | None = None, fields: tuple[str, ...] = FRAME_FIELDS) -> dict[str, np.ndarray]:
        """Every frame of a split stacked, e.g. for sampling reference states: one (N, …) array per field
        (clip fields, or `Derived` fields such as ``joint_vel`` or ``keypoint_pos``), plus ``clip`` (the
        index into ``ids(split)``) and ``frame`` (the frame within its clip)."""
        out: dict[str, list[np.ndarray]] = {f: [] for f in (*fields, "clip", "frame")}
        for i, clip in enumerate(self.clips(split)):
            for f in fields:
                value = getattr(clip.derived, f) if hasattr(clip.derived, f) else getattr(clip, f, None)
                if value is None:
                    raise ValueError(f"unknown clip field {f!r}")
                out[f].append(np.asarray(value))
            out["clip"].append(np.full(clip.num_frames, i, np.int64))
            out["frame"].append(np.arange(clip.num_frames, dtype=np.int64))
        return {k: np.concatenate(v) if v else np.zeros((0,)) for k, v in out.items()}

    def clip(self, clip_id: str) -> Clip:
        if clip_id not in self.by_id:
            raise MotionError(f"{self.root}: no clip {clip_id!r} in this motion set")
        if clip_id not in self._clips:
            self._clips[clip_id] = load_clip(self.root / self.by_id[clip_id].file)
        return self._clips[clip_id]

    def verify(self) -> list[str]:
        """Clip ids whose file does not match the manifest's content hash."""
        bad = []
        for e in self.entries:
            path = self.root / e.file
            if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != e.sha256:
                bad.append(e.clip_id)
        return bad


def default_build_dir() -> pathlib.Path:
    return MotionsCfg().out_dir()


@functools.cache
def _open_cached(root: str) -> MotionSet:
    return MotionSet(root)


def open_motion_set(path: str | pathlib.Path | None = None, *, build_missing: bool = False) -> MotionSet:
    """The motion set at ``path``; with None the default 900-clip set.

    Nothing builds a set implicitly (a worker that silently starts a 900-clip build is worse than an
    error): a missing set raises `MotionError` naming the command that builds it. ``build_missing``
    is the explicit opt-in for the default set only (no role passes it)."""
    if path is None:
        root = default_build_dir()
        if not (root / MANIFEST).is_file():
            if not build_missing:
                raise MotionError(f"the default motion set is not built ({root}): build it with "
                                  "`ddc motions build` (or pass --motions DIR of a built set)")
            build(MotionsCfg())
        path = root
    return _open_cached(str(pathlib.Path(path).resolve()))


def reference_for_clip(clip_id: str, motions_dir: str | None = None) -> Reference:
    """The `Reference` of a clip that a controller tracks (the one loader every role uses)."""
    return open_motion_set(motions_dir).clip(clip_id).reference()


@dataclass(frozen=True)
class ClipEpisode:
    """What an episode needs of a clip: its initial state, support side and the reference keypoints
    (the one episode type: the scorer's trials, ``ddc bench`` and the trainer use it)."""

    clip_id: str
    clip_class: str
    """Pose class, e.g. ``P1F2``."""
    support_side: Literal["left", "right"]
    init_qpos: npt.NDArray[np.float64]
    """(36,) MuJoCo qpos of the clip's first frame."""
    init_qvel: npt.NDArray[np.float64]
    """(35,) MuJoCo qvel of the clip's first frame."""
    ref_keypoint_pos: npt.NDArray[np.float64]
    """(T, 12, 3) reference keypoints, world frame."""
    ss_window: tuple[int, int]
    """[start, end) frames of the single-support window."""

    @property
    def num_frames(self) -> int:
        return int(self.ref_keypoint_pos.shape[0])


def episode_data(clip_id: str, motions_dir: str | None = None) -> ClipEpisode:
    """The `ClipEpisode` of a clip of the motion set at ``motions_dir`` (default: the built set)."""
    clip = open_motion_set(motions_dir).clip(clip_id)
    keypoints, qvel0 = derive_keypoints(clip)  # Clip.derived's values, without deriving the rest
    return ClipEpisode(clip_id=clip_id, clip_class=clip.clip_class, support_side=clip.side,
                       init_qpos=np.asarray(clip.qpos(0), np.float64), init_qvel=np.asarray(qvel0, np.float64),
                       ref_keypoint_pos=np.asarray(keypoints, np.float64),
                       ss_window=(int(clip.ss_window[0]), int(clip.ss_window[1])))
