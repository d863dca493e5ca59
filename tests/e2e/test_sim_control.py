"""The sim worker and the controller as real processes over real Zenoh on loopback."""

from __future__ import annotations

import numpy as np
import pytest

from ddc.robot import g1, plant
from ddc.schemas import codec, crc
from ddc.schemas.build import lowcmd_from_targets
from ddc.schemas.messages import ControlStatus, Episode, LowState, Operator, SimStatus
from tests.e2e.stackutil import Latest, Stack, stack, wait_until

pytestmark = pytest.mark.e2e


def _lockstep_run(ticks: int) -> list[bytes]:
    """One lockstep episode of ``ticks`` control ticks, two envs; returns every encoded SimTruthBatch and
    LowStateBatch in order."""
    with stack() as s:
        s.start("sim", "sim", "--mode", "lockstep", "--robot", "ls0", "--num-envs", "2")
        s.start("control", "control", "--mode", "lockstep", "--robot", "ls0", "--policy", "playback")
        node = s.node("ls0")
        truths, states = Latest(keep=True), Latest(keep=True)
        node.subscribe("truth_batch", truths)
        node.subscribe("lowstate_batch", states)
        assert wait_until(lambda: "sim" in _alive(node) and "control" in _alive(node)), s.output("sim")
        qpos = plant.stand_qpos()
        for env in (0, 1):
            q = qpos.copy()
            q[0] = 0.5 * env
            node.publish("episode", Episode(episode_id=f"e{env}", clip_id="hold", seed=0, support_side="left",
                                            start_frame=0, init_qpos=q, env=env))
        assert wait_until(lambda: truths.count >= ticks + 2, timeout_s=120), s.output("sim") + s.output("control")
        node.publish("operator", Operator(action="shutdown"))
        for name in ("sim", "control"):
            assert s.procs[name].wait(timeout=30) == 0, s.output(name)
        blobs = [codec.encode(m) for m in truths.all[: ticks + 2]] + [codec.encode(m) for m in states.all[: ticks + 2]]
        node.close()
        return blobs


def _alive(node) -> set[str]:  # type: ignore[no-untyped-def]
    from ddc.runtime.topics import list_alive

    return {role for role, _ in list_alive(node.session, timeout_s=0.5)}


def test_lockstep_episode_is_bit_identical_across_runs() -> None:
    first = _lockstep_run(120)
    second = _lockstep_run(120)
    assert len(first) == len(second) == 2 * 122
    truths = [codec.decode(b) for b in first[:122]]
    ticks = [int(t.tick[0]) for t in truths]
    assert ticks[-1] - ticks[0] >= 100  # ≥ 100 control ticks of one episode
    assert not np.allclose(truths[0].qpos, truths[-1].qpos)  # the robot moved: the comparison means something
    assert first == second


def _realtime_pair(s: Stack, ramp: str = "0.5") -> None:
    s.start("sim", "sim", "--mode", "realtime", "--band.enabled")
    s.start("control", "control", "--mode", "realtime", "--policy", "hold", "--autostart", "--safety.ramp-time", ramp)


def test_killing_the_sim_sends_the_controller_to_damping_and_a_new_sim_recovers_it() -> None:
    with stack() as s:
        _realtime_pair(s)
        node = s.node("g1")
        status: Latest = Latest(keep=True)
        node.subscribe("control_status", status)
        assert wait_until(lambda: status.last is not None and status.last.mode == "policy", 90), s.output("control")
        s.kill("sim")
        assert wait_until(lambda: status.last.mode == "damping", 30), s.output("control")
        st: ControlStatus = status.last
        assert st.fault == "stale_state"
        # never before 3 control periods (60 ms) without a state (how much later depends on the machine's load)
        assert st.fault_time - st.last_state_time >= 3 * g1.CONTROL_PERIOD - 1e-9
        s.start("sim2", "sim", "--mode", "realtime", "--band.enabled")
        assert wait_until(lambda: status.last.mode == "ramp", 60), s.output("control")
        assert wait_until(lambda: status.last.mode == "policy", 60), s.output("control")
        modes = [m.mode for m in status.all]
        i_damp = modes.index("damping")
        assert "ramp" in modes[i_damp:] and modes[-1] == "policy"
        assert int(status.last.fault_counts[0]) == 1


def test_sim_drops_and_counts_bad_lowcmds() -> None:
    with stack() as s:
        s.start("sim", "sim", "--mode", "realtime")
        node = s.node("g1")
        sim_status = Latest()
        node.subscribe("sim_status", sim_status)
        assert wait_until(lambda: sim_status.last is not None, 60), s.output("sim")
        z = np.zeros(g1.NUM_DOF)
        good = lowcmd_from_targets(g1.DEFAULT_POSE, z, g1.KP, g1.KD, z, mode_machine=5)
        bad_crc = good.replace_unchecked(crc=good.crc ^ 1)
        bad_machine = crc.with_crc(good.replace_unchecked(mode_machine=4))
        for cmd, n in ((bad_crc, 5), (bad_machine, 4)):
            for _ in range(n):
                node.publish("lowcmd", cmd)  # each is checked on arrival: no spacing needed to count them
        from ddc.runtime.topics import publisher

        raw = publisher(s.session, "lowcmd", robot="g1")
        import msgpack

        wire = msgpack.unpackb(codec.encode(good))
        wire["fields"]["q"]["data"] = np.full(35, np.nan, np.float32).tobytes()
        nan = msgpack.packb(wire)  # a NaN command: the codec refuses it on the wire, like garbage
        for blob in (b"\x00garbage", b"", nan):
            raw.put(blob)
        raw.undeclare()
        # the sim applies the newest valid command at its next physics step, so a good command is sent only
        # once the previous one shows as applied in the sim's status
        for k in range(1, 4):
            node.publish("lowcmd", good)
            assert wait_until(lambda k=k: sim_status.last.commands_applied == k, 30), (sim_status.last, s.output("sim"))

        def counted() -> bool:
            st: SimStatus = sim_status.last
            return st.drops.tolist() == [5, 4, 3, 0] and st.commands_applied == 3
        # every bad command counted by reason in the 1 Hz status (undecodable ones included), every good one
        # applied (then, silent, the drivers damp)
        assert wait_until(counted, 30), (sim_status.last, s.output("sim"))


def test_controller_drops_and_counts_garbage_and_bad_crc_lowstates() -> None:
    with stack() as s:
        s.start("control", "control", "--mode", "realtime")
        node = s.node("g1")
        status = Latest()
        node.subscribe("control_status", status)
        assert wait_until(lambda: status.last is not None, 60), s.output("control")
        from ddc.runtime.topics import key

        pub = s.session.declare_publisher(key("lowstate", robot="g1"))
        for blob in (b"\x00garbage", b"", b"\xff" * 100):
            pub.put(blob)
        st = LowState.zeros()
        node.publish("lowstate", st.replace_unchecked(mode_machine=5, crc=123))  # wrong CRC
        def counted() -> bool:
            d = status.last.state_drops.tolist()
            return d[0] == 3 and d[1] == 1
        assert wait_until(counted, 30), (status.last, s.output("control"))
        assert status.last.mode == "wait"  # nothing valid arrived: it still waits, commanding nothing
        pub.undeclare()
