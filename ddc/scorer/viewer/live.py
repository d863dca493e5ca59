"""Live view of a scoring run in Rerun: per-trial metrics as they are stored, and the robot of the
first env of a scoring worker, streamed to an ``.rrd`` file and/or a gRPC server for a viewer.

The robot stream is thinned to one env (env 0 of the first worker seen) and batched (Rerun's per-call
cost would otherwise dominate a lockstep run that plays many envs faster than real time).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

import rerun as rr

_METRICS = ("mos_ml", "mos_ap", "e_pos_mm", "xcom_out_s", "slip_mm_s", "jerk")
_TIERS = {"perfect": 2.0, "marginal": 1.0, "failure": 0.0}


class LiveScoreView:
    """Feeds one Rerun recording while `ddc score` runs."""

    def __init__(self, session: Any, cfg: Any, names: dict[str, str]) -> None:
        from ddc.runtime.topics import Node
        from ddc.scorer.viewer.rerun_view import LoggerCfg, RobotLogger, open_recording

        self.rec, self.uri = open_recording(rrd=cfg.rrd, serve=cfg.serve, application_id="ddc-score")
        if self.uri:
            print(f"live view: rerun --connect {self.uri}", flush=True)
        self.logger = RobotLogger(self.rec, LoggerCfg(batch_rows=50, joints=("legs",)))
        self.names = names
        self.seen: set[str] = set()
        self.count = 0
        self.lock = threading.Lock()
        self.robot: str | None = None
        self.node = Node(session, robot="*")
        self.node.subscribe("truth_batch", self._on_truth, with_key=True)

    def _on_truth(self, key: str, batch: Any) -> None:
        robot = key.split("/")[1]
        with self.lock:
            if self.robot is None:
                self.robot = robot
            if robot != self.robot:
                return
            self.logger.log_truth(batch.unbatch()[0])

    def update(self, store: Any, jobs: Sequence[Any]) -> None:
        """Log the metrics of every newly stored trial, on a ``trial`` sequence timeline."""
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
            self.rec.set_time("trial", sequence=self.count)
            self.count += 1
            self.rec.log(f"score/{policy}/tier", rr.Scalars(_TIERS.get(m["tier"], -1.0)))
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
