"""The design of one clip: random key poses, and the smooth per-frame IK targets built from them.

A clip is double support → weight shift → single support on one leg → return → double support:

- frames ``[0, ss_start)``: both feet flat; the CoM moves (minimum-jerk) from between the feet to over
  the support foot's sole centre; pelvis height, pelvis orientation, waist and arms move from a rest
  posture towards the first key pose;
- frames ``[ss_start, ss_end)``, the single-support window (≈ 3.3 s): the swing foot rises flat, its
  leg moves into 1–3 key poses (forward raise, side raise, back kick, front-side, knee-up; straight or
  bent knee) and between them, then comes back down flat onto the spot it left. Pelvis height (squat
  depth), pelvis orientation, waist and arms move between key values too; the CoM target wanders a few
  millimetres around the sole centre;
- frames ``[ss_end, 249)``: both feet flat again; the CoM returns between the feet.

How the swing foot is specified. Its keys are drawn as *leg joint angles* (per class: which pose
families, how far towards each family's extreme): a key pose so drawn is reachable and natural by
construction (a Cartesian foot target behind a deep squat is not — the IK then turns the whole body
about the support hip). The leg's path is a minimum-jerk joint-space track that starts at the leg's
actual pose at lift-off and returns to it at touch-down (so lift-off and landing follow the arcs a knee
and hip make, not straight lines), timed so its first and last swing stay under `LEG_SPEED`. The IK
tracks the path's *sole centre* in the pelvis frame (it turns with the pelvis, so it stays reachable
whatever attitude balance gives the pelvis); near the floor it is blended (weight β: 0 on the floor,
1 in the air) with a floor-anchored target that rises vertically and keeps the foot flat.

Hitting the class. The mean pelvis height is affine in the pelvis offset and is solved for exactly.
For the swing foot, each frame's sole target is the segment from a low point (under the hip, a few
centimetres off the floor) to the raw path point, at fraction λ ∈ [0, 1]: given the pelvis attitude the
mean sole height is affine in λ, so λ is solved for exactly too (λ > 1 means the drawn keys cannot reach
the class: redraw). The generator first solves coarsely to learn where balance puts the pelvis
(`Design.with_pelvis_motion`), then re-solves λ under that attitude.

Every track is a chain of minimum-jerk segments (`trajectory.keyed`), so all targets are C².
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ddc.motions import classes
from ddc.motions.batch_ik import BatchTargets, leg_in_pelvis, log3, skew
from ddc.motions.config import GeneratorCfg
from ddc.motions.ik import FrameTargets
from ddc.motions.trajectory import keyed, ramp
from ddc.robot import feet, g1

Array = npt.NDArray[np.float64]

W_PELVIS_Z = 20.0
"""Weight of the pelvis-height task (per m²)."""
W_SWING = 100.0
"""Weight of the swing sole-centre position task (per m²)."""
W_FOOT_ROT = 1.0
"""Weight of the swing-foot orientation task in the air (per rad²)."""
W_FLAT = 2.0
"""Extra weight, × (1 − β)², that keeps the swing foot flat near the floor."""
W_NEAR_FLOOR = 1000.0
"""Extra weight, × (1 − lift/clearance)⁴, that holds the foot exactly flat in its first and last
millimetres above the floor (a 1 mrad tilt there would put the toe 0.1 mm into the floor)."""
W_NEAR_FLOOR_POS = 1e4
"""The same for the sole-centre position: the foot lands exactly on its spot, so the switch to the
double-support constraint at touch-down is seamless."""
W_SWING_LEG = 0.01
"""Posture weight pulling the swing leg towards its key joints in the air (redundancy only)."""
W_LEG = 1e-3
W_WAIST = 0.05
W_ARM = 0.1
W_PELVIS_ROT = np.array([0.3, 0.5, 0.5])
"""Pelvis orientation weights (world x, y, z components). Moderate: balance still bends them, but the
designed lean (which the swing path is computed under) is mostly kept."""

LEG_SPEED = 6.0
"""Peak joint speed (rad/s) the first swing off the floor and the last one back are timed for."""
MINJERK_PEAK = 1.875
"""Peak speed of a minimum-jerk segment, in units of (distance / duration)."""
MAX_SWING_FRAMES = 32.0
"""Longest first (last) swing, frames."""
PATH_SMOOTHING = 0.03
"""Width (m) of the smooth max that keeps the raw swing path above the clearance height."""

J = g1.JOINT_INDEX
LEG_JOINTS = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
LEG_REST = np.array([-0.3, 0.1, 0.08, 0.65, -0.35, 0.0])
"""Posture reference of both legs (outward convention: hip roll and yaw > 0 turn the leg out), at low
weight. The slight abduction keeps a deep squat's thighs clear of the pelvis shell."""
MODES = ("front", "side", "back", "front-side", "knee-up")
"""Families of swing-leg key poses."""

_UPPER = tuple(n for n in g1.JOINT_NAMES if "shoulder" in n or "elbow" in n or "wrist" in n or "waist" in n)


def leg_indices(side: str) -> list[int]:
    """Joint indices of one leg in `LEG_JOINTS` order."""
    return [J[f"{side}_{n}_joint"] for n in LEG_JOINTS]


def leg_signs(side: str) -> Array:
    """Per-joint sign mapping the outward convention (roll, yaw > 0 turn the leg out) to ``side``'s joints."""
    out = 1.0 if side == "left" else -1.0
    return np.array([1.0, out, out, 1.0, 1.0, out])


def rpy_matrix(rpy: Array) -> Array:
    """Rotation matrix of roll, pitch, yaw (pinocchio's convention: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    return np.asarray(pin.rpy.rpyToMatrix(float(rpy[0]), float(rpy[1]), float(rpy[2])))


def rpy_matrices(rpy: Array) -> Array:
    """`rpy_matrix` of every row of ``rpy`` ([T, 3] → [T, 3, 3])."""
    r = np.asarray(rpy, np.float64)
    cr, sr = np.cos(r[:, 0]), np.sin(r[:, 0])
    cp, sp = np.cos(r[:, 1]), np.sin(r[:, 1])
    cy, sy = np.cos(r[:, 2]), np.sin(r[:, 2])
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
        np.stack([-sp, cp * sr, cp * cr], axis=-1),
    ], axis=1)


def exp3(w: Array) -> Array:
    """Rotation matrices ([T, 3, 3]) of rotation vectors ``w`` ([T, 3]) (Rodrigues)."""
    w = np.asarray(w, np.float64)
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(theta) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(theta)) / safe**2)
    K = skew(w)
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


# Per mode: the swing-leg pose (outward convention) at the low and the high end of its range; a key is
# drawn at an intensity u ∈ [0, 1] between them, plus jitter. High = the foot as high as the mode goes.
_MODE_RANGE: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "front": ((-0.8, 0.1, 0.0, 0.9, -0.2, 0.0), (-2.3, 0.2, 0.1, 0.05, 0.1, 0.0)),
    "side": ((-0.1, 0.6, 0.0, 0.8, -0.2, 0.0), (-0.5, 1.5, 0.1, 0.05, 0.0, 0.0)),
    "back": ((0.1, 0.1, 0.0, 1.0, -0.2, 0.0), (1.0, 0.15, 0.1, 2.0, 0.2, 0.0)),
    "front-side": ((-0.6, 0.4, 0.1, 1.0, -0.2, 0.0), (-1.8, 1.0, 0.3, 0.05, 0.0, 0.0)),
    "knee-up": ((-1.3, 0.1, 0.0, 2.2, -0.3, 0.0), (-2.3, 0.4, 0.2, 1.3, 0.1, 0.0)),
}
MIN_KEY_KNEE = 0.2
"""Keys never ask for a fully straight knee: the IK needs slack from the knee's stop (a key at the stop
makes the knee chatter against its barrier when the pelvis deviates from the design)."""
_JITTER = np.array([0.12, 0.08, 0.12, 0.15, 0.2, 0.0])
_INTENSITY = ((0.5, 1.0), (0.7, 1.0), (0.85, 1.0))
"""Range of the key intensity per swing-foot bin (F0, F1, F2): higher classes draw higher keys."""
_MODE_WEIGHTS: tuple[dict[str, float], ...] = (
    {"front": 1.0, "side": 1.0, "back": 1.0, "front-side": 1.0, "knee-up": 1.0},
    {"front": 1.0, "side": 1.0, "back": 1.0, "front-side": 1.0, "knee-up": 0.5},
    {"front": 3.0, "side": 0.2, "back": 0.7, "front-side": 0.7, "knee-up": 0.2},
)
"""Mode probabilities per swing-foot bin: the highest feet come from forward raises and back kicks."""
MIN_STANCE_PELVIS = 0.40
"""Lowest double-support pelvis height a design asks for (m): deeper, the two-foot crouch runs the waist
into its limits."""
_NEIGHBOURS = {
    "front": ("front", "front-side", "knee-up"),
    "front-side": ("front-side", "front", "side"),
    "side": ("side", "front-side", "back"),
    "back": ("back", "side"),
    "knee-up": ("knee-up", "front"),
}
"""Modes a later key may switch to from each mode."""
_SS_RISE = ((-0.04, 0.04), (-0.03, 0.06), (0.03, 0.15))
"""Range of the single-support pelvis offset from the double-support stance (m), per swing-foot bin."""
_LEAN = {"front": -0.55, "side": 0.05, "back": 0.45, "front-side": -0.25, "knee-up": -0.3}
"""Pelvis pitch (forward lean) added per mode at full intensity: a forward raise leans back, a back
kick leans forward — as a person does, and what lets the foot rise."""


def sample_leg_key(rng: np.random.Generator, mode: str, intensity: float) -> Array:
    """A raw (λ = 1) swing-leg key in the outward convention, for one of `MODES`."""
    if mode not in _MODE_RANGE:
        raise ValueError(f"unknown swing-leg mode {mode!r}; expected one of {MODES}")
    low, high = (np.array(x) for x in _MODE_RANGE[mode])
    key = low + intensity * (high - low) + rng.uniform(-1.0, 1.0, size=6) * _JITTER
    key[3] = max(key[3], MIN_KEY_KNEE)
    return key


def _arm_pose(
    rng: np.random.Generator, spread: float, swing_side: str | None = None, deep: bool = False
) -> dict[str, float]:
    """A random arm and waist posture; ``spread`` ∈ [0, 1] scales how far from the rest pose it goes.

    The arms are kept out from the body (shoulder roll ≥ 0.3; 0.9–1.5 on the swing side, whose arm
    would otherwise meet the raised thigh; ≥ 0.6 on the support side in deep squats, where the torso
    leans over the support thigh).
    """
    pose: dict[str, float] = {}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        pose[f"{side}_shoulder_pitch_joint"] = float(rng.uniform(0.3 - 1.8 * spread, 0.3 + 0.2 * spread))
        if side == swing_side:  # out of the raised thigh's way
            roll = float(rng.uniform(0.9, 1.5))
        elif deep:  # a deep squat leans the torso over the support thigh
            roll = float(rng.uniform(0.6, 1.3))
        else:
            roll = float(rng.uniform(0.3 + 0.2 * spread, 0.35 + 1.0 * spread))
        pose[f"{side}_shoulder_roll_joint"] = sign * roll
        pose[f"{side}_shoulder_yaw_joint"] = float(rng.uniform(-0.4, 0.4) * spread)
        pose[f"{side}_elbow_joint"] = float(rng.uniform(0.2, 0.6 + 0.8 * spread))
        pose[f"{side}_wrist_roll_joint"] = float(rng.uniform(-0.3, 0.3) * spread)
        pose[f"{side}_wrist_pitch_joint"] = float(rng.uniform(-0.3, 0.3) * spread)
        pose[f"{side}_wrist_yaw_joint"] = float(rng.uniform(-0.3, 0.3) * spread)
    pose["waist_yaw_joint"] = float(rng.uniform(-0.35, 0.35) * spread)
    pose["waist_roll_joint"] = float(rng.uniform(-0.12, 0.12) * spread)
    pose["waist_pitch_joint"] = float(rng.uniform(-0.05, 0.3) * spread)
    return pose


def _upper_vector(pose: dict[str, float]) -> Array:
    return np.array([pose[n] for n in _UPPER])


class SolePredictor:
    """Forward kinematics of one leg with the pelvis at the origin: the swing sole centre and foot
    orientation in the pelvis frame (batched numpy, `batch_ik.leg_in_pelvis`)."""

    def __init__(self, swing_side: str) -> None:
        self.side = 0 if swing_side == "left" else 1
        self.leg = leg_indices(swing_side)
        self.hip_in_pelvis = _hip_roll_origin(self.side)

    def sole_in_pelvis(self, leg_q: Array) -> tuple[Array, Array]:
        """Sole centre ([T, 3]) and foot orientation ([T, 3, 3]) in the pelvis frame for each row of
        swing-leg joints ([T, 6], joint convention)."""
        rot, origin = leg_in_pelvis(self.side, np.asarray(leg_q, np.float64))
        return origin + rot @ feet.SOLE_CENTER_FOOT, rot


def _hip_roll_origin(side: int) -> Array:
    """Origin of the hip-roll link in the pelvis frame in the zero pose."""
    from ddc.motions.batch_ik import _tree

    t = _tree()
    pitch, roll = t.leg[side][0], t.leg[side][1]
    return np.asarray(t.local_p[pitch] + t.local_R[pitch] @ t.local_p[roll])


@dataclass(frozen=True, kw_only=True)
class Design:
    """Everything drawn at random for one clip. The swing-leg path (``leg_raw`` and what follows from
    it) is filled in by `with_lift_off` once the leg's pose at lift-off is known."""

    cls: str
    support: int
    """0: the left foot supports (the right swings), 1: the right supports."""
    pelvis_target: float
    """Per-clip mean pelvis height the design aims at (m)."""
    swing_target: float
    """Per-clip mean swing sole-centre height the design aims at (m)."""
    ss_start: int
    ss_end: int
    """Single-support window ``[ss_start, ss_end)``."""
    support_pose: pin.SE3
    """World pose of the support foot's ankle-roll frame (fixed for the whole clip)."""
    swing_floor_pose: pin.SE3
    """World pose of the swing foot's ankle-roll frame while it stands on the floor."""
    com_xy: Array
    """Horizontal CoM target ([T, 2])."""
    pelvis_z: Array
    pelvis_rpy: Array
    beta: Array
    """Blend of the swing target: 0 floor-anchored, 1 the leg path ([T])."""
    swing_anchor: Array
    """Floor-anchored swing sole-centre target (world, [T, 3]): the floor spot plus a vertical lift."""
    lift: Array
    """Vertical lift of that anchor ([T], m)."""
    clearance: float
    """Sole-centre height of the λ = 0 end of the swing path (m)."""
    key_times: tuple[tuple[float, float], ...]
    """(arrive, leave) frames of the key poses inside the window."""
    intensity: tuple[float, ...]
    """Intensity u ∈ [0, 1] of each key (how high its mode takes the foot)."""
    leg_keys: tuple[tuple[float, ...], ...] = ()
    """Raw (λ = 1) swing-leg key of each key time (outward convention); empty until `draw_leg_keys`."""
    upper: Array
    """Waist and arm posture track ([T, 17])."""
    params: dict[str, float | int | str]
    """Scalar design parameters (recorded in the clip metadata)."""
    leg_raw: Array | None = None
    """Raw (λ = 1) swing-leg path, outward convention ([T, 6]); None until `with_lift_off`."""
    offset_raw: Array | None = None
    """Sole-centre offset from the pelvis origin (world axes, [T, 3]) along the raw path."""
    offset_low: Array | None = None
    """The λ = 0 end: under the swing hip, ``clearance`` above the floor (world axes, [T, 3])."""
    foot_rot_raw: Array | None = None
    """Swing-foot orientation (world, [T, 3, 3]) along the raw path."""
    path_rot: Array | None = None
    """Pelvis orientations ([T, 3, 3]) the world-axes path offsets were computed under."""
    pelvis_rot_track: Array | None = None
    """Pelvis orientation targets ([T, 3, 3]) that replace ``pelvis_rpy`` (see `with_pelvis_motion`)."""

    @property
    def num_frames(self) -> int:
        return int(self.pelvis_z.shape[0])

    @property
    def swing_side(self) -> str:
        return "right" if self.support == 0 else "left"

    @property
    def lift_off_frame(self) -> int:
        """The last double-support frame before the window: the leg's path starts from its pose there."""
        return self.ss_start - 1

    def with_lift_off(self, leg_joints: Array, pelvis_rot: Array | None = None, *, stride: int = 1) -> Design:
        """The design with its swing-leg path, starting from and returning to ``leg_joints`` (the swing
        leg's joint angles at the lift-off frame, joint convention).

        ``pelvis_rot`` is the pelvis orientation actually reached at the lift-off frame; the designed
        pelvis orientation track is re-anchored to it (a constant correction ``R_actual R_design⁻¹``), so
        that the path's first point and foot orientation are exactly those of the foot on the floor.
        ``stride`` > 1 evaluates the leg's forward kinematics on every ``stride``-th frame only and
        interpolates (a cheap estimate, for screening designs).
        """
        T = self.num_frames
        signs = leg_signs(self.swing_side)
        start = np.asarray(leg_joints, dtype=np.float64) * signs
        up0, down1 = float(self.ss_start - 1), float(self.ss_end)
        if len(self.leg_keys) != len(self.key_times):
            raise RuntimeError("Design.draw_leg_keys has not been called")
        times = [list(t) for t in self.key_times]
        # a big first (last) swing takes longer: its minimum-jerk peak joint speed stays ≤ LEG_SPEED
        dt = 1.0 / 50.0
        for idx, _end in ((0, up0), (-1, down1)):
            travel = float(np.abs(np.array(self.leg_keys[idx]) - start).max())
            frames = min(MINJERK_PEAK * travel / (LEG_SPEED * dt), MAX_SWING_FRAMES)
            a, lv = times[idx]
            if idx == 0:
                times[0] = [max(a, up0 + frames), max(lv, up0 + frames)]
            else:
                times[-1] = [min(a, down1 - frames), min(lv, down1 - frames)]
        if len(times) > 1 and times[0][1] > times[1][0]:
            times[0][1] = times[0][0] = min(times[0][0], times[1][0])
        if len(times) > 1 and times[-1][0] < times[-2][1]:
            times[-1][0] = times[-1][1] = max(times[-1][1], times[-2][1])
        keys: list[tuple[float, float, npt.ArrayLike]] = [(up0, up0, start)]
        keys += [(a, lv, np.array(v)) for (a, lv), v in zip(times, self.leg_keys)]
        keys.append((down1, down1, start))
        leg_raw = keyed(T, keys)
        rot = rpy_matrices(self.pelvis_rpy)
        if pelvis_rot is not None:
            correction = np.asarray(pelvis_rot) @ rot[self.lift_off_frame].T
            rot = np.einsum("ij,tjk->tik", correction, rot)
        return dataclasses.replace(self, leg_raw=leg_raw)._with_path(rot, stride)

    def with_pelvis_motion(self, pelvis_rot: Array, blend_frames: float = 15.0) -> Design:
        """The design with the swing path recomputed under the pelvis orientations ``pelvis_rot``
        ([T, 3, 3]) — those a first solve actually reached — which also become the pelvis orientation
        targets. The world-axes swing targets are then consistent with where balance puts the pelvis,
        so the leg really follows its joint-space path instead of straining after a foot point that
        assumed another pelvis attitude.
        The new targets blend in from the designed ones over ``blend_frames`` after lift-off, so the
        pelvis orientation target stays continuous across the switch to single support.
        """
        design = rpy_matrices(self.pelvis_rpy)
        frames = np.arange(self.num_frames, dtype=np.float64)
        w = ramp(frames, self.ss_start - 1.0, self.ss_start - 1.0 + blend_frames)
        rot = np.empty_like(design)
        for k in range(self.num_frames):
            if w[k] <= 0.0:
                rot[k] = design[k]
            else:
                qa, qb = pin.Quaternion(design[k]), pin.Quaternion(np.asarray(pelvis_rot[k]))
                rot[k] = qa.slerp(float(w[k]), qb).toRotationMatrix()
        return dataclasses.replace(self, pelvis_rot_track=rot)._with_path(rot)

    def _with_path(self, rot: Array, stride: int = 1) -> Design:
        """Cartesian swing path (world axes, pelvis-relative) of ``leg_raw`` under pelvis orientations ``rot``
        (forward kinematics on every ``stride``-th air frame, linearly interpolated in between)."""
        if self.leg_raw is None:
            raise RuntimeError("Design.with_lift_off has not been called")
        T = self.num_frames
        signs = leg_signs(self.swing_side)
        predictor = SolePredictor(self.swing_side)
        air = np.flatnonzero(self.beta > 0)
        offset_raw = np.zeros((T, 3))
        offset_low = np.zeros((T, 3))
        foot_rot = np.tile(np.eye(3), (T, 1, 1))
        if stride > 1:
            knots = np.unique(np.concatenate([air[::stride], air[-1:]]))
            kpos, krot = predictor.sole_in_pelvis((self.leg_raw * signs)[knots])
            rel_pos = np.stack([np.interp(air, knots, kpos[:, i]) for i in range(3)], axis=1)
            nearest = np.clip(np.searchsorted(knots, air), 0, len(knots) - 1)
            rel_rot = krot[nearest]
        else:
            rel_pos, rel_rot = predictor.sole_in_pelvis((self.leg_raw * signs)[air])
        offset_raw[air] = np.einsum("tij,tj->ti", rot[air], rel_pos)
        # where the joint-space path would dip below the clearance height (a knee straightening right
        # after lift-off, say), lift it smoothly: h ← c + smax(h − c), smax(x) = (x + √(x² + w²)) / 2
        height = self.pelvis_z[air] + offset_raw[air, 2] - self.clearance
        height = 0.5 * (height + np.sqrt(height**2 + PATH_SMOOTHING**2))
        offset_raw[air, 2] = self.clearance + height - self.pelvis_z[air]
        foot_rot[air] = np.einsum("tij,tjk->tik", rot[air], rel_rot)
        hip = np.einsum("tij,j->ti", rot[air], predictor.hip_in_pelvis)
        offset_low[air, :2] = hip[:, :2]
        offset_low[air, 2] = self.clearance - self.pelvis_z[air]
        return dataclasses.replace(
            self, offset_raw=offset_raw, offset_low=offset_low, foot_rot_raw=foot_rot, path_rot=rot.copy()
        )

    def with_pelvis_shift(self, dz: float) -> Design:
        """The design with the pelvis height target shifted by ``dz`` from the window on (the frames
        before it are already solved), fading in over the window's first 16 frames. The swing path,
        attached to the pelvis, moves with it."""
        frames = np.arange(self.num_frames, dtype=np.float64)
        fade = ramp(frames, self.ss_start - 1.0, self.ss_start + 15.0)
        return dataclasses.replace(self, pelvis_z=self.pelvis_z + dz * fade)

    def _path(self) -> tuple[Array, Array, Array, Array]:
        if self.leg_raw is None or self.offset_raw is None or self.offset_low is None or self.foot_rot_raw is None:
            raise RuntimeError("Design.with_lift_off has not been called: the swing-leg path is unknown")
        return self.leg_raw, self.offset_raw, self.offset_low, self.foot_rot_raw

    def swing_offset(self, lift_scale: float) -> Array:
        """Pelvis-relative swing sole-centre target for lift λ ([T, 3])."""
        _, raw, low, _ = self._path()
        return low + lift_scale * (raw - low)

    def swing_offset_local(self, lift_scale: float) -> Array:
        """`swing_offset` expressed in the pelvis frame of `path_rot` (what the IK tracks)."""
        if self.path_rot is None:
            raise RuntimeError("Design.with_lift_off has not been called: the swing path is unknown")
        return np.einsum("tji,tj->ti", self.path_rot, self.swing_offset(lift_scale))

    def sole_height(self, lift_scale: float) -> Array:
        """Designed swing sole-centre height per frame ([T]), including the floor-anchored blend."""
        air = self.pelvis_z + self.swing_offset(lift_scale)[:, 2]
        return (1.0 - self.beta) * self.lift + self.beta * air

    def lift_for(self, swing_mean: float) -> float:
        """The λ whose designed per-clip mean swing sole height is ``swing_mean`` (affine in λ)."""
        a = float(self.sole_height(0.0).mean())
        b = float(self.sole_height(1.0).mean()) - a
        return (swing_mean - a) / b if b > 1e-9 else math.inf

    def foot_rot_target(self, lift_scale: float) -> Array:
        """Swing-foot orientation target per frame: flat on the floor, turning (by β·λ of the rotation)
        into the orientation the raw leg path gives the foot.

        The partial rotation uses a rotation vector unwrapped along the path (a plain slerp takes the
        short arc, which flips when the foot passes half a turn from flat, as in a back kick)."""
        _, _, _, raw = self._path()
        flat = np.asarray(self.swing_floor_pose.rotation)
        out = np.tile(flat, (self.num_frames, 1, 1))
        air = np.flatnonzero(self.beta > 0)
        if air.size == 0:
            return out
        w = log3(np.einsum("ji,tjk->tik", flat, raw[air]))
        angle = np.linalg.norm(w, axis=1)
        other = w * (1.0 - 2.0 * math.pi / np.where(angle > 1e-9, angle, 1.0))[:, None]
        for n in range(1, air.size):  # unwrap along the path: the nearer of the two equivalent vectors
            if angle[n] > 1e-9 and np.linalg.norm(other[n] - w[n - 1]) < np.linalg.norm(w[n] - w[n - 1]):
                w[n] = other[n]
        out[air] = flat @ exp3((self.beta[air] * lift_scale)[:, None] * w)
        return out

    def plan(self, lift_scale: float) -> Plan:
        """The per-frame IK targets for lift λ."""
        leg_raw, _, _, _ = self._path()
        T = self.num_frames
        posture = np.tile(g1.DEFAULT_POSE, (T, 1))
        weight = np.full((T, g1.NUM_DOF), W_LEG)
        for side in ("left", "right"):
            posture[:, leg_indices(side)] = LEG_REST * leg_signs(side)
        posture[:, [J[n] for n in _UPPER]] = self.upper
        for n in _UPPER:
            weight[:, J[n]] = W_WAIST if "waist" in n else W_ARM
        leg = leg_indices(self.swing_side)
        rest = LEG_REST * leg_signs(self.swing_side)
        swing_leg = (LEG_REST + lift_scale * (leg_raw - LEG_REST)) * leg_signs(self.swing_side)
        b = self.beta[:, None]
        posture[:, leg] = (1.0 - b) * rest + b * swing_leg
        weight[:, leg] += W_SWING_LEG * b
        return Plan(
            design=self,
            lift_scale=lift_scale,
            posture=posture,
            posture_weight=weight,
            swing_offset=self.swing_offset_local(lift_scale),
            foot_rot=self.foot_rot_target(lift_scale),
        )

    def double_support_plan(self) -> Plan:
        """Targets valid for the frames before the window (they do not depend on the swing path)."""
        T = self.num_frames
        posture = np.tile(g1.DEFAULT_POSE, (T, 1))
        weight = np.full((T, g1.NUM_DOF), W_LEG)
        for side in ("left", "right"):
            posture[:, leg_indices(side)] = LEG_REST * leg_signs(side)
        posture[:, [J[n] for n in _UPPER]] = self.upper
        for n in _UPPER:
            weight[:, J[n]] = W_WAIST if "waist" in n else W_ARM
        return Plan(
            design=self,
            lift_scale=0.0,
            posture=posture,
            posture_weight=weight,
            swing_offset=np.zeros((T, 3)),
            foot_rot=np.tile(np.eye(3), (T, 1, 1)),
        )


@dataclass(frozen=True, kw_only=True)
class Plan:
    """A `Design` with its lift chosen: what the IK is asked, frame by frame."""

    design: Design
    lift_scale: float
    posture: Array
    posture_weight: Array
    swing_offset: Array
    """Swing sole-centre target offset from the pelvis origin, pelvis frame ([T, 3])."""
    foot_rot: Array

    @property
    def num_frames(self) -> int:
        return self.design.num_frames

    def in_double_support(self, k: int) -> bool:
        return not (self.design.ss_start <= k < self.design.ss_end)

    def batch_targets(self, start: int, stop: int) -> BatchTargets:
        """The IK targets of frames ``[start, stop)``, stacked (the same values `targets` gives frame by
        frame, as `batch_ik.stack_targets` stacks them)."""
        d = self.design
        f = np.arange(start, stop)
        B = f.size
        single = (f >= d.ss_start) & (f < d.ss_end)
        double = ~single
        sg = single.astype(np.float64)
        beta = d.beta[f]
        near = (1.0 - d.lift[f] / d.clearance) ** 4
        eye = np.broadcast_to(np.eye(3), (B, 3, 3))
        return BatchTargets(
            com_xy=np.array(d.com_xy[f], np.float64),
            posture=np.array(self.posture[f], np.float64),
            posture_weight=np.array(self.posture_weight[f], np.float64),
            pelvis_z=np.array(d.pelvis_z[f], np.float64),
            pelvis_z_weight=W_PELVIS_Z,
            pelvis_rot=rpy_matrices(d.pelvis_rpy[f]) if d.pelvis_rot_track is None else np.array(d.pelvis_rot_track[f]),
            pelvis_rot_weight=np.asarray(W_PELVIS_ROT, np.float64),
            double=double,
            swing_pose_R=np.where(double[:, None, None], np.asarray(d.swing_floor_pose.rotation), eye),
            swing_pose_p=double[:, None] * np.asarray(d.swing_floor_pose.translation),
            swing_pos=sg[:, None] * self.swing_offset[f],
            swing_pos_rel=np.where(single, beta, 1.0),
            swing_pos_abs=sg[:, None] * d.swing_anchor[f],
            swing_pos_weight=sg * (W_SWING + W_NEAR_FLOOR_POS * near),
            swing_rot=np.where(single[:, None, None], self.foot_rot[f], eye),
            swing_rot_weight=sg * (W_FOOT_ROT + W_FLAT * (1.0 - beta) ** 2 + W_NEAR_FLOOR * near),
        )

    def targets(self, k: int) -> FrameTargets:
        """The IK targets of frame ``k``."""
        d = self.design
        common = dict(
            com_xy=d.com_xy[k],
            posture=self.posture[k],
            posture_weight=self.posture_weight[k],
            pelvis_z=float(d.pelvis_z[k]),
            pelvis_z_weight=W_PELVIS_Z,
            pelvis_rot=rpy_matrix(d.pelvis_rpy[k]) if d.pelvis_rot_track is None else d.pelvis_rot_track[k],
            pelvis_rot_weight=W_PELVIS_ROT,
        )
        if self.in_double_support(k):
            return FrameTargets(**common, swing_pose=d.swing_floor_pose)  # type: ignore[arg-type]
        beta = float(d.beta[k])
        return FrameTargets(
            **common,  # type: ignore[arg-type]
            swing_pos=self.swing_offset[k],
            swing_pos_rel=beta,
            swing_pos_abs=d.swing_anchor[k],
            swing_pos_weight=W_SWING + W_NEAR_FLOOR_POS * (1.0 - float(d.lift[k]) / d.clearance) ** 4,
            swing_rot=self.foot_rot[k],
            swing_rot_weight=W_FOOT_ROT
            + W_FLAT * (1.0 - beta) ** 2
            + W_NEAR_FLOOR * (1.0 - float(d.lift[k]) / d.clearance) ** 4,
        )


def target_box(cls: str, cfg: GeneratorCfg) -> tuple[tuple[float, float], tuple[float, float]]:
    """((pelvis lo, hi), (swing lo, hi)) the per-clip targets of class ``cls`` are drawn in: the class bin
    ∩ ``target_pelvis_range`` / ``target_swing_range`` ∩ the class's ``class_targets`` entry."""
    (p_lo, p_hi), (f_lo, f_hi) = classes.bin_range(cls)
    p_lo, p_hi = max(p_lo, cfg.target_pelvis_range[0]), min(p_hi, cfg.target_pelvis_range[1])
    f_lo, f_hi = max(f_lo, cfg.target_swing_range[0]), min(f_hi, cfg.target_swing_range[1])
    for entry in cfg.class_targets:
        if entry[0] == cls:
            a, b, c, d = (float(x) for x in entry[1:5])
            p_lo, p_hi, f_lo, f_hi = max(p_lo, a), min(p_hi, b), max(f_lo, c), min(f_hi, d)
    if not (p_lo < p_hi and f_lo < f_hi):
        raise ValueError(f"GeneratorCfg: empty target box for class {cls}")
    return (p_lo, p_hi), (f_lo, f_hi)


def draw_leg_keys(rng: np.random.Generator, design: Design) -> Design:
    """The design with freshly drawn (jittered) swing-leg keys for its modes and intensities."""
    modes = str(design.params["modes"]).split(",")
    keys = tuple(
        tuple(float(x) for x in sample_leg_key(rng, m, u)) for m, u in zip(modes, design.intensity)
    )
    return dataclasses.replace(design, leg_keys=keys)


def sample_design(rng: np.random.Generator, cls: str, support: int, cfg: GeneratorCfg) -> Design:
    """Draw one clip design for class ``cls`` with the given support foot (0 left, 1 right)."""
    T = cfg.num_frames
    frames = np.arange(T, dtype=np.float64)
    (p_lo, p_hi), (f_lo, f_hi) = target_box(cls, cfg)
    inset = 0.003
    pelvis_target = float(rng.uniform(p_lo + inset, p_hi - inset))
    swing_target = float(rng.uniform(f_lo + inset, f_hi - inset))

    s = 1.0 if support == 1 else -1.0  # lateral sign of the swing foot
    width = float(rng.uniform(cfg.stance_width[0], cfg.stance_width[1]))
    stagger = float(rng.uniform(-0.03, 0.03))
    support_pose = pin.SE3(np.eye(3), np.array([-stagger / 2, -s * width / 2, feet.SOLE_HEIGHT]))
    swing_floor_pose = pin.SE3(np.eye(3), np.array([stagger / 2, s * width / 2, feet.SOLE_HEIGHT]))
    sup_sole = np.asarray(support_pose.act(feet.SOLE_CENTER_FOOT))
    swing_sole = np.asarray(swing_floor_pose.act(feet.SOLE_CENTER_FOOT))
    mid = 0.5 * (sup_sole + swing_sole)

    ss_start = int(rng.integers(cfg.ss_start[0], cfg.ss_start[1] + 1))
    ss_end = ss_start + int(rng.integers(cfg.ss_frames[0], cfg.ss_frames[1] + 1))
    n_lift = int(rng.integers(cfg.lift_frames[0], cfg.lift_frames[1] + 1))
    clearance = float(rng.uniform(cfg.lift_clearance[0], cfg.lift_clearance[1]))
    n_vert = max(6, n_lift // 2)
    up0 = ss_start - 1.0  # the last double-support frame: the foot starts to move right after it
    down1 = float(ss_end)  # the first double-support frame after the window: the foot is back
    in_ss = (frames >= ss_start) & (frames < ss_end)
    lift = clearance * np.minimum(ramp(frames, up0, up0 + n_vert), ramp(-frames, -down1, -(down1 - n_vert)))
    n_beta = max(n_vert, int(round(0.75 * n_lift)))
    beta = np.minimum(ramp(frames, up0, up0 + n_beta), ramp(-frames, -down1, -(down1 - n_beta)))
    beta[~in_ss] = 0.0
    lift[~in_ss] = 0.0
    first_key = up0 + n_lift
    last_key = down1 - n_lift

    # key times inside the single-support window
    n_keys = int(rng.choice([1, 2, 2, 3, 3]))
    span = last_key - first_key
    transitions = rng.uniform(30, 45, size=n_keys - 1)
    while n_keys > 1 and transitions.sum() > span - 10 * n_keys:
        n_keys -= 1
        transitions = transitions[:-1]
    holds = rng.dirichlet(np.ones(n_keys)) * (span - transitions.sum())
    times: list[tuple[float, float]] = []
    t = float(first_key)
    for i in range(n_keys):
        times.append((t, t + float(holds[i])))
        t = times[-1][1] + (float(transitions[i]) if i < n_keys - 1 else 0.0)
    times[-1] = (times[-1][0], float(last_key))

    # key values (the swing-leg keys are drawn separately: `draw_leg_keys`)
    foot_bin = classes.class_bins(cls)[1]
    # the single-support pelvis may sit above or below the double-support stance; high-foot classes
    # stand up a little in single support (a higher hip lifts the foot higher) and crouch lower in
    # double support, keeping the per-clip mean in the class
    rise = float(rng.uniform(*_SS_RISE[foot_bin]))
    # ... but the double-support crouch stays above MIN_STANCE_PELVIS (the window is ~2/3 of the clip)
    rise = min(rise, max(0.0, (pelvis_target - MIN_STANCE_PELVIS) / 0.7))
    pelvis_dz = rise + rng.uniform(-0.03, 0.03, size=n_keys)
    depth = float(np.clip(0.72 - pelvis_target, 0.0, 0.35))
    mode_p = np.array([_MODE_WEIGHTS[foot_bin][m] for m in MODES])
    mode_p /= mode_p.sum()
    first = str(rng.choice(MODES, p=mode_p))
    modes = [first]
    for _ in range(n_keys - 1):
        # a later key keeps the mode or moves to a neighbouring one (front ↔ back would sweep the foot
        # under the hip)
        near = [m for m in MODES if m in _NEIGHBOURS[modes[-1]]]
        p_near = np.array([_MODE_WEIGHTS[foot_bin][m] for m in near])
        modes.append(str(rng.choice(near, p=p_near / p_near.sum())) if rng.random() < 0.5 else modes[-1])
    intensity = rng.uniform(*_INTENSITY[foot_bin], size=n_keys)
    lean = 1.1 * depth + rng.uniform(-0.1, 0.1, size=n_keys)
    lean += np.array([_LEAN[m] for m in modes]) * intensity
    lean = np.clip(lean, -0.35, 0.7)
    rpy = np.stack([rng.uniform(-0.06, 0.06, size=n_keys), lean, rng.uniform(-0.2, 0.2, size=n_keys)], axis=1)
    spread = float(rng.uniform(0.3, 1.0))
    swing_side = "right" if support == 0 else "left"
    deep = depth > 0.15
    upper_keys = [_upper_vector(_arm_pose(rng, spread, swing_side, deep)) for _ in range(n_keys)]
    com_off = np.stack([rng.uniform(-0.02, 0.015, size=n_keys), rng.uniform(-0.004, 0.004, size=n_keys)], axis=1)

    rest_start = _upper_vector(_arm_pose(rng, 0.1))
    rest_end = _upper_vector(_arm_pose(rng, 0.1))
    rest_rpy = np.array([0.0, 1.0 * depth + float(rng.uniform(0.0, 0.1)), 0.0])
    dz_start, dz_end = rng.uniform(-0.02, 0.02, size=2)
    end_arrive = min(float(T - 4), float(ss_end) + float(rng.uniform(22, 32)))

    # the pelvis returns to its rest orientation and height together with the leg's descent (the
    # balance a raised leg needs goes away with it); the arms take their time
    body_arrive = float(ss_end) + float(rng.uniform(2, 10))

    def track(start: npt.ArrayLike, keys: list[Array] | Array, end: npt.ArrayLike, arrive: float = end_arrive) -> Array:
        ks: list[tuple[float, float, npt.ArrayLike]] = [(0.0, 2.0, start)]
        ks += [(a, lv, v) for (a, lv), v in zip(times, keys)]
        ks.append((arrive, float(T - 1), end))
        return keyed(T, ks)

    pelvis_dz_track = track([dz_start], pelvis_dz[:, None], [dz_end], body_arrive)[:, 0]
    pelvis_offset = pelvis_target - float(pelvis_dz_track.mean())
    pelvis_z = pelvis_offset + pelvis_dz_track
    pelvis_rpy = track(rest_rpy, rpy, rest_rpy, body_arrive)
    upper = track(rest_start, upper_keys, rest_end)

    com_keys: list[tuple[float, float, npt.ArrayLike]] = [(0.0, 3.0, mid[:2])]
    for i, ((a, lv), off) in enumerate(zip(times, com_off)):
        arrive = float(ss_start - 5) if i == 0 else a
        leave = float(ss_end + 3) if i == n_keys - 1 else lv
        com_keys.append((arrive, leave, sup_sole[:2] + off))
    com_keys.append((float(T - 5), float(T - 1), mid[:2]))
    com_xy = keyed(T, com_keys)

    params: dict[str, float | int | str] = {
        "stance_width": width,
        "stagger": stagger,
        "n_keys": n_keys,
        "modes": ",".join(modes),
        "lift_frames": n_lift,
        "lift_clearance": clearance,
        "pelvis_offset": float(pelvis_offset),
        "arm_spread": spread,
    }
    return Design(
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
        swing_anchor=swing_sole[None, :] + lift[:, None] * np.array([0.0, 0.0, 1.0]),
        lift=lift,
        clearance=clearance,
        key_times=tuple(times),
        intensity=tuple(float(u) for u in intensity),
        upper=upper,
        params=params,
    )
