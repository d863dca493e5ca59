"""The Rerun view: a real MuJoCo run logged into an .rrd, read back with rerun's own reader.

The logger tests need no Zenoh. One node test runs `view_cli.run` on a real (single, loopback-free)
Zenoh session and publishes into it.
"""

from __future__ import annotations

import dataclasses
import pathlib
import threading
import time
import uuid

import mujoco
import numpy as np
import pytest

from ddc.controller.dyncom import DynamicCom
from ddc.robot import feet, g1
from ddc.schemas.messages import LowCmd, LowState, SimTruth
from ddc.scorer.viewer import cli as view_cli
from ddc.scorer.viewer import rerun_view as rv
from ddc.sim_worker.env import BandCfg, EnvCfg, SimEnv, lowcmd_from_targets

TICKS = 50


@dataclasses.dataclass(frozen=True)
class Run:
    truths: list[SimTruth]
    states: list[LowState]
    cmd: LowCmd
    model: mujoco.MjModel


@pytest.fixture(scope="module")
def sim_run() -> Run:
    """50 control ticks of the G1 holding the default pose, held upright by the gantry band."""
    env = SimEnv(EnvCfg(band=BandCfg(enabled=True)))
    cmd = lowcmd_from_targets(g1.DEFAULT_POSE, np.zeros(g1.NUM_DOF), g1.KP, g1.KD, np.zeros(g1.NUM_DOF),
                              mode_machine=g1.MODE_MACHINE_G1_29)
    truths, states = [], []
    for _ in range(TICKS):
        assert env.control_tick(cmd)
        truths.append(env.truth())
        states.append(env.lowstate())
    return Run(truths, states, cmd, env.model)


def _log_run(run: Run, path: pathlib.Path, cfg: rv.LoggerCfg) -> rv.RobotLogger:
    rec, uri = rv.open_recording(rrd=path, recording_id=str(uuid.uuid4()))
    assert uri is None
    logger = rv.RobotLogger(rec, cfg)
    for i, (truth, state) in enumerate(zip(run.truths, run.states)):
        logger.log_truth(truth)
        logger.log_lowstate(state)
        logger.log_lowcmd(run.cmd)
        logger.log_control("hold" if i < 20 else "policy")
    logger.close()
    rec.disconnect()
    return logger


@pytest.fixture(scope="module", params=[1, 7], ids=["immediate", "batched"])
def logged(request: pytest.FixtureRequest, sim_run: Run,
           tmp_path_factory: pytest.TempPathFactory) -> tuple[rv.RobotLogger, rv.RrdContents]:
    """The run logged with every row sent at once, and with rows batched 7 at a time (50 is not a
    multiple of 7: the last rows only reach the file through the final flush)."""
    path = tmp_path_factory.mktemp("rrd") / f"view_{request.param}.rrd"
    logger = _log_run(sim_run, path, rv.LoggerCfg(batch_rows=request.param, joints=("balance", "waist_yaw")))
    return logger, rv.read_rrd(path)


def test_static_geometry_is_logged_once(logged: tuple[rv.RobotLogger, rv.RrdContents],
                                        sim_run: Run) -> None:
    logger, rrd = logged
    assert {"world", "world/floor"} <= set(rrd.static)
    meshes = rv.body_meshes(sim_run.model)
    assert len(meshes) == 35 and len(logger.bodies) == 35
    pelvis_mesh = next(m for m in meshes if m.body == "pelvis")
    for mesh in meshes:
        table = rrd.static[f"world/robot/{mesh.body}"]
        assert table.num_rows == 1
        verts = np.asarray(table.column("Mesh3D:vertex_positions").to_pylist()[0])
        assert verts.shape == mesh.vertices.shape
        assert f"world/robot/{mesh.body}" not in rrd.temporal or "Mesh3D:vertex_positions" not in \
            rrd.temporal[f"world/robot/{mesh.body}"].column_names
    # the pelvis mesh sits in the pelvis frame: the geom's local pose applied to MuJoCo's mesh frame
    m = sim_run.model
    gid = next(g for g in range(m.ngeom) if m.geom_group[g] == 1 and m.geom_bodyid[g] == pelvis_mesh.body_id)
    mid = m.geom_dataid[gid]
    v0 = m.mesh_vert[m.mesh_vertadr[mid]]
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.geom_quat[gid])
    np.testing.assert_allclose(pelvis_mesh.vertices[0], m.geom_pos[gid] + R.reshape(3, 3) @ v0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(pelvis_mesh.normals, axis=1), 1.0, atol=1e-4)


def test_every_tick_is_on_both_timelines(logged: tuple[rv.RobotLogger, rv.RrdContents],
                                         sim_run: Run) -> None:
    _, rrd = logged
    ticks = [t.tick for t in sim_run.truths]
    expected = [
        *(f"world/robot/{b}" for b in ("pelvis", "torso_link", "left_ankle_roll_link", "right_rubber_hand")),
        "world/com", "world/com_ground", "world/capture_point", "world/support/polygon", "world/support/feet",
        "world/keypoints", "truth/com_z", "truth/foot_force/left", "truth/foot_force/right", "truth/mos",
        "joints/left_knee/q", "joints/left_knee/q_target", "joints/waist_yaw/q", "joints/right_ankle_roll/q",
        "dyncom/r_x", "dyncom/r_y", "dyncom/rdot_x", "dyncom/rdot_y", "dyncom/support", "control/mode_id",
    ]
    for entity in expected:
        table = rrd.temporal[entity]
        assert table.num_rows == TICKS, entity
        assert table.column("tick").to_pylist() == ticks, entity
        np.testing.assert_allclose(rv.time_values(table), [t.sim_time for t in sim_run.truths], atol=1e-9,
                                   err_msg=entity)
    # only the selected joints are plotted
    assert "joints/left_shoulder_pitch/q" not in rrd.temporal
    assert sum(e.startswith("joints/") and e.endswith("/q") for e in rrd.temporal) == 11


def test_logged_values_equal_the_messages(logged: tuple[rv.RobotLogger, rv.RrdContents],
                                          sim_run: Run) -> None:
    _, rrd = logged
    truths = sim_run.truths
    com = np.array([t.com_pos for t in truths])
    np.testing.assert_allclose(rv.vec3_values(rrd.temporal["world/com"], "Points3D:positions"), com, atol=1e-6)
    np.testing.assert_allclose(rv.scalar_values(rrd.temporal["truth/com_z"]), com[:, 2], atol=1e-9)
    xi = np.array([t.com_pos[:2] + t.com_vel[:2] / np.sqrt(9.81 / t.com_pos[2]) for t in truths])
    cp = rv.vec3_values(rrd.temporal["world/capture_point"], "Points3D:positions")
    np.testing.assert_allclose(cp[:, :2], xi, atol=1e-6)
    np.testing.assert_allclose(rv.scalar_values(rrd.temporal["truth/foot_force/right"]),
                               [t.foot_force_z[1] for t in truths])

    # body poses from the logger's own forward kinematics agree with the sim's
    pelvis = rrd.temporal["world/robot/pelvis"]
    np.testing.assert_allclose(rv.vec3_values(pelvis, "Transform3D:translation"),
                               [t.qpos[0:3] for t in truths], atol=1e-6)
    quat_xyzw = np.array([row[0] for row in pelvis.column("Transform3D:quaternion").to_pylist()])
    np.testing.assert_allclose(quat_xyzw, [np.roll(t.base_quat, -1) for t in truths], atol=1e-6)
    foot = rv.vec3_values(rrd.temporal["world/robot/left_ankle_roll_link"], "Transform3D:translation")
    np.testing.assert_allclose(foot, [t.foot_pos[0] for t in truths], atol=1e-6)

    # joints: measured from LowState, target from LowCmd
    knee = g1.JOINT_INDEX["left_knee_joint"]
    np.testing.assert_allclose(rv.scalar_values(rrd.temporal["joints/left_knee/q"]),
                               [s.q[knee] for s in sim_run.states], atol=1e-6)
    np.testing.assert_allclose(rv.scalar_values(rrd.temporal["joints/left_knee/q_target"]),
                               g1.DEFAULT_POSE[knee], atol=1e-6)

    # dynamic CoM: the on-board reconstruction from the very LowStates
    dyn = DynamicCom()
    expect = np.array([dyn.compute(s.q[:29], s.dq[:29], s.imu_gyroscope, s.imu_quaternion).obs
                       for s in sim_run.states])
    for k, name in enumerate(("r_x", "r_y", "rdot_x", "rdot_y")):
        np.testing.assert_allclose(rv.scalar_values(rrd.temporal[f"dyncom/{name}"]), expect[:, k], atol=1e-9)


def test_support_polygon_is_the_hull_of_both_soles_in_double_support(
        logged: tuple[rv.RobotLogger, rv.RrdContents], sim_run: Run) -> None:
    _, rrd = logged
    mg = float(np.sum(sim_run.model.body_mass)) * 9.81
    assert all((t.foot_force_z > 0.05 * mg).all() for t in sim_run.truths)  # the band holds it in double support
    strips = rrd.temporal["world/support/polygon"].column("LineStrips3D:strips").to_pylist()
    last = sim_run.truths[-1]
    hull = feet.convex_hull_xy(rv.foot_polygons(last.foot_pos, last.foot_quat).reshape(-1, 3))
    poly = np.asarray(strips[-1][0])
    np.testing.assert_allclose(poly[0], poly[-1])  # closed
    np.testing.assert_allclose(poly[:-1, :2], hull, atol=1e-6)
    assert np.all(np.abs(poly[:, 2]) < 0.01)  # on the floor
    feet_strips = rrd.temporal["world/support/feet"].column("LineStrips3D:strips").to_pylist()
    assert all(len(row) == 2 for row in feet_strips)
    mos = rv.scalar_values(rrd.temporal["truth/mos"])
    xi = rv.capture_point(last.com_pos, last.com_vel)
    assert mos[-1] == pytest.approx(feet.signed_distance_to_polygon(xi, hull), abs=1e-9)


def test_modes_are_logged_on_transitions(logged: tuple[rv.RobotLogger, rv.RrdContents]) -> None:
    logger, rrd = logged
    assert rrd.temporal["control/mode"].column("TextLog:text").to_pylist() == [["mode: hold"], ["mode: policy"]]
    assert rrd.temporal["control/mode"].column("tick").to_pylist() == [1, 21]
    codes = rv.scalar_values(rrd.temporal["control/mode_id"])
    assert set(codes[:20]) == {rv.MODE_IDS["hold"]} and set(codes[20:]) == {rv.MODE_IDS["policy"]}
    assert rrd.temporal["control/command"].column("TextLog:text").to_pylist() == [["command: position"]]
    assert rrd.temporal["dyncom/support_mode"].num_rows == 1
    assert rv.scalar_values(rrd.temporal["dyncom/support"]).tolist() == [rv.SUPPORT_IDS["double"]] * TICKS
    assert rrd.temporal["events"].num_rows == 1
    # every call is timed
    timing = logger.timing_summary()
    for kind in ("truth", "lowstate", "lowcmd", "control"):
        assert timing[kind]["count"] == TICKS
        assert 0 < timing[kind]["p50"] <= timing[kind]["max"]


def test_stick_figure_without_meshes(sim_run: Run, tmp_path: pathlib.Path) -> None:
    path = tmp_path / "sticks.rrd"
    rec, _ = rv.open_recording(rrd=path)
    logger = rv.RobotLogger(rec, rv.LoggerCfg(meshes=False, keypoints=False, joints=()))
    for truth in sim_run.truths[:3]:
        logger.log_truth(truth)
    airborne = dataclasses.replace(sim_run.truths[3], foot_force_z=np.zeros(2))  # no foot supports
    logger.log_truth(airborne)
    logger.close()
    rec.disconnect()
    rrd = rv.read_rrd(path)
    assert not any(e.startswith("world/robot/") for e in rrd.entities())
    assert rrd.temporal["world/skeleton"].num_rows == 4
    strips = rrd.temporal["world/support/polygon"].column("LineStrips3D:strips").to_pylist()
    assert [len(row) for row in strips] == [1, 1, 1, 0]
    assert rrd.temporal["truth/mos"].num_rows == 3  # no margin without a base of support
    assert "world/keypoints" not in rrd.temporal
    assert not any(e.startswith("joints/") for e in rrd.entities())


# -- pure helpers ------------------------------------------------------------------------------------


def test_capture_point_and_contact() -> None:
    np.testing.assert_allclose(rv.capture_point([0.1, 0.0, 0.981], [0.5, -0.2, 0.3]),
                               [0.1 + 0.5 / np.sqrt(10.0), -0.2 / np.sqrt(10.0)])
    np.testing.assert_allclose(rv.capture_point([0.1, 0.2, 0.0], [1.0, 1.0, 0.0]), [0.1, 0.2])
    mass = 30.0
    threshold = 0.05 * mass * 9.81
    assert rv.contact_mask([threshold + 0.1, threshold - 0.1], mass).tolist() == [True, False]


def test_support_polygon_per_contact_mask() -> None:
    pos = np.array([[0.0, 0.1, feet.SOLE_HEIGHT], [0.0, -0.1, feet.SOLE_HEIGHT]])
    quat = np.array([[1.0, 0.0, 0.0, 0.0]] * 2)
    polys = rv.foot_polygons(pos, quat)
    assert polys.shape == (2, 4, 3)
    np.testing.assert_allclose(polys[:, :, 2], 0.0, atol=1e-12)  # soles flat on the floor
    assert rv.support_polygon(polys, [False, False]).shape == (0, 2)
    left = rv.support_polygon(polys, [True, False])
    assert len(left) == 4 and np.all(left[:, 1] > 0.05)
    both = rv.support_polygon(polys, [True, True])
    assert len(both) == 4  # heels and toes of the two feet
    assert both[:, 1].max() == pytest.approx(0.13) and both[:, 1].min() == pytest.approx(-0.13)


def test_command_mode() -> None:
    z = np.zeros(g1.NUM_DOF)
    position = lowcmd_from_targets(z, z, g1.KP, g1.KD, z, mode_machine=5)
    damping = lowcmd_from_targets(z, z, z, np.ones(g1.NUM_DOF), z, mode_machine=5)
    disabled = lowcmd_from_targets(z, z, g1.KP, g1.KD, z, mode_machine=5, enable=False)
    assert [rv.command_mode(c) for c in (position, damping, disabled)] == ["position", "damping", "disabled"]


def test_joint_selection() -> None:
    assert rv.resolve_joints(["all"]) == tuple(range(29))
    assert rv.resolve_joints(["left_knee", "right_knee_joint", "left_knee"]) == (3, 9)
    assert len(rv.resolve_joints(["balance"])) == 10
    with pytest.raises(ValueError, match="unknown joint"):
        rv.resolve_joints(["left_elbowz"])
    with pytest.raises(ValueError, match="batch_rows"):
        rv.LoggerCfg(batch_rows=0)


def test_default_blueprint_builds() -> None:
    assert rv.default_blueprint() is not None
    assert rv.default_blueprint(()) is not None


# -- the node ----------------------------------------------------------------------------------------


def test_view_cfg_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    cfg = view_cli.ViewCfg()
    assert cfg.serve and cfg.logger_cfg() == rv.LoggerCfg()
    with pytest.raises(ValueError):
        view_cli.ViewCfg(joints=("nope",))
    assert view_cli.main(["--help"]) == 0
    assert "--max-rate-hz" in capsys.readouterr().out
    assert view_cli.main(["--no-serve"]) == 2  # nothing would see the view
    assert "give --rrd, --serve or --connect" in capsys.readouterr().err


def test_rate_limit_thins_on_the_message_clock() -> None:
    limit = view_cli._RateLimit(50.0)
    passed = [t for t in np.arange(0.0, 0.1, 0.002) if limit(float(t))]
    np.testing.assert_allclose(passed, [0.0, 0.02, 0.04, 0.06, 0.08], atol=1e-9)
    assert limit(0.0)  # the clock jumped back: a reset passes at once
    assert all(view_cli._RateLimit(0.0)(0.0) for _ in range(3))


def test_node_logs_what_is_published(sim_run: Run, tmp_path: pathlib.Path) -> None:
    from ddc.runtime.session import ZenohCfg, open_session
    from ddc.runtime.topics import Node

    path = tmp_path / "node.rrd"
    cfg = view_cli.ViewCfg(robot="viewtest", rrd=path, serve=False, max_rate_hz=0.0, meshes=False,
                           joints=("left_knee",))
    stop, ready = threading.Event(), threading.Event()
    result: list[view_cli.ViewSummary] = []
    n = 10
    with open_session(ZenohCfg(connect=(), listen=())) as session:
        worker = threading.Thread(target=lambda: result.append(view_cli.run(cfg, session, stop=stop, ready=ready)))
        worker.start()
        assert ready.wait(30.0)
        with Node(session, robot="viewtest") as pub:
            for truth, state in zip(sim_run.truths[:n], sim_run.states[:n]):
                pub.publish("truth", truth)
                pub.publish("lowstate", state)
                pub.publish("lowcmd", sim_run.cmd)
            time.sleep(0.5)  # same-session delivery is immediate; leave Zenoh's callback threads time
        stop.set()
        worker.join(30.0)
    assert result, "view_cli.run did not return"
    summary = result[0]
    assert summary.logged == {"truth": n, "lowstate": n, "lowcmd": n}
    assert not summary.dropped and not summary.handler_errors
    rrd = rv.read_rrd(path)
    assert rrd.temporal["world/com"].num_rows == n
    assert rrd.temporal["joints/left_knee/q_target"].num_rows == n
    np.testing.assert_allclose(rv.vec3_values(rrd.temporal["world/com"], "Points3D:positions"),
                               [t.com_pos for t in sim_run.truths[:n]], atol=1e-6)


def _listen_addresses(port: int) -> set[str]:
    """Local addresses of the TCP sockets listening on ``port`` (IPv4 and IPv6), from /proc/net."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, hexport = local.split(":")
                if state == "0A" and int(hexport, 16) == port:  # 0A: LISTEN
                    found.add("loopback" if addr in ("0100007F", "00000000000000000000000001000000")
                              else "any" if set(addr) == {"0"} else addr)
    return found


def test_the_grpc_server_listens_on_loopback_unless_asked() -> None:
    from ddc.runtime.session import free_tcp_port

    assert view_cli.ViewCfg().grpc_host == "127.0.0.1"
    for host, expect in (("127.0.0.1", {"loopback"}), ("0.0.0.0", {"any"})):
        port = free_tcp_port()
        rec, uri = rv.open_recording(serve=True, grpc_port=port, grpc_host=host)
        try:
            assert uri is not None and str(port) in uri
            assert _listen_addresses(port) == expect, host
        finally:
            rec.disconnect()
