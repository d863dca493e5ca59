"""Real CycloneDDS on loopback (multicast off, peer 127.0.0.1, a domain id from the test's pid): a
CycloneDDS 0.10 peer built from the project's IDL, a plain unitree_hg client driving ``ddc sim --dds``,
and the whole chain sim --dds -> bridge -> Zenoh -> control -> Zenoh -> bridge -> DDS -> sim."""

from __future__ import annotations

import os
import pathlib
import re
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest

from ddc.deploy.dds import wire
from ddc.deploy.dds.transport import LOWCMD_TOPIC, LOWSTATE_TOPIC, DdsCfg, DdsLink, cyclone_xml
from ddc.deploy.dds.unitree_hg import hg_types
from ddc.robot import g1
from ddc.robot.remote import encode_remote
from ddc.schemas import crc
from ddc.schemas.build import lowcmd_from_targets
from ddc.schemas.messages import ControlStatus, LowCmd, Operator, SimStatus
from ddc.sim_worker.env import SimEnv
from tests.deploy import ddsutil
from tests.e2e.stackutil import Latest, stack, wait_until

pytestmark = pytest.mark.e2e

_PEER_C = pathlib.Path(__file__).with_name("dds_echo_peer.c")
_IDL = pathlib.Path(wire.__file__).with_name("unitree_hg.idl")


def _system_cyclonedds() -> str | None:
    header = pathlib.Path("/usr/include/dds/version.h")
    if not (header.is_file() and shutil.which("idlc") and shutil.which("cc")):
        return None
    m = re.search(r'#define DDS_VERSION "([^"]+)"', header.read_text())
    return m.group(1) if m else None


@pytest.fixture(scope="module")
def c_peer(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    version = _system_cyclonedds()
    if version is None or not version.startswith("0.10."):
        pytest.skip(f"needs CycloneDDS 0.10.x C headers, idlc and a C compiler (apt-get install cyclonedds-dev "
                    f"cyclonedds-tools gcc); found {version}")
    d = tmp_path_factory.mktemp("peer")
    subprocess.run(["idlc", str(_IDL)], cwd=d, check=True, capture_output=True)  # the system's idlc
    exe = d / "dds_echo_peer"
    subprocess.run(["cc", "-O1", "-o", str(exe), str(_PEER_C), "unitree_hg.c", "-I.", "-lddsc"], cwd=d, check=True,
                   capture_output=True)
    return exe


def test_idlc_0_10_type_information_equals_ours(c_peer: pathlib.Path) -> None:
    out = subprocess.run([str(c_peer), "typeinfo"], check=True, capture_output=True, text=True).stdout
    theirs = {tuple(line.split()[:2]): line.split()[2] for line in out.splitlines()}
    for cls in (hg_types("byte").LowCmd_, hg_types("byte").LowState_):
        cls.__idl__.fill_type_data()
        info, mapping = cls.__idl__._xt_bytedata
        name = cls.__name__
        assert info.hex() == theirs[(name, "info")], name  # same type identifiers: no type lookup needed
        assert mapping.hex() == theirs[(name, "map")], name
    # the uint8 flavour (cyclonedds >= 0.11's types.uint8) differs: a 0.10 peer would have to look it up
    hg_types("uint8").LowCmd_.__idl__.fill_type_data()
    assert hg_types("uint8").LowCmd_.__idl__._xt_bytedata[0].hex() != theirs[("LowCmd_", "info")]


def test_cyclonedds_0_10_peer_exchanges_lowcmd_and_lowstate(c_peer: pathlib.Path) -> None:
    dom = ddsutil.domain_id()
    cfg = DdsCfg.loopback(dom)
    n = 40
    peer = subprocess.Popen([str(c_peer), str(dom), str(n)], env={**os.environ, "CYCLONEDDS_URI": cyclone_xml(cfg)},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert "cyclonedds 0.10" in (peer.stdout.readline() if peer.stdout else "")
        link = DdsLink(cfg)
        got: list[tuple[object, bool]] = []
        link.reader(LOWSTATE_TOPIC, lambda data, _t: got.append(wire.decode_lowstate(data)))
        writer = link.writer(LOWCMD_TOPIC)
        assert wait_until(lambda: writer.matched > 0, 30)
        rng = np.random.default_rng(0)
        sent: list[LowCmd] = []
        for i in range(n):
            v = [rng.normal(size=g1.NUM_DOF) for _ in range(5)]
            cmd = lowcmd_from_targets(*v, mode_machine=5, reserve=np.array([i, 7, 8, 9], np.uint32))
            sent.append(cmd)
            writer.write(wire.encode_lowcmd(cmd))
            time.sleep(0.005)
        assert peer.wait(30) == 0, peer.stdout.read() if peer.stdout else ""
        assert wait_until(lambda: len(got) == n, 10), len(got)
    finally:
        if peer.poll() is None:
            peer.kill()
    for k, (st, _) in enumerate(got):  # every echoed field of every command, both directions
        cmd = sent[int(st.reserve[0])]  # type: ignore[attr-defined]
        assert st.tick == k + 1 and list(st.version) == [0, 10]  # type: ignore[attr-defined]
        assert st.mode_machine == 5 and st.crc == cmd.crc  # type: ignore[attr-defined]
        for ours, theirs in (("q", "q"), ("dq", "dq"), ("tau", "tau_est"), ("kp", "ddq"), ("kd", "vol"),
                             ("mode", "motor_mode"), ("motor_reserve", "motorstate")):
            np.testing.assert_array_equal(getattr(cmd, ours), getattr(st, theirs))
        np.testing.assert_array_equal(st.reserve, cmd.reserve)  # type: ignore[attr-defined]
        np.testing.assert_array_equal(st.wireless_remote, np.arange(40))  # type: ignore[attr-defined]
        np.testing.assert_array_equal(st.motor_reserve[:, 0], np.arange(35))  # type: ignore[attr-defined]


def _plain_cmd(q: np.ndarray, *, mode_machine: int = 5, bad_crc: bool = False) -> ddsutil.LowCmd_:
    c = ddsutil.LowCmd_(mode_machine=mode_machine)
    for i in range(g1.NUM_DOF):
        c.motor_cmd[i] = ddsutil.MotorCmd_(mode=1, q=float(q[i]), kp=float(g1.KP[i]), kd=float(g1.KD[i]))
    c.crc = ddsutil.lowcmd_crc(c) ^ (1 if bad_crc else 0)
    return c


def test_plain_unitree_hg_client_drives_sim_dds() -> None:
    dom = ddsutil.domain_id()
    with stack() as s:
        s.start("sim", "sim", "--dds", *ddsutil.loopback_args(dom), "--band.enabled", "--report-every", "0")
        node = s.node("g1")
        status: Latest = Latest()
        node.subscribe("sim_status", status)
        client = ddsutil.PlainClient(dom)
        first = client.wait_states(50)
        assert len(first) >= 50, s.output("sim")
        for st in first:  # what the robot sends: a valid CRC, mode_machine 5, a 2 ms tick
            assert st.crc == ddsutil.lowstate_crc(st) and st.mode_machine == 5
        ticks = np.array([st.tick for st in first])
        assert set(np.diff(ticks).tolist()) == {2}
        assert all(m.mode == 0 for m in first[-1].motor_state[:29])  # booted passive (damping)
        # the client turns the waist yaw (no gravity load) 0.3 rad off the default pose; bad commands first
        target = np.array(g1.DEFAULT_POSE)
        target[12] += 0.3
        good = _plain_cmd(target)
        bad = [_plain_cmd(target, bad_crc=True)] * 5 + [_plain_cmd(np.zeros(29), mode_machine=4)] * 4
        for c in bad:
            client.send(c)
        deadline = time.monotonic() + 60
        last = first[-1]
        while time.monotonic() < deadline and abs(last.motor_state[12].q - target[12]) > 0.03:
            client.send(good)  # a command every 2 ms, as Unitree's examples do (the newest state only)
            last = client.latest() or last
            time.sleep(0.002)
        assert abs(last.motor_state[12].q - target[12]) < 0.03, s.output("sim")
        assert all(m.mode == 1 for m in last.motor_state[:29])

        def counted() -> bool:
            st: SimStatus | None = status.last
            return st is not None and st.drops.tolist() == [5, 4, 0, 0] and not st.damping
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not counted():  # keep commanding until a status shows it
            client.send(good)
            time.sleep(0.002)
        assert counted(), status.last
        # the client falls silent: the drivers go to damping after the command timeout
        assert wait_until(lambda: status.last.damping, 30), status.last
        node.publish("operator", Operator(action="shutdown"))
        assert s.procs["sim"].wait(30) == 0, s.output("sim")
        assert "'crc': 5, 'mode_machine': 4" in s.output("sim")


def _summary(out: str, prefix: str) -> str:
    lines = [line for line in out.splitlines() if line.startswith(prefix)]
    assert lines, out[-3000:]
    return lines[-1]


def test_chain_sim_dds_bridge_control_holds_the_robot_and_a_stall_reaches_the_fault_path() -> None:
    dom = ddsutil.domain_id()
    lo = ["--interface", "lo", "--peers", "127.0.0.1"]
    with stack() as s:
        s.start("sim", "sim", "--dds", *ddsutil.loopback_args(dom), "--band.enabled", "--report-every", "0")
        s.start("bridge", "bridge", "--domain", str(dom), *lo, "--report-every", "0")
        s.start("control", "control", "--policy", "hold", "--autostart", "--safety.ramp-time", "0.5",
                "--report-every", "0")
        node = s.node("g1")
        status: Latest = Latest(keep=True)
        truth: Latest = Latest(keep=True)
        node.subscribe("control_status", status)
        node.subscribe("truth", truth)
        assert wait_until(lambda: status.last is not None and status.last.mode == "policy", 120), (
            s.output("control") + s.output("bridge") + s.output("sim"))
        # the robot booted passive and sagged into the band until the first command: judge the last 2 s of 3
        n0 = truth.count
        assert wait_until(lambda: truth.count >= n0 + 150, 120)
        held = truth.all[n0 + 50 : n0 + 150]
        q = np.array([t.qpos[7:] for t in held])
        # standing: pelvis at stand height (passive in the band it sinks below 0.66), the legs near the
        # default pose (the 10 Hz gains let knees and ankles give a little under the weight), feet loaded
        assert min(t.base_pos[2] for t in held) > 0.7
        assert np.abs(q[:, :12] - g1.DEFAULT_POSE[:12]).max() < 0.3
        assert np.mean([t.foot_force_z.sum() for t in held]) > 100.0
        assert status.last.mode == "policy"
        stale_before = int(status.last.fault_counts[0])  # a loaded CI machine may already have stalled once
        # the DDS state stream stalls (the robot process freezes): the controller sees no state -> damping
        os.killpg(s.procs["sim"].pid, signal.SIGSTOP)
        try:
            assert wait_until(lambda: status.last.mode == "damping", 60), s.output("control")
            st: ControlStatus = status.last
            assert st.fault == "stale_state" and int(st.fault_counts[0]) == stale_before + 1
        finally:
            os.killpg(s.procs["sim"].pid, signal.SIGCONT)
        # the stream resumes: ramp, then the policy again
        assert wait_until(lambda: status.last.mode == "policy", 120), s.output("control")
        node.publish("operator", Operator(action="shutdown"))
        for name in ("sim", "bridge", "control"):
            assert s.procs[name].wait(60) == 0, s.output(name)
        bridge = _summary(s.output("bridge"), "bridge ")
    m = re.search(r"states (\d+)/(\d+) forwarded.*commands (\d+)/(\d+) forwarded", bridge)
    assert m and int(m[1]) > 500 and int(m[3]) > 500, bridge
    assert "mode_machine 5" in bridge and "latency state->command p50" in bridge


def test_bridge_drops_and_counts_bad_states_and_bad_commands() -> None:
    dom = ddsutil.domain_id()
    with stack() as s:
        s.start("bridge", "bridge", "--domain", str(dom), "--interface", "lo", "--peers", "127.0.0.1",
                "--report-every", "0", "--state-timeout", "1.0")  # long: a loaded machine must not race it
        node = s.node("g1")
        states: Latest = Latest(keep=True)
        node.subscribe("lowstate", states)
        robot = DdsLink(DdsCfg.loopback(dom))  # this test plays the robot on DDS
        out = robot.writer(LOWSTATE_TOPIC)
        cmds: list[bytes] = []
        cmd_reader = robot.reader(LOWCMD_TOPIC, lambda data, _t: cmds.append(data))
        assert wait_until(lambda: out.matched > 0 and cmd_reader.matched > 0, 60), s.output("bridge")
        base = SimEnv().lowstate(with_crc=False)
        tick = [100]

        def state(**change: object) -> bytes:
            tick[0] += 2
            return wire.encode_lowstate(base.replace_unchecked(tick=tick[0], **change), set_crc=True)

        out.write(state())  # the first valid state: mode_machine 5
        assert wait_until(lambda: states.count == 1, 30), s.output("bridge")
        bad = [wire.encode_lowstate(base.replace_unchecked(tick=1, crc=123))] * 3  # crc
        bad += [state(mode_machine=4)] * 2  # mode_machine
        bad += [state(q=np.full(35, np.nan, np.float32))]  # invalid
        for blob in bad:  # spaced, so that none is superseded by the next before the bridge looks at it
            out.write(blob)
            time.sleep(0.1)
        good = state()
        out.write(good)
        time.sleep(0.1)
        out.write(good)  # repeated tick
        assert wait_until(lambda: states.count == 2, 30)
        # a big-endian sample (another peer's encoding) is read by the binding's deserializer and forwarded
        tick[0] += 2
        from cyclonedds.idl._support import Endianness

        from ddc.deploy.dds import convert

        big = convert.to_idl_lowstate(crc.with_crc(base.replace_unchecked(tick=tick[0]))).serialize(
            endianness=Endianness.Big)
        out.write(big)
        assert wait_until(lambda: states.count == 3, 30)
        assert states.last.tick == tick[0]
        # commands from Zenoh while the state is fresh: bad CRC, wrong mode_machine, then a good one
        z = np.zeros(g1.NUM_DOF)
        cmd = lowcmd_from_targets(g1.DEFAULT_POSE, z, g1.KP, g1.KD, z, mode_machine=5)
        for c in [cmd.replace_unchecked(crc=cmd.crc ^ 1)] * 2 + [crc.with_crc(cmd.replace_unchecked(mode_machine=6))]:
            out.write(state())
            node.publish("lowcmd", c)
            time.sleep(0.02)
        out.write(state())
        node.publish("lowcmd", cmd)
        assert wait_until(lambda: len(cmds) == 1, 30), s.output("bridge")
        sent, good_crc = wire.decode_lowcmd(cmds[0])
        assert good_crc and sent.mode_machine == 5
        np.testing.assert_array_equal(sent.q, cmd.q)
        time.sleep(1.5)  # the state is now stale: a command is refused
        node.publish("lowcmd", cmd)
        time.sleep(0.5)
        # the remote's e-stop button in a state: the bridge answers with damping itself, drops commands
        out.write(state(wireless_remote=np.frombuffer(encode_remote(["B"]), np.uint8)))
        assert wait_until(lambda: len(cmds) == 2, 30), s.output("bridge")
        damp, damp_crc = wire.decode_lowcmd(cmds[1])
        assert damp_crc and damp.mode_machine == 5
        assert np.all(damp.kp == 0) and np.all(damp.kd[:29] == 1.0) and np.all(damp.tau == 0)
        out.write(state())
        node.publish("lowcmd", cmd)
        assert wait_until(lambda: len(cmds) == 3, 30)
        assert np.all(wire.decode_lowcmd(cmds[2])[0].kp == 0)  # still damping: the e-stop is latched
        time.sleep(0.3)
        node.publish("operator", Operator(action="shutdown"))
        assert s.procs["bridge"].wait(30) == 0, s.output("bridge")
        summary = _summary(s.output("bridge"), "bridge ")
        robot.close()
    assert "'malformed': 0, 'crc': 3, 'mode_machine': 2, 'invalid': 1, 'repeated_tick': 1" in summary, summary
    assert "'crc': 2, 'mode_machine': 1, 'invalid': 0, 'no_state': 0, 'stale_state': 1" in summary, summary
    assert "'stale_state': 1, 'estop': 1" in summary and "estop remote (2 damping commands)" in summary, summary


def test_ddc_op_estop_latches_damping_in_the_bridge() -> None:
    dom = ddsutil.domain_id()
    with stack() as s:
        s.start("bridge", "bridge", "--domain", str(dom), "--interface", "lo", "--peers", "127.0.0.1",
                "--report-every", "0")
        robot = DdsLink(DdsCfg.loopback(dom))
        out = robot.writer(LOWSTATE_TOPIC)
        cmds: list[bytes] = []
        cmd_reader = robot.reader(LOWCMD_TOPIC, lambda data, _t: cmds.append(data))
        # both directions discovered: a command written before its reader is matched is lost
        assert wait_until(lambda: out.matched > 0 and cmd_reader.matched > 0, 60), s.output("bridge")
        base = SimEnv().lowstate(with_crc=False)
        op = s.start("op", "op", "estop")
        assert op.wait(60) == 0, s.output("op")
        assert "sent estop" in s.output("op")
        time.sleep(0.3)
        for k in range(10):
            out.write(wire.encode_lowstate(base.replace_unchecked(tick=10 + k), set_crc=True))
            time.sleep(0.05)
        assert wait_until(lambda: len(cmds) >= 3, 30), s.output("bridge")
        assert all(np.all(wire.decode_lowcmd(c)[0].kp == 0) for c in cmds)
        s.procs["bridge"].send_signal(signal.SIGTERM)
        assert s.procs["bridge"].wait(30) == 0
        robot.close()
    assert "E-STOP by operator ddc op" in s.output("bridge")


def test_unchecked_state_mode_takes_a_simulator_without_crc_and_mode_machine() -> None:
    """Unitree's unitree_mujoco sends crc 0 and mode_machine 0: only the named mode forwards such states."""
    dom = ddsutil.domain_id()
    with stack() as s:
        s.start("strict", "bridge", "--robot", "strict", "--domain", str(dom), "--interface", "lo",
                "--peers", "127.0.0.1", "--report-every", "0")
        s.start("lax", "bridge", "--robot", "lax", "--domain", str(dom), "--interface", "lo", "--peers",
                "127.0.0.1", "--report-every", "0", "--accept-unchecked-state", "--mode-machine", "5")
        strict, lax = Latest(), Latest()
        s.node("strict").subscribe("lowstate", strict)
        s.node("lax").subscribe("lowstate", lax)
        sim = DdsLink(DdsCfg.loopback(dom))
        out = sim.writer(LOWSTATE_TOPIC)
        assert wait_until(lambda: out.matched >= 2, 60), s.output("strict") + s.output("lax")
        base = SimEnv().lowstate(with_crc=False).replace_unchecked(mode_machine=0, crc=0)
        for k in range(20):
            out.write(wire.encode_lowstate(base.replace_unchecked(tick=k + 1)))
            time.sleep(0.02)
        assert wait_until(lambda: lax.count >= 10, 30), s.output("lax")
        st = lax.last
        assert st.mode_machine == 5 and crc.crc_ok(st)  # what the controller sees: a checked state
        time.sleep(0.3)
        assert strict.count == 0  # the robot's default refuses them all
        for name in ("strict", "lax"):
            s.procs[name].send_signal(signal.SIGTERM)
            assert s.procs[name].wait(30) == 0
        sim.close()
    summary = _summary(s.output("strict"), "bridge ")
    m = re.search(r"states 0/(\d+) forwarded \((\d+) superseded.*?'crc': (\d+),", summary)
    assert m and int(m[1]) == int(m[3]) and int(m[1]) + int(m[2]) == 20, summary  # each seen one: a CRC drop
