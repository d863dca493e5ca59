"""The reference a controller tracks: a small clip interface.

A `Reference` is the per-frame motion command of one clip at 50 Hz — reference joint positions and
velocities, root orientation and position, and the support phase. The motions package builds these from
its clips (`ddc.motions`); a `Reference` can equally be made from arrays (tests, a user's own motion).

The observation's future window samples `FUTURE_OFFSETS` control ticks ahead of the current frame
(20, 40, 80, 160 and 320 ms): dense near the present for the next step's command, sparse further out
so the policy sees a support switch or a swing-foot lift coming a third of a second before it starts
(the anticipatory postural adjustment of the paper). Frames past the clip end repeat the last frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ddc.robot import g1

FUTURE_OFFSETS: tuple[int, ...] = (1, 2, 4, 8, 16)
"""Control ticks ahead of the current frame sampled by the observation's future window."""
FPS = g1.CONTROL_HZ
"""Frames per second of a reference (the control rate)."""


@dataclass(frozen=True)
class Reference:
    """A motion reference at 50 Hz. All arrays have a leading frame axis T."""

    joint_pos: npt.NDArray[np.float64]
    """(T, 29) reference joint positions (rad, Unitree order)."""
    joint_vel: npt.NDArray[np.float64]
    """(T, 29) reference joint velocities (rad/s)."""
    root_quat: npt.NDArray[np.float64]
    """(T, 4) reference root (pelvis) orientation, w x y z, world frame."""
    root_pos: npt.NDArray[np.float64]
    """(T, 3) reference root position (m, world)."""
    support: npt.NDArray[np.float64]
    """(T, 2) reference support phase: 1 where the (left, right) foot is a support foot."""
    clip_id: str = "reference"
    """Name of the clip this reference came from."""
    ss_window: tuple[int, int] | None = None
    """[start, end) frames of the single-support window, if the clip has one."""

    def __post_init__(self) -> None:
        t = self.joint_pos.shape[0]
        shapes = {
            "joint_pos": (t, g1.NUM_DOF),
            "joint_vel": (t, g1.NUM_DOF),
            "root_quat": (t, 4),
            "root_pos": (t, 3),
            "support": (t, 2),
        }
        for name, shape in shapes.items():
            arr = getattr(self, name)
            if arr.shape != shape:
                raise ValueError(f"Reference.{name} has shape {arr.shape}, expected {shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"Reference.{name} contains NaN or Inf")
        if t < 1:
            raise ValueError("Reference has no frames")

    @property
    def num_frames(self) -> int:
        return int(self.joint_pos.shape[0])

    def clamp(self, frame: int) -> int:
        return min(max(frame, 0), self.num_frames - 1)

    @classmethod
    def hold(cls, joint_pos: npt.ArrayLike | None = None, frames: int = 1, height: float = 0.757) -> Reference:
        """A static reference: the default pose (or ``joint_pos``) held, double support."""
        q = np.asarray(g1.DEFAULT_POSE if joint_pos is None else joint_pos, dtype=np.float64)
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1))
        return cls(
            joint_pos=np.tile(q, (frames, 1)),
            joint_vel=np.zeros((frames, g1.NUM_DOF)),
            root_quat=quat,
            root_pos=np.tile([0.0, 0.0, height], (frames, 1)),
            support=np.ones((frames, 2)),
            clip_id="hold",
        )


def resolve_reference(clip_id: str, motions_dir: str | None = None) -> Reference:
    """The reference for a clip id: ``hold``/``stand`` is the default stand held; anything else is looked
    up in the motion set (``motions_dir``, or the default built set)."""
    if clip_id in ("hold", "stand", ""):
        return Reference.hold(frames=1)
    from ddc.motions import reference_for_clip  # the one loader every role uses

    return reference_for_clip(clip_id, motions_dir)
