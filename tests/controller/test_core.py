"""The controller core: LowState in, LowCmd out, drops counted, stamps echoed."""

from __future__ import annotations

import numpy as np

from ddc.controller.core import ControllerCore
from ddc.controller.policies import HoldPolicy, PlaybackPolicy
from ddc.controller.safety import SafetyCfg
from ddc.motions.reference import Reference
from ddc.robot import g1
from ddc.schemas import crc
from ddc.schemas.build import lockstep_stamp
from ddc.sim_worker.env import SimEnv


def test_bad_states_are_dropped_and_counted_and_nothing_is_commanded() -> None:
    env = SimEnv()
    st = env.lowstate()
    core = ControllerCore(policy=HoldPolicy())
    assert not core.on_lowstate(0.0, st.replace_unchecked(crc=st.crc ^ 0xFF))
    q = np.array(st.q)
    q[3] = np.nan
    assert not core.on_lowstate(0.0, crc.with_crc(st.replace_unchecked(q=q)))
    bad_quat = crc.with_crc(st.replace_unchecked(imu_quaternion=np.array([0.5, 0, 0, 0], np.float32)))
    assert not core.on_lowstate(0.0, bad_quat)
    assert (core.drops.crc, core.drops.non_finite, core.drops.bad_quaternion) == (1, 1, 1)
    assert core.step(0.02) == [None]  # still waiting for a valid state


def test_mode_machine_is_copied_and_stamps_are_echoed() -> None:
    env = SimEnv()
    st = crc.with_crc(env.lowstate().replace_unchecked(mode_machine=7))
    core = ControllerCore(policy=HoldPolicy(), safety_cfg=SafetyCfg(ramp_time=0.0))
    assert core.on_lowstate(0.0, st)
    (cmd,) = core.step(0.0, stamps=[lockstep_stamp(41, 3)])
    assert cmd is not None
    assert cmd.mode_machine == 7
    assert crc.crc_ok(cmd)
    assert list(cmd.reserve[:2]) == [41, 3]
    assert np.all(cmd.mode[: g1.NUM_DOF] == 1) and np.all(cmd.mode[g1.NUM_DOF :] == 0)


def test_playback_tracks_the_reference_frame_by_frame() -> None:
    frames = 5
    ref = Reference.hold(frames=frames)
    jp = ref.joint_pos.copy()
    jp[:, 3] += np.linspace(0.0, 0.4, frames)  # left knee bends over the clip
    ref = Reference(joint_pos=jp, joint_vel=ref.joint_vel, root_quat=ref.root_quat, root_pos=ref.root_pos,
                    support=ref.support)
    env = SimEnv()
    core = ControllerCore(policy=PlaybackPolicy())
    core.on_lowstate(0.0, env.lowstate())
    core.start_episode(0.0, 0, ref, skip_ramp=True)
    knees = []
    for k in range(frames + 2):
        core.on_lowstate(0.02 * k, env.lowstate())
        (cmd,) = core.step(0.02 * k)
        assert cmd is not None
        knees.append(float(cmd.q[3]))
    np.testing.assert_allclose(knees[:frames], jp[:, 3], atol=1e-6)
    assert knees[-1] == knees[frames - 1]  # past the end the last frame is held


def test_repeat_between_policy_steps_does_not_run_the_policy() -> None:
    env = SimEnv()
    core = ControllerCore(policy=HoldPolicy(), safety_cfg=SafetyCfg(ramp_time=0.0))
    core.on_lowstate(0.0, env.lowstate())
    core.start(0.0)
    core.step(0.0)
    n = core.policy_steps
    for i in range(9):
        core.on_lowstate(0.002 * i, env.lowstate())
        assert core.step(0.002 * i, run_policy=False)[0] is not None
    assert core.policy_steps == n


def test_the_batched_lockstep_path_gives_the_same_bytes_and_drops() -> None:
    """`on_lowstate_batch` + `step_batch` (the lockstep loop's path) against `on_lowstate` + `step` per env,
    stacked: the same command bytes, the same drops, bad envs included."""
    from ddc.schemas import codec
    from ddc.schemas.messages import LowCmdBatch, LowStateBatch

    envs = [SimEnv() for _ in range(4)]
    for i, e in enumerate(envs):
        e.data.qpos[7 + i] += 0.1 * (i + 1)  # distinct states
    states = [crc.with_crc(e.lowstate().replace_unchecked(mode_machine=5 + i)) for i, e in enumerate(envs)]
    q = np.array(states[2].q)
    q[0] = np.inf
    states[2] = crc.with_crc(states[2].replace_unchecked(q=q))  # env 2: non-finite
    states[3] = crc.with_crc(states[3].replace_unchecked(imu_quaternion=np.array([0.9, 0, 0, 0], np.float32)))
    batch = LowStateBatch.from_messages(states)
    stamps = np.stack([lockstep_stamp(7, i) for i in range(4)])
    ref = Reference.hold(frames=20)
    one, many = (ControllerCore(policy=PlaybackPolicy(), num_envs=4, reference=ref) for _ in range(2))
    for t in range(3):
        for i, st in enumerate(states):
            one.on_lowstate(0.02 * t, st, env=i)
        many.on_lowstate_batch(0.02 * t, batch, crc.crc_ok(batch))
        assert many.step_batch(0.02 * t, stamps) is None  # envs 2 and 3 never had a valid state
        one.step(0.02 * t)
    assert vars(one.drops) == vars(many.drops) == {"undecodable": 0, "crc": 0, "non_finite": 3, "bad_quaternion": 3,
                                                     "repeated": 0}
    good = LowStateBatch.from_messages(states[:2])
    two_a, two_b = (ControllerCore(policy=PlaybackPolicy(), num_envs=2, reference=ref,
                                   safety_cfg=SafetyCfg(ramp_time=0.04)) for _ in range(2))
    for t in range(5):  # through the ramp into the policy
        for i, st in enumerate(states[:2]):
            two_a.on_lowstate(0.02 * t, st, env=i)
        cmds = two_a.step(0.02 * t, stamps=list(stamps[:2]), with_crc=False)
        want = crc.with_crc(LowCmdBatch.from_messages([c for c in cmds if c is not None]))
        two_b.on_lowstate_batch(0.02 * t, good, crc.crc_ok(good))
        got = two_b.step_batch(0.02 * t, stamps[:2])
        assert got is not None and codec.encode(got) == codec.encode(want)
    assert two_b.modes() == two_a.modes() and two_b.commands_sent == two_a.commands_sent == 10
    assert list(got.mode_machine) == [5, 6]
