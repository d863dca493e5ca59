"""The live Rerun view of one robot: a pure logger from wire messages to a Rerun recording.

`RobotLogger` turns the messages one robot produces — `SimTruth` (sim only), `LowState`, `LowCmd` — and
the controller's mode into Rerun entities. It knows nothing about Zenoh: the ``ddc view`` node
(`ddc.scorer.viewer.cli`) feeds it from subscriptions, the demo and tests feed it directly.

What it shows
-------------
At construction, once and static: the floor and the URDF visual meshes of every body (vertices in the
body frame, the geom's local pose applied). Per message, on the timelines ``tick`` (control tick,
sequence) and ``sim_time`` (duration, s):

==================================  ============  =================================================
entity                              archetype     from
==================================  ============  =================================================
``world/robot/<body>``              Transform3D   SimTruth qpos → MuJoCo forward kinematics (the
                                                  body's visual mesh is a static Mesh3D here)
``world/com``                       Points3D      SimTruth true whole-body CoM
``world/com_ground``                Points3D      its ground projection
``world/capture_point``             Points3D      ξ = c + ċ/ω₀, ω₀ = √(g/h), on the floor
``world/support/polygon``           LineStrips3D  convex hull of the soles in contact (empty: none)
``world/support/feet``              LineStrips3D  each contacting foot's sole polygon
``world/keypoints``                 Points3D      the 12 tracking keypoints
``world/skeleton``                  LineStrips3D  stick figure, only with ``meshes=False``
``truth/com_z``                     Scalars       CoM height (m)
``truth/foot_force/{left,right}``   Scalars       vertical ground-reaction force (N)
``truth/mos``                       Scalars       capture point's signed margin to the polygon (m,
                                                  positive inside; only while a foot supports)
``joints/<joint>/q``                Scalars       LowState q of the selected joints (name without
                                                  ``_joint``, e.g. ``joints/left_knee/q``)
``joints/<joint>/q_target``         Scalars       LowCmd q
``dyncom/{r_x,r_y,rdot_x,rdot_y}``  Scalars       on-board `DynamicCom` from LowState, heading frame
``dyncom/support``                  Scalars       its support mode: 0 double, 1 left, 2 right
``dyncom/support_mode``             TextLog       on support-mode transitions
``control/mode_id``                 Scalars       controller mode as a number (`MODE_IDS`)
``control/mode``                    TextLog       on controller-mode transitions
``control/command``                 TextLog       on LowCmd-state transitions (`command_mode`)
``events``                          TextLog       a new episode (SimTruth ``episode_id`` changed)
==================================  ============  =================================================

Plus, from `ddc.scorer.viewer.overlays`: the joint torques against their limits (``torques/...``, every
LowState), and on request the reference pose as a ghost (`RobotLogger.log_reference`) and the live
verdict (``verdict/...``).

Contact is the benchmark's: a foot supports when its vertical force exceeds 0.05 · m · g (docs/metrics.md §2).

Cost
----
Each row is one ``rr.log``, 20–60 µs of the SDK's Python side. Measured on a 2-core CPU box (500
ticks, default 10 joints): a control tick of truth + lowstate + lowcmd + mode costs ≈ 4–5 ms
(SimTruth ≈ 2.5–3 ms, of it 35 body transforms; LowState incl. `DynamicCom` ≈ 0.6 ms). With
``LoggerCfg.batch_rows = N`` the fixed-size rows (transforms, points, scalars) are buffered per entity
and sent with one ``send_columns`` per N rows: ≈ 2.6 ms per tick at N = 10, ≈ 1.3 ms at N = 50, at N
ticks of display latency (spiky: the sends of one tick land together). Every call is timed in
`RobotLogger.timing`; `timing_summary` gives mean / p50 / p99 / max.

Reading a recording back
------------------------
`read_rrd` loads an ``.rrd`` with ``rerun.chunk.RrdReader`` (the reading API of rerun-sdk 0.41) into one
pyarrow table per entity; `scalar_values` / `vec3_values` turn a column into numpy.
"""

from __future__ import annotations

import collections
import pathlib
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import mujoco
import numpy as np
import numpy.typing as npt
import rerun as rr
import rerun.blueprint as rrb

from ddc.controller.dyncom import DynamicCom, DynComResult
from ddc.motions.reference import Reference
from ddc.robot import feet, g1, plant
from ddc.schemas.messages import LowCmd, LowState, SimTruth
from ddc.scorer.viewer.geometry import (  # noqa: F401  (re-exported: the view's public helpers)
    _ON_FLOOR,
    CONTACT_FRACTION,
    FLOOR_Z,
    GRAVITY,
    Array,
    BodyMesh,
    _closed,
    body_meshes,
    capture_point,
    command_mode,
    contact_mask,
    foot_polygons,
    support_polygon,
)
from ddc.scorer.viewer.overlays import ReferenceGhost, TorquePlot
from ddc.scorer.viewer.rrd import (  # noqa: F401  (re-exported)
    TIMELINE_SIM,
    TIMELINE_TICK,
    RrdContents,
    read_rrd,
    scalar_values,
    time_values,
    vec3_values,
)

JOINT_GROUPS: dict[str, tuple[int, ...]] = {
    "all": tuple(range(g1.NUM_DOF)),
    "legs": (*g1.LEFT_LEG, *g1.RIGHT_LEG),
    "left_leg": g1.LEFT_LEG,
    "right_leg": g1.RIGHT_LEG,
    "waist": g1.WAIST,
    "arms": (*g1.LEFT_ARM, *g1.RIGHT_ARM),
    "left_arm": g1.LEFT_ARM,
    "right_arm": g1.RIGHT_ARM,
    "balance": tuple(
        g1.JOINT_INDEX[f"{side}_{j}_joint"]
        for side in ("left", "right")
        for j in ("hip_pitch", "hip_roll", "knee", "ankle_pitch", "ankle_roll")
    ),
}
"""Named joint selections for `LoggerCfg.joints`; ``balance`` is each leg's hip pitch/roll, knee and
ankle pitch/roll — what a stance leg balances with."""

MODE_IDS: dict[str, int] = {"wait": 0, "ramp": 1, "hold": 2, "policy": 3, "damping": 4}
"""Numeric code of each controller mode for the ``control/mode_id`` series (the safety machine's
modes, docs/protocols.md §4); modes not listed get the next free codes in order of appearance."""
SUPPORT_IDS: dict[str, int] = {"double": 0, "left": 1, "right": 2}
"""Numeric code of each support mode for the ``dyncom/support`` series."""

_COLOR_COM = (230, 60, 50)
_COLOR_COM_GROUND = (230, 140, 130)
_COLOR_CP = (40, 120, 230)
_COLOR_SUPPORT = (30, 170, 60)
_COLOR_FOOT = (120, 200, 120)
_COLOR_KEYPOINT = (240, 190, 40)
_COLOR_FLOOR = (150, 155, 165, 255)


def joint_label(index: int) -> str:
    """The entity-path name of a joint: its URDF name without the ``_joint`` suffix."""
    return g1.JOINT_NAMES[index].removesuffix("_joint")


def resolve_joints(spec: Iterable[str]) -> tuple[int, ...]:
    """Joint indices (joint order, no duplicates) for a selection of group names and joint names.

    Args:
        spec: entries of `JOINT_GROUPS` (``legs``, ``balance``, ``all``, ...) and/or joint names, with or
            without the ``_joint`` suffix.

    Raises:
        ValueError: an entry names neither a group nor a joint.
    """
    chosen: set[int] = set()
    for item in spec:
        if item in JOINT_GROUPS:
            chosen.update(JOINT_GROUPS[item])
            continue
        name = item if item.endswith("_joint") else f"{item}_joint"
        if name not in g1.JOINT_INDEX:
            raise ValueError(
                f"unknown joint or joint group {item!r}; groups: {', '.join(JOINT_GROUPS)}; "
                f"joints: e.g. {joint_label(3)}"
            )
        chosen.add(g1.JOINT_INDEX[name])
    return tuple(sorted(chosen))


@dataclass(frozen=True, kw_only=True)
class LoggerCfg:
    """What `RobotLogger` logs and how."""

    joints: tuple[str, ...] = ("balance",)
    """Joints whose q / q_target are plotted: group names (balance, legs, all, ...) or joint names."""
    meshes: bool = True
    """Log the URDF visual meshes (about 5 MB once); without them a stick figure is drawn per tick."""
    keypoints: bool = True
    """Draw the 12 tracking keypoints."""
    batch_rows: int = 1
    """Messages buffered before fixed-size rows are sent with send_columns; 1 logs every message at once."""
    control_period: float = g1.CONTROL_PERIOD
    """Control period (s): turns a LowState's clock into the ``tick`` timeline."""

    def __post_init__(self) -> None:
        resolve_joints(self.joints)
        if self.batch_rows < 1:
            raise ValueError(f"LoggerCfg.batch_rows must be ≥ 1, got {self.batch_rows}")
        if self.control_period <= 0:
            raise ValueError(f"LoggerCfg.control_period must be > 0, got {self.control_period}")


# --------------------------------------------------------------------------------------------------
# Recording setup
# --------------------------------------------------------------------------------------------------


def default_blueprint(joints: Sequence[int] = JOINT_GROUPS["balance"]) -> rrb.Blueprint:
    """3-D scene on the left; balance, dynamic-CoM and joint-tracking plots and the mode log on the right."""
    joint_tabs = [rrb.TimeSeriesView(origin=f"joints/{joint_label(j)}", name=joint_label(j)) for j in joints]
    plots: list[rrb.Container | rrb.View] = [
        rrb.TimeSeriesView(origin="truth", name="CoM height, foot forces, MoS"),
        rrb.TimeSeriesView(origin="dyncom", name="dynamic CoM rᴮ, ṙᴮ (heading frame)"),
        rrb.TimeSeriesView(origin="torques", name="joint torques and limits"),
        rrb.TimeSeriesView(origin="verdict", name="verdict"),
    ]
    if joint_tabs:
        plots.append(rrb.Tabs(*joint_tabs, name="joint tracking"))
    plots.append(rrb.TextLogView(origin="/", contents=["/control/**", "/dyncom/support_mode", "/events",
                                                               "/verdict/**", "/score/**"],
                                 name="modes and events"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="robot"),
            rrb.Vertical(*plots, row_shares=[2, 2, 2, 1, 2, 1][: len(plots)]),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def open_recording(
    *,
    rrd: str | pathlib.Path | None = None,
    serve: bool = False,
    grpc_port: int = 9876,
    grpc_host: str = "127.0.0.1",
    connect: str | None = None,
    recording_id: str | None = None,
    blueprint: rrb.Blueprint | None = None,
    application_id: str = "ddc",
) -> tuple[rr.RecordingStream, str | None]:
    """A new, non-global recording stream with the requested sinks and the default blueprint.

    Args:
        rrd: write the recording to this ``.rrd`` file.
        serve: host a gRPC server remote viewers connect to (``rerun --connect <uri>``).
        grpc_port: port of that server.
        grpc_host: address the server binds: loopback by default; ``0.0.0.0`` exposes it on every
            interface (only when asked: a viewer elsewhere on the network).
        connect: stream to a running viewer at this URL (e.g. ``rerun+http://127.0.0.1:9876/proxy``).
        recording_id: the recording id (a fresh one if None); streams with one id merge in a viewer.
        blueprint: the default layout; `default_blueprint` if None.
        application_id: the Rerun application id.

    Returns:
        The stream and the URI of the hosted server (None without ``serve``). With no sink at all the
        stream buffers in memory (see ``RecordingStream.memory_recording``).
    """
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    sinks: list[Any] = []
    uri: str | None = None
    if rrd is not None:
        sinks.append(rr.FileSink(pathlib.Path(rrd)))
    if serve:
        server = rr.GrpcServerSink(bind_ip=grpc_host, port=grpc_port)
        uri = server.uri
        sinks.append(server)
    if connect:
        sinks.append(rr.GrpcSink(connect))
    if sinks:
        rec.set_sinks(*sinks, default_blueprint=blueprint or default_blueprint())
    return rec, uri


# --------------------------------------------------------------------------------------------------
# The logger
# --------------------------------------------------------------------------------------------------

_Kind = Literal["transform", "point", "scalar"]


@dataclass
class _Column:
    kind: _Kind
    ticks: list[int] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)


class _Rows:
    """Fixed-size rows (one transform, point or scalar per entity and message): logged at once, or
    buffered per entity and sent with one ``send_columns`` call once ``batch`` rows have gathered."""

    def __init__(self, rec: rr.RecordingStream, batch: int) -> None:
        self.rec = rec
        self.batch = batch
        self.columns: dict[str, _Column] = {}
        self._index_key: tuple[tuple[int, ...], tuple[float, ...]] | None = None
        self._indexes: list[rr.TimeColumn] = []

    def add(self, path: str, kind: _Kind, value: Any, tick: int, sim_time: float) -> None:
        if self.batch == 1:  # the stream's time was set by the caller
            self.rec.log(path, _archetype(kind, value))
            return
        col = self.columns.get(path)
        if col is None:
            col = self.columns[path] = _Column(kind)
        col.ticks.append(tick)
        col.times.append(sim_time)
        col.values.append(value)
        if len(col.values) >= self.batch:
            self._send(path, col)

    def _send(self, path: str, col: _Column) -> None:
        # the entities of one message kind fill up together: build their shared index columns once
        key = (tuple(col.ticks), tuple(col.times))
        if self._index_key != key:
            self._index_key = key
            self._indexes = [rr.TimeColumn(TIMELINE_TICK, sequence=np.array(col.ticks, dtype=np.int64)),
                             rr.TimeColumn(TIMELINE_SIM, duration=_nanos(col.times))]
        self.rec.send_columns(path, indexes=self._indexes, columns=_columns(col.kind, col.values))
        col.ticks.clear()
        col.times.clear()
        col.values.clear()

    def flush(self) -> None:
        for path, col in self.columns.items():
            if col.values:
                self._send(path, col)


def _nanos(seconds: list[float]) -> npt.NDArray[np.timedelta64]:
    """Durations as nanoseconds, rounded like ``set_time`` does (the SDK's float path truncates)."""
    return np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def _archetype(kind: _Kind, value: Any) -> Any:
    if kind == "transform":
        return rr.Transform3D(translation=value[0], quaternion=value[1])
    if kind == "point":
        return rr.Points3D.from_fields(positions=[value])
    return rr.Scalars(value)


def _columns(kind: _Kind, values: list[Any]) -> Any:
    if kind == "transform":
        return rr.Transform3D.columns(translation=np.array([v[0] for v in values]),
                                      quaternion=np.array([v[1] for v in values]))
    if kind == "point":
        return rr.Points3D.columns(positions=np.array(values))
    return rr.Scalars.columns(scalars=np.array(values, dtype=np.float64))


class CallTiming:
    """Wall time of one kind of logger call (the recent ``maxlen`` samples kept for percentiles)."""

    def __init__(self, maxlen: int = 10_000) -> None:
        self.count = 0
        self.total_s = 0.0
        self.max_s = 0.0
        self.samples: collections.deque[float] = collections.deque(maxlen=maxlen)

    def add(self, seconds: float) -> None:
        self.count += 1
        self.total_s += seconds
        self.max_s = max(self.max_s, seconds)
        self.samples.append(seconds)

    def summary_ms(self) -> dict[str, float]:
        """count, mean, p50, p99 and max in milliseconds."""
        if not self.count:
            return {"count": 0.0, "mean": 0.0, "p50": 0.0, "p99": 0.0, "max": 0.0}
        s = np.asarray(self.samples) * 1e3
        return {"count": float(self.count), "mean": self.total_s / self.count * 1e3,
                "p50": float(np.percentile(s, 50)), "p99": float(np.percentile(s, 99)),
                "max": self.max_s * 1e3}


class RobotLogger:
    """Logs one robot's messages into a Rerun recording stream (see the module docstring for entities).

    Not thread-safe: one caller at a time (the view node serialises its subscription callbacks).

    Args:
        rec: the stream to log into; the caller sets its sinks (`open_recording`) and owns it.
        cfg: what to log.
        model: the MuJoCo plant whose kinematics and meshes are drawn (the default plant, visual meshes
            on, if None). It must have the SimTruth's qpos layout.
    """

    def __init__(self, rec: rr.RecordingStream, cfg: LoggerCfg | None = None, *,
                 model: mujoco.MjModel | None = None) -> None:
        self.rec = rec
        self.cfg = cfg or LoggerCfg()
        self.model = model if model is not None else plant.build_model(plant.PlantCfg(visual_meshes=True))
        self._data = mujoco.MjData(self.model)
        self.mass = float(np.sum(self.model.body_mass))
        self.joints = resolve_joints(self.cfg.joints)
        self._joint_paths = [f"joints/{joint_label(j)}" for j in self.joints]
        self._dyncom = DynamicCom()
        self._rows = _Rows(rec, self.cfg.batch_rows)
        self.timing: dict[str, CallTiming] = collections.defaultdict(CallTiming)
        """Wall time per call kind: ``truth``, ``lowstate``, ``lowcmd``, ``control``, ``static``."""
        self._now: tuple[int, float] = (0, 0.0)
        self._mode: str | None = None
        self._mode_ids = dict(MODE_IDS)
        self._command: str | None = None
        self._support: str | None = None
        self._episode: str | None = None

        meshes = body_meshes(self.model) if self.cfg.meshes else []
        self._with_meshes = bool(meshes)
        if meshes:
            self.bodies = [m.body for m in meshes]
            self._body_ids = np.array([m.body_id for m in meshes], dtype=np.int64)
        else:  # every body but the world, for the stick figure
            self.bodies = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b)
                           for b in range(1, self.model.nbody)]
            self._body_ids = np.arange(1, self.model.nbody, dtype=np.int64)
        self._body_paths = [f"world/robot/{b}" for b in self.bodies]
        parents = self.model.body_parentid[self._body_ids]
        self._bones = [(int(p), int(b)) for p, b in zip(parents, self._body_ids) if p > 0]

        start = time.perf_counter()
        self._log_static(meshes)
        self.torques = TorquePlot(self)
        self._ghost: ReferenceGhost | None = None
        self.timing["static"].add(time.perf_counter() - start)

    # -- static ---------------------------------------------------------------------------------

    def _log_static(self, meshes: list[BodyMesh]) -> None:
        rec = self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        half = 3.0
        rec.log("world/floor", rr.Mesh3D(
            vertex_positions=[[-half, -half, FLOOR_Z], [half, -half, FLOOR_Z], [half, half, FLOOR_Z],
                              [-half, half, FLOOR_Z]],
            triangle_indices=[[0, 1, 2], [0, 2, 3]],
            vertex_normals=[[0.0, 0.0, 1.0]] * 4,
            albedo_factor=_COLOR_FLOOR,
        ), static=True)
        for mesh, path in zip(meshes, self._body_paths):
            rec.log(path, rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.triangles,
                                    vertex_normals=mesh.normals, vertex_colors=mesh.colors), static=True)
        # styling that never changes, so per-tick rows carry positions / values only
        rec.log("world/com", rr.Points3D.from_fields(radii=0.025, colors=_COLOR_COM, labels="CoM",
                                                     show_labels=False), static=True)
        rec.log("world/com_ground", rr.Points3D.from_fields(radii=0.015, colors=_COLOR_COM_GROUND),
                static=True)
        rec.log("world/capture_point", rr.Points3D.from_fields(radii=0.02, colors=_COLOR_CP,
                                                               labels="ξ", show_labels=False), static=True)
        for name, color in (("com_z", _COLOR_COM), ("mos", _COLOR_CP)):
            rec.log(f"truth/{name}", rr.SeriesLines(names=name, colors=color), static=True)
        rec.log("truth/foot_force/left", rr.SeriesLines(names="left Fz", colors=(220, 120, 40)), static=True)
        rec.log("truth/foot_force/right", rr.SeriesLines(names="right Fz", colors=(60, 140, 220)),
                static=True)
        for path in self._joint_paths:
            rec.log(f"{path}/q", rr.SeriesLines(names="q", colors=(40, 120, 230)), static=True)
            rec.log(f"{path}/q_target", rr.SeriesLines(names="q target", colors=(230, 130, 30)), static=True)
        for name in ("r_x", "r_y", "rdot_x", "rdot_y"):
            rec.log(f"dyncom/{name}", rr.SeriesLines(names=name), static=True)

    # -- time -----------------------------------------------------------------------------------

    @property
    def now(self) -> tuple[int, float]:
        """(tick, sim_time) of the latest message logged."""
        return self._now

    def _set_time(self, tick: int, sim_time: float) -> tuple[int, float]:
        self.rec.set_time(TIMELINE_TICK, sequence=tick)
        self.rec.set_time(TIMELINE_SIM, duration=sim_time)
        self._now = (tick, sim_time)
        return tick, sim_time

    # -- per message ----------------------------------------------------------------------------

    def log_truth(self, truth: SimTruth, *, tick: int | None = None, sim_time: float | None = None) -> None:
        """One control tick of ground truth: body poses, CoM, capture point, support, balance series.

        Args:
            truth: the sample; its ``sim_time`` and ``tick`` place it on the timelines.
            tick: override the ``tick`` timeline value.
            sim_time: override the ``sim_time`` timeline value (s).
        """
        start = time.perf_counter()
        t, s = self._set_time(int(truth.tick) if tick is None else tick,
                              float(truth.sim_time) if sim_time is None else sim_time)
        rows, rec = self._rows, self.rec
        if truth.episode_id != self._episode:
            self._episode = truth.episode_id
            rec.log("events", rr.TextLog(f"episode {truth.episode_id or '(unnamed)'}", level="INFO"))

        data = self._data
        data.qpos[:] = truth.qpos
        mujoco.mj_kinematics(self.model, data)
        pos = data.xpos[self._body_ids]
        quat_xyzw = data.xquat[self._body_ids][:, [1, 2, 3, 0]]
        if self._with_meshes:
            for path, p, q in zip(self._body_paths, pos, quat_xyzw):
                rows.add(path, "transform", (p, q), t, s)
        else:
            rec.log("world/skeleton", rr.LineStrips3D(
                [[data.xpos[a], data.xpos[b]] for a, b in self._bones], radii=0.01, colors=(90, 90, 100)))

        com = np.asarray(truth.com_pos, dtype=np.float64)
        xi = capture_point(com, truth.com_vel)
        rows.add("world/com", "point", com, t, s)
        rows.add("world/com_ground", "point", np.array([com[0], com[1], _ON_FLOOR]), t, s)
        rows.add("world/capture_point", "point", np.array([xi[0], xi[1], _ON_FLOOR]), t, s)
        if self.cfg.keypoints:
            rec.log("world/keypoints", rr.Points3D(truth.keypoint_pos, radii=0.012, colors=_COLOR_KEYPOINT))

        contact = contact_mask(truth.foot_force_z, self.mass)
        polys = foot_polygons(truth.foot_pos, truth.foot_quat)
        hull = support_polygon(polys, contact)
        if len(hull) >= 3:
            rec.log("world/support/polygon", rr.LineStrips3D([_closed(hull)], radii=0.004,
                                                             colors=_COLOR_SUPPORT))
            rows.add("truth/mos", "scalar", feet.signed_distance_to_polygon(xi, hull), t, s)
        else:
            rec.log("world/support/polygon", rr.LineStrips3D([]))
        rec.log("world/support/feet", rr.LineStrips3D(
            [_closed(polys[i][:, :2]) for i in range(2) if contact[i]], radii=0.002, colors=_COLOR_FOOT))

        rows.add("truth/com_z", "scalar", float(com[2]), t, s)
        rows.add("truth/foot_force/left", "scalar", float(truth.foot_force_z[0]), t, s)
        rows.add("truth/foot_force/right", "scalar", float(truth.foot_force_z[1]), t, s)
        self.timing["truth"].add(time.perf_counter() - start)

    def log_lowstate(self, st: LowState, *, sim_time: float | None = None,
                     tick: int | None = None) -> DynComResult:
        """Measured joint positions of the selected joints and the on-board dynamic CoM.

        Args:
            st: the robot's state; its ``tick`` (ms robot clock) gives ``sim_time`` unless overridden.
            sim_time: override the time (s).
            tick: override the control tick (default ``round(sim_time / control_period)``).

        Returns:
            The `DynComResult` computed from ``st`` (encoders, gyro, IMU quaternion only).
        """
        start = time.perf_counter()
        s = float(st.tick) * 1e-3 if sim_time is None else float(sim_time)
        t = round(s / self.cfg.control_period) if tick is None else tick
        self._set_time(t, s)
        rows = self._rows
        n = g1.NUM_DOF
        q = np.asarray(st.q[:n], dtype=np.float64)
        for j, path in zip(self.joints, self._joint_paths):
            rows.add(f"{path}/q", "scalar", float(q[j]), t, s)
        res = self._dyncom.compute(q, np.asarray(st.dq[:n], dtype=np.float64),
                                   np.asarray(st.imu_gyroscope, dtype=np.float64),
                                   np.asarray(st.imu_quaternion, dtype=np.float64))
        rows.add("dyncom/r_x", "scalar", float(res.r_h[0]), t, s)
        rows.add("dyncom/r_y", "scalar", float(res.r_h[1]), t, s)
        rows.add("dyncom/rdot_x", "scalar", float(res.rdot_h[0]), t, s)
        rows.add("dyncom/rdot_y", "scalar", float(res.rdot_h[1]), t, s)
        rows.add("dyncom/support", "scalar", float(SUPPORT_IDS[res.support_mode]), t, s)
        self.torques.log(st, t, s)
        if res.support_mode != self._support:
            self._support = res.support_mode
            self.rec.log("dyncom/support_mode", rr.TextLog(f"support: {res.support_mode}", level="INFO"))
        self.timing["lowstate"].add(time.perf_counter() - start)
        return res

    def log_lowcmd(self, cmd: LowCmd, *, sim_time: float | None = None, tick: int | None = None) -> None:
        """Commanded joint positions of the selected joints, and the command's state on transitions.

        A LowCmd carries no clock: it is placed at the latest time seen (the state it answers) unless
        ``sim_time`` / ``tick`` are given.
        """
        start = time.perf_counter()
        t, s = self._now
        if sim_time is not None:
            s = float(sim_time)
            t = round(s / self.cfg.control_period) if tick is None else tick
        elif tick is not None:
            t = tick
        self._set_time(t, s)
        q = np.asarray(cmd.q[: g1.NUM_DOF], dtype=np.float64)
        for j, path in zip(self.joints, self._joint_paths):
            self._rows.add(f"{path}/q_target", "scalar", float(q[j]), t, s)
        mode = command_mode(cmd)
        if mode != self._command:
            self._command = mode
            level = "WARN" if mode != "position" else "INFO"
            self.rec.log("control/command", rr.TextLog(f"command: {mode}", level=level))
        self.timing["lowcmd"].add(time.perf_counter() - start)

    def log_reference(self, reference: Reference, frame: int) -> None:
        """The reference pose at ``frame`` as a translucent ghost, at the time of the latest message."""
        if self._ghost is None:
            self._ghost = ReferenceGhost(self)
        self._ghost.log(reference, frame, *self._now)

    def log_control(self, mode: str, *, sim_time: float | None = None, tick: int | None = None) -> None:
        """The controller's mode (``wait``, ``ramp``, ``hold``, ``policy``, ``damping``, or any other name):
        a numeric series every call, a text entry on each transition. Placed like `log_lowcmd`."""
        start = time.perf_counter()
        t, s = self._now
        if sim_time is not None:
            s = float(sim_time)
            t = round(s / self.cfg.control_period) if tick is None else tick
        elif tick is not None:
            t = tick
        self._set_time(t, s)
        code = self._mode_ids.setdefault(mode, max(self._mode_ids.values(), default=-1) + 1)
        self._rows.add("control/mode_id", "scalar", float(code), t, s)
        if mode != self._mode:
            self._mode = mode
            level = "WARN" if mode == "damping" else "INFO"
            self.rec.log("control/mode", rr.TextLog(f"mode: {mode}", level=level))
        self.timing["control"].add(time.perf_counter() - start)

    # -- lifetime -------------------------------------------------------------------------------

    def timing_summary(self) -> dict[str, dict[str, float]]:
        """Per call kind: count, mean, p50, p99, max wall time (ms)."""
        return {name: t.summary_ms() for name, t in self.timing.items()}

    def flush(self) -> None:
        """Send buffered rows and flush the stream (blocks until the sinks have the data)."""
        self._rows.flush()
        self.rec.flush()

    def close(self) -> None:
        """Flush; the stream itself stays open (its owner disconnects it)."""
        self.flush()

    def __enter__(self) -> RobotLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
