"""The motion set: a small real build, every validity rule on its clips, determinism, splits, loaders."""

from __future__ import annotations

import json
import pathlib
import pickle
from collections import Counter

import numpy as np
import pytest

from ddc.motions.ams import load_ams, resample
from ddc.motions.clip import Clip, MotionError, load_clip
from ddc.motions.config import MotionsCfg
from ddc.motions.dataset import build, open_motion_set
from ddc.motions.splits import assign_splits
from ddc.motions.validate import check_set, measure_clip

EASY = ("P2F0", "P1F1")


@pytest.fixture(scope="module")
def small_set(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("motions") / "set"
    return build(MotionsCfg(per_class=4, classes=EASY, out=out, workers=2, progress=False))


def test_build_is_balanced_and_every_clip_valid(small_set: pathlib.Path) -> None:
    ms = open_motion_set(small_set)
    assert len(ms) == 8
    assert Counter((e.clip_class, e.side) for e in ms) == {(c, s): 2 for c in EASY for s in ("left", "right")}
    assert check_set(ms) == []  # hashes and every validity rule, measured again from the files
    for e in ms:
        clip = ms.clip(e.clip_id)
        assert clip.num_frames == 249 and clip.fps == 50.0
        start, end = clip.ss_window
        assert 150 <= end - start <= 175  # ≈ 3.3 s of single support
        stance = 0 if clip.side == "left" else 1
        assert np.all(clip.support[start:end, stance] == 1) and np.all(clip.support[start:end, 1 - stance] == 0)
        assert np.all(clip.support[:start] == 1) and np.all(clip.support[end:] == 1)
        from ddc.motions.classes import classify

        assert classify(e.pelvis_height, e.swing_height) == e.clip_class
        m = measure_clip(clip)
        assert m.min_com_margin_ss > 0.0 and m.max_contact_slip < 1e-6 and m.self_collision_frames == 0


def test_manifest_splits_are_disjoint_and_balanced(small_set: pathlib.Path) -> None:
    ms = open_motion_set(small_set)
    by_split = {s: ms.split(s) for s in ("train", "val", "test")}
    ids = [e.clip_id for es in by_split.values() for e in es]
    assert len(ids) == len(set(ids)) == len(ms)
    for s in ("val", "test"):
        assert Counter((e.clip_class, e.side) for e in by_split[s]) == {(c, d): 1 for c in EASY
                                                                       for d in ("left", "right")}
    assert ms.verify() == []


def test_same_seed_same_bytes(small_set: pathlib.Path, tmp_path: pathlib.Path) -> None:
    again = build(MotionsCfg(per_class=4, classes=("P2F0",), out=tmp_path / "again", workers=1, progress=False))
    for f in sorted((again / "clips").glob("*.npz")):
        assert f.read_bytes() == (small_set / "clips" / f.name).read_bytes(), f.name


def test_build_is_reused_when_config_matches(small_set: pathlib.Path) -> None:
    before = (small_set / "manifest.json").stat().st_mtime_ns
    build(MotionsCfg(per_class=4, classes=EASY, out=small_set, workers=2, progress=False))
    assert (small_set / "manifest.json").stat().st_mtime_ns == before


def test_split_rule_on_the_full_size() -> None:
    classes = [f"P{i // 300}F{(i // 100) % 3}" for i in range(900)]
    sides = ["left" if i % 2 == 0 else "right" for i in range(900)]
    ids = [f"c{i:03d}" for i in range(900)]
    splits = assign_splits(ids, classes, sides, seed=42)
    assert Counter(splits.values()) == {"train": 720, "val": 90, "test": 90}
    per = Counter((classes[i], sides[i], splits[ids[i]]) for i in range(900))
    for c in set(classes):
        for s in ("left", "right"):
            assert (per[(c, s, "train")], per[(c, s, "val")], per[(c, s, "test")]) == (40, 5, 5)
    assert assign_splits(ids, classes, sides, seed=42) == splits
    assert assign_splits(ids, classes, sides, seed=7) != splits
    shuffled = list(range(900))[::-1]
    assert assign_splits([ids[i] for i in shuffled], [classes[i] for i in shuffled],
                         [sides[i] for i in shuffled], seed=42) == splits  # order-independent


def test_tiny_builds_have_every_held_out_split_per_class() -> None:
    """``--per-class 2`` (one clip per class and side): one validation and one test clip per class."""
    from ddc.motions.classes import CLASS_NAMES

    ids = [f"{c}-{i:03d}" for c in CLASS_NAMES for i in range(2)]
    classes = [c for c in CLASS_NAMES for _ in range(2)]
    sides = ["left", "right"] * len(CLASS_NAMES)
    splits = assign_splits(ids, classes, sides, seed=42)
    for c in CLASS_NAMES:
        assert sorted(splits[f"{c}-{i:03d}"] for i in range(2)) == ["test", "val"]
    assert {(sides[i], splits[ids[i]]) for i in range(len(ids))} >= {("left", "val"), ("left", "test")}
    assert assign_splits(ids[::-1], classes[::-1], sides[::-1], seed=42) == splits


def test_a_missing_default_set_is_an_error_not_a_build(tmp_path: pathlib.Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from ddc.motions import MotionSet

    monkeypatch.setenv("DDC_CACHE", str(tmp_path / "cache"))
    with pytest.raises(MotionError, match=r"`ddc motions build`"):
        open_motion_set(None)
    with pytest.raises(MotionError, match=r"`ddc motions build`"):
        MotionSet.default()
    with pytest.raises(MotionError, match=r"ddc motions build --out"):
        open_motion_set(tmp_path / "elsewhere")
    assert not (tmp_path / "cache").exists()  # nothing was started


def test_reference_and_episode_data(small_set: pathlib.Path) -> None:
    from ddc.motions import episode_data, reference_for_clip

    ms = open_motion_set(small_set)
    cid = ms.split("test")[0].clip_id
    ref = reference_for_clip(cid, str(small_set))
    clip = ms.clip(cid)
    np.testing.assert_array_equal(ref.joint_pos, clip.joint_pos)
    np.testing.assert_allclose(ref.joint_vel[10], (clip.joint_pos[11] - clip.joint_pos[9]) * 25.0)
    ep = episode_data(cid, str(small_set))
    assert ep.ref_keypoint_pos.shape == (249, 12, 3)
    np.testing.assert_allclose(ep.init_qpos[3:7], clip.root_quat[0])
    assert ep.ref_keypoint_pos[0, 0, 2] == pytest.approx(clip.root_pos[0, 2])  # keypoint 0 is the pelvis


def test_ams_round_trip_resamples_and_converts_quaternions(small_set: pathlib.Path, tmp_path: pathlib.Path) -> None:
    ms = open_motion_set(small_set)
    clip = ms.clip(ms.entries[0].clip_id)
    fps_in = 30.0
    t_in = np.arange(int(clip.num_frames * fps_in / 50.0)) / fps_in
    src = np.clip(np.round(t_in * 50.0).astype(int), 0, clip.num_frames - 1)
    ams = {
        "root_trans_offset": clip.root_pos[src],
        "root_rot": clip.root_quat[src][:, [1, 2, 3, 0]],  # AMS stores x y z w
        "dof": clip.joint_pos[src],
        "fps": fps_in,
        "stance_leg": clip.side,
    }
    path = tmp_path / "clips.pkl"
    path.write_bytes(pickle.dumps({"mine": ams}))
    (loaded,) = load_ams(path)
    assert loaded.fps == 50.0
    assert abs(loaded.num_frames - (len(t_in) - 1) / fps_in * 50.0) <= 1.0
    np.testing.assert_allclose(loaded.root_quat[0], clip.root_quat[0], atol=1e-9)  # w x y z again
    np.testing.assert_allclose(loaded.root_pos[0], clip.root_pos[0], atol=1e-9)
    assert loaded.side == clip.side
    s, e = loaded.ss_window
    # support read back from foot heights (2 cm threshold): the first / last cm of the lift count as contact
    assert (e - s) / 50.0 == pytest.approx((clip.ss_window[1] - clip.ss_window[0]) / 50.0, abs=0.2)
    single = np.asarray(ams.copy()["dof"])  # a one-clip pickle works too
    path2 = tmp_path / "one.pkl"
    path2.write_bytes(pickle.dumps({**ams, "dof": single}))
    assert len(load_ams(path2)) == 1


def test_resample_is_exact_on_linear_motion() -> None:
    x = np.linspace(0.0, 1.0, 31)[:, None] * [1.0, 2.0]  # 1 s at 30 Hz
    y = resample(x, 30.0, 50.0)
    assert y.shape == (51, 2)
    np.testing.assert_allclose(y[:, 0], np.linspace(0.0, 1.0, 51), atol=1e-12)


def test_clear_errors(small_set: pathlib.Path, tmp_path: pathlib.Path) -> None:
    with pytest.raises(MotionError, match="no such clip file"):
        load_clip(tmp_path / "missing.npz")
    ms = open_motion_set(small_set)
    good = ms.clip(ms.entries[0].clip_id)
    base = {"root_pos": good.root_pos, "root_quat": good.root_quat, "joint_pos": good.joint_pos,
            "support": good.support, "ss_window": good.ss_window}
    with pytest.raises(MotionError, match=r"joint_pos .* expected"):
        Clip(**{**base, "joint_pos": good.joint_pos[:, :23]})
    bad = good.root_pos.copy()
    bad[5, 1] = np.nan
    with pytest.raises(MotionError, match="root_pos contains NaN"):
        Clip(**{**base, "root_pos": bad})
    with pytest.raises(MotionError, match="fps"):
        Clip(**base, fps=30.0)
    pkl = tmp_path / "bad.pkl"
    pkl.write_bytes(pickle.dumps({"root_trans_offset": good.root_pos, "root_rot": good.root_quat,
                                  "dof": good.joint_pos[:, :23], "fps": 50.0}))
    with pytest.raises(MotionError, match="dof has shape"):
        load_ams(pkl)
    pkl.write_bytes(pickle.dumps({"root_trans_offset": good.root_pos, "root_rot": good.root_quat,
                                  "dof": good.joint_pos, "fps": 0.0}))
    with pytest.raises(MotionError, match="fps must be positive"):
        load_ams(pkl)
    with pytest.raises(MotionError, match=r"no manifest\.json"):
        open_motion_set(tmp_path)
    meta = json.loads((small_set / "manifest.json").read_text())
    assert meta["config_hash"]


def test_frame_reference_ids_and_frames(small_set: pathlib.Path) -> None:
    from ddc.motions import MotionSet

    ms = open_motion_set(small_set)
    test_ids = ms.ids("test")
    assert test_ids == [e.clip_id for e in ms.split("test")]
    assert set(ms.ids("train")) | set(ms.ids("val")) | set(test_ids) == set(ms.ids())
    assert all(ms.by_id[c].side == "left" for c in ms.ids(side="left"))
    clip = ms.clip(test_ids[0])
    start, _ = clip.ss_window
    r = clip.reference(start + 10)
    np.testing.assert_array_equal(r.joint_pos, clip.joint_pos[start + 10])
    np.testing.assert_allclose(r.joint_vel, (clip.joint_pos[start + 11] - clip.joint_pos[start + 9]) * 25.0)
    np.testing.assert_array_equal(r.root_quat, clip.root_quat[start + 10])
    stance = 0 if clip.side == "left" else 1
    assert r.support[stance] == 1.0 and r.support[1 - stance] == 0.0  # single support
    np.testing.assert_array_equal(clip.reference(10_000).joint_pos, clip.joint_pos[-1])  # clamped past the end
    d = clip.derived
    assert d.keypoint_quat.shape == (249, 12, 4) and d.body_quat.shape == (249, 14, 4)
    np.testing.assert_allclose(np.linalg.norm(d.keypoint_quat, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(d.keypoint_quat[:, 0], clip.root_quat, atol=1e-12)  # keypoint 0 = pelvis
    frames = ms.frames("val", fields=("joint_pos", "keypoint_pos"))
    n = sum(ms.clip(c).num_frames for c in ms.ids("val"))
    assert frames["joint_pos"].shape == (n, 29) and frames["keypoint_pos"].shape == (n, 12, 3)
    k = 300
    np.testing.assert_array_equal(frames["joint_pos"][k],
                                  ms.clip(ms.ids("val")[frames["clip"][k]]).joint_pos[frames["frame"][k]])
    assert MotionSet.default is not None


def test_ams_stance_as_index_and_missing_file(small_set: pathlib.Path, tmp_path: pathlib.Path) -> None:
    ms = open_motion_set(small_set)
    clip = ms.clip(ms.entries[1].clip_id)
    ams = {"root_trans_offset": clip.root_pos, "root_rot": clip.root_quat[:, [1, 2, 3, 0]], "dof": clip.joint_pos,
           "fps": 50.0, "stance_leg": 0 if clip.side == "left" else 1}
    path = tmp_path / "one.pkl"
    path.write_bytes(pickle.dumps(ams))
    (loaded,) = load_ams(path)
    assert loaded.side == clip.side and loaded.num_frames == clip.num_frames
    np.testing.assert_allclose(loaded.root_quat, clip.root_quat, atol=1e-12)
    with pytest.raises(MotionError, match="no such AMS file"):
        load_ams(tmp_path / "nope.pkl")
    bad = dict(ams, root_rot=np.where(np.arange(len(clip.root_pos))[:, None] == 7, np.nan, ams["root_rot"]))
    path.write_bytes(pickle.dumps(bad))
    with pytest.raises(MotionError, match="root_rot contains NaN"):
        load_ams(path)


def test_clip_file_with_a_bad_field_names_it(small_set: pathlib.Path, tmp_path: pathlib.Path) -> None:
    ms = open_motion_set(small_set)
    src = ms.root / ms.entries[0].file
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    from ddc.motions.clip import write_npz

    broken = tmp_path / "broken.npz"
    write_npz(broken, {k: v for k, v in arrays.items() if k != "joint_pos"})
    with pytest.raises(MotionError, match="missing field 'joint_pos'"):
        load_clip(broken)
    write_npz(broken, {**arrays, "fps": np.array(30.0)})
    with pytest.raises(MotionError, match="fps is 30"):
        load_clip(broken)
    write_npz(broken, {**arrays, "joint_pos": arrays["joint_pos"][:, :27]})
    with pytest.raises(MotionError, match=r"joint_pos has shape \(249, 27\)"):
        load_clip(broken)


def test_card_reports_coverage_against_each_bin(small_set: pathlib.Path) -> None:
    from ddc.motions.card import card_text, coverage_lines

    ms = open_motion_set(small_set)
    lines = coverage_lines(ms)
    rows = [ln for ln in lines if ln.strip().startswith(("P", "swing")) and "–" in ln]
    assert len(rows) == 2 * len(EASY)  # a pelvis and a swing row per class
    first = next(ln for ln in rows if ln.strip().startswith("P1F1"))
    assert "0.51 – 0.65" in first  # the class's pelvis bin ...
    mine = sorted(e.pelvis_height for e in ms if e.clip_class == "P1F1")
    assert f"{mine[0]:.3f} – {mine[-1]:.3f}" in first  # ... and the covered range of its clips
    assert "coverage per class" in card_text(ms)


def test_target_boxes_lie_in_their_bins_and_reach_the_deep_end() -> None:
    from ddc.motions.classes import CLASS_NAMES, bin_range
    from ddc.motions.config import GeneratorCfg
    from ddc.motions.design import target_box

    cfg = GeneratorCfg()
    for cls in CLASS_NAMES:
        (p_lo, p_hi), (f_lo, f_hi) = target_box(cls, cfg)
        (bp_lo, bp_hi), (bf_lo, bf_hi) = bin_range(cls)
        assert bp_lo <= p_lo < p_hi <= bp_hi and bf_lo <= f_lo < f_hi <= bf_hi
    assert target_box("P0F0", cfg)[0][0] < 0.40  # the deep bin is no longer cut at 0.45
    assert target_box("P1F2", cfg)[1][1] > 0.58  # nor the high-foot bin at 0.56
    with pytest.raises(ValueError, match="empty target box"):
        target_box("P0F0", GeneratorCfg(class_targets=(("P0F0", 0.6, 0.7, 0.1, 0.2),)))
    assert GeneratorCfg.from_dict(json.loads(json.dumps(dataclasses_asdict(cfg)))) == cfg


def dataclasses_asdict(obj: object) -> dict[str, object]:
    import dataclasses

    return dataclasses.asdict(obj)  # type: ignore[call-overload]
