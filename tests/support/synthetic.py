"""Synthetic trials for the metric tests: a G1 standing still on one flat foot at a known pose.

No physics: every array is scripted. `standing_fields` returns the `Trial` keyword arguments as plain
(writeable) arrays so a test can script the part it is about, then `build` makes the `Trial`.

The stance foot lies flat with its sole centre at `SOLE_XY` on the floor, heading ``yaw``; the CoM sits
`COM_HEIGHT` above the sole centre at rest; the swing foot is lifted; the stance foot carries m·g.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from ddc.robot import feet
from ddc.robot.g1 import CONTROL_PERIOD
from ddc.scorer.trial import Trial

MASS = 35.0
"""Mass of the synthetic robot, kg."""
G = 9.81
NOMINAL_BASE_HEIGHT = 0.75
"""Pelvis height of the synthetic nominal stand, m."""
COM_HEIGHT = 0.7
"""CoM height above the stance sole, m."""
SOLE_XY = np.array([0.2, 0.1])
"""World xy of the stance foot's sole centre."""

# Hand-derived geometry of the support polygon (foot frame, see ddc.robot.feet): heel at x = −0.05 with
# half-width 0.025, toe at x = 0.12 with half-width 0.03; the sole centre is at x = 0.035.
HEEL_X, TOE_X = -0.05, 0.12
SOLE_X = (2 * HEEL_X + 2 * TOE_X) / 4


def half_width_at(x_foot: float) -> float:
    """Lateral half-width of the support polygon at foot-frame x (edges extended as lines)."""
    return 0.025 + (x_foot - HEEL_X) * (0.03 - 0.025) / (TOE_X - HEEL_X)


def yaw_matrix(yaw: float) -> npt.NDArray[np.float64]:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_quat(yaw: float) -> npt.NDArray[np.float64]:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def roll_quat(angle: float) -> npt.NDArray[np.float64]:
    return np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])


def heading_to_world(v_heading: npt.ArrayLike, yaw: float) -> npt.NDArray[np.float64]:
    """Rotate (..., 2) heading-frame xy vectors into the world."""
    v = np.asarray(v_heading, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def standing_fields(
    n_ticks: int = 100,
    *,
    support_side: str = "left",
    yaw: float = 0.0,
    window: tuple[int, int] | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Keyword arguments of a `Trial` of a robot standing still on one foot (writeable arrays)."""
    T = n_ticks
    stance = 0 if support_side == "left" else 1
    R = yaw_matrix(yaw)
    sole = np.array([*SOLE_XY, 0.0])
    stance_pos = sole - R @ feet.SOLE_CENTER_FOOT
    side = 1.0 if support_side == "left" else -1.0
    swing_pos = stance_pos + R @ np.array([0.0, -side * 0.2, 0.15])
    foot_pos = np.zeros((T, 2, 3))
    foot_pos[:, stance] = stance_pos
    foot_pos[:, 1 - stance] = swing_pos
    foot_quat = np.tile(yaw_quat(yaw), (T, 2, 1))
    force = np.zeros((T, 2))
    force[:, stance] = MASS * G
    com = np.tile([*SOLE_XY, COM_HEIGHT], (T, 1))
    base_pos = np.tile([*SOLE_XY, NOMINAL_BASE_HEIGHT], (T, 1))
    base_quat = np.tile(yaw_quat(yaw), (T, 1))
    rng = np.random.default_rng(seed)
    keypoints = np.tile(rng.uniform(-0.5, 0.5, (12, 3)) + np.array([0.0, 0.0, 0.6]), (T, 1, 1))
    keypoints[:, 0] = base_pos  # keypoint 0 is the pelvis origin (the fall rule reads the reference's)
    qpos = np.zeros((T, 36))
    qpos[:, :3] = base_pos
    qpos[:, 3:7] = base_quat
    return {
        "com_pos": com,
        "com_vel": np.zeros((T, 3)),
        "base_pos": base_pos,
        "base_quat": base_quat,
        "keypoint_pos": keypoints,
        "foot_force_z": force,
        "foot_pos": foot_pos,
        "foot_quat": foot_quat,
        "qpos": qpos,
        "qvel": np.zeros((T, 35)),
        "ref_keypoint_pos": keypoints.copy(),
        "support_side": support_side,
        "ss_window": window if window is not None else (0, T),
        "mass": MASS,
        "nominal_base_height": NOMINAL_BASE_HEIGHT,
        "dt": CONTROL_PERIOD,
        "clip_id": "synthetic",
        "seed": 0,
        "policy": "scripted",
    }


def build(kw: dict[str, Any]) -> Trial:
    return Trial(**kw)


def standing_trial(n_ticks: int = 100, **kwargs: Any) -> Trial:
    return build(standing_fields(n_ticks, **kwargs))
