"""What a balance researcher looks at besides the robot itself, logged next to `RobotLogger`'s entities:
the reference pose as a ghost, the joint torques against their limits, and the tier verdict as it
happens.

==================================  ============  =================================================
entity                              archetype     from
==================================  ============  =================================================
``world/reference/<body>``          Transform3D   the reference clip's pose at the tracked frame →
                                                  forward kinematics (translucent static meshes)
``world/reference/keypoints``       Points3D      the reference's 12 tracking keypoints
``reference/frame``                 Scalars       the reference frame shown
``torques/<joint>/{tau,limit}``     Scalars       LowState ``tau_est`` and the joint's effort limit
``torques/max_fraction``            Scalars       max over all joints of \\|τ\\| / limit
``verdict/fallen``                  Scalars       1 while the robot is fallen (the scorer's fall rule)
``verdict/tier``                    Scalars       the trial's tier once the clip has played: 2
                                                  perfect, 1 marginal, 0 failure
``verdict/log``                     TextLog       the fall, then the tier and its metrics
==================================  ============  =================================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import rerun as rr

from ddc.robot import g1

if TYPE_CHECKING:
    from ddc.motions.reference import Reference
    from ddc.schemas.messages import LowState, SimTruth
    from ddc.scorer.live_trial import LiveTrial
    from ddc.scorer.viewer.rerun_view import RobotLogger

__all__ = ["TIER_VALUES", "ReferenceGhost", "TorquePlot", "VerdictLog", "reference_qpos"]

TIER_VALUES = {"perfect": 2.0, "marginal": 1.0, "failure": 0.0}
"""The ``verdict/tier`` (and ``score/<policy>/tier``) series value of each tier."""
_GHOST_RGBA = (120, 170, 255, 90)


def reference_qpos(reference: Reference, frame: int) -> np.ndarray:
    """(36,) MuJoCo qpos of the reference at ``frame`` (clamped to the clip): root position, root
    quaternion (w, x, y, z), 29 joints."""
    f = reference.clamp(frame)
    return np.concatenate([reference.root_pos[f], reference.root_quat[f], reference.joint_pos[f]])


class ReferenceGhost:
    """The reference pose drawn as a translucent robot next to the real one (same world frame)."""

    def __init__(self, logger: RobotLogger) -> None:
        self.logger = logger
        self._data = mujoco.MjData(logger.model)
        self._paths: list[str] = []
        self._ids = np.zeros(0, dtype=np.int64)
        self._kp_ids = np.array([mujoco.mj_name2id(logger.model, mujoco.mjtObj.mjOBJ_BODY, b)
                                 for b in g1.KEYPOINT_BODIES], dtype=np.int64)
        self._static_done = False

    def _static(self) -> None:
        from ddc.scorer.viewer.geometry import body_meshes

        meshes = body_meshes(self.logger.model) if self.logger.cfg.meshes else []
        for mesh in meshes:
            path = f"world/reference/{mesh.body}"
            self.logger.rec.log(path, rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.triangles,
                                                vertex_normals=mesh.normals, albedo_factor=_GHOST_RGBA),
                                static=True)
            self._paths.append(path)
        self._ids = np.array([m.body_id for m in meshes], dtype=np.int64)
        self.logger.rec.log("world/reference/keypoints", rr.Points3D.from_fields(radii=0.01, colors=_GHOST_RGBA),
                            static=True)
        self._static_done = True

    def log(self, reference: Reference, frame: int, tick: int, sim_time: float) -> None:
        """The reference at ``frame``, placed at (``tick``, ``sim_time``) on the timelines."""
        if not self._static_done:
            self._static()
        data = self._data
        data.qpos[:] = reference_qpos(reference, frame)
        mujoco.mj_kinematics(self.logger.model, data)
        rows = self.logger._rows
        for path, p, q in zip(self._paths, data.xpos[self._ids], data.xquat[self._ids][:, [1, 2, 3, 0]]):
            rows.add(path, "transform", (p, q), tick, sim_time)
        self.logger.rec.log("world/reference/keypoints", rr.Points3D(data.xpos[self._kp_ids]))
        rows.add("reference/frame", "scalar", float(reference.clamp(frame)), tick, sim_time)


class TorquePlot:
    """Each selected joint's estimated torque against its effort limit, and the worst ratio of all."""

    def __init__(self, logger: RobotLogger) -> None:
        self.logger = logger
        self._paths = [f"torques/{g1.JOINT_NAMES[j].removesuffix('_joint')}" for j in logger.joints]
        for path in self._paths:
            logger.rec.log(f"{path}/tau", rr.SeriesLines(names="τ est", colors=(200, 80, 40)), static=True)
            logger.rec.log(f"{path}/limit", rr.SeriesLines(names="limit", colors=(120, 120, 120)), static=True)
        logger.rec.log("torques/max_fraction", rr.SeriesLines(names="max |τ|/limit"), static=True)

    def log(self, st: LowState, tick: int, sim_time: float) -> None:
        tau = np.asarray(st.tau_est[: g1.NUM_DOF], dtype=np.float64)
        rows = self.logger._rows
        for j, path in zip(self.logger.joints, self._paths):
            rows.add(f"{path}/tau", "scalar", float(tau[j]), tick, sim_time)
            rows.add(f"{path}/limit", "scalar", float(g1.EFFORT_LIMIT[j]), tick, sim_time)
        rows.add("torques/max_fraction", "scalar", float(np.max(np.abs(tau) / g1.EFFORT_LIMIT)), tick, sim_time)


class VerdictLog:
    """The trial's verdict while it plays: fallen or not each tick, then its tier when the clip is over."""

    def __init__(self, logger: RobotLogger, live: LiveTrial) -> None:
        self.logger = logger
        self.live = live
        self.fall_logged = False
        self.tier: str | None = None
        logger.rec.log("verdict/fallen", rr.SeriesLines(names="fallen", colors=(220, 40, 40)), static=True)
        logger.rec.log("verdict/tier", rr.SeriesLines(names="tier (2 perfect, 1 marginal, 0 failure)"), static=True)

    def on_frame(self, frame: int) -> None:
        self.live.on_frame(frame)

    def log(self, truth: SimTruth, tick: int, sim_time: float) -> None:
        """One truth: fed to the trial; the fall and the tier logged when they happen."""
        live = self.live
        live.on_truth(truth)
        if not live.started or self.tier is not None:
            return
        self.logger._rows.add("verdict/fallen", "scalar", float(live.fall_frame is not None), tick, sim_time)
        if live.fall_frame is not None and not self.fall_logged:
            self.fall_logged = True
            self.logger.rec.log("verdict/log", rr.TextLog(f"FALL at frame {live.fall_frame} "
                                                          f"({live.fall_frame * g1.CONTROL_PERIOD:.2f} s)",
                                                          level="WARN"))
        if live.played:
            self._final(tick, sim_time)

    def _final(self, tick: int, sim_time: float) -> None:
        try:
            m = self.live.metrics()
        except ValueError as exc:
            self.tier = "unscored"
            self.logger.rec.log("verdict/log", rr.TextLog(f"not scored: {exc}", level="WARN"))
            return
        self.tier = m.tier.value
        self.logger._rows.add("verdict/tier", "scalar", TIER_VALUES[m.tier.value], tick, sim_time)
        self.logger.rec.log("verdict/log", rr.TextLog(describe(m), level="INFO" if m.tier.value == "perfect"
                                                      else "WARN"))


def describe(m: Any) -> str:
    """One line for a `TrialMetrics`: tier and the headline metrics."""
    return (f"{m.clip_id}: {m.tier.value.upper()} (fall {m.fall}, hop {m.hop}, touchdown {m.touchdown}); "
            f"TTF {m.ttf_episode_s:.2f} s, "
            f"MoS ml {m.mos_ml * 1e3:+.1f} mm, E_pos {m.e_pos_mm:.1f} mm")
