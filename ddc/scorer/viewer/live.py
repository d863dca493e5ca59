"""Live view of a scoring run in Rerun: the robot of env 0 of the newest scoring pair (sim worker +
controller; each worker starts one per policy) as it plays its trials — meshes, CoM, capture point,
support polygon, and the clip's reference pose as a ghost — and every trial's tier and metrics as they
are stored, into an ``.rrd`` file and/or a gRPC server.

The scoring workers' sim workers and controllers join the scoring run's router for this (``ddc score
--rrd/--serve`` starts them so), so their ``truth_batch`` reaches the view; only the followed pairs'
stream is subscribed. The robot stream is thinned to one env and batched (Rerun's per-call cost would
otherwise dominate a lockstep run that plays many envs faster than real time). Trials follow each other
on the ``tick`` timeline (a running count of env 0's control ticks, ``sim_time`` = ticks × dt), so the
whole run plays as one sequence; the per-trial scalars are on it too (at the tick the result arrived)
and on a ``trial`` sequence of their own.

Entities besides `RobotLogger`'s and the ghost: ``score/<policy>/tier`` (2 perfect, 1 marginal, 0
failure), ``score/<policy>/<metric>``, ``score/trials`` (one text line per trial) and ``score/episode``
(the clip env 0 plays now).
"""

from __future__ import annotations

import pathlib
import threading
from collections.abc import Sequence
from typing import Any

import rerun as rr

from ddc.robot.g1 import CONTROL_PERIOD
from ddc.scorer.viewer.overlays import TIER_VALUES

_METRICS = ("mos_ml", "mos_ap", "e_pos_mm", "xcom_out_s", "slip_mm_s", "jerk", "ttf_episode_s")


def clip_of_episode(episode_id: str) -> str:
    """The clip id of a scorer episode id (``<clip>#<seed>#<n>``, `TrialRunner`)."""
    return episode_id.split("#", 1)[0]


class LiveScoreView:
    """Feeds one Rerun recording while `ddc score` runs.

    Args:
        session: the scoring run's Zenoh session.
        names: policy hash → the name shown.
        rrd: write the recording here (its folder is created).
        serve: host a gRPC server for a viewer.
        motions: the motion set the clips are in (for the reference ghost; empty: the default set).
    """

    def __init__(self, session: Any, names: dict[str, str], *, rrd: pathlib.Path | None = None,
                 serve: bool = False, motions: str = "") -> None:
        from ddc.runtime.topics import Node
        from ddc.scorer.viewer.rerun_view import LoggerCfg, RobotLogger, open_recording

        if rrd is not None:
            rrd.parent.mkdir(parents=True, exist_ok=True)
        self.rec, self.uri = open_recording(rrd=rrd, serve=serve, application_id="ddc-score")
        if self.uri:
            print(f"live view: rerun --connect {self.uri}", flush=True)
        self.logger = RobotLogger(self.rec, LoggerCfg(batch_rows=50, joints=("legs",)))
        self.names = names
        self.motions = motions
        self.seen: set[str] = set()
        self.count = 0
        self.lock = threading.Lock()
        self.robot: str | None = None
        """The scoring pair whose env 0 is shown: the newest one (a new policy's pair takes over)."""
        self._followed: set[str] = set()
        self.ticks = 0
        """Control ticks of env 0 logged so far (the running ``tick`` timeline)."""
        self._episode: str | None = None
        self._references: dict[str, Any] = {}
        self.node = Node(session, robot="*")
        # only the first scoring sim worker's stream travels here: the others' truth never reaches this process
        self.node.watch_alive("sim", self._on_alive)

    def _reference(self, clip_id: str) -> Any:
        if clip_id not in self._references:
            from ddc.motions.reference import resolve_reference

            try:
                self._references[clip_id] = resolve_reference(clip_id, self.motions or None)
            except (ValueError, OSError):  # no ghost for a clip the view cannot load; the robot still shows
                self._references[clip_id] = None
        return self._references[clip_id]

    def _on_alive(self, role: str, robot: str, alive: bool) -> None:
        """A scoring pair came up: follow it (its policy's trials are the ones running now)."""
        with self.lock:
            if not alive or robot in self._followed or not robot.startswith("score-"):  # `TrialRunner.robot`
                return
            self._followed.add(robot)
            self.robot = robot
        self.node.subscribe("truth_batch", self._on_truth, robot=robot, with_key=True)

    def _on_truth(self, key: str, batch: Any) -> None:
        with self.lock:
            if key.split("/")[1] != self.robot:
                return
            truth = batch.unbatch()[0]
            reference = self._reference(clip_of_episode(truth.episode_id))
            if reference is not None and int(truth.tick) >= reference.num_frames:
                return  # the trial is over; the pair runs on until the batch's next episodes
            tick = self.ticks
            self.ticks += 1
            self.logger.log_truth(truth, tick=tick, sim_time=tick * CONTROL_PERIOD)
            if truth.episode_id != self._episode:
                self._episode = truth.episode_id
                self.rec.log("score/episode", rr.TextLog(f"env 0 plays {clip_of_episode(truth.episode_id)}"))
            if reference is not None:
                self.logger.log_reference(reference, int(truth.tick))

    def update(self, store: Any, jobs: Sequence[Any]) -> None:
        """Log the metrics of every newly stored trial, on the ``trial`` sequence and the ``tick`` timeline."""
        from ddc.scorer.store import ResultKey

        for job in jobs:
            if job.job_id in self.seen:
                continue
            stored = store.get(ResultKey.of(job))
            if stored is None:
                continue
            rec = stored["result"]
            self.seen.add(job.job_id)
            m = rec["metrics"]
            policy = self.names.get(job.policy_hash, job.policy_hash)
            with self.lock:
                self.rec.set_time("trial", sequence=self.count)
                self.rec.set_time("tick", sequence=self.ticks)
                self.rec.set_time("sim_time", duration=self.ticks * CONTROL_PERIOD)
                self.count += 1
                self.rec.log(f"score/{policy}/tier", rr.Scalars(TIER_VALUES.get(m["tier"], -1.0)))
                for name in _METRICS:
                    value = m.get(name)
                    if isinstance(value, int | float):
                        self.rec.log(f"score/{policy}/{name}", rr.Scalars(float(value)))
                self.rec.log("score/trials", rr.TextLog(f"{policy} {job.clip_id} seed {job.seed}: {m['tier']}"))

    def close(self) -> None:
        self.node.close()
        with self.lock:
            self.logger.close()
        self.rec.flush()
