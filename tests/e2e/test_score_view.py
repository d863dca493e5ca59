"""``ddc score --rrd`` / ``--watch`` end to end: the scoring workers' robots reach the run's recording —
env 0's body transforms, the reference ghost, and each trial's tier — read back from the ``.rrd``."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import numpy as np
import pytest

from ddc.motions.config import MotionsCfg
from ddc.motions.dataset import build, open_motion_set
from ddc.scorer.viewer import rerun_view as rv

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def motions(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("view-motions") / "set"
    return build(MotionsCfg(per_class=2, classes=("P2F0",), out=out, workers=2, progress=False))


def score(motions: pathlib.Path, out: pathlib.Path, *args: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run([sys.executable, "-m", "ddc", "score", "--motions", str(motions), "--out", str(out),
                           "--rrd", str(out / "view" / "score.rrd"), *args],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def test_the_scoring_recording_has_the_moving_robot_its_ghost_and_the_tiers(motions: pathlib.Path,
                                                                             tmp_path: pathlib.Path) -> None:
    out = tmp_path / "run"
    score(motions, out, "--policy", "playback", "--policy", "balance", "--envs", "2", "--workers", "1")
    clip = open_motion_set(motions).ids("test")[0]
    frames = open_motion_set(motions).clip(clip).num_frames
    rec = rv.read_rrd(out / "view" / "score.rrd")  # its folder was created on demand
    pelvis = rv.vec3_values(rec.temporal["world/robot/pelvis"], "Transform3D:translation")
    ghost = rv.vec3_values(rec.temporal["world/reference/pelvis"], "Transform3D:translation")
    # env 0 played the one test clip for each policy (the second policy's pair took over), every tick once
    assert len(pelvis) == len(ghost) == 2 * frames
    assert "world/robot/pelvis" in rec.static and "world/reference/pelvis" in rec.static  # both meshes
    # naive playback falls (docs/robot.md §1): its robot's pelvis drops far below the reference's
    assert pelvis[frames - 1, 2] < 0.5 * ghost[frames - 1, 2]
    np.testing.assert_allclose(ghost[:frames], ghost[frames:])  # one clip, one reference, twice
    assert abs(ghost[:, 2].max() - ghost[:, 2].min()) < 0.2  # the reference itself stays up
    assert np.ptp(pelvis[frames:], axis=0).max() > 0.01  # the second robot moves too
    for entity in ("world/com", "world/capture_point", "world/support/polygon"):
        assert entity in rec.temporal, entity
    assert rv.scalar_values(rec.temporal["score/playback/tier"]).tolist() == [0.0]  # one trial, a failure
    assert len(rv.scalar_values(rec.temporal["score/balance/tier"])) == 1


def test_watch_scores_one_clip_paced_for_a_person(motions: pathlib.Path, tmp_path: pathlib.Path) -> None:
    clip = open_motion_set(motions).ids("val")[0]  # any split: --watch takes the clip wherever it is
    frames = open_motion_set(motions).clip(clip).num_frames
    out = tmp_path / "watch"
    score(motions, out, "--watch", clip, "--policy", "hold")
    rec = rv.read_rrd(out / "view" / "score.rrd")
    assert len(rec.temporal["world/robot/pelvis"]) == frames
    keypoints = rec.temporal["world/keypoints"]  # logged one row at a time, on arrival
    wall = rv.time_values(keypoints, "log_time")
    # paced to real time: the clip's ticks arrive over (about) the clip's own duration, not in a burst
    assert wall.max() - wall.min() > 0.8 * frames * 0.02
    assert len(rv.scalar_values(rec.temporal["score/hold/tier"])) == 1
    assert np.isfinite(rv.scalar_values(rec.temporal["truth/com_z"])).all()
