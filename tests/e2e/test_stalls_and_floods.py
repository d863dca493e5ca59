"""Hardening of the realtime loop with real processes over real Zenoh on loopback: a flood of bad-CRC
LowStates never starves the controller of the good ones, and a short stall of the sim leaves a
free-standing robot standing. Assertions are on the processes' counters and the sim's ground truth,
never on wall time (the machine's load decides how late things happen)."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from ddc.runtime.topics import publisher
from ddc.schemas import codec
from ddc.schemas.messages import ControlStatus, LowState, Operator, SimTruth
from tests.e2e.stackutil import Latest, Stack, stack, wait_until

pytestmark = pytest.mark.e2e


def _standing_pair(s: Stack, *extra: str, policy: str = "hold") -> tuple[Latest, Latest, Latest]:
    """A realtime sim (band on) and a controller in its policy; status, truth and (one) state subscribers."""
    s.start("sim", "sim", "--mode", "realtime", "--band.enabled", "--report-every", "0")
    s.start("control", "control", "--mode", "realtime", "--policy", policy, "--autostart",
            "--safety.ramp-time", "0.5", "--report-every", "0", *extra)
    node = s.node("g1")
    status, truth, state = Latest(keep=True), Latest(keep=True), Latest()
    node.subscribe("control_status", status)
    node.subscribe("truth", truth)
    sub = node.subscribe("lowstate", state)
    assert wait_until(lambda: status.last is not None and status.last.mode == "policy", 120), s.output("control")
    assert wait_until(lambda: state.last is not None, 30)
    sub.undeclare()  # one state is all the tests need; decoding a flood here would only slow the test down
    return status, truth, state


def test_a_10khz_bad_crc_lowstate_flood_causes_no_stale_fault() -> None:
    with stack() as s:
        status, _, state = _standing_pair(s)
        good: LowState = state.last
        bad = codec.encode(good.replace_unchecked(crc=good.crc ^ 0xDEAD))  # a real state, one CRC bit pattern off
        pub = publisher(s.session, "lowstate", robot="g1")  # the topic's QoS: real-time priority, express
        before: ControlStatus = status.last
        sent = 0
        t0 = time.perf_counter()
        # paced at 10 per ms (10 kHz, the flood of the report) until 30 000 are out; a loaded machine
        # sends them more slowly, so the flood is counted, not timed
        while sent < 30_000 and time.perf_counter() - t0 < 20.0:
            target = min(30_000, int((time.perf_counter() - t0) * 10_000))
            while sent < target:
                pub.put(bad)
                sent += 1
            time.sleep(0.0005)
        flood_s = time.perf_counter() - t0
        pub.undeclare()
        drops0 = int(before.state_drops[1])
        assert wait_until(lambda: status.last.time > before.time + flood_s + 0.5, 60)
        st: ControlStatus = status.last
        crc_drops = int(st.state_drops[1]) - drops0
        refused = crc_drops + st.repeated - before.repeated
        received = st.states_received - before.states_received
        # the flood reached the controller: each bad state is refused (a CRC failure, then replays of it,
        # refused at the cost of a hash) or superseded unexamined
        assert sent >= 10_000 and received >= 10_000 and crc_drops >= 1 and refused >= 1000, (
            sent, flood_s, received, crc_drops, refused, st)
        # ... and never hid the good states: no stale fault, no damping, the policy ran throughout
        assert int(st.fault_counts[0]) == 0, (st, s.output("control"))
        assert st.mode == "policy" and "damping" not in [m.mode for m in status.all], st
        assert st.policy_steps > before.policy_steps + 50


def test_a_short_sigstop_of_the_free_standing_sim_leaves_the_robot_standing() -> None:
    with stack() as s:
        status, truth, _ = _standing_pair(s, policy="balance")  # a PD hold of the stand pose alone would fall
        node = s.node("g1")
        node.publish("operator", Operator(action="band_off", source="test"))
        assert wait_until(lambda: len(truth.all) > 150, 60)  # 3 s of truth at 50 Hz
        n0 = len(truth.all)
        assert wait_until(lambda: len(truth.all) > n0 + 100, 60)  # 2 s free-standing before the stall
        standing: SimTruth = truth.last
        assert standing.base_pos[2] > 0.65, standing.base_pos  # it stands on its own, band off
        before: ControlStatus = status.last
        n_stop = len(truth.all)
        pid = s.procs["sim"].pid
        os.killpg(pid, signal.SIGSTOP)
        threading.Event().wait(0.1)  # the stall: 0.1 s
        os.killpg(pid, signal.SIGCONT)
        assert wait_until(lambda: len(truth.all) > n_stop + 150, 60)  # 3 s of sim time after the stall
        heights = np.array([t.base_pos[2] for t in truth.all[n_stop:]])
        after: ControlStatus = status.last
        assert after.stalls > before.stalls, (before, after)  # the controller did see the stall ...
        assert int(after.fault_counts[0]) == 0 and after.mode == "policy", (after, s.output("control"))
        assert heights.min() > 0.65, heights.min()  # ... and the robot kept standing through it
