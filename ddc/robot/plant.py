"""The MuJoCo plant of the G1, built from the shipped URDF with ``mujoco.MjSpec`` (no hand-copied XML).

What the URDF lacks and this module adds (docs/robot.md §2):

- a free joint on the pelvis and a floor;
- rotor armature per motor type on each joint (`g1.ARMATURE`);
- one torque actuator per joint, limited to the joint's effort. The actuator's affine bias carries the
  PD gains of the current ``LowCmd`` (``biasprm = [0, −kp, −kd]``, ``ctrl = tau_ff + kp q* + kd dq*``), so
  the force is exactly ``clip(tau_ff + kp (q* − q) + kd (dq* − dq), ±effort)`` of docs/robot.md §2, applied at
  every physics step by MuJoCo itself, and the implicit-in-velocity integrator treats the ``−kd·dq``
  term implicitly (stable at 5 ms with any sane gain). `set_motor_command` writes one command;
- contact: only the four foot spheres per foot (URDF collision) touch the floor with condim 3 and
  rubber-on-floor friction; the link collision meshes collide with the floor and the feet (so a fall lands
  on the body) and, with ``self_collision=True``, with each other;
- a pelvis IMU site (at the URDF ``imu_in_pelvis`` frame) with orientation, gyro and accelerometer
  sensors, and one touch sensor per foot whose box site encloses the foot's spheres;
- timestep 5 ms and the ``implicitfast`` integrator.

The compiled model is cached per `PlantCfg` (building parses ~30 STL meshes, about half a second).

``PlantCfg.mjcf`` hosts another G1 model instead (``ddc sim --plant.mjcf PATH``): any MJCF whose 29
hinge joints carry the Unitree names (and whose bodies carry the URDF's link names), e.g. Unitree's own
``g1_29dof.xml`` — a second, independently authored plant for sim2sim scoring. The mapping is checked at
load with one clear error naming what is missing; the model keeps its own geometry, inertias and contacts,
its actuators and sensors are replaced by this module's (the same torque actuators with the PD bias, IMU
and foot sensors), a free joint and a floor are added where it has none. Its joints may come in any
order: `PlantIndex` maps the canonical qpos / qvel (motor order) onto the model's.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np
import numpy.typing as npt

from ddc.robot import assets, g1

IMU_SITE = "imu"
SENSOR_IMU_QUAT = "imu_quat"
SENSOR_IMU_GYRO = "imu_gyro"
SENSOR_IMU_ACC = "imu_acc"
FOOT_TOUCH_SENSORS = ("left_foot_touch", "right_foot_touch")
FLOOR_GEOM = "floor"

# contype/conaffinity bits: bit 0 = ground & feet, bit 1 = body meshes
_GROUND = 1
_BODY = 2
COLLISION_GROUP = 3
"""Geom group of collision geoms (hidden in viewers by default); visuals are group 1."""


@dataclass(frozen=True, kw_only=True)
class PlantCfg:
    """How to build the MuJoCo plant."""

    timestep: float = 0.005
    """Physics step (s); the control tick is 4 steps (20 ms, 50 Hz)."""
    integrator: Literal["implicitfast", "implicit", "euler", "rk4"] = "implicitfast"
    """MuJoCo integrator; implicit-in-velocity integrates the motor damping implicitly."""
    foot_friction: float = 1.0
    """Sliding friction of the foot spheres (rubber on floor)."""
    floor_friction: float = 1.0
    """Sliding friction of the floor."""
    self_collision: bool = False
    """Let link collision meshes collide with each other (costlier; off for training and scoring)."""
    visual_meshes: bool = True
    """Keep the URDF visual meshes (for viewers and Rerun); collision is unaffected."""
    mjcf: str = ""
    """Host this G1 MJCF file instead of the shipped URDF: its joints must carry the Unitree names (checked
    at load); its own geometry, inertias and contacts are kept; empty: the URDF plant."""

    def __post_init__(self) -> None:
        if not 0.0 < self.timestep <= 0.02:
            raise ValueError(f"PlantCfg.timestep must be in (0, 0.02] s, got {self.timestep}")
        if self.foot_friction <= 0 or self.floor_friction <= 0:
            raise ValueError("PlantCfg frictions must be positive")


def _urdf_for_mujoco(cfg: PlantCfg) -> str:
    """The URDF text with mesh paths made local and a MuJoCo compiler block added."""
    text = assets.urdf_text().replace(assets.PACKAGE_PREFIX, "")
    compiler = (
        f'<mujoco><compiler meshdir="{assets.mesh_dir()}" fusestatic="false" '
        f'discardvisual="{"false" if cfg.visual_meshes else "true"}" strippath="false"/></mujoco>'
    )
    head = text.index(">", text.index("<robot")) + 1
    return text[:head] + compiler + text[head:]


class PlantError(ValueError):
    """A model that cannot be the G1 plant (a hosted MJCF whose names do not map), named in one line."""


def _mjcf_spec(cfg: PlantCfg) -> mujoco.MjSpec:
    """A foreign G1 MJCF, checked against the Unitree names and stripped of its actuators and sensors."""
    import pathlib

    path = pathlib.Path(cfg.mjcf)
    if not path.is_file():
        raise PlantError(f"--plant.mjcf {path}: no such file")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with a multi-line message
        raise PlantError(f"--plant.mjcf {path}: not a loadable MJCF ({str(exc).splitlines()[0]})") from None
    joints = {j.name: j for j in spec.joints}
    missing = [n for n in g1.JOINT_NAMES if n not in joints]
    if missing:
        raise PlantError(f"--plant.mjcf {path}: no joint named {', '.join(missing)} ({len(missing)} of the 29 "
                         f"Unitree joint names missing; the model has {sorted(joints)[:8]}...)")
    not_hinge = [n for n in g1.JOINT_NAMES if joints[n].type != mujoco.mjtJoint.mjJNT_HINGE]
    if not_hinge:
        raise PlantError(f"--plant.mjcf {path}: joint(s) {', '.join(not_hinge)} are not hinges")
    bodies = {b.name for b in spec.bodies}
    need = (g1.ROOT_BODY, g1.IMU_BODY, "torso_link", *g1.FOOT_BODIES, *g1.CRITIC_BODIES, *g1.KEYPOINT_BODIES)
    lacking = sorted({b for b in need if b not in bodies})
    if lacking:
        raise PlantError(f"--plant.mjcf {path}: no body named {', '.join(lacking)} (the G1 URDF's link names)")
    extra = [j.name or "(unnamed)" for j in spec.joints
             if j.name not in g1.JOINT_NAMES and j.type != mujoco.mjtJoint.mjJNT_FREE]
    if extra:
        raise PlantError(f"--plant.mjcf {path}: joints beyond the 29 of the G1: {', '.join(extra)}")
    pelvis = spec.body(g1.ROOT_BODY)
    free = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) > 1 or (free and free[0].parent.name != g1.ROOT_BODY):
        raise PlantError(f"--plant.mjcf {path}: the only free joint must be the pelvis's")
    if free:
        free[0].name = "root"
    else:
        pelvis.add_freejoint(name="root")
    ours = {IMU_SITE, *(t.removesuffix("_touch") + "_sole" for t in FOOT_TOUCH_SENSORS)}
    own_sites = [site for site in spec.sites if site.name in ours]
    for element in [*spec.actuators, *spec.sensors, *own_sites]:  # replaced by the plant's own
        spec.delete(element)
    if not any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.worldbody.geoms):
        spec.worldbody.add_geom(name=FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05],
                                friction=[cfg.floor_friction, 0.005, 0.0001], condim=3)
    return spec


def build_spec(cfg: PlantCfg | None = None) -> mujoco.MjSpec:
    """Build (not compile) the plant's `MjSpec` — callers may edit it further before compiling."""
    cfg = cfg or PlantCfg()
    if cfg.mjcf:
        return _add_motors_and_sensors(_mjcf_spec(cfg), cfg)
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(cfg))
    spec.modelname = "g1_29dof"
    spec.option.timestep = cfg.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{cfg.integrator.upper()}")
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.compiler.degree = False

    pelvis = spec.body(g1.ROOT_BODY)
    pelvis.add_freejoint(name="root")

    floor = spec.worldbody.add_geom(
        name=FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 0.05],
        friction=[cfg.floor_friction, 0.005, 0.0001],
        contype=_GROUND,
        conaffinity=_GROUND | _BODY,
        condim=3,
        rgba=[0.55, 0.6, 0.65, 1.0],
    )
    del floor
    spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1])

    for geom in spec.geoms:
        if geom.name == FLOOR_GEOM:
            continue
        if geom.contype == 0 and geom.conaffinity == 0:
            continue  # a visual mesh
        geom.group = COLLISION_GROUP
        if geom.type == mujoco.mjtGeom.mjGEOM_SPHERE:
            geom.contype, geom.conaffinity = _GROUND, _GROUND | _BODY
            geom.condim = 3
            geom.friction = [cfg.foot_friction, 0.005, 0.0001]
        else:
            geom.contype = _BODY
            geom.conaffinity = _GROUND | (_BODY if cfg.self_collision else 0)
            geom.condim = 3
    return _add_motors_and_sensors(spec, cfg)


def _add_motors_and_sensors(spec: mujoco.MjSpec, cfg: PlantCfg) -> mujoco.MjSpec:
    """Options, rotor armature, the PD torque actuators, the IMU and the foot touch sensors."""
    spec.modelname = spec.modelname or "g1_29dof"
    spec.option.timestep = cfg.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{cfg.integrator.upper()}")
    for i, name in enumerate(g1.JOINT_NAMES):
        joint = spec.joint(name)
        joint.armature = float(g1.ARMATURE[i])
        effort = float(g1.EFFORT_LIMIT[i])
        spec.add_actuator(
            name=name.removesuffix("_joint"),
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            dyntype=mujoco.mjtDyn.mjDYN_NONE,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[1.0] + [0.0] * 9,
            biasprm=[0.0, -float(g1.KP[i]), -float(g1.KD[i])] + [0.0] * 7,
            ctrllimited=0,
            forcelimited=1,
            forcerange=[-effort, effort],
        )

    imu_body = spec.body(g1.IMU_BODY)
    imu_body.add_site(name=IMU_SITE, size=[0.01, 0.01, 0.01], group=4)
    spec.add_sensor(name=SENSOR_IMU_QUAT, type=mujoco.mjtSensor.mjSENS_FRAMEQUAT,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=IMU_SITE)
    spec.add_sensor(name=SENSOR_IMU_GYRO, type=mujoco.mjtSensor.mjSENS_GYRO,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=IMU_SITE)
    spec.add_sensor(name=SENSOR_IMU_ACC, type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=IMU_SITE)

    # One touch sensor per foot: a box site enclosing the foot's four contact spheres.
    from ddc.robot.feet import FOOT_SPHERES

    lo, hi = FOOT_SPHERES.min(axis=0), FOOT_SPHERES.max(axis=0)
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0 + np.array([0.02, 0.02, 0.015])
    for body_name, sensor in zip(g1.FOOT_BODIES, FOOT_TOUCH_SENSORS):
        site = sensor.removesuffix("_touch") + "_sole"
        spec.body(body_name).add_site(name=site, type=mujoco.mjtGeom.mjGEOM_BOX, pos=centre.tolist(),
                                      size=half.tolist(), group=4, rgba=[0.2, 0.8, 0.2, 0.2])
        spec.add_sensor(name=sensor, type=mujoco.mjtSensor.mjSENS_TOUCH,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname=site)
    return spec


@functools.cache
def build_model(cfg: PlantCfg | None = None) -> mujoco.MjModel:
    """The compiled plant, cached per config. Treat it as read-only; `copy_model` for a private one."""
    return build_spec(cfg or PlantCfg()).compile()


def copy_model(cfg: PlantCfg | None = None) -> mujoco.MjModel:
    """A private copy of the compiled plant (for per-env randomization or per-env gains)."""
    import copy

    return copy.deepcopy(build_model(cfg or PlantCfg()))


@dataclass(frozen=True)
class PlantIndex:
    """Addresses into a compiled plant, resolved by name once (everything in joint order)."""

    qpos_adr: npt.NDArray[np.int64]
    """qpos address of each joint."""
    dof_adr: npt.NDArray[np.int64]
    """qvel address of each joint."""
    actuator_id: npt.NDArray[np.int64]
    """actuator of each joint."""
    root_body: int
    foot_bodies: tuple[int, int]
    imu_quat_adr: int
    imu_gyro_adr: int
    imu_acc_adr: int
    foot_touch_adr: tuple[int, int]
    qpos_perm: npt.NDArray[np.int64]
    """Model qpos address of each canonical qpos entry (base 7, then the joints in motor order): the
    identity for the URDF plant, a permutation for a hosted MJCF whose joints come in another order."""
    qvel_perm: npt.NDArray[np.int64]
    """Model qvel address of each canonical qvel entry (base 6, then the joints in motor order)."""

    @classmethod
    def of(cls, model: mujoco.MjModel) -> PlantIndex:
        def sensor_adr(name: str) -> int:
            return int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)])

        jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in g1.JOINT_NAMES]
        if min(jids) < 0:
            raise ValueError("model lacks a G1 joint")
        aids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n.removesuffix("_joint"))
                for n in g1.JOINT_NAMES]
        feet = tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in g1.FOOT_BODIES)
        root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "root")
        if root < 0 or model.jnt_qposadr[root] != 0 or model.jnt_dofadr[root] != 0 or model.nq != 36:
            raise PlantError("plant: the pelvis free joint must come first in qpos and the model must have "
                             f"36 qpos (free joint + 29 hinges), got nq {model.nq}")
        qpos_adr = np.array([model.jnt_qposadr[j] for j in jids], dtype=np.int64)
        dof_adr = np.array([model.jnt_dofadr[j] for j in jids], dtype=np.int64)
        return cls(
            qpos_adr=qpos_adr,
            dof_adr=dof_adr,
            actuator_id=np.array(aids, dtype=np.int64),
            root_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY),
            foot_bodies=(int(feet[0]), int(feet[1])),
            imu_quat_adr=sensor_adr(SENSOR_IMU_QUAT),
            imu_gyro_adr=sensor_adr(SENSOR_IMU_GYRO),
            imu_acc_adr=sensor_adr(SENSOR_IMU_ACC),
            foot_touch_adr=(sensor_adr(FOOT_TOUCH_SENSORS[0]), sensor_adr(FOOT_TOUCH_SENSORS[1])),
            qpos_perm=np.concatenate([np.arange(7), qpos_adr]),
            qvel_perm=np.concatenate([np.arange(6), dof_adr]),
        )


@functools.cache
def plant_index(cfg: PlantCfg | None = None) -> PlantIndex:
    """`PlantIndex` of the cached plant."""
    return PlantIndex.of(build_model(cfg or PlantCfg()))


def set_motor_command(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    index: PlantIndex,
    *,
    q: npt.ArrayLike,
    dq: npt.ArrayLike,
    kp: npt.ArrayLike,
    kd: npt.ArrayLike,
    tau: npt.ArrayLike,
) -> None:
    """Apply one motor command (29 joints, joint order) to every following physics step.

    Writes the gains into the actuators' bias (so ``model`` must be private to this env when gains
    differ between envs) and ``ctrl = tau + kp q + kd dq``; MuJoCo then applies
    ``clip(tau + kp (q − q_meas) + kd (dq − dq_meas), ±effort)`` at every step.
    """
    kp_ = np.asarray(kp, dtype=np.float64)
    kd_ = np.asarray(kd, dtype=np.float64)
    aid = index.actuator_id
    model.actuator_biasprm[aid, 1] = -kp_
    model.actuator_biasprm[aid, 2] = -kd_
    data.ctrl[aid] = np.asarray(tau, dtype=np.float64) + kp_ * np.asarray(q) + kd_ * np.asarray(dq)


def default_qpos(height: float = 0.793) -> npt.NDArray[np.float64]:
    """MuJoCo qpos (pos xyz, quat wxyz, 29 joints) of the default stand, feet on the floor.

    ``height`` is the pelvis height at which the default pose's foot spheres touch the floor; use
    `stand_qpos` to compute it exactly.
    """
    qpos = np.zeros(7 + g1.NUM_DOF)
    qpos[2] = height
    qpos[3] = 1.0
    qpos[7:] = g1.DEFAULT_POSE
    return qpos


@functools.cache
def _stand_height(joints: tuple[float, ...]) -> float:
    model = build_model(PlantCfg(visual_meshes=False))
    data = mujoco.MjData(model)
    idx = PlantIndex.of(model)
    data.qpos[:] = 0.0
    data.qpos[3] = 1.0
    data.qpos[idx.qpos_adr] = joints
    mujoco.mj_kinematics(model, data)
    lowest = min(
        data.geom_xpos[g, 2] - model.geom_size[g, 0]
        for g in range(model.ngeom)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
    )
    return float(-lowest)


def stand_qpos(joints: npt.ArrayLike | None = None) -> npt.NDArray[np.float64]:
    """qpos with the given joint positions (default pose if None), pelvis upright, lowest foot sphere
    exactly on the floor."""
    j = g1.DEFAULT_POSE if joints is None else np.asarray(joints, dtype=np.float64)
    qpos = default_qpos(_stand_height(tuple(float(x) for x in j)))
    qpos[7:] = j
    return qpos
