"""`SimBatch`, the lockstep sim core: K envs behind stamped command batches, physics checked bit for bit
against single envs, stale batches refused, threads changing nothing."""

from __future__ import annotations

import numpy as np
import pytest

from ddc.robot import g1, plant
from ddc.runtime.lockstep import Verdict
from ddc.schemas import crc
from ddc.schemas.build import lowcmd_from_targets
from ddc.schemas.messages import LowCmdBatch
from ddc.sim_worker.batch import SimBatch
from ddc.sim_worker.env import SimEnv

Z = np.zeros(g1.NUM_DOF)


def targets(seed: int) -> np.ndarray:
    return (g1.DEFAULT_POSE + np.random.default_rng(seed).normal(0, 0.15, g1.NUM_DOF)).astype(np.float32)


def answer(sims: SimBatch, tick_seed: int) -> LowCmdBatch:
    """Commands for the batch's current states, stamped with them (what a controller sends)."""
    cmds = [lowcmd_from_targets(targets(tick_seed * 10 + i), Z, g1.KP, g1.KD, Z,
                                mode_machine=g1.MODE_MACHINE_G1_29, reserve=stamp, with_crc=False)
            for i, stamp in enumerate(sims.sync.stamps())]
    return crc.with_crc(LowCmdBatch.from_messages(cmds))


def start(k: int, **kw: int) -> SimBatch:
    sims = SimBatch(num_envs=k, **kw)
    for i in range(k):
        qpos = plant.stand_qpos()
        qpos[0] = 0.1 * i  # distinct envs
        assert sims.reset(i, qpos, episode_id=f"ep{i}") == (i == k - 1)  # due once every env has its episode
    return sims


def test_k_envs_step_exactly_like_k_single_envs() -> None:
    sims = start(3)
    singles = []
    for i in range(3):
        env = SimEnv()
        qpos = plant.stand_qpos()
        qpos[0] = 0.1 * i
        env.reset(qpos, episode_id=f"ep{i}")
        singles.append(env)
    for n in range(6):
        batch = answer(sims, n)
        assert sims.step(batch) is Verdict.APPLY
        for env, cmd in zip(singles, batch.unbatch()):
            env.control_tick(cmd)
    for env, mine in zip(singles, sims.envs):
        np.testing.assert_array_equal(env.data.qpos, mine.data.qpos)
        np.testing.assert_array_equal(env.data.qvel, mine.data.qvel)
    assert not np.allclose(sims.envs[0].data.qpos[7:], plant.stand_qpos()[7:])  # it moved
    st = sims.lowstate()
    assert crc.crc_ok(st).all() and list(st.reserve[:, 0]) == [6, 6, 6] and list(st.reserve[:, 1]) == [1, 1, 1]
    tr = sims.truth()
    assert list(tr.tick) == [6, 6, 6] and tr.episode_id == ("ep0", "ep1", "ep2")


def test_physics_threads_change_nothing() -> None:
    one, two = start(4), start(4, threads=2)
    try:
        for n in range(5):
            assert one.step(answer(one, n)) is Verdict.APPLY
            assert two.step(answer(two, n)) is Verdict.APPLY
        for a, b in zip(one.envs, two.envs):
            np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    finally:
        two.close()


def test_stale_and_wrong_size_batches_are_refused_and_counted() -> None:
    sims = start(2)
    old = answer(sims, 0)
    assert sims.step(old) is Verdict.APPLY
    before = sims.envs[0].data.qpos.copy()
    assert sims.step(old) is Verdict.STALE  # the answer to the previous states
    np.testing.assert_array_equal(sims.envs[0].data.qpos, before)  # nothing moved
    one = SimBatch(num_envs=1)
    assert one.step(answer(one, 0)) is Verdict.APPLY
    assert sims.step(answer(one, 0)) is Verdict.BATCH_SIZE
    assert (sims.stale, sims.wrong_size, sims.ticks_applied) == (1, 1, 1)
    assert sims.drops() == {"batch_size": 1, "crc": 0, "mode_machine": 0, "undecodable": 0, "non_finite": 0}


def test_a_reset_mid_batch_supersedes_commands_in_flight() -> None:
    sims = start(2)
    sims.step(answer(sims, 0))
    in_flight = answer(sims, 1)
    assert not sims.reset(1, plant.stand_qpos(), episode_id="next")  # env 0 still in its old episode
    assert sims.step(in_flight) is Verdict.STALE
    assert sims.reset(0, plant.stand_qpos(), episode_id="next0")
    st = sims.lowstate()
    assert list(st.reserve[:, 0]) == [0, 0] and list(st.reserve[:, 1]) == [2, 2]
    assert sims.step(answer(sims, 2)) is Verdict.APPLY


def test_a_bad_crc_in_one_env_is_counted_there_and_the_others_go_on() -> None:
    sims = start(2)
    batch = answer(sims, 0)
    crcs = batch.crc.copy()
    crcs[1] ^= 1
    assert sims.step(batch.replace_unchecked(crc=crcs)) is Verdict.APPLY
    assert (sims.envs[0].drops.crc, sims.envs[1].drops.crc) == (0, 1)
    assert sims.envs[0].commands_applied == 1 and sims.envs[1].commands_applied == 0
    assert sims.envs[1].damping  # no command yet: the drivers hold damping


def test_target_arrays_equal_the_lowcmd_path() -> None:
    a, b = start(2), start(2)
    q = np.stack([targets(1), targets(2)]).astype(np.float64)  # float32-exact, as a LowCmd carries
    kp, kd = np.asarray(g1.KP, np.float32).astype(np.float64), np.asarray(g1.KD, np.float32).astype(np.float64)
    cmds = [lowcmd_from_targets(q[i], Z, kp, kd, Z, mode_machine=g1.MODE_MACHINE_G1_29, reserve=s)
            for i, s in enumerate(a.sync.stamps())]
    assert a.step(LowCmdBatch.from_messages(cmds)) is Verdict.APPLY
    b.step_targets(q, Z, kp, kd, Z)
    for x, y in zip(a.envs, b.envs):
        np.testing.assert_array_equal(x.data.qpos, y.data.qpos)
    assert b.sync.ticks == [1, 1]


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="at least one env"):
        SimBatch(num_envs=0)
    with pytest.raises(ValueError, match="threads"):
        SimBatch(num_envs=1, threads=0)
    with pytest.raises(ValueError, match="env 3"):
        SimBatch(num_envs=2).reset(3)


def test_each_refusal_is_counted_in_its_env_and_the_others_apply() -> None:
    sims = start(4)
    batch = answer(sims, 0)
    machine = batch.mode_machine.copy()
    machine[1] = 3  # env 1: another robot's mode_machine
    q = batch.q.copy()
    q[2, 5] = np.nan  # env 2: a NaN target
    batch = crc.with_crc(batch.replace_unchecked(mode_machine=machine, q=q))
    crcs = batch.crc.copy()
    crcs[3] ^= 4  # env 3: a bad CRC
    assert sims.step(batch.replace_unchecked(crc=crcs)) is Verdict.APPLY
    drops = [(e.drops.crc, e.drops.mode_machine, e.drops.non_finite) for e in sims.envs]
    assert drops == [(0, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 0)]
    assert [e.commands_applied for e in sims.envs] == [1, 0, 0, 0]
    ref = start(1)
    ref.envs[0].apply_lowcmd(batch.unbatch()[0])
    ref.envs[0].step(ref.cfg.decimation)
    np.testing.assert_array_equal(ref.envs[0].data.qpos, sims.envs[0].data.qpos)  # env 0 as a single env
