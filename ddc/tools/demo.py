"""``ddc demo`` — the main job on an embedded default: sim (realtime, elastic band on) + controller +
Rerun logger as three processes over Zenoh, headless for ~10 s; writes an ``.rrd`` and prints what
happened (rates achieved, faults, real-time factor).

No router, robot or GPU needed: the demo starts its own Zenoh router on a free loopback port, exactly as
``ddc launch`` does for a stack file, and drives the stack as an operator would (start the policy,
release the band).
"""

from __future__ import annotations

import pathlib
import threading
import time
from dataclasses import dataclass
from typing import Any

from ddc import verbs


@dataclass(frozen=True, kw_only=True)
class DemoCfg:
    """The demo stack."""

    duration: float = 10.0
    """Seconds the stack runs (wall clock), after every role is up."""
    policy: str = "balance"
    """Controller policy: balance (model-based), hold, playback, or an exported .onnx actor."""
    release_band: float = 5.0
    """Seconds after the start at which the elastic band lets go of the torso (0: never)."""
    out: pathlib.Path = pathlib.Path("runs/demo")
    """Folder for the recording (demo.rrd) and the summary (summary.txt)."""
    serve: bool = False
    """Also host a Rerun gRPC server for a remote viewer while it runs."""

    def __post_init__(self) -> None:
        if self.duration <= 0:
            raise ValueError("--duration must be > 0")


@dataclass
class DemoResult:
    exit_code: int
    rrd: pathlib.Path
    sim: Any
    control: Any
    control_modes: list[str]
    wall: float

    def summary(self) -> str:
        lines = [f"ddc demo — {self.wall:.1f} s", ""]
        if self.sim is not None:
            s = self.sim
            lines.append(f"sim worker   real-time factor {s.real_time_factor:.3f} (last second), "
                         f"{s.sim_time:.1f} s simulated, {s.commands_applied} commands applied, "
                         f"dropped (crc, mode_machine, undecodable, non_finite) {s.drops.tolist()}, "
                         f"superseded {s.superseded}, "
                         f"band {'on' if s.band else 'off'}")
        else:
            lines.append("sim worker   (no status received)")
        if self.control is not None:
            c = self.control
            rate = c.states_received / max(c.time, 1e-9)
            lines.append(f"controller   mode {c.mode}, {c.states_received} LowStates in ({rate:.0f}/s), "
                         f"{c.commands_sent} LowCmds out, {c.policy_steps} policy steps, "
                         f"faults (stale, tilt, bad action) {c.fault_counts.tolist()}, "
                         f"LowStates dropped {c.state_drops.tolist()}")
            seen: list[str] = []
            for m in self.control_modes:
                if not seen or seen[-1] != m:
                    seen.append(m)
            lines.append(f"             modes {' → '.join(seen)}")
        else:
            lines.append("controller   (no status received)")
        size = self.rrd.stat().st_size if self.rrd.exists() else 0
        lines.append(f"recording    {self.rrd} ({size / 1e6:.1f} MB) — open with `rerun {self.rrd}`")
        lines.append(f"stack exit   {self.exit_code}")
        return "\n".join(lines)


def run(cfg: DemoCfg) -> DemoResult:
    from ddc.runtime.launcher import LaunchCfg, Launcher
    from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, open_session, wait_for_endpoint
    from ddc.runtime.stack import parse_stack
    from ddc.runtime.topics import Node
    from ddc.schemas.messages import Operator

    cfg.out.mkdir(parents=True, exist_ok=True)
    rrd = (cfg.out / "demo.rrd").resolve()
    rrd.unlink(missing_ok=True)
    endpoint = free_tcp_endpoint()
    view = ["ddc", "view", "--rrd", str(rrd), "--batch-rows", "1", "--joints", "legs"]
    view += ["--serve"] if cfg.serve else ["--no-serve"]
    stack = parse_stack({
        "name": "demo",
        "grace_s": 15.0,  # the viewer flushes its recording on the way out
        "zenoh": {"router": True, "endpoint": endpoint},
        "role": [
            {"name": "sim", "argv": ["ddc", "sim", "--mode", "realtime", "--band.enabled", "--report-every", "0"],
             "publishes": ["lowstate:LowState", "truth:SimTruth"], "subscribes": ["lowcmd:LowCmd"]},
            {"name": "control", "argv": ["ddc", "control", "--mode", "realtime", "--policy", cfg.policy,
                                         "--report-every", "0"],
             "publishes": ["lowcmd:LowCmd"], "subscribes": ["lowstate:LowState"]},
            {"name": "view", "argv": view, "required": False,
             "subscribes": ["lowstate:LowState", "lowcmd:LowCmd", "truth:SimTruth"]},
        ],
    })
    launcher = Launcher(stack, LaunchCfg(router_endpoint=endpoint))
    result: dict[str, int] = {}
    thread = threading.Thread(target=lambda: result.setdefault("rc", launcher.run()), daemon=True)
    thread.start()
    assert wait_for_endpoint(endpoint, 30.0), "the demo's Zenoh router did not come up"
    status: dict[str, Any] = {}
    modes: list[str] = []
    t_start = time.monotonic()
    with open_session(ZenohCfg(connect=(endpoint,))) as session:
        node = Node(session, robot="g1")

        def on_control(msg: Any) -> None:
            status["control"] = msg
            modes.append(msg.mode)

        node.subscribe("control_status", on_control)
        node.subscribe("sim_status", lambda m: status.__setitem__("sim", m))
        # the clock starts when the controller reports (every role is up)
        deadline = time.monotonic() + 60.0
        while "control" not in status and time.monotonic() < deadline and thread.is_alive():
            time.sleep(0.05)
        t0 = time.monotonic()
        started = released = False
        while time.monotonic() - t0 < cfg.duration and thread.is_alive():
            mode = status["control"].mode if "control" in status else ""
            if not started and mode == "hold":
                node.publish("operator", Operator(action="start", source="demo"))
                started = True
            if cfg.release_band and not released and time.monotonic() - t0 >= cfg.release_band:
                node.publish("operator", Operator(action="band_off", source="demo"))
                released = True
            time.sleep(0.05)
        node.close()
    launcher.request_stop("demo finished")
    thread.join(60.0)
    return DemoResult(exit_code=result.get("rc", 1), rrd=rrd, sim=status.get("sim"), control=status.get("control"),
                      control_modes=modes, wall=time.monotonic() - t_start)


PROG = "ddc demo"


def parse(argv: list[str]) -> DemoCfg:
    """The parsed command line; raises `verbs.UsageError`."""
    return verbs.parse(DemoCfg, argv, prog=PROG, description=(__doc__ or "").strip().replace("``", "`"))


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    cfg = parse(argv)
    res = run(cfg)
    text = res.summary()
    print("\n" + text)
    (cfg.out / "summary.txt").write_text(text + "\n")
    return res.exit_code


__all__ = ["DemoCfg", "DemoResult", "main", "run"]
