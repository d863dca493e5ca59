"""The sim worker's read-outs: every LowState / SimTruth field against MuJoCo's own data, and the K-env
batches (built row by row, without K messages in between) equal to stacking the per-env messages."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ddc.robot import g1
from ddc.schemas import codec, crc
from ddc.schemas.build import lockstep_stamp, lowcmd_from_targets
from ddc.schemas.messages import LowStateBatch, SimTruthBatch
from ddc.sim_worker.env import SimEnv, lowstate_rows, truth_rows


def moving_envs(k: int) -> list[SimEnv]:
    """K envs in different states: each pushed off the stand by a different random command for a while."""
    rng = np.random.default_rng(11)
    envs = []
    for i in range(k):
        env = SimEnv()
        env.reset(episode_id=f"ep{i}")
        z = np.zeros(g1.NUM_DOF)
        cmd = lowcmd_from_targets(g1.DEFAULT_POSE + rng.normal(0, 0.2, g1.NUM_DOF), z, g1.KP, g1.KD, z,
                                  mode_machine=env.cfg.mode_machine)
        for _ in range(3 + i):
            env.control_tick(cmd)
        envs.append(env)
    return envs


def test_lowstate_fields_are_mujocos_values() -> None:
    env = moving_envs(2)[1]
    d, idx = env.data, env.index
    st = env.lowstate(reserve=np.array([1, 2, 3, 4], np.uint32))
    np.testing.assert_array_equal(st.q[: g1.NUM_DOF], d.qpos[idx.qpos_adr].astype(np.float32))
    np.testing.assert_array_equal(st.dq[: g1.NUM_DOF], d.qvel[idx.dof_adr].astype(np.float32))
    np.testing.assert_array_equal(st.tau_est[: g1.NUM_DOF], d.actuator_force[idx.actuator_id].astype(np.float32))
    assert not st.q[g1.NUM_DOF :].any() and not st.dq[g1.NUM_DOF :].any()
    quat = d.sensordata[idx.imu_quat_adr : idx.imu_quat_adr + 4]
    np.testing.assert_allclose(st.imu_quaternion, quat / np.linalg.norm(quat), atol=1e-7)
    np.testing.assert_array_equal(st.imu_gyroscope, d.sensordata[idx.imu_gyro_adr : idx.imu_gyro_adr + 3]
                                  .astype(np.float32))
    assert st.tick == round(d.time * 1000) and isinstance(st.tick, int) and st.mode_machine == env.cfg.mode_machine
    assert list(st.reserve) == [1, 2, 3, 4] and st.crc == crc.lowstate_crc(st)
    assert codec.decode(codec.encode(st)) == st  # passes every schema and value rule


def test_truth_fields_are_mujocos_values() -> None:
    env = moving_envs(3)[2]
    m, d = env.model, env.data
    tr = env.truth()
    mujoco.mj_subtreeVel(m, d)
    root = env.index.root_body
    np.testing.assert_array_equal(tr.com_pos, d.subtree_com[root])
    np.testing.assert_array_equal(tr.com_vel, d.subtree_linvel[root])
    np.testing.assert_array_equal(tr.qpos, d.qpos)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, d.qpos[3:7] / np.linalg.norm(d.qpos[3:7]))
    np.testing.assert_allclose(tr.base_ang_vel, R.reshape(3, 3) @ d.qvel[3:6], atol=1e-12)  # world frame
    assert tr.tick == env.tick == 5 and tr.sim_time == pytest.approx(d.time) and tr.episode_id == "ep2"
    assert codec.decode(codec.encode(tr)) == tr


def test_batches_equal_the_stacked_messages() -> None:
    envs = moving_envs(4)
    stamps = [lockstep_stamp(e.tick, i) for i, e in enumerate(envs)]
    rows = crc.with_crc(lowstate_rows(envs, stamps))
    stacked = crc.with_crc(LowStateBatch.from_messages([e.lowstate(reserve=s, with_crc=False)
                                                         for e, s in zip(envs, stamps)]))
    assert rows == stacked and rows.k == 4
    assert truth_rows(envs) == SimTruthBatch.from_messages([e.truth() for e in envs])
    assert truth_rows(envs).episode_id == ("ep0", "ep1", "ep2", "ep3")
    # distinct envs really are distinct rows (a bug writing one row K times would pass the equalities)
    assert len({float(q) for q in truth_rows(envs).com_pos[:, 0]}) == 4
    assert codec.decode(codec.encode(rows), LowStateBatch) == rows
