"""``ddc sim --plant.mjcf PATH``: a G1 MJCF authored elsewhere, joints in another order, hosted behind the
same LowCmd / LowState / SimTruth; the name mapping checked at load. The MJCFs are generated here from the
project's own plant (nothing downloaded): one with the legs' subtrees swapped (so every leg joint sits at
another qpos address) and its actuators renamed, and broken variants."""

from __future__ import annotations

import pathlib
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from ddc.robot import g1, plant
from ddc.schemas.build import lowcmd_from_targets
from ddc.sim_worker.config import SimCfg
from ddc.sim_worker.env import EnvCfg, SimEnv


def _native_xml() -> ET.Element:
    spec = plant.build_spec(plant.PlantCfg(visual_meshes=False))
    spec.compile()
    return ET.fromstring(spec.to_xml())


def _write(root: ET.Element, path: pathlib.Path) -> str:
    path.write_text(ET.tostring(root, encoding="unicode"))
    return str(path)


def _reordered(tmp_path: pathlib.Path) -> str:
    root = _native_xml()
    pelvis = root.find(".//body[@name='pelvis']")
    assert pelvis is not None
    left = pelvis.find("body[@name='left_hip_pitch_link']")
    assert left is not None
    pelvis.remove(left)
    pelvis.append(left)  # the left leg's 6 joints now come after the right leg and the waist/arms
    for act in root.iter("general"):
        act.set("name", "foreign_" + act.get("name", ""))  # its own actuator names: replaced at load
    return _write(root, tmp_path / "g1_reordered.xml")


def _run(env: SimEnv, ticks: int) -> np.ndarray:
    z = np.zeros(g1.NUM_DOF)
    target = np.array(g1.DEFAULT_POSE)
    target[3] += 0.4  # bend the left knee: the left leg must move, whatever its qpos address
    cmd = lowcmd_from_targets(target, z, g1.KP, g1.KD, z, mode_machine=5)
    out = []
    for _ in range(ticks):
        env.apply_lowcmd(cmd)
        env.step(env.cfg.decimation)
        out.append(env.truth().qpos)
    return np.array(out)


def test_a_reordered_mjcf_plays_like_the_native_plant(tmp_path: pathlib.Path) -> None:
    path = _reordered(tmp_path)
    native = SimEnv(EnvCfg(plant=plant.PlantCfg(visual_meshes=False)))
    hosted = SimEnv(EnvCfg(plant=plant.PlantCfg(visual_meshes=False, mjcf=path)))
    left_knee = g1.JOINT_NAMES.index("left_knee_joint")
    assert hosted.index.qpos_adr[left_knee] != native.index.qpos_adr[left_knee]  # really another order
    assert not np.array_equal(hosted.index.qpos_perm, np.arange(36))
    a, b = _run(native, 25), _run(hosted, 25)
    assert abs(a[-1, 7 + left_knee] - a[0, 7 + left_knee]) > 0.1  # the knee moved
    np.testing.assert_allclose(b, a, atol=1e-6)  # same physics, canonical qpos in motor order
    la, lb = native.lowstate(), hosted.lowstate()
    np.testing.assert_allclose(lb.q, la.q, atol=1e-6)
    np.testing.assert_allclose(lb.imu_quaternion, la.imu_quaternion, atol=1e-6)


def test_a_mjcf_without_the_unitree_names_is_refused_in_one_line(tmp_path: pathlib.Path) -> None:
    root = _native_xml()
    knee = root.find(".//joint[@name='left_knee_joint']")
    assert knee is not None
    knee.set("name", "L_knee")
    for act in list(root.iter("actuator")):
        for a in list(act):
            act.remove(a)  # (its actuator pointed at the old name)
    for sens in list(root.iter("sensor")):
        for x in list(sens):
            sens.remove(x)
    bad = _write(root, tmp_path / "renamed.xml")
    with pytest.raises(plant.PlantError, match="no joint named left_knee_joint") as err:
        plant.build_model(plant.PlantCfg(mjcf=bad))
    assert "\n" not in str(err.value)
    with pytest.raises(plant.PlantError, match="no such file"):
        plant.build_model(plant.PlantCfg(mjcf=str(tmp_path / "missing.xml")))
    (tmp_path / "junk.xml").write_text("<mujoco><worldbody><body name='x'>")
    with pytest.raises(plant.PlantError, match="not a loadable MJCF"):
        plant.build_model(plant.PlantCfg(mjcf=str(tmp_path / "junk.xml")))


def test_the_sim_cli_takes_the_mjcf(tmp_path: pathlib.Path) -> None:
    from ddc.sim_worker.cli import parse

    cfg = parse(["--plant.mjcf", str(tmp_path / "g1.xml")]).cfg
    assert isinstance(cfg, SimCfg) and cfg.plant.mjcf == str(tmp_path / "g1.xml")


def test_the_sim_refuses_a_bad_mjcf_with_a_usage_error(tmp_path: pathlib.Path) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "ddc", "sim", "--plant.mjcf", str(tmp_path / "none.xml")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "no such file" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
