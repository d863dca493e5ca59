"""The viewer's overlays: the reference ghost posed by forward kinematics of the reference, joint torques
against their limits, the verdict as it happens — logged into an .rrd and read back."""

from __future__ import annotations

import pathlib
import uuid

import mujoco
import numpy as np
import pytest

from ddc.motions.reference import Reference
from ddc.robot import g1
from ddc.scorer.viewer import rerun_view as rv
from ddc.scorer.viewer.overlays import reference_qpos
from ddc.sim_worker.env import BandCfg, EnvCfg, SimEnv, lowcmd_from_targets

TICKS = 20


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[rv.RobotLogger, rv.RrdContents, Reference, list]:
    env = SimEnv(EnvCfg(band=BandCfg(enabled=True)))
    cmd = lowcmd_from_targets(g1.DEFAULT_POSE, np.zeros(g1.NUM_DOF), g1.KP, g1.KD, np.zeros(g1.NUM_DOF),
                              mode_machine=g1.MODE_MACHINE_G1_29)
    # a reference that squats: the pelvis 1 cm lower each frame, the knees bending
    ref = Reference.hold(frames=TICKS)
    ref = Reference(joint_pos=ref.joint_pos + np.linspace(0, 0.4, TICKS)[:, None] * (np.arange(29) == 3),
                    joint_vel=ref.joint_vel, root_quat=ref.root_quat,
                    root_pos=ref.root_pos - np.linspace(0, 0.01 * (TICKS - 1), TICKS)[:, None] * [0, 0, 1],
                    support=ref.support, clip_id="squat")
    path = tmp_path_factory.mktemp("overlay") / "v.rrd"
    rec, _ = rv.open_recording(rrd=path, recording_id=str(uuid.uuid4()))
    logger = rv.RobotLogger(rec, rv.LoggerCfg(joints=("left_knee_joint",)))
    states = []
    for frame in range(TICKS):
        assert env.control_tick(cmd)
        logger.log_truth(env.truth())
        st = env.lowstate()
        states.append(st)
        logger.log_lowstate(st, tick=frame)
        logger.log_reference(ref, frame)
    logger.close()
    rec.disconnect()
    return logger, rv.read_rrd(path), ref, states


def test_the_ghost_is_the_reference_pose_by_forward_kinematics(recording: tuple) -> None:
    logger, rrd, ref, _ = recording
    assert "world/reference/pelvis" in rrd.static  # its translucent mesh, once
    pelvis = rv.vec3_values(rrd.temporal["world/reference/pelvis"], "Transform3D:translation")
    np.testing.assert_allclose(pelvis, ref.root_pos, atol=1e-6)  # the floating base is the root
    knee = rv.vec3_values(rrd.temporal["world/reference/left_ankle_pitch_link"], "Transform3D:translation")
    data = mujoco.MjData(logger.model)
    data.qpos[:] = reference_qpos(ref, TICKS - 1)
    mujoco.mj_kinematics(logger.model, data)
    body = mujoco.mj_name2id(logger.model, mujoco.mjtObj.mjOBJ_BODY, "left_ankle_pitch_link")
    np.testing.assert_allclose(knee[-1], data.xpos[body], atol=1e-6)
    assert np.linalg.norm(knee[-1] - knee[0]) > 0.05  # the knee bend moves the shank: not a static ghost
    frames = rv.scalar_values(rrd.temporal["reference/frame"])
    assert frames.tolist() == list(range(TICKS))


def test_torques_are_logged_against_their_limits(recording: tuple) -> None:
    _, rrd, _, states = recording
    tau = rv.scalar_values(rrd.temporal["torques/left_knee/tau"])
    limit = rv.scalar_values(rrd.temporal["torques/left_knee/limit"])
    knee = g1.JOINT_INDEX["left_knee_joint"]
    np.testing.assert_allclose(tau, [float(s.tau_est[knee]) for s in states], rtol=1e-6)
    assert np.all(limit == g1.EFFORT_LIMIT[knee]) and np.any(np.abs(tau) > 1.0)  # the knee carries the robot
    worst = rv.scalar_values(rrd.temporal["torques/max_fraction"])
    want = [float(np.max(np.abs(np.asarray(s.tau_est[:29], np.float64)) / g1.EFFORT_LIMIT)) for s in states]
    np.testing.assert_allclose(worst, want, rtol=1e-6)
    assert np.all((worst > 0) & (worst < 1))


def test_the_verdict_shows_the_fall_when_it_happens_then_the_tier(tmp_path: pathlib.Path) -> None:
    from ddc.scorer.live_trial import LiveTrial
    from ddc.scorer.viewer.overlays import VerdictLog
    from tests.scorer.test_live_trial import OFFSET, T, episode, fields, truths
    from tests.support import synthetic

    f = fields()
    f["base_pos"][25:, 2] = 0.2  # falls at frame 25
    rec, _ = rv.open_recording(rrd=tmp_path / "verdict.rrd", recording_id=str(uuid.uuid4()))
    logger = rv.RobotLogger(rec, rv.LoggerCfg(meshes=False, joints=()))
    verdict = VerdictLog(logger, LiveTrial(episode(f), mass=synthetic.MASS))
    for tick, truth in truths(f, range(OFFSET - 5, OFFSET + T + 5)).items():
        verdict.log(truth, tick, tick * 0.02)
        if tick == OFFSET:
            verdict.on_frame(0)  # the controller's status follows the state of its tick
    logger.close()
    rec.disconnect()
    rrd = rv.read_rrd(tmp_path / "verdict.rrd")
    fallen = rv.scalar_values(rrd.temporal["verdict/fallen"])
    # rows from frame 1 on (the pairing is known after frame 0): fallen from frame 25 on, as it happens
    assert fallen[:24].sum() == 0 and fallen[24:].min() == 1.0
    assert rv.scalar_values(rrd.temporal["verdict/tier"]).tolist() == [0.0]  # then: failure
    log = rrd.temporal["verdict/log"].column("TextLog:text").to_pylist()
    assert "FALL at frame 25" in log[0][0] and "FAILURE" in log[1][0]
