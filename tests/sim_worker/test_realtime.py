"""The realtime sim worker's pieces: the newest-valid-command slot, operator handling, the status clock."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddc.robot import g1
from ddc.schemas import crc
from ddc.schemas.build import lowcmd_from_targets
from ddc.schemas.messages import Operator
from ddc.sim_worker.env import SimEnv
from ddc.sim_worker.realtime import LatestCommand, Pacer, on_control, sim_status


@dataclass
class Counts:
    commands_received: int = 0
    episodes: int = 0
    late_steps: int = 0


def test_every_command_is_checked_on_arrival_and_only_the_newest_valid_one_is_taken() -> None:
    env, counts = SimEnv(), Counts()
    slot = LatestCommand(env, counts)
    z = np.zeros(g1.NUM_DOF)
    good = [lowcmd_from_targets(g1.DEFAULT_POSE + 0.01 * i, z, g1.KP, g1.KD, z, mode_machine=5) for i in range(2)]
    slot(good[0])
    slot(good[1])
    slot(good[1].replace_unchecked(crc=good[1].crc ^ 1))  # arrives last, but is refused
    assert counts.commands_received == 3 and env.drops.crc == 1
    assert slot.superseded == 1  # good[0], replaced before a physics step took it
    assert slot.take() is good[1] and slot.take() is None
    nan_q = np.array(good[0].q)
    nan_q[3] = np.nan
    slot(crc.with_crc(good[0].replace_unchecked(q=nan_q)))  # in-process, past the codec: non_finite
    assert env.drops.non_finite == 1 and slot.take() is None
    env.drops.undecodable = 7  # the node's count of refused payloads on the command key
    st = sim_status(env, wall=1.0, rtf=1.0, superseded=slot.superseded)
    assert st.drops.tolist() == [1, 0, 7, 1] and st.superseded == 1


def test_operator_messages_and_the_status() -> None:
    env, counts = SimEnv(), Counts()
    assert on_control(env, Operator(action="band_on", source="t"), counts) and env.band_on
    assert not on_control(env, Operator(action="shutdown", source="t"), counts)
    st = sim_status(env, wall=2.0, rtf=0.5)
    assert st.band and st.damping and st.real_time_factor == 0.5 and st.drops.tolist() == [0, 0, 0, 0]


def test_the_status_is_due_each_wall_second_with_the_real_time_factor_since_the_last() -> None:
    pace = Pacer(dt=0.001, report_every=5.0)
    assert pace.status_due(0.5, 0.5) is None
    assert pace.status_due(1.0, 0.8) == 0.8  # 0.8 s simulated in 1 s of wall time
    assert pace.status_due(1.5, 1.0) is None
    assert pace.status_due(2.0, 1.8) == 1.0
    assert not pace.report_due(4.9) and pace.report_due(5.0) and not pace.report_due(5.1)


def test_a_sim_far_behind_resumes_in_real_time_instead_of_sprinting() -> None:
    counts = Counts()
    pace = Pacer(dt=0.001, report_every=0.0, t0=0.0)
    import unittest.mock as mock

    with mock.patch("ddc.sim_worker.realtime.time") as clock:
        clock.perf_counter.return_value = 0.010  # 10 ms behind at step 0: caught up (jitter)
        pace.pace(0, counts)
        assert pace.resyncs == 0 and counts.late_steps == 1
        clock.perf_counter.return_value = 0.200  # stopped for ~0.2 s: the backlog is dropped
        pace.pace(1, counts)
        assert pace.resyncs == 1 and abs(pace.lost - 0.199) < 1e-9
        clock.perf_counter.return_value = 0.2005  # the next step is due 1 ms after the resync, not at once
        pace.pace(2, counts)
        clock.sleep.assert_called_once()
        assert abs(clock.sleep.call_args[0][0] - 0.0005) < 1e-9
