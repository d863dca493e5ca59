"""``ddc demo`` end to end: three processes over Zenoh, an .rrd that reads back with the robot in it."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import numpy as np
import pytest

from ddc.scorer.viewer import rerun_view as rv

pytestmark = pytest.mark.e2e


def test_demo_writes_a_recording_with_the_expected_entities(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "ddc", "demo", "--duration", "6", "--policy", "hold", "--release-band", "0",
         "--out", str(out)],
        capture_output=True, text=True, timeout=240,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = (out / "summary.txt").read_text()
    assert "real-time factor" in summary and "hold → policy" in summary
    rec = rv.read_rrd(out / "demo.rrd")
    entities = rec.entities()
    for expected in ("world/robot/pelvis", "world/robot/left_ankle_roll_link", "world/com", "world/capture_point",
                     "world/support/polygon", "joints/left_knee/q", "joints/left_knee/q_target", "dyncom/r_x",
                     "dyncom/rdot_y", "truth/com_z", "control/mode_id"):
        assert expected in entities, sorted(entities)
    com_z = rv.scalar_values(rec.temporal["truth/com_z"])
    assert len(com_z) > 50  # over a second of truth at 50 Hz (the viewer starts last, after loading meshes)
    assert np.all((com_z > 0.4) & (com_z < 1.0))  # a standing robot in the band: CoM at hip height
    assert "world/robot/pelvis" in rec.static  # the mesh is logged once, statically


@pytest.fixture(scope="module")
def one_clip_set(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    from ddc.motions.config import MotionsCfg
    from ddc.motions.dataset import build

    out = tmp_path_factory.mktemp("demo-motions") / "set"
    return build(MotionsCfg(per_class=2, classes=("P2F0",), out=out, workers=2, progress=False))


def test_demo_plays_a_clip_and_exits_nonzero_when_the_robot_falls(one_clip_set: pathlib.Path,
                                                                   tmp_path: pathlib.Path) -> None:
    from ddc.motions.dataset import open_motion_set

    clip = open_motion_set(one_clip_set).ids("test")[0]
    out = tmp_path / "clip"
    proc = subprocess.run(
        [sys.executable, "-m", "ddc", "demo", "--clip", clip, "--motions", str(one_clip_set), "--policy", "playback",
         "--out", str(out)],
        capture_output=True, text=True, timeout=240,
    )
    summary = (out / "summary.txt").read_text()
    # naive playback cannot hold the robot once the band lets go (docs/robot.md §1): a fall, exit 1
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "hold → policy" in summary and "band off" in summary, summary  # the band let go at the start
    assert "verdict      FELL" in summary, summary
    assert f"trial        {clip}" in summary and "tier FAILURE; fall yes" in summary, summary
    # the viewer drew the clip's reference as a ghost and saw the fall as it happened
    rec = rv.read_rrd(out / "demo.rrd")
    assert len(rec.temporal["world/reference/pelvis"]) > 50 and "world/reference/pelvis" in rec.static
    assert rv.scalar_values(rec.temporal["verdict/fallen"]).max() == 1.0
    assert any("FALL at frame" in row[0] for row in rec.temporal["verdict/log"].column("TextLog:text").to_pylist())
    assert "torques/left_knee/tau" in rec.temporal


def test_demo_refuses_an_unknown_clip(one_clip_set: pathlib.Path, tmp_path: pathlib.Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "ddc", "demo", "--clip", "P9F9-999", "--motions", str(one_clip_set),
                           "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "P9F9-999" in proc.stderr, proc.stderr
    assert not (tmp_path / "x").exists()  # refused before any process started
