"""The design of one clip: random key poses and the smooth per-frame task targets built from them.

A clip is double support → weight shift → single support on one leg → return → double support:

- frames ``[0, ss_start)``: both feet flat; the CoM moves (minimum-jerk) from between the feet to over
  the support foot's sole centre, the pelvis from its rest height and posture to the first key pose;
- frames ``[ss_start, ss_end)``, the single-support window (≈ 3.3 s): the swing foot rises flat by a few
  centimetres, blends into pelvis-relative key poses (azimuth forward → sideways → back, leg extension
  and absolute sole height), moves between 1–3 of them, and comes back down flat onto the spot it left;
  the pelvis height (squat depth), pelvis orientation, waist and arms move between key values too, and
  the CoM target wanders a few millimetres around the sole centre;
- frames ``[ss_end, 249)``: both feet flat again, the CoM returns between the feet.

The swing-foot key poses are pelvis-relative (world axes) because reachability is a property of the
leg, not of where balance puts the pelvis; the IK blends the relative target with the floor-anchored
one through β (0 on the floor, 1 in the air). Every track is a chain of minimum-jerk segments, so the
targets are C².

The two class axes are hit by construction: the per-clip mean pelvis height is affine in the pelvis
height offset ``Z`` and the mean swing-foot height affine in the sole-height scale ``H`` (the IK tracks
both closely), so both are solved for exactly from the targets drawn inside the class bin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ddc.motions import classes
from ddc.motions.config import GeneratorCfg
from ddc.motions.ik import FrameTargets
from ddc.motions.trajectory import keyed, ramp
from ddc.robot import feet, g1

Array = npt.NDArray[np.float64]

HIP_DROP = 0.12
"""Approximate height of the hip centre below the pelvis origin (m), for reach estimates."""
HIP_LATERAL = 0.09
"""Approximate lateral offset of the hip centre from the pelvis origin (m)."""
LEG_REACH = 0.69
"""Hip centre → sole centre distance with the knee straight (m)."""

W_PELVIS_Z = 20.0
W_SWING = 20.0
W_FLAT = 5.0
W_LEG = 1e-3
W_WAIST = 0.05
W_ARM = 0.1
W_ANKLE = 0.05
W_PELVIS_ROT = np.array([0.05, 0.05, 0.5])

J = g1.JOINT_INDEX


@dataclass(frozen=True, kw_only=True)
class Plan:
    """Everything sampled for one clip plus its per-frame targets (arrays over frames)."""

    cls: str
    support: int
    """0: the left foot supports (the right swings), 1: the right supports."""
    pelvis_target: float
    """The per-clip mean pelvis height the design aims at (m)."""
    swing_target: float
    """The per-clip mean swing sole-centre height the design aims at (m)."""
    ss_start: int
    ss_end: int
    """Single-support window ``[ss_start, ss_end)``."""
    support_pose: pin.SE3
    """World pose of the support foot's ankle-roll frame (fixed for the whole clip)."""
    swing_floor_pose: pin.SE3
    """World pose of the swing foot's ankle-roll frame while it stands on the floor."""
    com_xy: Array
    pelvis_z: Array
    pelvis_rpy: Array
    beta: Array
    """0: swing target is the floor-anchored one; 1: pelvis-relative."""
    swing_anchor: Array
    """Floor-anchored swing sole-centre target (world, [T, 3])."""
    swing_offset: Array
    """Pelvis-relative swing sole-centre target (world axes, [T, 3])."""
    flat_weight: Array
    posture: Array
    posture_weight: Array
    params: dict[str, float | int | str]
    """The scalar design parameters (recorded in the clip metadata)."""

    @property
    def num_frames(self) -> int:
        return int(self.pelvis_z.shape[0])

    def in_double_support(self, k: int) -> bool:
        return not (self.ss_start <= k < self.ss_end)

    def targets(self, k: int) -> FrameTargets:
        """The IK targets of frame ``k``."""
        rot = _rpy(self.pelvis_rpy[k])
        common = dict(
            com_xy=self.com_xy[k],
            posture=self.posture[k],
            posture_weight=self.posture_weight[k],
            pelvis_z=float(self.pelvis_z[k]),
            pelvis_z_weight=W_PELVIS_Z,
            pelvis_rot=rot,
            pelvis_rot_weight=W_PELVIS_ROT,
        )
        if self.in_double_support(k):
            return FrameTargets(**common, swing_pose=self.swing_floor_pose)  # type: ignore[arg-type]
        return FrameTargets(
            **common,  # type: ignore[arg-type]
            swing_pos=self.swing_offset[k],
            swing_pos_rel=float(self.beta[k]),
            swing_pos_abs=self.swing_anchor[k],
            swing_pos_weight=W_SWING,
            swing_rot=self.swing_floor_pose.rotation,
            swing_rot_weight=float(self.flat_weight[k]),
        )


def _rpy(rpy: Array) -> Array:
    return np.asarray(pin.rpy.rpyToMatrix(float(rpy[0]), float(rpy[1]), float(rpy[2])))


def _sole_centre(pose: pin.SE3) -> Array:
    return np.asarray(pose.act(feet.SOLE_CENTER_FOOT))


def _arm_pose(rng: np.random.Generator, wide: float) -> dict[str, float]:
    """A random arm/waist posture; ``wide`` ∈ [0, 1] scales how far from the rest pose it goes."""
    pose: dict[str, float] = {}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        pose[f"{side}_shoulder_pitch_joint"] = float(rng.uniform(0.3 - 1.9 * wide, 0.3 + 0.3 * wide))
        pose[f"{side}_shoulder_roll_joint"] = sign * float(rng.uniform(0.15, 0.2 + 1.0 * wide))
        pose[f"{side}_shoulder_yaw_joint"] = float(rng.uniform(-0.4, 0.4) * wide)
        pose[f"{side}_elbow_joint"] = float(rng.uniform(0.1, 0.6 + 0.9 * wide))
        pose[f"{side}_wrist_roll_joint"] = float(rng.uniform(-0.3, 0.3) * wide)
        pose[f"{side}_wrist_pitch_joint"] = float(rng.uniform(-0.3, 0.3) * wide)
        pose[f"{side}_wrist_yaw_joint"] = float(rng.uniform(-0.3, 0.3) * wide)
    pose["waist_yaw_joint"] = float(rng.uniform(-0.35, 0.35) * wide)
    pose["waist_roll_joint"] = float(rng.uniform(-0.15, 0.15) * wide)
    pose["waist_pitch_joint"] = float(rng.uniform(-0.05, 0.3) * wide)
    return pose


_UPPER = [n for n in g1.JOINT_NAMES if "shoulder" in n or "elbow" in n or "wrist" in n or "waist" in n]


def _upper_vector(pose: dict[str, float]) -> Array:
    return np.array([pose[n] for n in _UPPER])


def sample_plan(rng: np.random.Generator, cls: str, support: int, cfg: GeneratorCfg) -> Plan:
    """Draw one clip design for class ``cls`` with the given support foot (0 left, 1 right)."""
    T = cfg.num_frames
    frames = np.arange(T, dtype=np.float64)
    (p_lo, p_hi), (f_lo, f_hi) = classes.bin_range(cls)
    inset = 0.003
    pelvis_target = float(rng.uniform(p_lo + inset, p_hi - inset))
    swing_target = float(rng.uniform(f_lo + inset, f_hi - inset))

    s = 1.0 if support == 1 else -1.0  # lateral sign of the swing foot
    width = float(rng.uniform(*cfg.stance_width))
    stagger = float(rng.uniform(-0.03, 0.03))
    support_pose = pin.SE3(np.eye(3), np.array([-stagger / 2, -s * width / 2, feet.SOLE_HEIGHT]))
    swing_floor_pose = pin.SE3(np.eye(3), np.array([stagger / 2, s * width / 2, feet.SOLE_HEIGHT]))
    sup_sole = _sole_centre(support_pose)
    swing_sole = _sole_centre(swing_floor_pose)
    mid = 0.5 * (sup_sole + swing_sole)

    ss_start = int(rng.integers(cfg.ss_start[0], cfg.ss_start[1] + 1))
    ss_end = ss_start + int(rng.integers(cfg.ss_frames[0], cfg.ss_frames[1] + 1))
    n_lift = int(rng.integers(cfg.lift_frames[0], cfg.lift_frames[1] + 1))
    clearance = float(rng.uniform(*cfg.lift_clearance))
    n_vert = max(4, n_lift // 2)
    up0 = ss_start - 1.0  # the last double-support frame: the foot starts to move right after it
    down1 = float(ss_end)  # the first double-support frame after the window: the foot is back
    vert = clearance * np.minimum(ramp(frames, up0, up0 + n_vert), ramp(-frames, -down1, -(down1 - n_vert)))
    beta_up = ramp(frames, up0 + n_vert / 2, up0 + n_vert / 2 + n_lift)
    beta_down = ramp(-frames, -(down1 - n_vert / 2), -(down1 - n_vert / 2 - n_lift))
    beta = np.minimum(beta_up, beta_down)
    in_ss = (frames >= ss_start) & (frames < ss_end)
    beta[~in_ss] = 0.0
    vert[~in_ss] = 0.0
    first_key = int(math.ceil(up0 + n_vert / 2 + n_lift))
    last_key = int(math.floor(down1 - n_vert / 2 - n_lift))

    # key times inside the single-support window
    n_keys = int(rng.choice([1, 2, 2, 3, 3]))
    span = last_key - first_key
    transitions = rng.uniform(28, 45, size=n_keys - 1)
    while n_keys > 1 and transitions.sum() > span - 8 * n_keys:
        n_keys -= 1
        transitions = transitions[:-1]
    holds = rng.dirichlet(np.ones(n_keys)) * (span - transitions.sum())
    times: list[tuple[float, float]] = []
    t = float(first_key)
    for i in range(n_keys):
        arrive = t
        leave = arrive + float(holds[i])
        times.append((arrive, leave))
        t = leave + (float(transitions[i]) if i < n_keys - 1 else 0.0)
    times[-1] = (times[-1][0], float(last_key))

    # key values
    azimuth = [float(rng.uniform(0.0, math.pi))]
    for _ in range(n_keys - 1):
        azimuth.append(float(np.clip(azimuth[-1] + rng.uniform(-1.3, 1.3), 0.0, math.pi)))
    extension = rng.uniform(0.62, 0.95, size=n_keys)
    height_factor = 1.0 + rng.uniform(-0.2, 0.2, size=n_keys)
    pelvis_dz = rng.uniform(-0.035, 0.035, size=n_keys)
    rpy = np.stack(
        [
            rng.uniform(-0.08, 0.08, size=n_keys),
            rng.uniform(-0.05, 0.35, size=n_keys),
            rng.uniform(-0.2, 0.2, size=n_keys),
        ],
        axis=1,
    )
    wide = float(rng.uniform(0.3, 1.0))
    upper = [_upper_vector(_arm_pose(rng, wide)) for _ in range(n_keys)]
    ankle = rng.uniform(-0.4, 0.3, size=n_keys)
    com_off = np.stack([rng.uniform(-0.025, 0.015, size=n_keys), rng.uniform(-0.004, 0.004, size=n_keys)], axis=1)

    rest_start = _upper_vector(_arm_pose(rng, 0.15))
    rest_end = _upper_vector(_arm_pose(rng, 0.15))
    rest_rpy = np.array([0.0, float(rng.uniform(0.0, 0.15)), 0.0])
    dz_start, dz_end = rng.uniform(-0.02, 0.02, size=2)
    end_arrive = min(float(T - 4), float(ss_end) + float(rng.uniform(22, 32)))

    def track(start: npt.ArrayLike, keys: list[Array] | Array, end: npt.ArrayLike) -> Array:
        ks: list[tuple[float, float, npt.ArrayLike]] = [(0.0, 2.0, start)]
        ks += [(a, lv, v) for (a, lv), v in zip(times, keys)]
        ks.append((end_arrive, float(T - 1), end))
        return keyed(T, ks)

    pelvis_dz_track = track([dz_start], pelvis_dz[:, None], [dz_end])[:, 0]
    pelvis_offset = pelvis_target - float(pelvis_dz_track.mean())
    pelvis_z = pelvis_offset + pelvis_dz_track
    pelvis_rpy = track(rest_rpy, rpy, rest_rpy)
    upper_track = track(rest_start, upper, rest_end)
    ankle_track = keyed(T, [(a, lv, [v]) for (a, lv), v in zip(times, ankle)])[:, 0]

    # CoM: between the feet → over the support sole → back
    com_keys: list[tuple[float, float, npt.ArrayLike]] = [(0.0, 3.0, mid[:2])]
    for i, ((a, lv), off) in enumerate(zip(times, com_off)):
        arrive = float(ss_start - 5) if i == 0 else a
        leave = float(ss_end + 3) if i == n_keys - 1 else lv
        com_keys.append((arrive, leave, sup_sole[:2] + off))
    com_keys.append((float(T - 5), float(T - 1), mid[:2]))
    com_xy = keyed(T, com_keys)

    # swing foot: pelvis-relative offsets from (azimuth, extension, height factor)
    swing_keys = keyed(T, [(a, lv, [az, ex, hf]) for (a, lv), az, ex, hf in zip(times, azimuth, extension, height_factor)])
    mean_lift = float(((1.0 - beta) * vert).mean())
    lift_gain = float((beta * swing_keys[:, 2]).mean())
    height_scale = (swing_target - mean_lift) / lift_gain
    sole_height = height_scale * swing_keys[:, 2]
    dz_hip = sole_height - (pelvis_z - HIP_DROP)
    reach = LEG_REACH * swing_keys[:, 1]
    radius = np.sqrt(np.maximum(reach**2 - dz_hip**2, 0.03**2))
    az = swing_keys[:, 0]
    swing_offset = np.stack(
        [radius * np.cos(az), s * (HIP_LATERAL + radius * np.sin(az)), sole_height - pelvis_z], axis=1
    )
    swing_anchor = swing_sole[None, :] + vert[:, None] * np.array([0.0, 0.0, 1.0])

    posture = np.tile(g1.DEFAULT_POSE, (T, 1))
    weight = np.full((T, g1.NUM_DOF), W_LEG)
    upper_idx = [J[n] for n in _UPPER]
    posture[:, upper_idx] = upper_track
    for n in _UPPER:
        weight[:, J[n]] = W_WAIST if "waist" in n else W_ARM
    swing_side = "right" if support == 0 else "left"
    posture[:, J[f"{swing_side}_ankle_pitch_joint"]] = ankle_track
    posture[:, J[f"{swing_side}_ankle_roll_joint"]] = 0.0
    weight[:, J[f"{swing_side}_ankle_pitch_joint"]] += W_ANKLE * beta
    weight[:, J[f"{swing_side}_ankle_roll_joint"]] += W_ANKLE * beta
    flat_weight = W_FLAT * (1.0 - beta) ** 2

    params: dict[str, float | int | str] = {
        "stance_width": width,
        "stagger": stagger,
        "n_keys": n_keys,
        "lift_frames": n_lift,
        "lift_clearance": clearance,
        "height_scale": float(height_scale),
        "pelvis_offset": float(pelvis_offset),
        "azimuth": ",".join(f"{a:.3f}" for a in azimuth),
        "extension": ",".join(f"{e:.3f}" for e in extension),
        "arm_spread": wide,
    }
    return Plan(
        cls=cls,
        support=support,
        pelvis_target=pelvis_target,
        swing_target=swing_target,
        ss_start=ss_start,
        ss_end=ss_end,
        support_pose=support_pose,
        swing_floor_pose=swing_floor_pose,
        com_xy=com_xy,
        pelvis_z=pelvis_z,
        pelvis_rpy=pelvis_rpy,
        beta=beta,
        swing_anchor=swing_anchor,
        swing_offset=swing_offset,
        flat_weight=flat_weight,
        posture=posture,
        posture_weight=weight,
        params=params,
    )
