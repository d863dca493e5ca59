"""K simulated G1s in one process, in lockstep: the sim worker's pure core (no Zenoh here).

`SimBatch` owns K `SimEnv`s and the sim side of the lockstep protocol (`runtime.lockstep.SimSync`).
It is the batched environment that the lockstep Zenoh node, ``ddc bench`` and the trainer drive:

- `reset(env, qpos, qvel, episode_id)` puts one env in a new episode; it returns True once every env
  has its new episode (batch-synchronous resets), when the K first states are due;
- `step(cmds)` judges a `LowCmdBatch` by its stamps and, if every stamp is current, applies each env's
  command through the motor model (CRC checked for the batch at once) and advances all K envs by one
  control tick — the physics of the K envs optionally on threads (MuJoCo releases the GIL, and each env
  owns its model and data, so the result does not depend on the thread count);
- `step_targets(q, dq, kp, kd, tau)` does the same from (K, 29) target arrays without messages (a
  trainer's path: no CRC, no stamps);
- `lowstate()` / `truth()` read out the stamped `LowStateBatch` (CRCs set) and the `SimTruthBatch`.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import numpy.typing as npt

from ddc.robot import g1
from ddc.runtime.lockstep import SimSync, Verdict
from ddc.schemas import crc
from ddc.schemas.messages import LowCmdBatch, LowStateBatch, SimTruthBatch
from ddc.sim_worker.env import EnvCfg, SimEnv, lowstate_rows, truth_rows

__all__ = ["SimBatch"]


class SimBatch:
    """K G1s behind one batched LowCmd / LowState interface, stepping in lockstep."""

    def __init__(self, cfg: EnvCfg | None = None, num_envs: int = 1, *, threads: int = 1) -> None:
        """Args:
            cfg: the config of every env.
            num_envs: K ≥ 1.
            threads: physics threads (1: step the envs in this thread, in order).
        """
        if num_envs < 1:
            raise ValueError(f"SimBatch needs at least one env, got {num_envs}")
        if threads < 1:
            raise ValueError(f"SimBatch threads must be ≥ 1, got {threads}")
        self.cfg = cfg or EnvCfg()
        self.envs = [SimEnv(self.cfg) for _ in range(num_envs)]
        self.sync = SimSync(num_envs)
        self.stale = 0
        """Command batches dropped because a stamp was not current."""
        self.wrong_size = 0
        """Command batches dropped because they were for another number of envs."""
        self.ticks_applied = 0
        """Control ticks the K envs advanced."""
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="sim") if threads > 1 else None

    @property
    def num_envs(self) -> int:
        return len(self.envs)

    def close(self) -> None:
        """Stop the physics threads (if any)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # -- episodes -------------------------------------------------------------------------------
    def reset(self, env: int, qpos: npt.ArrayLike | None = None, qvel: npt.ArrayLike | None = None,
              episode_id: str = "") -> bool:
        """Start a new episode of env ``env`` (default stand if ``qpos`` is None). True when every env has
        its new episode: the K first states are due (`lowstate`, `truth`)."""
        if not 0 <= env < self.num_envs:
            raise ValueError(f"episode for env {env}, but this batch has {self.num_envs} envs")
        self.envs[env].reset(qpos, qvel, episode_id=episode_id)
        return self.sync.on_episode(env)

    def reset_all(self) -> None:
        """Every env back to the default stand at once (a new epoch for each); the states are due."""
        for env in self.envs:
            env.reset()
        self.sync.on_reset_all()

    def set_band(self, on: bool) -> None:
        for env in self.envs:
            env.set_band(on)

    # -- commands -------------------------------------------------------------------------------
    def step(self, cmds: LowCmdBatch) -> Verdict:
        """Apply a stamped command batch and advance one control tick, if its stamps are current."""
        verdict = self.sync.judge(cmds.reserve) if cmds.k == self.num_envs else Verdict.BATCH_SIZE
        if verdict is Verdict.BATCH_SIZE:
            self.wrong_size += 1
            return verdict
        if verdict is Verdict.STALE:
            self.stale += 1
            return verdict
        # the robot's checks for the K commands at once (the order `SimEnv.check_lowcmd` takes them: CRC,
        # mode_machine, finite values), then each valid command through its env's motor model
        n = g1.NUM_DOF
        crc_good = crc.crc_ok(cmds)  # one vectorized CRC for the K commands
        machine_ok = cmds.mode_machine == self.cfg.mode_machine
        targets = np.stack([cmds.q[:, :n], cmds.dq[:, :n], cmds.kp[:, :n], cmds.kd[:, :n], cmds.tau[:, :n]],
                           axis=1).astype(np.float64)  # (K, 5, 29)
        finite = np.asarray(np.isfinite(targets).all(axis=(1, 2)))
        enabled = cmds.mode[:, :n] == 1
        for i, env in enumerate(self.envs):
            if not crc_good[i]:
                env.drops.crc += 1
            elif not machine_ok[i]:
                env.drops.mode_machine += 1
            elif not finite[i]:
                env.drops.non_finite += 1
            else:
                q, dq, kp, kd, tau = targets[i]
                env.apply_targets(q, dq, kp, kd, tau, enabled=enabled[i])
        self._physics()
        return verdict

    def step_targets(self, q: npt.ArrayLike, dq: npt.ArrayLike, kp: npt.ArrayLike, kd: npt.ArrayLike,
                     tau: npt.ArrayLike) -> None:
        """Apply (K, 29) joint targets through the motor model and advance one control tick (no messages:
        nothing to check, every motor enabled)."""
        arrays = [np.broadcast_to(np.asarray(a, np.float64), (self.num_envs, g1.NUM_DOF))
                  for a in (q, dq, kp, kd, tau)]
        for i, env in enumerate(self.envs):
            env.apply_targets(*(a[i] for a in arrays))
        self._physics()

    def _physics(self) -> None:
        n = self.cfg.decimation
        if self._pool is None:
            for env in self.envs:
                env.step(n)
        else:
            list(self._pool.map(lambda e: e.step(n), self.envs))
        for env in self.envs:
            env.tick += 1
        self.sync.advance()
        self.ticks_applied += 1

    # -- read-out -------------------------------------------------------------------------------
    def lowstate(self) -> LowStateBatch:
        """The K stamped LowStates now, CRCs computed for the whole batch at once."""
        return crc.with_crc(lowstate_rows(self.envs, self.sync.stamps()))

    def truth(self) -> SimTruthBatch:
        """The K envs' ground truth now."""
        return truth_rows(self.envs)

    def drops(self) -> dict[str, int]:
        """Commands refused, by reason, summed over the envs (plus whole batches: ``batch_size``)."""
        out: dict[str, int] = {"batch_size": self.wrong_size} if self.wrong_size else {}
        for env in self.envs:
            for k, v in dataclasses.asdict(env.drops).items():
                out[k] = out.get(k, 0) + v
        return out

    def sim_time(self) -> float:
        """Mean simulated time of the K envs (s)."""
        return float(sum(e.data.time for e in self.envs) / self.num_envs)

    def __enter__(self) -> SimBatch:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
