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
    assert "real-time factor" in summary and "modes wait → ramp → hold → policy" in summary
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
