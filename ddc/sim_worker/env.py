"""One simulated G1: the MuJoCo plant behind the robot's command interface.

A `SimEnv` takes `LowCmd`, steps physics, and reads out `LowState` (what the robot would send) and
`SimTruth` (what only a simulator knows). It behaves like the robot where a controller could tell the
difference (docs/protocols.md §4):

- a `LowCmd` is applied only if its CRC is right and its ``mode_machine`` matches; otherwise it is
  dropped and counted (`drops`) — the robot ignores such commands silently;
- motor slots whose ``mode`` is 0 are disabled (no torque);
- with no valid command for ``command_timeout`` seconds, every motor goes to damping (kp 0, small kd),
  as the drivers do.

State bookkeeping: between calls the `MjData` always sits right after ``mj_step1`` — positions,
velocities, kinematics and position/velocity sensors describe the *current* state exactly — so a
`LowState` read between ticks is consistent with the `SimTruth` read at the same instant. One physics
step is then ``mj_step2`` (uses the command) followed by ``mj_step1``; the cost is one ``mj_step``.
The foot contact forces (touch sensors) are those that acted during the last physics step.

The optional elastic band (gantry) pulls the torso towards an anchor above the start pose with a
spring-damper, like the harness robots hang in when they boot; it can be switched at run time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt

from ddc.robot import g1, plant
from ddc.robot.rotations import quat_wxyz_to_matrix
from ddc.schemas import crc
from ddc.schemas.build import lowcmd_from_targets
from ddc.schemas.messages import LowCmd, LowState, LowStateBatch, SimTruth, SimTruthBatch

__all__ = ["BandCfg", "EnvCfg", "SimEnv", "lowcmd_from_targets"]

_TORSO = "torso_link"


@dataclass(frozen=True, kw_only=True)
class BandCfg:
    """The elastic band (gantry) holding the torso."""

    enabled: bool = False
    """Start with the band on."""
    stiffness: float = 2000.0
    """Vertical spring stiffness (N/m) towards the anchor."""
    damping: float = 300.0
    """Linear damping (N·s/m)."""
    angular_damping: float = 30.0
    """Angular damping on the torso (N·m·s/rad), so the robot does not swing."""
    height: float = 0.0
    """Anchor height above the torso's start height (m); 0 holds it where it starts."""


@dataclass(frozen=True, kw_only=True)
class EnvCfg:
    """One simulated robot."""

    plant: plant.PlantCfg = field(default_factory=plant.PlantCfg)
    """How the MuJoCo plant is built."""
    decimation: int = 4
    """Physics steps per control tick (4 × 5 ms = 20 ms)."""
    mode_machine: int = g1.MODE_MACHINE_G1_29
    """`mode_machine` this robot reports; a LowCmd must echo it."""
    command_timeout: float = 0.1
    """Seconds without a valid LowCmd after which the motors go to damping (realtime)."""
    timeout_kd: float = 1.0
    """kd of the drivers' damping mode."""
    band: BandCfg = field(default_factory=BandCfg)
    """The elastic band."""

    def __post_init__(self) -> None:
        if self.decimation < 1:
            raise ValueError("EnvCfg.decimation must be ≥ 1")


@dataclass
class DropCounts:
    """LowCmds the sim refused, by reason."""

    crc: int = 0
    mode_machine: int = 0
    undecodable: int = 0
    """Payloads on the command key the codec (or the DDS decoder) refused: garbage, NaN/Inf, wrong shape.
    The node fills it from its subscription's drop count."""
    non_finite: int = 0
    """Non-finite commands handed over in-process (past the codec, which refuses NaN/Inf on the wire)."""

    def total(self) -> int:
        return self.crc + self.mode_machine + self.undecodable + self.non_finite


class SimEnv:
    """One G1 in MuJoCo behind LowCmd / LowState."""

    def __init__(self, cfg: EnvCfg | None = None) -> None:
        self.cfg = cfg or EnvCfg()
        self.model = plant.copy_model(self.cfg.plant)  # private: gains live in the actuators
        self.data = mujoco.MjData(self.model)
        self.index = plant.PlantIndex.of(self.model)
        self._names = {
            "critic": np.array([self._body(n) for n in g1.CRITIC_BODIES]),
            "keypoint": np.array([self._body(n) for n in g1.KEYPOINT_BODIES]),
            "feet": np.array(self.index.foot_bodies),
        }
        self.torso = self._body(_TORSO)
        self.drops = DropCounts()
        self.commands_applied = 0
        self.band_on = self.cfg.band.enabled
        self.band_anchor = np.zeros(3)
        self.tick = 0
        self.episode_id = ""
        self.last_cmd_time = -np.inf
        self.damping = False
        self._enabled = np.zeros(g1.NUM_DOF, dtype=bool)
        self._xfrc = self.data.xfrc_applied[self.torso]  # a view: the torso's applied wrench
        self._band_force = True
        """Whether the torso's applied wrench may be nonzero (the band pulled since it was last zeroed)."""
        self.reset()

    def _body(self, name: str) -> int:
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise ValueError(f"plant has no body {name}")
        return int(bid)

    # -- episode --------------------------------------------------------------------------------
    def reset(self, qpos: npt.ArrayLike | None = None, qvel: npt.ArrayLike | None = None,
              episode_id: str = "") -> None:
        """Put the robot in ``qpos``/``qvel`` (default stand, at rest, if None) and zero the clock."""
        mujoco.mj_resetData(self.model, self.data)
        self._band_force = True
        # canonical (motor order) → the model's order (the identity but for a hosted MJCF)
        self.data.qpos[self.index.qpos_perm] = plant.stand_qpos() if qpos is None else np.asarray(qpos, np.float64)
        self.data.qvel[self.index.qvel_perm] = 0.0 if qvel is None else np.asarray(qvel, dtype=np.float64)
        # until the first command arrives the motors hold damping (the robot boots passive)
        self._set_damping()
        self.damping = True
        mujoco.mj_forward(self.model, self.data)
        mujoco.mj_step1(self.model, self.data)
        self.band_anchor = self.data.xpos[self.torso].copy() + [0.0, 0.0, self.cfg.band.height]
        self.tick = 0
        self.episode_id = episode_id
        self.last_cmd_time = self.data.time

    def set_band(self, on: bool) -> None:
        """Switch the elastic band; switching it on anchors it above the torso's current position."""
        if on and not self.band_on:
            self.band_anchor = self.data.xpos[self.torso].copy()
            self.band_anchor[2] += self.cfg.band.height
        self.band_on = on

    # -- commands -------------------------------------------------------------------------------
    def check_lowcmd(self, cmd: LowCmd, *, crc_checked: bool = False) -> bool:
        """Would the robot take this command? Counts the reason in `drops` if not (thread-safe enough
        for one receiving thread: it only increments counters)."""
        if cmd.mode_machine != self.cfg.mode_machine:
            self.drops.mode_machine += 1
            return False
        if not crc_checked and not crc.crc_ok(cmd):
            self.drops.crc += 1
            return False
        values = (cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau)
        if not all(np.all(np.isfinite(np.asarray(v[: g1.NUM_DOF]))) for v in values):
            self.drops.non_finite += 1
            return False
        return True

    def apply_lowcmd(self, cmd: LowCmd, *, checked: bool = False) -> bool:
        """Apply a LowCmd as the robot would; returns False (and counts) if the robot would ignore it.
        ``checked``: `check_lowcmd` already passed (the realtime receiver checks on arrival)."""
        if not checked and not self.check_lowcmd(cmd):
            return False
        n = g1.NUM_DOF
        q, dq, kp, kd, tau = (np.asarray(a[:n], dtype=np.float64) for a in (cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau))
        self.apply_targets(q, dq, kp, kd, tau, enabled=np.asarray(cmd.mode[:n]) == 1)
        return True

    def apply_targets(self, q: npt.NDArray[np.float64], dq: npt.NDArray[np.float64], kp: npt.NDArray[np.float64],
                      kd: npt.NDArray[np.float64], tau: npt.NDArray[np.float64], *,
                      enabled: npt.NDArray[np.bool_] | None = None) -> None:
        """Apply (29,) joint targets through the motor model (what a valid LowCmd does; no checks):
        ``tau = clip(tau + kp (q − q_meas) + kd (dq − dq_meas))`` on the ``enabled`` motors (default all)."""
        enabled = np.ones(g1.NUM_DOF, dtype=bool) if enabled is None else enabled
        self._enabled = enabled
        plant.set_motor_command(self.model, self.data, self.index, q=q * enabled, dq=dq * enabled,
                                kp=kp * enabled, kd=kd * enabled, tau=tau * enabled)
        self.commands_applied += 1
        self.last_cmd_time = self.data.time
        self.damping = False

    def _set_damping(self) -> None:
        z = np.zeros(g1.NUM_DOF)
        plant.set_motor_command(self.model, self.data, self.index, q=z, dq=z, kp=z,
                                kd=np.full(g1.NUM_DOF, self.cfg.timeout_kd), tau=z)

    # -- physics --------------------------------------------------------------------------------
    def _apply_band(self) -> None:
        xfrc = self._xfrc
        if not self.band_on:
            if self._band_force:  # zeroed once, then nothing to do each physics step (nothing else sets it)
                xfrc[:] = 0.0
                self._band_force = False
            return
        self._band_force = True
        b = self.cfg.band
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self.torso, vel, 0)
        pos = self.data.xpos[self.torso]
        xfrc[0:3] = b.stiffness * (self.band_anchor - pos) - b.damping * vel[3:6]
        xfrc[3:6] = -b.angular_damping * vel[0:3]

    def step(self, n: int = 1, *, check_timeout: bool = False) -> None:
        """``n`` physics steps with the current command."""
        for _ in range(n):
            if check_timeout and not self.damping and self.data.time - self.last_cmd_time > self.cfg.command_timeout:
                self._set_damping()
                self.damping = True
            self._apply_band()
            mujoco.mj_step2(self.model, self.data)
            mujoco.mj_step1(self.model, self.data)

    def control_tick(self, cmd: LowCmd | None, *, crc_checked: bool = False) -> bool:
        """Lockstep: apply ``cmd`` (if valid) and advance one control tick. Returns whether it applied.
        ``crc_checked``: the caller verified the CRC already (a whole batch at once)."""
        ok = (cmd is not None and self.check_lowcmd(cmd, crc_checked=crc_checked)
              and self.apply_lowcmd(cmd, checked=True))
        self.step(self.cfg.decimation)
        self.tick += 1
        return ok

    # -- read-out -------------------------------------------------------------------------------
    def lowstate(self, *, reserve: npt.NDArray[np.uint32] | None = None, with_crc: bool = True) -> LowState:
        """The robot's LowState now, with ``reserve`` words (lockstep stamps) and the CRC set (skip the CRC
        with ``with_crc=False`` when the caller sets it for a whole batch at once)."""
        rows = _zero_rows(LowStateBatch, 1)
        self.write_lowstate(rows, 0, reserve)
        msg = LowState.make_unchecked(**{n: _item(rows[n]) for n, _ in LowState.schema()})
        return crc.with_crc(msg) if with_crc else msg

    def write_lowstate(self, rows: dict[str, Any], i: int, reserve: npt.NDArray[np.uint32] | None = None) -> None:
        """Write the LowState now into row ``i`` of a `LowStateBatch`'s zeroed field arrays (no CRC): how a
        lockstep worker builds one batch for K envs without K messages in between."""
        d, idx, n = self.data, self.index, g1.NUM_DOF
        rows["q"][i, :n] = d.qpos[idx.qpos_adr]
        rows["dq"][i, :n] = d.qvel[idx.dof_adr]
        rows["ddq"][i, :n] = d.qacc[idx.dof_adr]
        rows["tau_est"][i, :n] = d.actuator_force[idx.actuator_id]
        quat = d.sensordata[idx.imu_quat_adr : idx.imu_quat_adr + 4].astype(np.float32)
        rows["imu_quaternion"][i] = quat / np.sqrt(quat.dot(quat))  # np.linalg.norm's own formula (float32)
        rows["imu_gyroscope"][i] = d.sensordata[idx.imu_gyro_adr : idx.imu_gyro_adr + 3]
        rows["imu_accelerometer"][i] = d.sensordata[idx.imu_acc_adr : idx.imu_acc_adr + 3]
        rows["imu_rpy"][i] = _rpy(d.qpos[3:7])
        rows["mode_machine"][i] = self.cfg.mode_machine
        rows["tick"][i] = int(round(d.time * 1000.0)) & 0xFFFFFFFF
        rows["imu_temperature"][i] = 40
        rows["motor_mode"][i, :n] = self._enabled
        rows["motor_temperature"][i] = 40
        rows["vol"][i] = 48.0
        if reserve is not None:
            rows["reserve"][i] = reserve

    def truth(self) -> SimTruth:
        """The simulator's ground truth now."""
        rows = _zero_rows(SimTruthBatch, 1)
        self.write_truth(rows, 0)
        return SimTruth.make_unchecked(**{n: _item(rows[n]) for n, _ in SimTruth.schema()})

    def write_truth(self, rows: dict[str, Any], i: int) -> None:
        """Write the ground truth now into row ``i`` of a `SimTruthBatch`'s field arrays (`_zero_rows`:
        ``episode_id`` is a list until the batch is made)."""
        m, d = self.model, self.data
        mujoco.mj_subtreeVel(m, d)
        R = quat_wxyz_to_matrix(d.qpos[3:7], normalize=False)
        touch = self.index.foot_touch_adr
        names = self._names
        rows["sim_time"][i] = d.time
        rows["tick"][i] = self.tick
        rows["com_pos"][i] = d.subtree_com[self.index.root_body]
        rows["com_vel"][i] = d.subtree_linvel[self.index.root_body]
        rows["base_pos"][i] = d.qpos[0:3]
        base_quat = d.qpos[3:7]
        rows["base_quat"][i] = base_quat / math.sqrt(base_quat.dot(base_quat))  # np.linalg.norm's formula
        rows["base_lin_vel"][i] = d.qvel[0:3]
        rows["base_ang_vel"][i] = R @ d.qvel[3:6]
        rows["body_pos"][i] = d.xpos[names["critic"]]
        rows["body_quat"][i] = d.xquat[names["critic"]]
        rows["keypoint_pos"][i] = d.xpos[names["keypoint"]]
        rows["foot_force_z"][i] = (d.sensordata[touch[0]], d.sensordata[touch[1]])
        rows["foot_pos"][i] = d.xpos[names["feet"]]
        rows["foot_quat"][i] = d.xquat[names["feet"]]
        rows["qpos"][i] = d.qpos[self.index.qpos_perm]
        rows["qvel"][i] = d.qvel[self.index.qvel_perm]
        rows["episode_id"][i] = self.episode_id


def lowstate_rows(envs: Sequence[SimEnv], reserves: Sequence[npt.NDArray[np.uint32] | None]) -> LowStateBatch:
    """The K envs' LowStates as one batch (CRCs not set: the caller sets them for the batch at once)."""
    rows = _zero_rows(LowStateBatch, len(envs))
    for i, (env, reserve) in enumerate(zip(envs, reserves)):
        env.write_lowstate(rows, i, reserve)
    return LowStateBatch.make_unchecked(**rows)


def truth_rows(envs: Sequence[SimEnv]) -> SimTruthBatch:
    """The K envs' ground truth as one batch."""
    rows = _zero_rows(SimTruthBatch, len(envs))
    for i, env in enumerate(envs):
        env.write_truth(rows, i)
    rows["episode_id"] = tuple(rows["episode_id"])
    return SimTruthBatch.make_unchecked(**rows)


_TEMPLATES: dict[tuple[type, int], dict[str, Any]] = {}


def _zero_template(batch: type[LowStateBatch] | type[SimTruthBatch], k: int) -> dict[str, Any]:
    key = (batch, k)
    if key not in _TEMPLATES:
        _TEMPLATES[key] = dict(batch.raw_zeros(k).__dict__)
    return _TEMPLATES[key]


def _zero_rows(batch: type[LowStateBatch] | type[SimTruthBatch], k: int) -> dict[str, Any]:
    """Fresh, writable all-zero field arrays of a K-env batch (string fields: a list to fill); copies of a
    cached template, which is cheaper than building the zeros from the schema each call."""
    return {name: value.copy() if isinstance(value, np.ndarray) else list(value)
            for name, value in _zero_template(batch, k).items()}


def _item(value: Any) -> Any:
    """Row 0 of a K = 1 batch field: an array row (a view), a Python scalar, or a string."""
    if isinstance(value, (tuple, list)):
        return value[0]
    if value.ndim == 1:
        return value[0].item()
    return value[0]


def _rpy(quat: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Roll, pitch, yaw (ZYX) of a w x y z quaternion."""
    q = np.asarray(quat, dtype=np.float64)
    # plain floats for the arithmetic (the same IEEE operations as on numpy scalars), numpy's own
    # arctan2 / arcsin for the angles; the norm is np.linalg.norm's formula, sqrt(q·q)
    w, x, y, z = (q / math.sqrt(q.dot(q))).tolist()
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = 2 * (w * y - z * x)
    pitch = np.arcsin(-1.0 if s < -1.0 else (1.0 if s > 1.0 else s))  # np.clip's result
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])
