"""``ddc bridge``: the robot's DDS topics to the project's Zenoh keys and back.

    DDS rt/lowstate  --(decode, CRC, mode_machine, values, freshness)-->  Zenoh ddc/<robot>/lowstate
    Zenoh ddc/<robot>/lowcmd  --(CRC, mode_machine echo, values)-->  DDS rt/lowcmd (CRC computed)

Inbound states: a sample is forwarded only if it decodes, its CRC is right, it carries the
``mode_machine`` of the robot (the first valid state fixes it, or ``--mode-machine``), its values pass
the wire rules (finite, unit quaternion) and its ``tick`` is new (a robot that repeats an old state is
stale). Anything else is dropped and counted by reason; a stalled or bad stream therefore reaches the
controller as *no state*, which sends it down its own stale-state fault path — the bridge never
invents or repeats a state.

Outbound commands: forwarded only while the robot's state is fresh (``state_timeout``), with the
``mode_machine`` the robot reports (a command carrying another one is dropped: the robot would ignore
it), a correct CRC from the controller (corruption on the way is dropped) and finite values; the CRC
written to DDS is computed here on the packed image. A silent controller means no command on DDS: the
robot's drivers then hold, and later damp, on their own.

Counters, rates and the state→command latency (from a state's arrival on DDS to the write of the
command that answers it, matched by the tick the controller echoes in ``reserve[0]``) are logged every
``report_every`` seconds and in the final summary.

E-stop: an operator ``estop`` (``ddc op estop``) or the remote's e-stop button (``B``, see
`ddc.robot.remote`) latches damping *in the bridge*: from then on every controller command is dropped
(reason ``estop``) and the bridge itself answers each robot state with a damping command (kp 0, kd
``estop_kd``, no torque) until it is restarted — it does not depend on the controller being alive.

``--accept-unchecked-state`` is the explicit, named mode for simulators that publish states without a
CRC and with ``mode_machine`` 0 (Unitree's unitree_mujoco): their states are forwarded with the CRC
recomputed and ``mode_machine`` set to ``--mode-machine``. Never for the robot.
"""

from __future__ import annotations

import collections
import logging
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ddc.deploy.dds import convert, wire
from ddc.deploy.dds.transport import LOWCMD_TOPIC, LOWSTATE_TOPIC, DdsCfg, DdsLink
from ddc.robot.remote import RemoteMapper, decode_remote
from ddc.runtime.role import stop_event
from ddc.runtime.topics import Node
from ddc.schemas import crc
from ddc.schemas.build import lowcmd_from_targets
from ddc.schemas.codec import validate
from ddc.schemas.messages import NUM_DOF, LowCmd, Operator

__all__ = ["CMD_DROPS", "STATE_DROPS", "BridgeCfg", "BridgeStats", "run"]

log = logging.getLogger("ddc.bridge")

STATE_DROPS = ("malformed", "crc", "mode_machine", "invalid", "repeated_tick")
"""Reasons a DDS state is not forwarded."""
CMD_DROPS = ("crc", "mode_machine", "invalid", "no_state", "stale_state", "estop")
"""Reasons a Zenoh command is not forwarded."""


@dataclass(frozen=True, kw_only=True)
class BridgeCfg:
    """The DDS bridge between one robot and the Zenoh network."""

    robot: str = "g1"
    """Robot name in the Zenoh keys (``ddc/<robot>/lowstate|lowcmd``)."""
    domain: int = 0
    """DDS domain id (0 on the real G1; 1 for Unitree's simulator and ``ddc sim --dds``)."""
    interface: str = ""
    """Network interface on the robot's network (the one with the 192.168.123.x address), or ``lo``."""
    peers: tuple[str, ...] = ()
    """Unicast DDS discovery peers; given, multicast is off (e.g. 192.168.123.161 or 127.0.0.1)."""
    uint8_as: Literal["byte", "uint8"] = "byte"
    """8-bit member flavour of the unitree_hg types: byte for CycloneDDS 0.10.x peers (the robot)."""
    mode_machine: int = 0
    """Expected ``mode_machine`` (5 for the 29-DoF G1); 0: take it from the first valid state."""
    state_timeout: float = 0.05
    """Seconds after the last forwarded state beyond which commands are not forwarded (stale robot)."""
    accept_unchecked_state: bool = False
    """Forward states with a bad CRC / mode_machine 0 (simulators such as unitree_mujoco that send
    neither); CRC recomputed, mode_machine set to --mode-machine. Never on the robot."""
    estop_kd: float = 1.0
    """kd of the damping the bridge sends once e-stopped."""
    remote_estop: bool = True
    """Latch the e-stop when the wireless remote's e-stop button goes down."""
    duration: float = 0.0
    """Stop after this many seconds (0: until SIGINT/SIGTERM or an operator shutdown)."""
    report_every: float = 5.0
    """Seconds between status lines; 0 for none."""

    def __post_init__(self) -> None:
        if not 0 <= self.mode_machine <= 255:
            raise ValueError("--mode-machine must be in [0, 255]")
        if self.accept_unchecked_state and self.mode_machine == 0:
            raise ValueError("--accept-unchecked-state needs --mode-machine (the robot type to report)")
        if self.state_timeout <= 0 or self.duration < 0:
            raise ValueError("--state-timeout > 0 and --duration ≥ 0 are required")

    def dds(self) -> DdsCfg:
        """The DDS side."""
        return DdsCfg(domain_id=self.domain, interface=self.interface, peers=tuple(self.peers),
                      multicast=not self.peers, uint8_as=self.uint8_as)


@dataclass
class BridgeStats:
    """Counters of one bridge run."""

    wall_time: float = 0.0
    states_in: int = 0
    states_out: int = 0
    commands_in: int = 0
    commands_out: int = 0
    state_drops: dict[str, int] = field(default_factory=lambda: dict.fromkeys(STATE_DROPS, 0))
    command_drops: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CMD_DROPS, 0))
    latency: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=100_000))
    """State→command latencies (s), the latest 100 000."""
    mode_machine: int = 0
    estopped: str = ""
    """Who latched the e-stop ("" while not)."""
    damping_sent: int = 0
    superseded: int = 0
    """DDS states not looked at because a newer one had arrived by the time the bridge got to them."""

    def latency_ms(self) -> tuple[float, float, float]:
        """p50, p99, max of the state→command latency in ms (NaN before any command)."""
        if not self.latency:
            return (float("nan"),) * 3
        a = np.asarray(self.latency) * 1e3
        return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())

    def summary(self) -> str:
        p50, p99, mx = self.latency_ms()
        return (f"bridge {self.wall_time:.1f} s: states {self.states_out}/{self.states_in} forwarded "
                f"({self.superseded} superseded by newer ones), dropped {self.state_drops}; "
                f"commands {self.commands_out}/{self.commands_in} forwarded, dropped {self.command_drops}; "
                f"mode_machine {self.mode_machine}; "
                f"estop {self.estopped or 'no'} ({self.damping_sent} damping commands); latency state->command "
                f"p50 {p50:.3f} ms p99 {p99:.3f} ms max {mx:.3f} ms ({len(self.latency)} samples)")


def run(cfg: BridgeCfg, session: Any, *, stop: threading.Event | None = None) -> BridgeStats:
    """Bridge until ``stop``, ``cfg.duration`` or an operator shutdown; returns the counters."""
    stop = stop_event(stop)
    # CycloneDDS calls the state handler from its receive thread, which must take the GIL: with Python's
    # default 5 ms switch interval a busy thread can hold it for longer than two robot periods, and the
    # samples then queue in the socket buffer. 0.5 ms keeps the hand-over well inside one period.
    sys.setswitchinterval(min(sys.getswitchinterval(), 0.0005))
    stats = BridgeStats(mode_machine=cfg.mode_machine)
    lock = threading.Lock()
    node = Node(session, robot=cfg.robot)
    link = DdsLink(cfg.dds())
    writer = link.writer(LOWCMD_TOPIC)
    last_tick: list[int | None] = [None]
    last_state_t = [-np.inf]
    arrivals: collections.OrderedDict[int, float] = collections.OrderedDict()
    mapper = RemoteMapper()
    zeros = np.zeros(NUM_DOF)

    def estop(who: str) -> None:
        if not stats.estopped:
            stats.estopped = who
            log.warning("E-STOP by %s: damping latched, controller commands dropped until restart", who)

    def drop_state(reason: str) -> None:
        with lock:
            stats.state_drops[reason] += 1

    def on_state(data: bytes, t: float) -> bool:
        """Check and forward one DDS state; True if forwarded (the reader then supersedes older ones)."""
        stats.states_in += 1
        try:
            st, crc_good = convert.decode_lowstate_any(data, link.types)
        except ValueError:
            drop_state("malformed")
            return False
        if cfg.accept_unchecked_state:
            st = crc.with_crc(st.replace_unchecked(mode_machine=cfg.mode_machine))
        elif not crc_good:
            drop_state("crc")
            return False
        if stats.mode_machine == 0 and st.mode_machine != 0:
            stats.mode_machine = st.mode_machine
            log.info("robot reports mode_machine %d", st.mode_machine)
        if st.mode_machine != stats.mode_machine:
            drop_state("mode_machine")
            return False
        try:
            validate(st)
        except ValueError:
            drop_state("invalid")
            return False
        if st.tick == last_tick[0]:
            drop_state("repeated_tick")
            return False
        last_tick[0] = st.tick
        if cfg.remote_estop:
            try:
                if mapper(decode_remote(st.wireless_remote)) == "estop":
                    estop("remote")
            except ValueError:
                pass  # a garbled remote sample is no button press
        if stats.estopped:
            damp = lowcmd_from_targets(zeros, zeros, zeros, np.full(NUM_DOF, cfg.estop_kd), zeros,
                                       mode_machine=stats.mode_machine, with_crc=False)
            writer.write(wire.encode_lowcmd(damp, set_crc=True))
            stats.damping_sent += 1
        with lock:
            arrivals[st.tick] = t
            while len(arrivals) > 64:
                arrivals.popitem(last=False)
            last_state_t[0] = t
        node.publish("lowstate", st)
        stats.states_out += 1
        return True

    def drop_cmd(reason: str) -> None:
        with lock:
            stats.command_drops[reason] += 1

    def on_cmd(cmd: LowCmd) -> None:
        stats.commands_in += 1
        if stats.estopped:
            drop_cmd("estop")
            return
        if stats.mode_machine == 0:
            drop_cmd("no_state")
            return
        if time.perf_counter() - last_state_t[0] > cfg.state_timeout:
            drop_cmd("stale_state")
            return
        if cmd.mode_machine != stats.mode_machine:
            drop_cmd("mode_machine")
            return
        if not crc.crc_ok(cmd):
            drop_cmd("crc")
            return
        if not all(np.isfinite(a[:NUM_DOF]).all() for a in (cmd.q, cmd.dq, cmd.tau, cmd.kp, cmd.kd)):
            drop_cmd("invalid")
            return
        writer.write(wire.encode_lowcmd(cmd, set_crc=True))
        t_out = time.perf_counter()
        stats.commands_out += 1
        with lock:
            t_in = arrivals.pop(int(cmd.reserve[0]), None)
        if t_in is not None:
            stats.latency.append(t_out - t_in)

    def on_operator(msg: Operator) -> None:
        if msg.action == "shutdown":
            stop.set()
        elif msg.action == "estop":
            estop(f"operator {msg.source or '?'}")

    node.subscribe("lowcmd", on_cmd)
    node.subscribe("operator", on_operator)
    state_reader = link.reader(LOWSTATE_TOPIC, on_state, latest_only=True)
    node.declare_alive("bridge", cfg.robot)
    log.info("bridging DDS domain %d (%s) rt/lowstate|rt/lowcmd <-> Zenoh ddc/%s/lowstate|lowcmd", cfg.domain,
             cfg.interface or "any interface", cfg.robot)
    t0 = time.perf_counter()
    next_report = cfg.report_every
    mark = (0.0, 0, 0)
    try:
        while not stop.wait(0.05):
            wall = time.perf_counter() - t0
            if cfg.report_every and wall >= next_report:
                next_report += cfg.report_every
                dt = max(wall - mark[0], 1e-9)
                p50, p99, _ = stats.latency_ms()
                log.info("states %.0f Hz, commands %.0f Hz; drops state %s (superseded %d) command %s; "
                         "latency p50 %.2f p99 %.2f ms", (stats.states_out - mark[1]) / dt,
                         (stats.commands_out - mark[2]) / dt, stats.state_drops, state_reader.superseded,
                         stats.command_drops, p50, p99)
                mark = (wall, stats.states_out, stats.commands_out)
            if cfg.duration and wall >= cfg.duration:
                break
    finally:
        stats.wall_time = time.perf_counter() - t0
        stats.superseded = state_reader.superseded
        node.close()
        link.close()
    return stats
