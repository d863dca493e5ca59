"""The G1 training environment: K in-process MuJoCo robots on train-split clips behind `VecEnv`.

One env is one `ddc.sim_worker.env.SimEnv` (the plant, motor model and read-outs the benchmark uses),
driven through LowCmd-equivalent targets at 50 Hz (4 physics steps of 5 ms per control tick). Everything
that touches the sim goes through one small adapter, `_Plant`, so the lockstep core it wraps can change
without this module noticing.

Episodes (docs/training.md §2):

- **Start**: a clip drawn uniformly from the selected clips (default: the motion set's train split), a
  start frame drawn uniformly in ``[0, min(T − 1, latest_start_s · 50)]``, and the robot put exactly in the
  clip's state at that frame (qpos and the clip's finite-difference qvel).
- **Length**: 500 control ticks (10 s). The clips are 249 frames (4.98 s) long, so most episodes run past
  the clip's end; **after its last frame the reference holds that frame** (the clips end at rest in double
  support, with zero joint velocity), and the future window repeats it — exactly what the deployed
  controller's `Reference.clamp` does past a clip's end. Reaching the time limit is a *truncation*.
- **Terminations** (no bootstrap): a fall as the benchmark defines it — base tilt above 1 rad, or the
  pelvis below half the *reference* pelvis height at that frame (a well-tracked deep squat is not a fall);
  the tilt must also exceed the reference's own pelvis tilt by ``tilt_slack_rad`` (some generated clips
  lean the pelvis past 1 rad: tracking them is not a fall); a tracking blow-up — the 14 tracked bodies'
  mean world position error above ``track_blowup_m``; or the physics going unstable (a MuJoCo
  instability warning, after which MuJoCo has reset the data, or a non-finite state; that env's
  observations are zeroed before they are returned). ``info["ended_fall" | "ended_blowup" |
  "ended_unstable"]`` say which.

Observations:

- **Actor** (463): `ddc.controller.obs.ObservationBuilder` — the deployed controller's builder — on the
  proprioception a `LowState` carries (float32 encoders, gyro and IMU quaternion, joint startup bias
  included), with the on-board dynamic CoM; then the training noise (uniform per term, docs/training.md §4) and the
  observation variant's mask (`controller.obs.actor_mask`; ablations zero blocks, the layout is unchanged).
- **Critic** (593): `ObservationBuilder.critic`'s terms from the sim's truth (clean): the true CoM, the
  support centre (support-weighted sole centres of the feet the reference says support), base velocity,
  the 14 bodies' base-frame poses and the reference root position.

Actions: the controller's ``a``: ``q* = default + ACTION_SCALE · a`` (clamped to the URDF limits with
``clamp_targets``, like the controller's `MotorTargets.pose`), default gains, as an ONNX policy's targets,
rounded to float32 as a LowCmd carries them. Rewards: `ddc.trainer.rewards` on the true state.
Randomization (per episode, per env, from the env's own seeded stream): `ddc.trainer.randomization`.

Determinism: env i draws everything (clip, start frame, randomization, pushes, noise) from
``SeedSequence([seed, i])``; the same seed and actions give bit-identical results on one machine.

Speed: `rollout_speed` measures env steps/s against bare ``mj_step`` in the same call and splits the env's
time by stage (`TIMING_STAGES`); `env_steps_per_second` is the probe ``ddc bench train`` calls.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt

from ddc.controller.obs import (
    ACTOR_LAYOUT,
    CRITIC_LAYOUT,
    OBS_VARIANTS,
    ObservationBuilder,
    Proprio,
    actor_mask,
    critic_from_actor,
    privileged_obs,
)
from ddc.controller.policies import StepInput
from ddc.motions.reference import Reference
from ddc.robot import feet, g1, kinematics, plant
from ddc.robot.rotations import quat_wxyz_to_matrix
from ddc.trainer import rewards as R
from ddc.trainer.randomization import (
    DomainRandCfg,
    DomainSample,
    ObsNoiseCfg,
    PushCfg,
    noise_amplitude,
    push_delay_ticks,
    sample_domain,
    sample_push,
)
from ddc.trainer.vecenv import StepResult, VecEnv

Array = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

CONTROL_DT = 0.02
"""Control period (s): 50 Hz."""


@dataclass(frozen=True, kw_only=True)
class TerminationCfg:
    """When an episode ends with no future."""

    tilt_rad: float = 1.0
    """Fall: base tilt (pelvis z axis vs vertical) above this (rad) — and above the reference's own tilt by
    ``tilt_slack_rad``, so tracking a clip whose pelvis leans far (some generated clips lean past 1 rad)
    is not a fall."""
    tilt_slack_rad: float = 0.3
    """Fall: how far (rad) the base tilt must also exceed the reference pelvis tilt at that frame."""
    height_fraction: float = 0.5
    """Fall: pelvis height below this fraction of the reference pelvis height at the current frame."""
    track_blowup_m: float = 0.5
    """Tracking blow-up: mean world position error of the 14 tracked bodies above this (m); 0 disables."""

    def __post_init__(self) -> None:
        if not self.tilt_rad > 0 or self.tilt_slack_rad < 0 or not 0 < self.height_fraction < 1 \
                or self.track_blowup_m < 0:
            raise ValueError("TerminationCfg: tilt_rad > 0, tilt_slack_rad ≥ 0, 0 < height_fraction < 1 and "
                             "track_blowup_m ≥ 0")


@dataclass(frozen=True, kw_only=True)
class EnvTrainCfg:
    """The G1 training environment (docs/training.md §2)."""

    motions: str | None = None
    """Motion set folder; None: the default 900-clip set (built by `ddc motions build`; never implicitly)."""
    split: str = "train"
    """Which split's clips to train on (``train``; ``val``/``test`` only for probes)."""
    classes: tuple[str, ...] = ()
    """Only clips of these pose classes (e.g. a curriculum stage); empty: every class."""
    clips: tuple[str, ...] = ()
    """Only these clip ids (overrides ``classes``); empty: every clip of the split."""
    num_envs: int = 8
    """K envs stepped together."""
    episode_ticks: int = 500
    """Episode length in control ticks (500 = 10 s at 50 Hz); reaching it truncates."""
    random_start: bool = True
    """Start each episode at a random frame of its clip (False: frame 0)."""
    latest_start_s: float = 4.0
    """Latest start time within a clip (s), so an episode always sees some of the motion."""
    start_frame: int | None = None
    """Start every episode at this frame (clamped to the clip) instead of a random one, e.g. for probes."""
    obs_variant: str = "full"
    """Actor-observation variant (`controller.obs.OBS_VARIANTS`): ``full`` or an ablation."""
    clamp_targets: bool = True
    """Clamp joint targets to the URDF limits (as the controller's `MotorTargets.pose` does)."""
    rewards: R.RewardCfg = field(default_factory=R.RewardCfg)
    """Reward weights and shapes."""
    domain: DomainRandCfg = field(default_factory=DomainRandCfg)
    """Per-episode physics randomization."""
    push: PushCfg = field(default_factory=PushCfg)
    """Random pushes."""
    noise: ObsNoiseCfg = field(default_factory=ObsNoiseCfg)
    """Training observation noise (actor only)."""
    termination: TerminationCfg = field(default_factory=TerminationCfg)
    """Fall and blow-up rules."""
    plant: plant.PlantCfg = field(default_factory=lambda: plant.PlantCfg(visual_meshes=False))
    """The MuJoCo plant (visual meshes off: they cost time and change nothing physical)."""

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise ValueError(f"EnvTrainCfg.num_envs must be ≥ 1, got {self.num_envs}")
        if self.episode_ticks < 1:
            raise ValueError(f"EnvTrainCfg.episode_ticks must be ≥ 1, got {self.episode_ticks}")
        if self.split not in ("train", "val", "test"):
            raise ValueError(f"EnvTrainCfg.split must be train, val or test, got {self.split!r}")
        if self.obs_variant not in OBS_VARIANTS:
            raise ValueError(f"EnvTrainCfg.obs_variant {self.obs_variant!r}: expected one of {sorted(OBS_VARIANTS)}")
        if self.latest_start_s < 0:
            raise ValueError("EnvTrainCfg.latest_start_s must be ≥ 0")
        if abs(self.rewards.dt - CONTROL_DT) > 1e-12:
            raise ValueError(f"EnvTrainCfg.rewards.dt must be the control period {CONTROL_DT}")


# --------------------------------------------------------------------------------------------------
# The reference of one clip, with what the rewards compare against


def _log_so3(R_: Array) -> Array:
    """Rotation vectors (..., 3) of rotation matrices (..., 3, 3)."""
    cos = np.clip((np.trace(R_, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    vee = np.stack([R_[..., 2, 1] - R_[..., 1, 2], R_[..., 0, 2] - R_[..., 2, 0], R_[..., 1, 0] - R_[..., 0, 1]], -1)
    sin = np.sin(angle)
    factor = np.where(sin > 1e-9, angle / np.where(sin > 1e-9, 2.0 * sin, 1.0), 0.5)
    return np.asarray(vee * factor[..., None])


@dataclass(frozen=True, eq=False)
class ClipTrack:
    """A clip as the environment uses it: the controller's `Reference`, initial states and the tracked
    bodies' reference poses and velocities per frame."""

    clip_id: str
    reference: Reference
    qpos: Array
    """(T, 36) MuJoCo qpos per frame."""
    qvel: Array
    """(T, 35) MuJoCo qvel per frame."""
    body_pos: Array
    """(T, 14, 3) world positions of `g1.CRITIC_BODIES`."""
    body_rot: Array
    """(T, 14, 3, 3) their rotations."""
    body_lin_vel: Array
    """(T, 14, 3) world linear velocities (central differences)."""
    body_ang_vel: Array
    """(T, 14, 3) world angular velocities (central differences of the rotations)."""
    support: Array
    """(T, 2) the reference support phase (left, right)."""

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    @classmethod
    def of(cls, clip: Any) -> ClipTrack:
        """From a `ddc.motions.Clip`."""
        d = clip.derived
        T = clip.num_frames
        qpos = np.concatenate([clip.root_pos, clip.root_quat, clip.joint_pos], axis=1)
        qvel = np.concatenate([d.root_lin_vel, d.root_ang_vel, d.joint_vel], axis=1)
        rot = quat_wxyz_to_matrix(d.body_quat)
        lo, hi = np.maximum(np.arange(T) - 1, 0), np.minimum(np.arange(T) + 1, T - 1)
        span = ((hi - lo) * CONTROL_DT)[:, None, None]
        ang = _log_so3(np.einsum("tbij,tbkj->tbik", rot[hi], rot[lo])) / span  # world: R_hi R_loᵀ
        lin = np.gradient(d.body_pos, CONTROL_DT, axis=0) if T > 1 else np.zeros_like(d.body_pos)
        return cls(clip_id=clip.clip_id, reference=clip.reference(), qpos=qpos, qvel=qvel,
                   body_pos=np.asarray(d.body_pos), body_rot=rot, body_lin_vel=lin, body_ang_vel=ang,
                   support=np.asarray(clip.support, dtype=np.float64))


# --------------------------------------------------------------------------------------------------
# The adapter: the only code that touches the simulator


class _Plant:
    """One simulated G1 (`SimEnv`) as the training env needs it.

    Commands take the LowCmd path's float32 rounding and states the LowState's, so a policy sees and
    commands exactly what it would through the sim worker (tests check both against `SimEnv.lowstate`
    and `SimEnv.apply_lowcmd`). Randomization writes into the env's private model copy.
    """

    def __init__(self, plant_cfg: plant.PlantCfg, *, fast: bool = True) -> None:
        from ddc.sim_worker.env import EnvCfg, SimEnv

        self.fast = fast
        """Step MuJoCo directly (see `advance`); False goes through `SimEnv.step`."""
        self.sim = SimEnv(EnvCfg(plant=plant_cfg, decimation=4))
        m = self.sim.model
        self.model, self.data, self.index = m, self.sim.data, self.sim.index
        self.decimation = self.sim.cfg.decimation

        def body(name: str) -> int:
            return int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name))

        self.root = body(g1.ROOT_BODY)
        self.critic_bodies = np.array([body(n) for n in g1.CRITIC_BODIES])
        self.feet = np.array(self.index.foot_bodies)
        base = {self.root}
        for b in range(m.nbody):  # the pelvis and what is welded to it: "the base", not mass-randomized
            if m.body_parentid[b] in base and m.body_jntnum[b] == 0 and b != 0:
                base.add(b)
        self.links = np.array([b for b in range(1, m.nbody) if b not in base])
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, plant.FLOOR_GEOM)
        spheres = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
                   and m.geom_bodyid[g] in self.feet]
        self.contact_geoms = np.array([floor, *spheres])
        self.allowed_geom = np.isin(m.geom_bodyid, [0, *self.feet])
        """Geoms whose contacts are expected (the floor and the feet)."""
        self.bodies = np.array([*self.critic_bodies, *self.feet])
        self._nominal = {"friction": m.geom_friction.copy(), "solref": m.geom_solref.copy(),
                         "mass": m.body_mass.copy(), "inertia": m.body_inertia.copy(), "ipos": m.body_ipos.copy()}
        idx = self.index
        ids = np.asarray(idx.actuator_id)
        contiguous = bool(np.array_equal(ids, np.arange(ids[0], ids[0] + len(ids))))
        self._actuators: slice | npt.NDArray[np.int64] = (slice(int(ids[0]), int(ids[0]) + len(ids)) if contiguous
                                                          else ids)
        self._sensors = np.array([*range(idx.imu_quat_adr, idx.imu_quat_adr + 4),
                                  *range(idx.imu_gyro_adr, idx.imu_gyro_adr + 3), *idx.foot_touch_adr])
        self._warnings = self._warning_count()

    @property
    def n_links(self) -> int:
        return len(self.links)

    def total_mass(self) -> float:
        return float(self.model.body_subtreemass[self.root])

    def randomize(self, s: DomainSample) -> None:
        """Apply one episode's draw to the model (from the nominal values; call before `reset`)."""
        m, nom = self.model, self._nominal
        m.geom_friction[:] = nom["friction"]
        m.geom_friction[self.contact_geoms, 0] = s.friction
        m.geom_solref[:] = nom["solref"]
        m.geom_solref[self.contact_geoms, 1] = s.dampratio
        m.body_mass[:] = nom["mass"]
        m.body_inertia[:] = nom["inertia"]
        m.body_mass[self.links] *= s.link_mass_scale
        m.body_inertia[self.links] *= s.link_mass_scale[:, None]
        m.body_ipos[:] = nom["ipos"]
        m.body_ipos[self.root] += s.base_com_offset
        mujoco.mj_setConst(m, self.data)  # subtree masses and the constraint scalings follow the masses

    def reset(self, qpos: Array, qvel: Array) -> None:
        """Put the robot in a state; the motors get the default gains (the booting robot's damping mode,
        which `SimEnv.reset` sets, ends with the first command, which follows at once)."""
        self.sim.reset(qpos, qvel)
        self.data.xfrc_applied[:] = 0.0
        z = np.zeros(g1.NUM_DOF)
        plant.set_motor_command(self.model, self.data, self.index, q=z, dq=z, kp=_KP32, kd=_KD32, tau=z)
        self._warnings = self._warning_count()

    def command(self, q_target: Array, bias: Array) -> None:
        """Joint targets with the default gains, as a LowCmd carries them (float32), applied by a servo
        whose encoder reads ``q + bias``. The gains are in the actuators since `reset`, so this writes
        ``ctrl = kp q*`` alone — the value `plant.set_motor_command` writes for zero ``dq*`` and ``tau``."""
        self.set_ctrl(motor_ctrl(q_target, bias))

    def set_ctrl(self, ctrl: Array) -> None:
        """Write precomputed `motor_ctrl` values (the batched form of `command`)."""
        self.data.ctrl[self._actuators] = ctrl

    def push(self, lin: Array, ang: Array) -> None:
        """Add a world-frame velocity kick to the pelvis (the free joint's qvel: linear in world, angular in
        the body frame), keeping the stepped state consistent."""
        d = self.data
        Rb = d.xmat[self.root].reshape(3, 3)
        d.qvel[0:3] += lin
        d.qvel[3:6] += Rb.T @ ang
        mujoco.mj_step1(self.model, d)

    def advance(self) -> None:
        """One control tick of physics. `SimEnv.step` does, per physics step, its band/timeout bookkeeping
        then ``mj_step2`` + ``mj_step1``; with the band off and no timeout check that bookkeeping only zeroes
        the torso's applied force (done once per episode in `reset`), so the fast path calls the two MuJoCo
        stages itself — the same state, bit for bit (tested), without a Python call per stage."""
        if not self.fast or self.sim.band_on:
            self.sim.step(self.decimation)
            return
        m, d = self.model, self.data
        for _ in range(self.decimation):
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)

    def gather(self, raw: _Raw, i: int) -> None:
        """Copy the state now into row ``i`` of the raw buffers (the math happens batched, in `_Truth.of`)."""
        m, d = self.model, self.data
        mujoco.mj_subtreeVel(m, d)
        raw.qpos[i] = d.qpos
        raw.qvel[i] = d.qvel
        sel = self.bodies
        raw.xpos[i] = d.xpos[sel]
        raw.xmat[i] = d.xmat[sel]
        raw.cvel[i] = d.cvel[sel]
        raw.com_pos[i] = d.subtree_com[self.root]
        raw.com_vel[i] = d.subtree_linvel[self.root]
        raw.sensors[i] = d.sensordata[self._sensors]
        raw.undesired[i] = self._undesired_contacts()
        raw.unstable[i] = self._warning_count() != self._warnings

    def _undesired_contacts(self) -> int:
        n = self.data.ncon
        if n == 0:
            return 0
        geoms = self.data.contact.geom[:n].reshape(-1)
        ok = self.allowed_geom[geoms]
        if ok.all():
            return 0
        return int(np.unique(self.model.geom_bodyid[geoms[~ok]]).size)

    def _warning_count(self) -> int:
        """MuJoCo's count of bad positions / velocities / accelerations (it resets the data on each)."""
        w = self.data.warning
        return int(w[_BADQACC].number) + int(w[_BADQVEL].number) + int(w[_BADQPOS].number)


_BADQACC, _BADQVEL, _BADQPOS = (int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQVEL),
                                int(mujoco.mjtWarning.mjWARN_BADQPOS))
_KP32 = g1.KP.astype(np.float32).astype(np.float64)


def motor_ctrl(q_target: Array, bias: Array) -> Array:
    """The actuator controls of joint targets (any leading shape) sent as float32 LowCmd fields to servos
    whose encoders read ``q + bias``: ``kp (q*₃₂ − bias)``."""
    return np.asarray(_KP32 * (q_target.astype(np.float32).astype(np.float64) - bias))
_KD32 = g1.KD.astype(np.float32).astype(np.float64)
_NB = len(g1.CRITIC_BODIES)
_SENSORS = ("quat", "gyro", "touch")


@dataclass
class _Raw:
    """The K envs' simulator fields after a step, copied row by row (`_Plant.gather`)."""

    qpos: Array
    qvel: Array
    xpos: Array
    """(K, 16, 3): the 14 tracked bodies, then the (left, right) feet."""
    xmat: Array
    cvel: Array
    com_pos: Array
    com_vel: Array
    sensors: Array
    """(K, 9): IMU quaternion (4), gyro (3), foot touch forces (2)."""
    undesired: Array
    unstable: npt.NDArray[np.bool_]

    @classmethod
    def zeros(cls, k: int, nq: int, nv: int) -> _Raw:
        n = _NB + 2
        return cls(qpos=np.zeros((k, nq)), qvel=np.zeros((k, nv)), xpos=np.zeros((k, n, 3)), xmat=np.zeros((k, n, 9)),
                   cvel=np.zeros((k, n, 6)), com_pos=np.zeros((k, 3)),
                   com_vel=np.zeros((k, 3)), sensors=np.zeros((k, 9)), undesired=np.zeros(k),
                   unstable=np.zeros(k, bool))


@dataclass
class _Truth:
    """The K envs' true state after a step, world frame (derived from `_Raw`, batched)."""

    com_pos: Array
    com_vel: Array
    base_pos: Array
    base_quat: Array
    base_lin_vel: Array
    joint_pos: Array
    body_pos: Array
    body_rot: Array
    body_lin_vel: Array
    body_ang_vel: Array
    foot_pos: Array
    foot_rot: Array
    sole_vel: Array
    foot_force: Array
    undesired: Array
    unstable: npt.NDArray[np.bool_]

    @classmethod
    def of(cls, raw: _Raw, qpos_adr: npt.NDArray[np.int64]) -> _Truth:
        k = raw.qpos.shape[0]
        rot = raw.xmat.reshape(k, -1, 3, 3)
        foot_pos, foot_rot = raw.xpos[:, _NB:], rot[:, _NB:]
        soles = foot_pos + foot_rot @ feet.SOLE_CENTER_FOOT
        points = np.concatenate([raw.xpos[:, :_NB], soles], axis=1)
        # cvel = (ω, v at the tree's CoM); the G1 is one tree under the free joint, so the lever's origin is
        # the whole-body CoM: v_p = v + ω × (p − c)
        w, v = raw.cvel[..., :3], raw.cvel[..., 3:]
        r = points - raw.com_pos[:, None]
        vel = v + np.stack([w[..., 1] * r[..., 2] - w[..., 2] * r[..., 1],
                            w[..., 2] * r[..., 0] - w[..., 0] * r[..., 2],
                            w[..., 0] * r[..., 1] - w[..., 1] * r[..., 0]], axis=-1)
        finite = np.isfinite(raw.qpos).all(axis=1) & np.isfinite(raw.qvel).all(axis=1)
        return cls(com_pos=raw.com_pos, com_vel=raw.com_vel, base_pos=raw.qpos[:, 0:3], base_quat=raw.qpos[:, 3:7],
                   base_lin_vel=raw.qvel[:, 0:3], joint_pos=raw.qpos[:, qpos_adr], body_pos=raw.xpos[:, :_NB],
                   body_rot=rot[:, :_NB], body_lin_vel=vel[:, :_NB],
                   body_ang_vel=w[:, :_NB], foot_pos=foot_pos, foot_rot=foot_rot, sole_vel=vel[:, _NB:],
                   foot_force=raw.sensors[:, 7:9], undesired=raw.undesired, unstable=raw.unstable | ~finite)


def _proprio_rows(raw: _Raw, bias: Array, qpos_adr: npt.NDArray[np.int64],
                  dof_adr: npt.NDArray[np.int64]) -> tuple[Array, Array, Array, npt.NDArray[np.float32]]:
    """What the K envs' LowStates report (float32 fields): joint positions (encoder bias included), joint
    velocities, gyro, and the raw float32 IMU quaternion (normalized per row by the caller, as the LowState
    read-out does)."""
    q = (raw.qpos[:, qpos_adr] + bias).astype(np.float32).astype(np.float64)
    dq = raw.qvel[:, dof_adr].astype(np.float32).astype(np.float64)
    gyro = raw.sensors[:, 4:7].astype(np.float32).astype(np.float64)
    return q, dq, gyro, raw.sensors[:, 0:4].astype(np.float32)


def _unit32(quat: npt.NDArray[np.float32]) -> Array:
    """A float32 quaternion normalized in float32 (the LowState's ``imu_quaternion``), as float64."""
    return np.asarray((quat / np.linalg.norm(quat)).astype(np.float64))


# --------------------------------------------------------------------------------------------------
# The environment


TIMING_STAGES = ("physics", "readout", "observation", "reward", "reset")
"""Where `G1TrainEnv.timing` accounts a step's time."""


class G1TrainEnv:
    """K G1 envs behind `ddc.trainer.vecenv.VecEnv` (see the module docstring)."""

    obs_dim = ACTOR_LAYOUT.dim
    critic_dim = CRITIC_LAYOUT.dim
    action_dim = g1.NUM_DOF

    def __init__(self, cfg: EnvTrainCfg | None = None, *, seed: int = 0) -> None:
        from ddc.controller.dyncom import DynamicCom
        from ddc.motions import open_motion_set

        self.cfg = cfg = cfg or EnvTrainCfg()
        self.num_envs = k = cfg.num_envs
        self.seed = seed
        self._motions = open_motion_set(cfg.motions)
        self.clip_ids = self._select_clips()
        self._tracks: dict[str, ClipTrack] = {}
        self._plants = [_Plant(cfg.plant) for _ in range(k)]
        dyncom = DynamicCom()  # one pinocchio workspace for every builder (single-threaded)
        self._builders = [ObservationBuilder(reference=Reference.hold(), dyncom=dyncom) for _ in range(k)]
        amp = noise_amplitude(cfg.noise, ACTOR_LAYOUT)
        self._noisy = np.flatnonzero(amp)
        """Actor dims that get training noise."""
        self._noise = amp[self._noisy]
        self._mask = actor_mask(cfg.obs_variant)
        self._lower, self._upper = kinematics.joint_limits()
        self._rngs: list[np.random.Generator] = []
        self._track: list[ClipTrack] = []
        self._frame = np.zeros(k, np.int64)
        self._tick = np.zeros(k, np.int64)
        self._next_push = np.zeros(k, np.int64)
        self._bias = np.zeros((k, g1.NUM_DOF))
        self._prev = np.zeros((k, g1.NUM_DOF))
        self._prev2 = np.zeros((k, g1.NUM_DOF))
        self._xi_prev = np.zeros((k, 2))
        self._return = np.zeros(k)
        self._threshold = np.zeros(k)
        self._obs = np.zeros((k, self.obs_dim), np.float32)
        self._critic = np.zeros((k, self.critic_dim), np.float32)
        p0 = self._plants[0]
        self._qadr, self._dadr = p0.index.qpos_adr, p0.index.dof_adr
        self._raw = _Raw.zeros(k, p0.model.nq, p0.model.nv)
        self._truth = _Truth.of(self._raw, self._qadr)
        nb = len(g1.CRITIC_BODIES)
        self._ref: dict[str, Array] = {"support": np.zeros((k, 2)), "body_pos": np.zeros((k, nb, 3)),
                                       "body_rot": np.zeros((k, nb, 3, 3)), "body_lin_vel": np.zeros((k, nb, 3)),
                                       "body_ang_vel": np.zeros((k, nb, 3))}
        """Each env's reference at its current frame (`_load_reference`)."""
        self.samples: list[DomainSample | None] = [None] * k
        """Each env's current randomization draw (for logging and tests)."""
        self.timing = dict.fromkeys(TIMING_STAGES, 0.0)
        """CPU seconds spent per stage since construction (`TIMING_STAGES`)."""
        self.steps = 0
        """Vector steps taken."""

    # -- clips ----------------------------------------------------------------------------------
    def _select_clips(self) -> list[str]:
        cfg, ms = self.cfg, self._motions
        if cfg.clips:
            unknown = [c for c in cfg.clips if c not in ms.by_id]
            if unknown:
                raise ValueError(f"clips {unknown} are not in the motion set {ms.root}")
            return list(cfg.clips)
        ids = [e.clip_id for e in ms.split(cfg.split) if not cfg.classes or e.clip_class in cfg.classes]
        if not ids:
            raise ValueError(f"no {cfg.split} clips" + (f" of classes {list(cfg.classes)}" if cfg.classes else "")
                             + f" in the motion set {ms.root}")
        return ids

    def track(self, clip_id: str) -> ClipTrack:
        """The `ClipTrack` of a clip (built on first use, then cached)."""
        if clip_id not in self._tracks:
            self._tracks[clip_id] = ClipTrack.of(self._motions.clip(clip_id))
        return self._tracks[clip_id]

    def prepare_tracks(self) -> int:
        """Build every clip's `ClipTrack` now (each is otherwise built on its first episode, ≈ 90 ms for a
        249-frame clip); returns how many clips there are."""
        for clip_id in self.clip_ids:
            self.track(clip_id)
        return len(self.clip_ids)

    # -- VecEnv ---------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> tuple[F32, F32]:
        """Seed every env's stream (env i draws from ``SeedSequence([seed, i])``) and start every episode."""
        self.seed = self.seed if seed is None else int(seed)
        self._rngs = [np.random.default_rng(np.random.SeedSequence([self.seed, i])) for i in range(self.num_envs)]
        self._track = [self.track(self.clip_ids[0])] * self.num_envs
        t0 = time.process_time()
        self._reset_envs(np.arange(self.num_envs))
        self.timing["reset"] += time.process_time() - t0
        return self._obs.copy(), self._critic.copy()

    def step(self, actions: npt.ArrayLike) -> StepResult:
        """One control tick of every env (auto-reset where an episode ended; see `VecEnv`)."""
        if not self._rngs:
            raise RuntimeError("G1TrainEnv.step before reset(seed)")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"actions must have shape {(self.num_envs, self.action_dim)}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("actions contain NaN or Inf")
        t0 = time.process_time()
        targets = g1.DEFAULT_POSE + g1.ACTION_SCALE * a
        if self.cfg.clamp_targets:
            targets = np.clip(targets, self._lower, self._upper)
        push = self.cfg.push
        ctrl = motor_ctrl(targets, self._bias)
        for i, p in enumerate(self._plants):
            p.set_ctrl(ctrl[i])
            if push.enabled and self._tick[i] >= self._next_push[i]:
                p.push(*sample_push(self._rngs[i], push))
                self._next_push[i] = self._tick[i] + push_delay_ticks(self._rngs[i], push, CONTROL_DT)
            p.advance()
        self._frame += 1
        self._tick += 1
        t1 = time.process_time()
        every = np.arange(self.num_envs)
        self._load_reference(every)
        self._read(every)
        proprios = self._proprios(every)
        t2 = time.process_time()
        for i in range(self.num_envs):
            self._builders[i].record_action(a[i])
        self._observe(every, proprios)
        t3 = time.process_time()
        reward, terms, xi = self._reward(a)
        self._prev2[:] = self._prev
        self._prev[:] = a
        self._xi_prev[:] = xi
        self._return += reward
        why = self._terminated()
        terminated = why["fall"] | why["blowup"] | why["unstable"]
        truncated = (self._tick >= self.cfg.episode_ticks) & ~terminated
        done = terminated | truncated
        if np.any(self._truth.unstable):
            bad = self._truth.unstable
            self._obs[bad] = 0.0
            self._critic[bad] = 0.0
        final_obs, final_critic = self._obs.copy(), self._critic.copy()
        info = {"episode_return": np.where(done, self._return, 0.0),
                "episode_length": np.where(done, self._tick, 0).astype(np.float64),
                **{f"ended_{k}": v.astype(np.float64) for k, v in why.items()}}
        t4 = time.process_time()
        if np.any(done):
            self._reset_envs(np.flatnonzero(done))
        t5 = time.process_time()
        self.timing["physics"] += t1 - t0
        self.timing["readout"] += t2 - t1
        self.timing["observation"] += t3 - t2
        self.timing["reward"] += t4 - t3
        self.timing["reset"] += t5 - t4
        self.steps += 1
        return StepResult(obs=self._obs.copy(), critic_obs=self._critic.copy(), reward=reward,
                          terminated=terminated, truncated=truncated, final_obs=final_obs,
                          final_critic_obs=final_critic, terms=terms, info=info)

    def close(self) -> None:
        self._plants.clear()
        self._builders.clear()
        self._rngs = []

    # -- helpers for tests, benches and warm starts -----------------------------------------------
    def playback_actions(self) -> F32:
        """(K, 29) the actions that command each env's current reference joint positions (what the
        ``playback`` policy sends), e.g. a sane action for benches and tests."""
        q = np.stack([t.reference.joint_pos[t.reference.clamp(int(f))] for t, f in zip(self._track, self._frame)])
        return ((q - g1.DEFAULT_POSE) / g1.ACTION_SCALE).astype(np.float32)

    def step_inputs(self) -> list[StepInput]:
        """What a controller runner (`controller.policies.Policy`) reads for each env now: the LowState's
        proprioception, the env's reference clip and frame (no actor observation), e.g. for a teacher."""
        proprios = self._proprios(np.arange(self.num_envs))
        return [StepInput(proprio=p, reference=t.reference, frame=int(f), obs=None, env=i)
                for i, (p, t, f) in enumerate(zip(proprios, self._track, self._frame))]

    @property
    def frames(self) -> npt.NDArray[np.int64]:
        """(K,) each env's current reference frame."""
        return self._frame.copy()

    @property
    def ticks(self) -> npt.NDArray[np.int64]:
        """(K,) control ticks into each env's episode."""
        return self._tick.copy()

    @property
    def clips(self) -> list[str]:
        """Each env's current clip id."""
        return [t.clip_id for t in self._track]

    def truth(self) -> _Truth:
        """The true state the last step read (a copy)."""
        return dataclasses.replace(self._truth, **{f.name: getattr(self._truth, f.name).copy()
                                                   for f in dataclasses.fields(self._truth)})

    def set_band(self, env: int, on: bool) -> None:
        """Hang one env on the elastic band (the gantry of `SimEnv`) from its current pose, or release it: for
        tests and probes of the episode logic with a robot that cannot fall. Its physics then steps through
        `SimEnv.step`, which applies the band; the band stays as set across resets."""
        self._plants[env].sim.set_band(on)

    def push_now(self, env: int, lin: npt.ArrayLike, ang: npt.ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Kick one env's pelvis now (world-frame linear / angular velocity), e.g. to test a fall."""
        self._plants[env].push(np.asarray(lin, np.float64), np.asarray(ang, np.float64))

    # -- internals ------------------------------------------------------------------------------
    def _reset_envs(self, envs: npt.NDArray[np.int64]) -> None:
        cfg = self.cfg
        for i in envs:
            rng, p = self._rngs[i], self._plants[i]
            track = self.track(self.clip_ids[int(rng.integers(len(self.clip_ids)))])
            last = min(track.num_frames - 1, int(round(cfg.latest_start_s / CONTROL_DT)))
            start = int(rng.integers(last + 1)) if cfg.random_start else 0
            if cfg.start_frame is not None:
                start = min(max(cfg.start_frame, 0), track.num_frames - 1)
            sample = sample_domain(rng, cfg.domain, p.n_links, g1.NUM_DOF)
            p.randomize(sample)
            p.reset(track.qpos[start], track.qvel[start])
            self.samples[i] = sample
            self._track[i] = track
            self._bias[i] = sample.joint_bias
            self._frame[i] = start
            self._tick[i] = 0
            self._next_push[i] = push_delay_ticks(rng, cfg.push, CONTROL_DT) if cfg.push.enabled else 0
            self._prev[i] = 0.0
            self._prev2[i] = 0.0
            self._return[i] = 0.0
            self._threshold[i] = 0.05 * p.total_mass() * cfg.rewards.gravity
        self._read(envs)
        self._load_reference(envs)
        proprios = self._proprios(envs)
        for j, i in enumerate(envs):
            self._builders[i].reset(self._track[i].reference, proprios[j], int(self._frame[i]))
        self._observe(envs, proprios)
        t = self._truth
        centre = R.support_centre(t.foot_pos[envs], t.foot_rot[envs], self._support(envs))
        self._xi_prev[envs] = R.xcom(t.com_pos[envs], t.com_vel[envs], centre[:, 2], cfg.rewards)

    def _read(self, envs: npt.NDArray[np.int64]) -> None:
        for i in envs:
            self._plants[i].gather(self._raw, int(i))
        self._truth = _Truth.of(self._raw, self._qadr)

    def _proprios(self, envs: npt.NDArray[np.int64]) -> list[Proprio]:
        """What each env's LowState reports (the controller's `Proprio`)."""
        every = len(envs) == self.num_envs
        raw = self._raw if every else dataclasses.replace(
            self._raw, qpos=self._raw.qpos[envs], qvel=self._raw.qvel[envs], sensors=self._raw.sensors[envs])
        q, dq, gyro, quat = _proprio_rows(raw, self._bias if every else self._bias[envs], self._qadr, self._dadr)
        rows = range(len(envs)) if not every else envs
        return [Proprio(q=q[j], dq=dq[j], gyro=gyro[j], quat=_unit32(quat[j])) for j in rows]

    def _support(self, envs: Sequence[int] | npt.NDArray[np.int64]) -> Array:
        return self._ref["support"][envs]

    def _load_reference(self, envs: Sequence[int] | npt.NDArray[np.int64]) -> None:
        """Copy each env's reference rows at its current (clamped) frame into `_ref`."""
        ref = self._ref
        for i in envs:
            track = self._track[i]
            k = min(int(self._frame[i]), track.num_frames - 1)
            ref["support"][i] = track.support[k]
            ref["body_pos"][i] = track.body_pos[k]
            ref["body_rot"][i] = track.body_rot[k]
            ref["body_lin_vel"][i] = track.body_lin_vel[k]
            ref["body_ang_vel"][i] = track.body_ang_vel[k]

    def _observe(self, envs: npt.NDArray[np.int64], proprios: list[Proprio]) -> None:
        """Actor observations from the controller's builder, critic observations from the same shared terms
        and the batched privileged block."""
        t = self._truth
        centre = R.support_centre(t.foot_pos[envs], t.foot_rot[envs], self._support(envs))
        clean = np.empty((len(envs), self.obs_dim), np.float32)
        ref_root = np.empty((len(envs), 3))
        for j, i in enumerate(envs):
            b, f = self._builders[i], int(self._frame[i])
            clean[j] = b.actor(proprios[j], f)
            ref_root[j] = b.ref_root_position(f)
        priv = privileged_obs(base_pos=t.base_pos[envs], base_quat=t.base_quat[envs],
                              base_lin_vel=t.base_lin_vel[envs], com_pos=t.com_pos[envs], com_vel=t.com_vel[envs],
                              body_pos=t.body_pos[envs], body_quat=None, support_center=centre,
                              ref_root_pos=ref_root, base_rot=t.body_rot[envs, R.ROOT], body_rot=t.body_rot[envs])
        self._critic[envs] = critic_from_actor(clean, priv)
        if self._noisy.size:
            for j, i in enumerate(envs):
                draw = self._rngs[i].uniform(-1.0, 1.0, self._noisy.size).astype(np.float32)
                clean[j, self._noisy] += draw * self._noise
        self._obs[envs] = clean * self._mask

    def _reward(self, a: Array) -> tuple[F32, dict[str, F32], Array]:
        t, cfg = self._truth, self.cfg.rewards
        support = self._support(range(self.num_envs))
        centre = R.support_centre(t.foot_pos, t.foot_rot, support)
        xi = R.xcom(t.com_pos, t.com_vel, centre[:, 2], cfg)
        ref = self._ref
        state = R.RewardState(
            com_pos=t.com_pos, com_vel=t.com_vel, xcom_vel=(xi - self._xi_prev) / CONTROL_DT, support=support,
            foot_pos=t.foot_pos, foot_rot=t.foot_rot, sole_vel=t.sole_vel,
            contact=t.foot_force > self._threshold[:, None], undesired_contacts=t.undesired, action=a,
            prev_action=self._prev, prev_prev_action=self._prev2, joint_pos=t.joint_pos,
            joint_lower=self._lower, joint_upper=self._upper, body_pos=t.body_pos, body_rot=t.body_rot,
            body_lin_vel=t.body_lin_vel, body_ang_vel=t.body_ang_vel, ref_body_pos=ref["body_pos"],
            ref_body_rot=ref["body_rot"], ref_body_lin_vel=ref["body_lin_vel"], ref_body_ang_vel=ref["body_ang_vel"])
        reward, terms = R.compute(cfg, state)
        return reward, terms, xi

    def _terminated(self) -> dict[str, npt.NDArray[np.bool_]]:
        """Why each env's episode ends now: ``fall`` (tilt or height), ``blowup`` (tracking), ``unstable``."""
        t, c = self._truth, self.cfg.termination
        tilt = np.arccos(np.clip(t.body_rot[:, R.ROOT, 2, 2], -1.0, 1.0))
        ref = self._ref["body_rot"][:, R.ROOT]
        ref_tilt = np.arccos(np.clip(ref[:, 2, 2], -1.0, 1.0))
        tilted = (tilt > c.tilt_rad) & (tilt > ref_tilt + c.tilt_slack_rad)
        low = t.base_pos[:, 2] < c.height_fraction * self._ref["body_pos"][:, R.ROOT, 2]
        blowup = np.zeros(self.num_envs, bool)
        if c.track_blowup_m > 0:
            err = np.linalg.norm(t.body_pos - self._ref["body_pos"], axis=-1).mean(-1)
            blowup = err > c.track_blowup_m
        unstable = t.unstable.copy()
        return {"fall": (tilted | low) & ~unstable, "blowup": blowup & ~unstable, "unstable": unstable}


def _is_a_vecenv(env: G1TrainEnv) -> VecEnv:
    return env  # the type checker proves G1TrainEnv satisfies the VecEnv protocol


# --------------------------------------------------------------------------------------------------
# Factory and speed


def replace_nested(cfg: Any, changes: dict[str, Any], *, where: str = "") -> Any:
    """A copy of the dataclass ``cfg`` with ``changes`` applied; a dict value replaces fields of a nested
    dataclass (``{"rewards": {"alive": 50.0}}``), lists become tuples. Unknown names raise ``ValueError``."""
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    out: dict[str, Any] = {}
    for name, value in changes.items():
        if name not in fields:
            raise ValueError(f"{type(cfg).__name__} has no field {where}{name!r}; fields are {sorted(fields)}")
        current = getattr(cfg, name)
        if isinstance(value, dict) and dataclasses.is_dataclass(current):
            out[name] = replace_nested(current, value, where=f"{where}{name}.")
        else:
            out[name] = tuple(value) if isinstance(value, list) else value
    return dataclasses.replace(cfg, **out)


def make_env(num_envs: int = 8, seed: int = 0, *, cfg: EnvTrainCfg | None = None, motions: str | None = None,
             ablation: str = "full", overrides: dict[str, Any] | None = None) -> G1TrainEnv:
    """The learner's default env factory (``ddc.trainer.env:make_env``): a `G1TrainEnv` of ``num_envs``
    envs seeded with ``seed``.

    Args:
        num_envs: K.
        seed: the envs' seed (`G1TrainEnv.reset` takes it again).
        cfg: a full config (its ``num_envs`` is replaced); default `EnvTrainCfg` or the ablation's.
        motions: motion set folder (replaces ``cfg.motions`` when given).
        ablation: a row of the paper's ablation table (`ddc.trainer.ablations.ABLATIONS`), applied to
            ``cfg`` (``full``: none).
        overrides: `EnvTrainCfg` fields to change, nested groups as dicts (`replace_nested`), applied before
            the ablation — from the CLI: ``--rollout.env-kwargs '{"overrides": {"random_start": false,
            "rewards": {"alive": 50.0, "rate_units": "range"}}}'``.
    """
    from ddc.trainer.ablations import apply_ablation

    base = apply_ablation(replace_nested(cfg or EnvTrainCfg(), overrides or {}), ablation)
    changes: dict[str, Any] = {"num_envs": int(num_envs)}
    if motions is not None:
        changes["motions"] = motions
    return G1TrainEnv(dataclasses.replace(base, **changes), seed=seed)


def env_steps_per_second(env: Any, n: int, *, seed: int = 0, actions: str = "playback", reset: bool = True,
                         clock: Callable[[], float] = time.perf_counter) -> float:
    """Env steps (K per vector step) per second over ``n`` vector steps of a `VecEnv`.

    Args:
        env: the env (reset here with ``seed``).
        n: vector steps timed (after the reset).
        seed: the reset seed.
        actions: ``playback`` (a `G1TrainEnv`'s reference-tracking actions; zeros for other envs),
            ``zeros`` or ``random`` (uniform in [−1, 1]).
        reset: reset the env first (untimed); False continues its episodes.
        clock: the clock (wall time by default; ``time.process_time`` measures this process' CPU time,
            steadier on a shared machine).
    """
    if n < 1:
        raise ValueError("n must be ≥ 1")
    if actions not in ("playback", "zeros", "random"):
        raise ValueError(f"actions must be playback, zeros or random, got {actions!r}")
    if reset:
        env.reset(seed)
    rng = np.random.default_rng(seed)
    t0 = clock()
    for _ in range(n):
        if actions == "playback" and hasattr(env, "playback_actions"):
            a = env.playback_actions()
        elif actions == "random":
            a = rng.uniform(-1.0, 1.0, (env.num_envs, env.action_dim)).astype(np.float32)
        else:
            a = np.zeros((env.num_envs, env.action_dim), np.float32)
        env.step(a)
    return float(n * env.num_envs / (clock() - t0))


def raw_physics_steps_per_second(n: int, *, decimation: int = 4, plant_cfg: plant.PlantCfg | None = None,
                                 clock: Callable[[], float] = time.perf_counter) -> float:
    """The baseline: control ticks per second of bare ``mj_step`` (``decimation`` per tick) on one G1 holding
    the default pose from the stand — what an env step would cost with nothing but physics."""
    cfg = plant_cfg or plant.PlantCfg(visual_meshes=False)
    model = plant.copy_model(cfg)
    data = mujoco.MjData(model)
    data.qpos[:] = plant.stand_qpos()
    z = np.zeros(g1.NUM_DOF)
    plant.set_motor_command(model, data, plant.PlantIndex.of(model), q=g1.DEFAULT_POSE, dq=z, kp=g1.KP, kd=g1.KD,
                            tau=z)
    mujoco.mj_forward(model, data)
    t0 = clock()
    for _ in range(n * decimation):
        mujoco.mj_step(model, data)
    return float(n / (clock() - t0))


def rollout_speed(env: G1TrainEnv, n: int, *, seed: int = 0, rounds: int = 3,
                  clock: Callable[[], float] = time.perf_counter) -> dict[str, float]:
    """Env steps/s of ``env`` against raw physics measured in the same call (interleaved: ``rounds`` of raw
    ticks then ``n`` env steps; the ratio is the median of the rounds'), and where the env's time goes.

    Returns:
        ``env_steps_per_s``, ``raw_ticks_per_s`` (medians), ``ratio`` (env steps/s ÷ raw ticks/s: 1.0 would
        be an env as fast as bare physics) and ``share_<stage>`` for each of `TIMING_STAGES` (fractions of the
        env's stepping time, from `G1TrainEnv.timing`).
    """
    env.reset(seed)
    before = dict(env.timing)
    rates, raws = [], []
    for _ in range(rounds):
        raws.append(raw_physics_steps_per_second(max(50, n), clock=clock))
        rates.append(env_steps_per_second(env, n, seed=seed, reset=False, clock=clock))
    spent = {k: env.timing[k] - before[k] for k in TIMING_STAGES}
    total = sum(spent.values()) or 1.0
    out = {"env_steps_per_s": float(np.median(rates)), "raw_ticks_per_s": float(np.median(raws)),
           "ratio": float(np.median(np.array(rates) / np.array(raws)))}
    out.update({f"share_{k}": v / total for k, v in spent.items()})
    return out
