"""``ddc demo`` — the main job on an embedded default: sim (realtime, elastic band on) + controller +
Rerun logger as three processes over Zenoh, headless; writes an ``.rrd`` and prints what happened
(rates achieved, faults, real-time factor) and a verdict: did the robot fall. `ddc demo` holds the
stand with the balance controller for 10 s; `ddc demo --clip P2F0-001 --policy balance` plays a
benchmark clip live, scored as the benchmark scores it.

No router, robot or GPU needed: the demo starts its own Zenoh router on a free loopback port, exactly as
``ddc launch`` does for a stack file, and drives the stack as an operator would. The band holds the
robot until the controller holds the default pose; then the demo starts the policy and releases the
band (with ``--release-band 0`` it stays on until ``ddc op band-off``). With ``--clip`` the controller
tracks the clip from the moment the policy starts, the demo ends when the clip has played, and the
summary ends with the trial's tier and metrics from the scorer's own metric suite. Exit code 0: the
robot stayed up; 1: it fell (or the stack failed).
"""

from __future__ import annotations

import pathlib
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any

from ddc import verbs

if TYPE_CHECKING:
    from ddc.scorer.live_trial import LiveTrial
    from ddc.scorer.metrics import TrialMetrics


@dataclass(frozen=True, kw_only=True)
class DemoCfg:
    """The demo stack."""

    duration: float = 10.0
    """Seconds the stack runs (wall clock) after every role is up; with --clip, the clip's length after
    the policy starts instead."""
    policy: str = "balance"
    """Controller policy: balance (model-based), hold, playback, or an exported .onnx actor."""
    clip: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Benchmark clip id to play live (e.g. P2F0-001; the motion set's manifest.json lists them); default:
    hold the stand."""
    motions: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Motion-set folder the clip is in (default: the built default set)."""
    release_band: float = 5.0
    """Seconds after every role is up at which the elastic band lets go of the torso; with --clip it lets
    go when the policy starts; 0: never (release it with `ddc op band-off`)."""
    out: pathlib.Path = pathlib.Path("runs/demo")
    """Folder for the recording (demo.rrd) and the summary (summary.txt)."""
    serve: bool = False
    """Also host a Rerun gRPC server for a remote viewer while it runs."""

    def __post_init__(self) -> None:
        if self.duration <= 0:
            raise ValueError("--duration must be > 0")
        if self.release_band < 0:
            raise ValueError("--release-band must be ≥ 0")


@dataclass
class DemoResult:
    exit_code: int
    """The stack's exit code (the launcher's)."""
    rrd: pathlib.Path
    sim: Any
    control: Any
    control_modes: list[str]
    wall: float
    fell: bool | None = None
    """The robot fell (the scorer's fall rule) after the band let go; None: nothing to judge."""
    fall_time: float | None = None
    """Seconds from the policy start (with --clip) or the band release (without) to the first fallen sample."""
    clip: str = ""
    metrics: TrialMetrics | None = None
    """The clip's trial, scored by the benchmark's metric suite (with --clip, when it played fully)."""
    note: str = ""
    """Why there is no verdict or no metrics, if so."""

    @property
    def code(self) -> int:
        """The demo's exit code: 1 if the robot fell (whatever the stack's code, e.g. 3 for a viewer that had
        to be killed on the way out), else the stack's (0 when it ended cleanly)."""
        return 1 if self.fell else self.exit_code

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
        lines += self._verdict()
        return "\n".join(lines)

    def _verdict(self) -> list[str]:
        if self.fell is None:
            return [f"verdict      none: {self.note}"]
        since = "the policy started" if self.clip else "the band let go"
        what = (f"FELL {self.fall_time:.2f} s after {since}" if self.fell and self.fall_time is not None
                else "FELL" if self.fell else "stayed up")
        lines = [f"verdict      {what} (exit {self.code})"]
        if self.clip and self.metrics is None:
            lines.append(f"trial        {self.clip}: not scored: {self.note}")
        elif self.metrics is not None:
            m = self.metrics
            lines.append(f"trial        {self.clip} ({m.support_side} stance): tier {m.tier.value.upper()}; "
                         f"fall {'yes' if m.fall else 'no'}, hop {'yes' if m.hop else 'no'}, "
                         f"touchdown {'yes' if m.touchdown else 'no'}, track fail {'yes' if m.track_fail else 'no'}")
            lines.append(f"             TTF {m.ttf_episode_s:.2f} s, MoS ml {m.mos_ml * 1e3:+.1f} mm / "
                         f"ap {m.mos_ap * 1e3:+.1f} mm, XCoM out {m.xcom_out_s:.2f} s, E_pos {m.e_pos_mm:.1f} mm, "
                         f"slip {m.slip_mm_s:.1f} mm/s, jerk {m.jerk:.3g}")
        return lines


def _stack(cfg: DemoCfg, endpoint: str, rrd: pathlib.Path) -> Any:
    from ddc.runtime.stack import parse_stack

    clip = ["--clip", cfg.clip] if cfg.clip else []
    motions = ["--motions", cfg.motions] if cfg.motions else []
    view = ["ddc", "view", "--rrd", str(rrd), "--batch-rows", "10", "--max-rate-hz", "25", "--joints", "legs",
            *clip, *motions]
    view += ["--serve"] if cfg.serve else ["--no-serve"]
    return parse_stack({
        "name": "demo",
        "grace_s": 60.0,  # the viewer flushes its recording on the way out (slow on a loaded machine)
        "zenoh": {"router": True, "endpoint": endpoint},
        "role": [
            {"name": "sim", "argv": ["ddc", "sim", "--mode", "realtime", "--band.enabled", "--report-every", "0"],
             "publishes": ["lowstate:LowState", "truth:SimTruth"], "subscribes": ["lowcmd:LowCmd"]},
            {"name": "control", "argv": ["ddc", "control", "--mode", "realtime", "--policy", cfg.policy,
                                         *clip, *motions, "--report-every", "0"],
             "publishes": ["lowcmd:LowCmd"], "subscribes": ["lowstate:LowState"]},
            {"name": "view", "argv": view, "required": False,
             "subscribes": ["lowstate:LowState", "lowcmd:LowCmd", "truth:SimTruth"]},
        ],
    })


class _FallWatch:
    """Without a clip: the scorer's fall rule on every truth after the band let go, against the stand."""

    def __init__(self) -> None:
        from ddc.scorer.runner import nominal_base_height

        self.height = nominal_base_height()
        self.armed_at: float | None = None
        self.fall_time: float | None = None

    def on_truth(self, truth: Any) -> None:
        from ddc.scorer.metrics import fallen

        if self.armed_at is None or self.fall_time is not None:
            return
        if bool(fallen(truth.base_pos[2], truth.base_quat, self.height)):
            self.fall_time = max(0.0, float(truth.sim_time) - self.armed_at)

    def arm(self, sim_time: float) -> None:
        if self.armed_at is None:
            self.armed_at = sim_time


def _episode(cfg: DemoCfg) -> Any:
    from ddc.motions.clip import MotionError
    from ddc.motions.dataset import episode_data

    try:
        return episode_data(cfg.clip, cfg.motions or None)
    except MotionError as exc:
        raise ValueError(str(exc)) from None


def run(cfg: DemoCfg) -> DemoResult:
    from ddc.runtime.launcher import LaunchCfg, Launcher
    from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, open_session, wait_for_endpoint
    from ddc.runtime.topics import Node
    from ddc.schemas.messages import Operator
    from ddc.scorer.live_trial import LiveTrial
    from ddc.scorer.runner import nominal_base_height

    live: LiveTrial | None = None
    if cfg.clip:  # a bad clip id is a usage error before any process starts
        live = LiveTrial(_episode(cfg), policy=cfg.policy, nominal_base_height=nominal_base_height())
    cfg.out.mkdir(parents=True, exist_ok=True)
    rrd = (cfg.out / "demo.rrd").resolve()
    rrd.unlink(missing_ok=True)
    endpoint = free_tcp_endpoint()
    launcher = Launcher(_stack(cfg, endpoint, rrd), LaunchCfg(router_endpoint=endpoint))
    result: dict[str, int] = {}
    thread = threading.Thread(target=lambda: result.setdefault("rc", launcher.run()), daemon=True)
    thread.start()
    assert wait_for_endpoint(endpoint, 30.0), "the demo's Zenoh router did not come up"
    status: dict[str, Any] = {}
    modes: list[str] = []
    watch = _FallWatch()
    lock = threading.Lock()
    t_start = time.monotonic()
    with open_session(ZenohCfg(connect=(endpoint,))) as session:
        node = Node(session, robot="g1")

        def on_control(msg: Any) -> None:
            with lock:
                status["control"] = msg
                modes.append(msg.mode)
                if live is not None and msg.mode == "policy":
                    live.on_frame(int(msg.frame))

        def on_truth(msg: Any) -> None:
            with lock:
                status["sim_time"] = float(msg.sim_time)
                watch.on_truth(msg)
                if live is not None:
                    live.on_truth(msg)

        node.subscribe("control_status", on_control)
        node.subscribe("sim_status", lambda m: status.__setitem__("sim", m))
        node.subscribe("truth", on_truth)
        viewing = threading.Event()  # the viewer is alive once it has loaded its meshes and subscribed
        node.watch_alive("view", lambda _role, _id, alive: viewing.set() if alive else None)
        print(f"ddc demo: operator commands with `ddc op band-off --zenoh.connect {endpoint}` "
              "(start, stop, band-on, ...)", flush=True)
        # the clock starts when the controller reports and the viewer logs (every role is up)
        deadline = time.monotonic() + 60.0
        while ((("control" not in status) or not viewing.is_set())
               and time.monotonic() < deadline and thread.is_alive()):
            time.sleep(0.05)
        t0 = time.monotonic()
        started = released = False
        t_policy: float | None = None

        def running() -> bool:
            now = time.monotonic()
            if live is None:
                return now - t0 < cfg.duration
            if t_policy is None:  # the controller still has to come up, ramp and hold
                return now - t0 < 60.0
            return not live.played and now - t_policy < live.num_frames * 0.02 + 10.0

        while running() and thread.is_alive():
            mode = status["control"].mode if "control" in status else ""
            if not started and mode == "hold":
                node.publish("operator", Operator(action="start", source="demo"))
                started = True
            if t_policy is None and mode == "policy":
                t_policy = time.monotonic()
            band_due = (t_policy is not None) if live is not None else time.monotonic() - t0 >= cfg.release_band
            if cfg.release_band and not released and band_due:
                node.publish("operator", Operator(action="band_off", source="demo"))
                released = True
            if released or (live is not None and t_policy is not None):
                with lock:
                    watch.arm(status.get("sim_time", 0.0))
            time.sleep(0.02)
        time.sleep(0.2)  # the clip's last truths in flight
        node.close()
    launcher.request_stop("demo finished")
    thread.join(60.0)
    res = DemoResult(exit_code=result.get("rc", 1), rrd=rrd, sim=status.get("sim"), control=status.get("control"),
                     control_modes=modes, wall=time.monotonic() - t_start, clip=cfg.clip)
    _judge(res, live, watch)
    return res


def _judge(res: DemoResult, live: LiveTrial | None, watch: _FallWatch) -> None:
    """Fill the verdict: the clip's trial scored, or the fall rule against the stand."""
    if live is None:
        if watch.armed_at is None:
            res.note = "the band never let go (the robot could not fall)"
            return
        res.fell, res.fall_time = watch.fall_time is not None, watch.fall_time
        return
    if not live.started:
        res.note = "the policy never ran"
        return
    res.fell = live.fall_frame is not None
    res.fall_time = None if live.fall_frame is None else live.fall_frame * 0.02
    try:
        res.metrics = live.metrics()
    except ValueError as exc:
        res.note = str(exc)
        return
    res.fell = res.fell or res.metrics.fall


PROG = "ddc demo"


def parse(argv: list[str]) -> DemoCfg:
    """The parsed command line; raises `verbs.UsageError`."""
    return verbs.parse(DemoCfg, argv, prog=PROG, description=(__doc__ or "").strip().replace("``", "`"))


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    cfg = parse(argv)
    try:
        res = run(cfg)
    except (ValueError, FileNotFoundError) as exc:
        raise verbs.UsageError(str(exc), prog=PROG) from None
    text = res.summary()
    print("\n" + text)
    (cfg.out / "summary.txt").write_text(text + "\n")
    return res.code


__all__ = ["DemoCfg", "DemoResult", "main", "run"]
