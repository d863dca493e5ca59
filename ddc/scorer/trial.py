"""One recorded benchmark trial: the simulator's true state over T control ticks, plus the reference.

A `Trial` is what the metric suite (`ddc.scorer.metrics`) reads. It holds the `SimTruth` fields the
metrics need, stacked over the T ticks of one episode (50 Hz, ``dt`` = 0.02 s), the reference keypoints
of the clip on the same ticks (the sim starts at the clip's first frame, so tick ``t`` pairs with
reference frame ``t``), and what the scorer must know about the clip: which leg is the stance leg, the
single-support window, the robot's mass and its nominal standing pelvis height (recorded; the fall rule
compares with the reference's pelvis).

Arrays are stored as read-only float64 copies, validated once on construction; nothing here depends on
Zenoh or MuJoCo.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt

from ddc.robot.g1 import CONTROL_PERIOD
from ddc.schemas.messages import NQ, NUM_KEYPOINTS, NV

if TYPE_CHECKING:
    from ddc.schemas.messages import SimTruth

__all__ = ["ARRAY_FIELDS", "SupportSide", "Trial"]

SupportSide = Literal["left", "right"]
"""The stance leg of a clip's single-support phase."""

Array = npt.NDArray[np.float64]

# Per-tick shape (after the leading T axis) of every stacked array field.
_TICK_SHAPES: dict[str, tuple[int, ...]] = {
    "com_pos": (3,),
    "com_vel": (3,),
    "base_pos": (3,),
    "base_quat": (4,),
    "keypoint_pos": (NUM_KEYPOINTS, 3),
    "foot_force_z": (2,),
    "foot_pos": (2, 3),
    "foot_quat": (2, 4),
    "qpos": (NQ,),
    "qvel": (NV,),
    "ref_keypoint_pos": (NUM_KEYPOINTS, 3),
}
ARRAY_FIELDS: tuple[str, ...] = tuple(_TICK_SHAPES)
"""Names of the per-tick array fields of `Trial`, in declaration order."""
_TRUTH_FIELDS = tuple(name for name in _TICK_SHAPES if name != "ref_keypoint_pos")


@dataclass(frozen=True, kw_only=True, eq=False)
class Trial:
    """One recorded trial, arrays over T control ticks, world frame, SI units.

    Quaternions are (w, x, y, z). Foot arrays are ordered (left, right), as in `SimTruth`.
    """

    com_pos: Array
    """(T, 3) true whole-body CoM position, m."""
    com_vel: Array
    """(T, 3) true whole-body CoM velocity, m/s."""
    base_pos: Array
    """(T, 3) pelvis position, m (floor at z = 0)."""
    base_quat: Array
    """(T, 4) pelvis orientation (w, x, y, z)."""
    keypoint_pos: Array
    """(T, 12, 3) the 12 tracking keypoints (`ddc.robot.g1.KEYPOINT_BODIES`), m."""
    foot_force_z: Array
    """(T, 2) vertical ground-reaction force on the (left, right) foot, N."""
    foot_pos: Array
    """(T, 2, 3) positions of the (left, right) ankle-roll links, m."""
    foot_quat: Array
    """(T, 2, 4) orientations of the (left, right) ankle-roll links (w, x, y, z)."""
    qpos: Array
    """(T, 36) MuJoCo qpos: base position, base quaternion (w, x, y, z), 29 joints."""
    qvel: Array
    """(T, 35) MuJoCo qvel: base linear velocity (world), base angular velocity (body), 29 joints."""
    ref_keypoint_pos: Array
    """(T, 12, 3) reference keypoints of the clip on the same ticks, world frame, m."""
    support_side: SupportSide
    """Stance leg of the single-support phase."""
    ss_window: tuple[int, int]
    """Single-support window ``(start, end)`` in ticks, end exclusive; ``0 <= start < end <= T``."""
    mass: float
    """Whole-body mass m, kg (sets the contact threshold 0.05·m·g)."""
    nominal_base_height: float
    """Pelvis height of the nominal stand, m (recorded for reference; the fall rule compares the base
    with the clip's reference pelvis height, `metrics.fall_mask`)."""
    dt: float = CONTROL_PERIOD
    """Control period, s."""
    clip_id: str = ""
    """Motion clip id."""
    seed: int = 0
    """Seed of the episode (0-9 in the noisy protocol)."""
    policy: str = ""
    """Name of the policy that produced the trial."""

    def __post_init__(self) -> None:
        n_ticks: int | None = None
        for name, tick_shape in _TICK_SHAPES.items():
            value = np.asarray(getattr(self, name))
            if value.ndim != 1 + len(tick_shape) or value.shape[1:] != tick_shape:
                raise ValueError(
                    f"Trial.{name}: expected shape (T, {', '.join(map(str, tick_shape))}), got {value.shape}"
                )
            if n_ticks is None:
                n_ticks = value.shape[0]
            elif value.shape[0] != n_ticks:
                raise ValueError(
                    f"Trial.{name}: has {value.shape[0]} ticks but com_pos has {n_ticks}; "
                    "every array must cover the same T ticks"
                )
            if not np.issubdtype(value.dtype, np.number) or np.issubdtype(value.dtype, np.complexfloating):
                raise TypeError(f"Trial.{name}: expected a real numeric array, got dtype {value.dtype}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"Trial.{name}: contains non-finite values")
            # Store a read-only float64 copy: the same values, never aliased to the caller's buffer.
            stored = np.array(value, dtype=np.float64, copy=True)
            stored.flags.writeable = False
            object.__setattr__(self, name, stored)
        assert n_ticks is not None
        if n_ticks < 1:
            raise ValueError("Trial: needs at least one tick")
        if self.support_side not in ("left", "right"):
            raise ValueError(f"Trial.support_side: expected 'left' or 'right', got {self.support_side!r}")
        window = tuple(self.ss_window)
        if len(window) != 2 or not all(isinstance(i, int | np.integer) for i in window):
            raise ValueError(f"Trial.ss_window: expected (start, end) integer ticks, got {self.ss_window!r}")
        start, end = int(window[0]), int(window[1])
        if not 0 <= start < end <= n_ticks:
            raise ValueError(
                f"Trial.ss_window: expected 0 <= start < end <= T = {n_ticks}, got ({start}, {end})"
            )
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"Trial.dt: expected a positive period, got {self.dt}")
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"Trial.mass: expected a positive mass, got {self.mass}")
        if not (np.isfinite(self.nominal_base_height) and self.nominal_base_height > 0):
            raise ValueError(
                f"Trial.nominal_base_height: expected a positive height, got {self.nominal_base_height}"
            )
        for name in ("base_quat", "foot_quat"):
            norm = np.linalg.norm(getattr(self, name), axis=-1)
            if np.any(np.abs(norm - 1.0) > 1e-3):
                raise ValueError(f"Trial.{name}: quaternions must be unit length (max |‖q‖−1| > 1e-3)")

    @property
    def n_ticks(self) -> int:
        """Number of control ticks T."""
        return int(self.com_pos.shape[0])

    @property
    def stance(self) -> int:
        """Index of the stance foot in the (left, right) foot arrays."""
        return 0 if self.support_side == "left" else 1

    @property
    def swing(self) -> int:
        """Index of the swing foot in the (left, right) foot arrays."""
        return 1 - self.stance

    @property
    def window(self) -> slice:
        """The single-support window as a slice over ticks."""
        return slice(int(self.ss_window[0]), int(self.ss_window[1]))

    @property
    def window_s(self) -> float:
        """Length of the single-support window, s."""
        return (int(self.ss_window[1]) - int(self.ss_window[0])) * self.dt

    @classmethod
    def from_truths(
        cls,
        truths: Sequence[SimTruth],
        ref_keypoint_pos: npt.ArrayLike,
        *,
        support_side: SupportSide,
        ss_window: tuple[int, int],
        nominal_base_height: float,
        mass: float | None = None,
        dt: float = CONTROL_PERIOD,
        clip_id: str = "",
        seed: int = 0,
        policy: str = "",
    ) -> Trial:
        """Stack the `SimTruth` samples of one episode into a trial.

        Args:
            truths: the episode's samples, one per control tick, in order (consecutive ``tick``, one
                ``episode_id``).
            ref_keypoint_pos: (T, 12, 3) reference keypoints on the same ticks (world frame, m).
            support_side: stance leg of the clip.
            ss_window: single-support window (start, end) in ticks, end exclusive.
            nominal_base_height: pelvis height of the nominal stand, m.
            mass: whole-body mass, kg; None takes the G1 model's (`ddc.robot.kinematics.total_mass`).
            dt: control period, s.
            clip_id, seed, policy: identifiers carried into the metrics.

        Raises:
            ValueError: no samples, ticks not consecutive, several episodes mixed, sample spacing not
                ``dt``, or any shape / window / value check of `Trial` fails.
        """
        if len(truths) == 0:
            raise ValueError("Trial.from_truths: no SimTruth samples")
        ticks = np.array([s.tick for s in truths], dtype=np.int64)
        if np.any(np.diff(ticks) != 1):
            bad = int(np.flatnonzero(np.diff(ticks) != 1)[0])
            raise ValueError(
                f"Trial.from_truths: ticks must be consecutive; sample {bad} has tick {ticks[bad]} "
                f"and sample {bad + 1} has tick {ticks[bad + 1]} (dropped or reordered samples?)"
            )
        episodes = {s.episode_id for s in truths}
        if len(episodes) != 1:
            raise ValueError(f"Trial.from_truths: samples from several episodes {sorted(episodes)}")
        times = np.array([s.sim_time for s in truths], dtype=np.float64)
        if len(times) > 1 and np.any(np.abs(np.diff(times) - dt) > 0.05 * dt):
            gaps = np.diff(times)
            raise ValueError(
                f"Trial.from_truths: sim_time spacing {gaps.min():.4g}–{gaps.max():.4g} s "
                f"does not match dt = {dt} s"
            )
        ref = np.asarray(ref_keypoint_pos, dtype=np.float64)
        if ref.shape != (len(truths), NUM_KEYPOINTS, 3):
            raise ValueError(
                f"Trial.from_truths: ref_keypoint_pos must be ({len(truths)}, {NUM_KEYPOINTS}, 3) to match "
                f"the {len(truths)} samples, got {ref.shape}"
            )
        if mass is None:
            # Imported here: pinocchio is only needed when the caller does not give the mass.
            from ddc.robot.kinematics import total_mass

            mass = total_mass()
        stacked = {name: np.stack([np.asarray(getattr(s, name)) for s in truths]) for name in _TRUTH_FIELDS}
        return cls(
            **stacked,
            ref_keypoint_pos=ref,
            support_side=support_side,
            ss_window=(int(ss_window[0]), int(ss_window[1])),
            mass=float(mass),
            nominal_base_height=float(nominal_base_height),
            dt=float(dt),
            clip_id=clip_id,
            seed=int(seed),
            policy=policy,
        )
