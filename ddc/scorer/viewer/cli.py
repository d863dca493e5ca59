"""``ddc view``: the live Rerun view of one robot, fed over Zenoh.

A thin node around `ddc.scorer.viewer.rerun_view.RobotLogger`: it subscribes to the robot's ``truth``,
``lowstate`` and ``lowcmd`` topics and logs every message into one Rerun recording, which goes to any
of an ``.rrd`` file (``--rrd``), a hosted gRPC server a remote viewer connects to (``--serve``, the
default; ``rerun --connect <uri>``) and a running viewer (``--connect URL``).

LowState (500 Hz in realtime) and LowCmd (repeated at 500 Hz) are thinned to ``--max-rate-hz`` on their
own clock; SimTruth arrives once per control tick and is always logged.

With ``--clip ID`` (the clip the controller tracks) the view also draws the reference pose as a ghost
at the frame the controller reports, and the verdict as it happens: the fall when it happens (the
scorer's fall rule) and the trial's tier and metrics once the clip has played (the scorer's metrics).
"""

from __future__ import annotations

import contextlib
import math
import pathlib
import sys
import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, Any

from ddc import verbs
from ddc.scorer.viewer.rerun_view import LoggerCfg, RobotLogger, default_blueprint, open_recording, resolve_joints

if TYPE_CHECKING:
    import zenoh

    from ddc.schemas.messages import ControlStatus, LowCmd, LowState, SimTruth


@dataclass(frozen=True, kw_only=True)
class ViewCfg:
    """The live Rerun view of one robot."""

    robot: str = "g1"
    """Robot whose topics are viewed: ddc/<robot>/truth, lowstate, lowcmd."""
    rrd: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """Also write the recording to this .rrd file (its folder is created)."""
    serve: bool = True
    """Host a Rerun gRPC server that a remote viewer connects to (rerun --connect <uri>)."""
    grpc_port: int = 9876
    """Port of that gRPC server."""
    grpc_host: str = "127.0.0.1"
    """Address the gRPC server binds: loopback unless asked (0.0.0.0 serves every interface)."""
    connect: Annotated[str | None, verbs.OPT_URL] = None
    """Stream to a running Rerun viewer at this URL, e.g. rerun+http://127.0.0.1:9876/proxy."""
    duration: float = 0.0
    """Seconds to run; 0 runs until interrupted (Ctrl-C)."""
    joints: tuple[str, ...] = ("balance",)
    """Joints whose q / q_target are plotted: groups (balance, legs, all, left_leg, arms, ...) or names."""
    max_rate_hz: float = 50.0
    """Log LowState and LowCmd at most at this rate on their own clock (0: every message)."""
    meshes: bool = True
    """Log the robot's visual meshes (else a stick figure)."""
    batch_rows: int = 1
    """Rows buffered per entity before sending (fewer, larger sends; adds batch_rows ticks of latency)."""
    recording_id: Annotated[str | None, verbs.OPT_ID] = None
    """Rerun recording id (fresh if unset); loggers sharing one id merge in the viewer."""
    clip: Annotated[str, verbs.DOC_DEFAULT] = ""
    """The clip the controller tracks (its --clip): draw its reference as a ghost and the live verdict
    (default: none)."""
    motions: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Motion-set folder of --clip (default: the built default set)."""

    def __post_init__(self) -> None:
        if self.duration < 0 or self.max_rate_hz < 0:
            raise ValueError("ViewCfg: duration and max_rate_hz must be ≥ 0")
        if not 0 < self.grpc_port < 65536:
            raise ValueError(f"ViewCfg.grpc_port must be a TCP port, got {self.grpc_port}")
        self.logger_cfg()  # validates joints / batch_rows

    def logger_cfg(self) -> LoggerCfg:
        """The `LoggerCfg` this view logs with."""
        return LoggerCfg(joints=self.joints, meshes=self.meshes, batch_rows=self.batch_rows)


@dataclass
class ViewSummary:
    """What a `run` saw."""

    logged: Counter[str] = field(default_factory=Counter)
    """Messages logged per topic."""
    thinned: Counter[str] = field(default_factory=Counter)
    """Messages skipped per topic by the rate limit."""
    dropped: dict[str, int] = field(default_factory=dict)
    """Undecodable messages per topic (the runtime node's count)."""
    handler_errors: dict[str, int] = field(default_factory=dict)
    """Exceptions raised while logging, per topic."""
    timing_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    """The logger's per-call wall time (`RobotLogger.timing_summary`)."""
    server_uri: str | None = None
    """URI of the hosted gRPC server, if any."""


class RuntimeApiMissing(ImportError):
    """The Zenoh runtime (``ddc.runtime``) lacks what the view node needs."""


def _runtime() -> Any:
    """The runtime's topic-registry ``Node`` class, or a clear error if it is not there."""
    try:
        from ddc.runtime.topics import Node
    except ImportError as exc:  # pragma: no cover - only while the runtime is being written
        raise RuntimeApiMissing(
            f"ddc view needs the Zenoh runtime (ddc.runtime.topics.Node): {exc}"
        ) from exc
    return Node


class _RateLimit:
    """Passes at most one message per ``1/hz`` seconds of the message's own clock; a clock that jumps
    back (an episode reset) passes at once."""

    def __init__(self, hz: float) -> None:
        self.period = 1.0 / hz if hz > 0 else 0.0
        self.last = -math.inf

    def __call__(self, t: float) -> bool:
        if self.period and self.last <= t < self.last + self.period * (1.0 - 1e-6):
            return False
        self.last = t
        return True


def _clip_overlays(cfg: ViewCfg, logger: RobotLogger) -> tuple[Any, Any]:
    """(reference, `VerdictLog`) of ``cfg.clip``, or (None, None) without a clip."""
    if not cfg.clip:
        return None, None
    from ddc.motions.dataset import episode_data
    from ddc.motions.reference import resolve_reference
    from ddc.scorer.live_trial import LiveTrial
    from ddc.scorer.runner import nominal_base_height
    from ddc.scorer.viewer.overlays import VerdictLog

    reference = resolve_reference(cfg.clip, cfg.motions or None)
    if cfg.clip in ("hold", "stand"):
        return reference, None
    live = LiveTrial(episode_data(cfg.clip, cfg.motions or None), nominal_base_height=nominal_base_height(),
                     mass=logger.mass)
    return reference, VerdictLog(logger, live)


def serve_topics(
    session: zenoh.Session,
    logger: RobotLogger,
    cfg: ViewCfg,
    *,
    stop: threading.Event,
    ready: threading.Event | None = None,
) -> ViewSummary:
    """Subscribe to the robot's topics and feed ``logger`` until ``stop`` is set (or ``cfg.duration``
    elapses, or Ctrl-C). The only part of the view that touches Zenoh."""
    node_cls = _runtime()
    summary = ViewSummary()
    lock = threading.Lock()  # Zenoh calls back on its own threads; the logger is single-threaded
    state_rate, cmd_rate = _RateLimit(cfg.max_rate_hz), _RateLimit(cfg.max_rate_hz)

    reference, verdict = _clip_overlays(cfg, logger)
    frame = [0]

    def on_truth(msg: SimTruth) -> None:
        with lock:
            logger.log_truth(msg)
            summary.logged["truth"] += 1
            if reference is not None:
                logger.log_reference(reference, frame[0])
            if verdict is not None:
                verdict.log(msg, *logger.now)

    def on_lowstate(msg: LowState) -> None:
        with lock:
            if not state_rate(float(msg.tick) * 1e-3):
                summary.thinned["lowstate"] += 1
                return
            logger.log_lowstate(msg)
            summary.logged["lowstate"] += 1

    def on_lowcmd(msg: LowCmd) -> None:
        with lock:
            if not cmd_rate(logger.now[1]):  # a LowCmd has no clock: the time of the state it answers
                summary.thinned["lowcmd"] += 1
                return
            logger.log_lowcmd(msg)
            summary.logged["lowcmd"] += 1

    def on_status(msg: ControlStatus) -> None:
        with lock:  # the controller's mode on the robot's clock (its status carries no sim time)
            logger.log_control(msg.mode)
            summary.logged["control_status"] += 1
            if msg.mode == "policy":
                frame[0] = int(msg.frame)
                if verdict is not None:
                    verdict.on_frame(frame[0])

    with node_cls(session, robot=cfg.robot) as node:
        node.subscribe("truth", on_truth)
        node.subscribe("control_status", on_status)
        node.subscribe("lowstate", on_lowstate)
        node.subscribe("lowcmd", on_lowcmd)
        node.declare_alive("view", cfg.robot)  # after subscribing: alive means logging
        if ready is not None:
            ready.set()
        with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C ends the view cleanly
            stop.wait(cfg.duration if cfg.duration > 0 else None)
        summary.dropped = dict(node.drop_counts)
        summary.handler_errors = dict(node.handler_errors)
    return summary


def run(
    cfg: ViewCfg,
    session: zenoh.Session | None = None,
    *,
    stop: threading.Event | None = None,
    ready: threading.Event | None = None,
) -> ViewSummary:
    """Run the view: open the recording's sinks, subscribe, log until done, flush and close.

    Args:
        cfg: the view.
        session: an open Zenoh session (one is opened from the ``DDC_ZENOH_*`` environment if None).
        stop: set it to end the view early.
        ready: set once the subscriptions are declared.

    Returns:
        The `ViewSummary`.
    """
    node_cls = _runtime()  # fail before opening anything if the runtime is missing
    del node_cls
    rec, uri = open_recording(rrd=cfg.rrd, serve=cfg.serve, grpc_port=cfg.grpc_port, grpc_host=cfg.grpc_host,
                              connect=cfg.connect, recording_id=cfg.recording_id,
                              blueprint=default_blueprint(resolve_joints(cfg.joints)))
    if uri is not None:
        local = uri.replace("0.0.0.0", "127.0.0.1")
        hint = ("from another machine, put this machine's address in the URL" if cfg.grpc_host != "127.0.0.1"
                else "this machine only; --grpc-host 0.0.0.0 serves other machines")
        print(f"ddc view: Rerun gRPC server at {uri}; view it with `rerun --connect {local}` ({hint})", flush=True)
    logger = RobotLogger(rec, cfg.logger_cfg())
    own_session = session is None
    if session is None:
        from ddc.runtime.session import open_session

        session = open_session()
    try:
        summary = serve_topics(session, logger, cfg, stop=stop or threading.Event(), ready=ready)
    finally:
        logger.close()
        rec.disconnect()
        if own_session:
            session.close()
    summary.timing_ms = logger.timing_summary()
    summary.server_uri = uri
    return summary


PROG = "ddc view"
DESCRIPTION = "Live Rerun view of one robot's truth, lowstate and lowcmd over Zenoh."


def parse(argv: list[str]) -> Any:
    """The parsed command line (`runtime.role.RoleArgs` of `ViewCfg`); raises `verbs.UsageError`."""
    from ddc.runtime.role import parse_role

    args = parse_role(ViewCfg, argv, prog=PROG, description=DESCRIPTION)
    cfg = args.cfg
    if cfg.rrd is None and not cfg.serve and not cfg.connect:
        raise verbs.UsageError("nothing would see the view: give --rrd, --serve or --connect", prog=PROG)
    return args


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    """``ddc view [--robot g1] [--rrd out.rrd] [--no-serve] [--connect URL] [--duration S] ...``."""
    from ddc.runtime.session import open_session

    args = parse(argv)
    cfg = args.cfg
    if cfg.rrd is not None:
        cfg.rrd.parent.mkdir(parents=True, exist_ok=True)
    with open_session(args.zenoh) as session:
        summary = run(cfg, session)
    logged = ", ".join(f"{k} {v}" for k, v in sorted(summary.logged.items())) or "nothing"
    print(f"ddc view: logged {logged}" + (f"; wrote {cfg.rrd}" if cfg.rrd else ""))
    for kind, t in summary.timing_ms.items():
        if kind != "static" and t["count"]:
            print(f"  {kind:<9} {int(t['count']):>7} calls  mean {t['mean']:.2f} ms  p99 {t['p99']:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
