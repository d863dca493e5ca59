"""The Unitree G1 (29 DoF): the one file of truth for joint order, motors, gains, action scale and
default pose.

Joint order is the Unitree motor index (docs/robot.md §1), which is also the URDF joint order and the order
in which the MuJoCo plant and the pinocchio model are built. Position limits are read from the URDF
(`limits.py`); everything a sim-to-real contract must agree on lives here and is written into ONNX
metadata by export.

Gains follow docs/robot.md §1: per motor type, ``kp = a ω²`` and ``kd = 2 ζ a ω`` with the rotor armature
``a``, natural frequency 10 Hz and damping ratio 2; action scale ``0.25 · effort / kp``.

Effort limits: docs/robot.md §1. The URDF shipped by example-robot-data lists 35 N·m for the ankles and
waist roll/pitch; those joints are driven by two 5020 motors through a linkage and Unitree rates them
at 50 N·m, which is also what the published action scale (0.438577) implies. We use 50.
"""

from __future__ import annotations

import enum
import math

import numpy as np
import numpy.typing as npt

NUM_DOF = 29
"""Actuated joints of the 29-DoF G1."""
NUM_MOTORS = 35
"""Motor slots in the unitree_hg LowCmd / LowState messages (29–34 unused)."""

CONTROL_PERIOD = 0.02
"""Control period (s): the policy's 50 Hz tick, one frame of a motion clip, one lockstep tick."""
CONTROL_HZ = 50
"""Control (and motion-clip) rate, 1 / `CONTROL_PERIOD`."""
PHYSICS_PERIOD = 0.005
"""Physics timestep of the lockstep plant (s): 4 MuJoCo steps per control tick."""
GRAVITY = 9.81
"""Gravitational acceleration (m/s²), the plant's and every model's."""

JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)
"""URDF joint names in Unitree motor-index order."""

JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

LEFT_LEG = tuple(range(0, 6))
RIGHT_LEG = tuple(range(6, 12))
WAIST = (12, 13, 14)
LEFT_ARM = tuple(range(15, 22))
RIGHT_ARM = tuple(range(22, 29))

ROOT_BODY = "pelvis"
FOOT_BODIES = ("left_ankle_roll_link", "right_ankle_roll_link")
"""The bodies that carry each foot's contact spheres, (left, right)."""
IMU_BODY = "imu_in_pelvis"
"""The pelvis IMU — the one whose readings arrive in LowState."""


class Motor(enum.Enum):
    """Motor types of the G1 and their reflected rotor inertia (kg·m²), effort (N·m), speed (rad/s)."""

    M7520_14 = (0.010177520, 88.0, 32.0)
    M7520_22 = (0.025101925, 139.0, 20.0)
    M5020 = (0.003609725, 25.0, 37.0)
    M4010 = (0.00425, 5.0, 22.0)
    DUAL_5020 = (0.00721945, 50.0, 37.0)
    """Two 5020 through a linkage: ankles and waist roll/pitch."""

    @property
    def armature(self) -> float:
        return self.value[0]

    @property
    def effort(self) -> float:
        return self.value[1]

    @property
    def velocity(self) -> float:
        return self.value[2]


_LEG = (Motor.M7520_14, Motor.M7520_22, Motor.M7520_14, Motor.M7520_22, Motor.DUAL_5020, Motor.DUAL_5020)
_ARM = (Motor.M5020, Motor.M5020, Motor.M5020, Motor.M5020, Motor.M5020, Motor.M4010, Motor.M4010)
MOTORS: tuple[Motor, ...] = (*_LEG, *_LEG, Motor.M7520_14, Motor.DUAL_5020, Motor.DUAL_5020, *_ARM, *_ARM)
"""Motor type per joint, in joint order."""

NATURAL_FREQ_HZ = 10.0
DAMPING_RATIO = 2.0
_OMEGA = 2.0 * math.pi * NATURAL_FREQ_HZ

ARMATURE: npt.NDArray[np.float64] = np.array([m.armature for m in MOTORS])
EFFORT_LIMIT: npt.NDArray[np.float64] = np.array([m.effort for m in MOTORS])
VELOCITY_LIMIT: npt.NDArray[np.float64] = np.array([m.velocity for m in MOTORS])
KP: npt.NDArray[np.float64] = ARMATURE * _OMEGA**2
KD: npt.NDArray[np.float64] = 2.0 * DAMPING_RATIO * ARMATURE * _OMEGA
ACTION_SCALE: npt.NDArray[np.float64] = 0.25 * EFFORT_LIMIT / KP

_DEFAULT = {
    "left_hip_pitch_joint": -0.312,
    "right_hip_pitch_joint": -0.312,
    "left_knee_joint": 0.669,
    "right_knee_joint": 0.669,
    "left_ankle_pitch_joint": -0.363,
    "right_ankle_pitch_joint": -0.363,
    "left_shoulder_pitch_joint": 0.2,
    "right_shoulder_pitch_joint": 0.2,
    "left_shoulder_roll_joint": 0.2,
    "right_shoulder_roll_joint": -0.2,
    "left_elbow_joint": 0.6,
    "right_elbow_joint": 0.6,
}
DEFAULT_POSE: npt.NDArray[np.float64] = np.array([_DEFAULT.get(n, 0.0) for n in JOINT_NAMES])
"""Default standing joint positions (rad), the centre of the action space."""

for _arr in (ARMATURE, EFFORT_LIMIT, VELOCITY_LIMIT, KP, KD, ACTION_SCALE, DEFAULT_POSE):
    _arr.flags.writeable = False

MODE_MACHINE_G1_29 = 5
"""`mode_machine` the 29-DoF G1 reports in LowState; a LowCmd must echo it."""

MIRROR_PERMUTATION: tuple[int, ...] = (
    *range(6, 12), *range(0, 6), 12, 13, 14, *range(22, 29), *range(15, 22)
)
"""Joint index of each joint's left/right mirror image."""
MIRROR_SIGN: npt.NDArray[np.float64] = np.array(
    [1.0 if ("pitch" in n or "knee" in n or "elbow" in n) else -1.0 for n in JOINT_NAMES]
)
"""Sign flip of each joint's angle under the sagittal mirror (roll and yaw flip, pitch does not)."""
MIRROR_SIGN.flags.writeable = False


def mirror_joints(q: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Mirror joint positions (or velocities) left↔right about the sagittal plane."""
    q = np.asarray(q, dtype=np.float64)
    return q[..., list(MIRROR_PERMUTATION)] * MIRROR_SIGN

KEYPOINT_BODIES: tuple[str, ...] = (
    "pelvis",
    "torso_link",
    "left_hip_roll_link",
    "right_hip_roll_link",
    "left_knee_link",
    "right_knee_link",
    "left_ankle_roll_link",
    "right_ankle_roll_link",
    "left_shoulder_roll_link",
    "right_shoulder_roll_link",
    "left_wrist_yaw_link",
    "right_wrist_yaw_link",
)
"""The 12 tracking keypoints (HuB / OmniH2O convention; the paper does not list them, docs/robot.md §1):
pelvis, torso, hips, knees, ankles, shoulders and wrists. Keypoint = the link's origin."""

CRITIC_BODIES: tuple[str, ...] = (
    "pelvis",
    "torso_link",
    "left_hip_roll_link",
    "left_knee_link",
    "left_ankle_roll_link",
    "right_hip_roll_link",
    "right_knee_link",
    "right_ankle_roll_link",
    "left_shoulder_roll_link",
    "left_elbow_link",
    "left_wrist_yaw_link",
    "right_shoulder_roll_link",
    "right_elbow_link",
    "right_wrist_yaw_link",
)
"""The 14 rigid bodies whose base-frame positions and orientations the critic observes (docs/robot.md §7)."""
