"""`ddc train`: the training run — experience in, updates out, checkpoints and curves in ``runs/<name>/``.

Run folder::

    runs/<name>/config.json             the resolved TrainCfg
    runs/<name>/checkpoints/ckpt_<update>.pt   learner state (see `Learner.state_dict`) + run counters
    runs/<name>/curves.csv, curves.png  one row every ``log_every`` updates
    runs/<name>/workers.json            per rollout worker: chunks, lost chunks, last policy version, alive

Experience comes from rollout workers over Zenoh (``rollout.workers >= 0``; `ddc train` starts that many
local ``ddc train worker`` processes wired to its own router, default 1) or, with ``rollout.workers = -1``,
from the env stepped inside this process (no Zenoh: tests, benches, a quick look).

Updates are owed per vector step received: ``updates_per_step`` for each step of K envs, once the replay
holds ``learning_starts`` vector steps. Resume (``--resume``) restores networks, optimizers, normalizers,
temperature, counters and the learner's RNG from the latest checkpoint; the replay is not checkpointed (it
would be tens of GB at the paper's size) and refills before updates continue, and the envs restart with a
seed derived from the resumed step.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import pathlib
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ddc.trainer.config import TrainCfg, cfg_to_dict, load_cfg, save_cfg
from ddc.trainer.curves import Curves, EpisodeWindow
from ddc.trainer.rollout import make_env, weights_message
from ddc.trainer.sac import Learner

log = logging.getLogger(__name__)

Callback = Callable[["TrainState"], None]
"""Called after every logged row with the run's state (e.g. a validation probe through the scorer)."""


@dataclass
class TrainState:
    """What callbacks and the caller see of a run."""

    cfg: TrainCfg
    learner: Learner
    run_dir: pathlib.Path
    policy_version: int = 0
    chunks_dropped: int = 0
    chunks_bad: int = 0
    chunks_used: int = 0
    last_row: dict[str, float] = dataclasses.field(default_factory=dict)
    mean_return: float = math.nan
    extra: dict[str, float] = dataclasses.field(default_factory=dict)
    """Values callbacks add to the next curves row (e.g. ``val_perfect``)."""

    def summary(self) -> str:
        return (f"ddc train {self.cfg.name}: {self.learner.updates} updates, {self.learner.env_steps} env steps, "
                f"last mean return {self.mean_return:.4g}, {self.chunks_used} chunks used, "
                f"{self.chunks_dropped} dropped (policy lag), {self.chunks_bad} rejected; {self.run_dir}")


# --------------------------------------------------------------------------------------------------
# checkpoints
# --------------------------------------------------------------------------------------------------


def checkpoint_dir(run_dir: pathlib.Path) -> pathlib.Path:
    return run_dir / "checkpoints"


def latest_checkpoint(run_dir: pathlib.Path) -> pathlib.Path | None:
    """The checkpoint with the most updates, or None."""
    found = sorted(checkpoint_dir(run_dir).glob("ckpt_*.pt"))
    return found[-1] if found else None


def save_checkpoint(state: TrainState) -> pathlib.Path:
    """Write ``checkpoints/ckpt_<update>.pt`` atomically (temp file + rename)."""
    return write_checkpoint(state.run_dir, state.learner, state.cfg, policy_version=state.policy_version,
                            mean_return=state.mean_return)


def write_checkpoint(run_dir: pathlib.Path, learner: Learner, cfg: TrainCfg, *, policy_version: int = 0,
                     mean_return: float = math.nan, extra: dict[str, Any] | None = None) -> pathlib.Path:
    """Write ``run_dir/checkpoints/ckpt_<learner.updates>.pt`` atomically (temp file + rename): the format
    `learner_from_checkpoint`, ``ddc export`` and ``--resume`` read; ``extra`` adds plain-data entries."""
    folder = checkpoint_dir(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"ckpt_{learner.updates:09d}.pt"
    payload = {
        "learner": learner.state_dict(),
        "config": json.dumps(cfg_to_dict(cfg)),
        "policy_version": policy_version,
        "mean_return": mean_return,
        "torch_rng": torch.get_rng_state(),
        **(extra or {}),
    }
    tmp = path.with_suffix(".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def load_checkpoint(path: pathlib.Path, device: str | torch.device = "cpu") -> dict[str, Any]:
    """A checkpoint's payload (tensors mapped to ``device``); plain tensors and containers only."""
    payload: dict[str, Any] = torch.load(path, map_location=device, weights_only=True)
    return payload


def learner_from_checkpoint(path: pathlib.Path, device: str = "cpu") -> tuple[Learner, TrainCfg, dict[str, Any]]:
    """Rebuild the learner of a checkpoint (for export and inspection): (learner, its config, payload)."""
    from ddc.trainer.nets import ActorSpec

    payload = load_checkpoint(path, device)
    cfg = _cfg_from_json(payload["config"])
    state = payload["learner"]
    spec = ActorSpec.from_json(state["actor_spec"])
    critic_dim = int(state["critic_norm"]["mean"].shape[0])
    sac = dataclasses.replace(cfg.sac, buffer_size=max(1, cfg.sac.batch_size))  # no replay needed
    learner = Learner(cfg.net, sac, obs_dim=spec.obs_dim, critic_dim=critic_dim, action_dim=spec.action_dim,
                      device=device, bound=state["actor"]["bound"].cpu().numpy())
    learner.load_state_dict(state)
    return learner, cfg, payload


def warm_start(learner: Learner, ckpt: pathlib.Path) -> None:
    """Load a checkpoint's actor and observation normalizer into ``learner`` (``--init-from``)."""
    from ddc.trainer.nets import ActorSpec

    if not ckpt.is_file():
        raise FileNotFoundError(f"--init-from {ckpt}: no such checkpoint")
    state = load_checkpoint(ckpt, learner.device)["learner"]
    spec = ActorSpec.from_json(state["actor_spec"])
    if spec != learner.spec:
        raise ValueError(f"--init-from {ckpt}: its actor {state['actor_spec']} differs from this run's "
                         f"{learner.spec.to_json()} (match --net.actor-width)")
    learner.actor.load_state_dict(state["actor"])
    learner.obs_norm.load_state_dict(state["obs_norm"])
    log.info("actor and observation normalizer from %s", ckpt)
    if learner.sac_cfg.anchor_weight > 0:
        learner.set_anchor()
        log.info("behaviour-cloning anchor on that actor, weight %g", learner.sac_cfg.anchor_weight)


def _cfg_from_json(text: str) -> TrainCfg:
    from ddc.trainer.config import cfg_from_dict

    return cfg_from_dict(json.loads(text))


# --------------------------------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------------------------------


def prepare_run(cfg: TrainCfg) -> TrainCfg:
    """Create (or, with ``resume``, reopen) the run folder; returns the config in force.

    On resume the saved config is used, except ``total_updates``, ``resume``, ``progress`` and ``rerun``,
    which come from ``cfg`` (so a run can be extended).
    """
    run_dir = cfg.run_dir
    saved = run_dir / "config.json"
    if cfg.resume:
        if not saved.is_file():
            raise FileNotFoundError(f"--resume: {run_dir} has no config.json (no run to resume)")
        old = load_cfg(saved)
        cfg = dataclasses.replace(old, total_updates=cfg.total_updates, resume=True, progress=cfg.progress,
                                  rerun=cfg.rerun, runs_dir=cfg.runs_dir)
    else:
        if latest_checkpoint(run_dir) is not None:
            raise FileExistsError(f"{run_dir} already holds checkpoints: pass --resume, or another --name")
        run_dir.mkdir(parents=True, exist_ok=True)
        for stale in ("curves.csv", "curves.png", "workers.json"):
            (run_dir / stale).unlink(missing_ok=True)
    save_cfg(cfg, saved)
    return cfg


def _env_dims(cfg: TrainCfg) -> tuple[int, int, int]:
    env = make_env(cfg.rollout.env, 1, cfg.rollout.env_kwargs)
    try:
        return env.obs_dim, env.critic_dim, env.action_dim
    finally:
        env.close()


def build_learner(cfg: TrainCfg, dims: tuple[int, int, int]) -> Learner:
    return Learner(cfg.net, cfg.sac, obs_dim=dims[0], critic_dim=dims[1], action_dim=dims[2],
                   device=cfg.device, seed=cfg.seed)


class _Loop:
    """Bookkeeping shared by both experience sources: owed updates, logging, checkpoints, progress."""

    def __init__(self, state: TrainState, callbacks: Sequence[Callback], publish: Callable[[], None] | None) -> None:
        self.state = state
        self.cfg = state.cfg
        self.callbacks = callbacks
        self.publish = publish
        self.window = EpisodeWindow()
        self.curves = Curves(state.run_dir, rerun=self.cfg.rerun, plot_every=self.cfg.plot_every)
        self.owed = 0.0
        self.diag: dict[str, float] = {}
        self.t_start = time.monotonic()
        self.t_row = time.monotonic()
        self.updates_row = state.learner.updates
        self.steps_row = state.learner.env_steps
        self.ready_at = self.cfg.sac.learning_starts * self.cfg.rollout.num_envs
        self.pbar: Any = None
        if self.cfg.progress:
            from tqdm import tqdm

            self.pbar = tqdm(total=self.cfg.total_updates, initial=state.learner.updates, unit="upd",
                             dynamic_ncols=True, desc=self.cfg.name)
        self.worker_snapshot: Callable[[], dict[str, Any]] | None = None

    @property
    def done(self) -> bool:
        return self.state.learner.updates >= self.cfg.total_updates

    MAX_OWED = 1000.0
    """Owed updates beyond this are forgiven: when workers outpace the learner it runs flat out, and when they
    stop it stops updating soon after instead of grinding through a backlog on stale data."""

    def owe(self, vector_steps: float) -> None:
        if self.state.learner.replay.size >= max(self.ready_at, 1):
            self.owed = min(self.owed + vector_steps * self.cfg.sac.updates_per_step, self.MAX_OWED)

    def run_updates(self, max_s: float | None = None) -> int:
        """Do the owed updates (for at most ``max_s`` seconds); log / checkpoint / publish on their schedules."""
        n = 0
        learner = self.state.learner
        t_end = None if max_s is None else time.monotonic() + max_s
        while self.owed >= 1.0 and not self.done and (t_end is None or time.monotonic() < t_end):
            self.diag = learner.update()
            self.owed -= 1.0
            n += 1
            u = learner.updates
            if self.pbar is not None:
                self.pbar.update(1)
            if self.publish is not None and u % self.cfg.rollout.publish_every == 0:
                self.publish()
            if u % self.cfg.log_every == 0:
                self.log_row()
            if u % self.cfg.checkpoint_every == 0:
                save_checkpoint(self.state)
        return n

    def log_row(self) -> None:
        learner = self.state.learner
        now = time.monotonic()
        dt = max(now - self.t_row, 1e-9)
        row: dict[str, float] = {
            "update": float(learner.updates),
            "env_steps": float(learner.env_steps),
            "wall_s": now - self.t_start,
            "updates_per_s": (learner.updates - self.updates_row) / dt,
            "env_steps_per_s": (learner.env_steps - self.steps_row) / dt,
            "policy_version": float(self.state.policy_version),
            "chunks_dropped": float(self.state.chunks_dropped),
            **self.diag,
            **self.window.row(),
            "val_perfect": math.nan,
            **self.state.extra,
        }
        self.state.extra = {}
        self.t_row, self.updates_row, self.steps_row = now, learner.updates, learner.env_steps
        if math.isfinite(row["episode_return"]):
            self.state.mean_return = row["episode_return"]
        self.state.last_row = row
        self.curves.append(row)
        if self.worker_snapshot is not None:
            path = self.state.run_dir / "workers.json"
            path.with_suffix(".tmp").write_text(json.dumps(self.worker_snapshot(), indent=1))
            path.with_suffix(".tmp").replace(path)  # atomic: readers never see half a file
        if self.pbar is not None:
            self.pbar.set_postfix(ret=f"{row['episode_return']:.3g}", ups=f"{row['updates_per_s']:.1f}",
                                  sps=f"{row['env_steps_per_s']:.0f}")
        for cb in self.callbacks:
            cb(self.state)

    def finish(self) -> None:
        if self.state.learner.updates % self.cfg.log_every != 0:
            self.log_row()
        save_checkpoint(self.state)
        self.curves.plot()
        if self.pbar is not None:
            self.pbar.close()


def _train_in_process(loop: _Loop, stop: threading.Event) -> None:
    state, cfg = loop.state, loop.cfg
    learner = state.learner
    env = make_env(cfg.rollout.env, cfg.rollout.num_envs, cfg.rollout.env_kwargs)
    try:
        obs, cobs = env.reset(cfg.seed + learner.env_steps)
        while not loop.done and not stop.is_set():
            action = learner.act(obs)
            res = env.step(action)
            learner.observe(obs=obs, critic_obs=cobs, action=action, reward=res.reward,
                            terminated=res.terminated, next_obs=res.final_obs, next_critic_obs=res.final_critic_obs)
            learner.env_steps += env.num_envs
            loop.window.add_steps(res.terms)
            ended = res.terminated | res.truncated
            if ended.any() and "episode_return" in res.info:
                loop.window.add_episodes(res.info["episode_return"][ended], res.info["episode_length"][ended])
            obs, cobs = res.obs, res.critic_obs
            loop.owe(1.0)
            loop.run_updates()
    finally:
        env.close()


def _train_over_zenoh(loop: _Loop, stop: threading.Event, session: Any, endpoint: str) -> None:
    from ddc.runtime.spawn import spawn_role, stop_role
    from ddc.trainer.rollout import RolloutServer

    state, cfg = loop.state, loop.cfg
    learner = state.learner
    server = RolloutServer(session, cfg.name)
    loop.worker_snapshot = server.snapshot

    published = [-1]  # update count of the last published weights

    def publish() -> None:
        # a new version whenever the weights changed since the last publication (a re-publish for a new
        # worker of unchanged weights keeps the version)
        if published[0] >= 0 and learner.updates != published[0]:
            state.policy_version += 1
        published[0] = learner.updates
        server.publish(weights_message(learner, state.policy_version))

    loop.publish = publish
    procs: list[subprocess.Popen[Any]] = []
    try:
        publish()
        for i in range(cfg.rollout.workers):
            procs.append(_spawn_worker(cfg, i, endpoint, spawn_role))
        while not loop.done and not stop.is_set():
            if server.new_worker.is_set():
                server.new_worker.clear()
                publish()
            _drain(server, loop, stop)
            # a bounded burst, so that new chunks and new workers are seen between updates
            loop.run_updates(max_s=0.25)
            for i, p in enumerate(procs):
                if p.poll() is not None and not stop.is_set() and not loop.done:
                    log.warning("local rollout worker %d exited (%s): restarting it", i, p.returncode)
                    procs[i] = _spawn_worker(cfg, i, endpoint, spawn_role)
    finally:
        for p in procs:
            stop_role(p)
        server.close()


_MAX_DRAIN = 64
"""Chunks ingested between two bursts of updates at most."""


def _drain(server: Any, loop: _Loop, stop: threading.Event) -> int:
    """Ingest the chunks that arrived, at most `_MAX_DRAIN`, and return how many were taken.

    Workers faster than the learner keep a backlog queued; a bounded drain lets the updates, new workers and
    a stop be seen between bursts. It waits a little (0.2 s) for a first chunk only when no update is owed.
    Chunks acted by a policy older than ``max_policy_lag`` versions and inconsistent chunks are counted and
    dropped.
    """
    from ddc.schemas.spec import SchemaError

    state, cfg = loop.state, loop.cfg
    got = 0
    while got < _MAX_DRAIN and not stop.is_set():
        chunk = server.get(0.0 if (got or loop.owed >= 1.0) else 0.2)
        if chunk is None:
            break
        got += 1
        server.record(chunk)
        if state.policy_version - chunk.policy_version > cfg.rollout.max_policy_lag:
            state.chunks_dropped += 1
            continue
        try:
            chunk.check_consistent()
        except SchemaError as exc:
            state.chunks_bad += 1
            log.warning("rejected a chunk from %s: %s", chunk.worker, exc)
            continue
        _ingest(loop, chunk)
    return got


def _spawn_worker(cfg: TrainCfg, i: int, endpoint: str, spawn_role: Any) -> subprocess.Popen[Any]:
    r = cfg.rollout
    args = ["train", "worker", "--id", f"{cfg.name}-local{i}", "--env", r.env, "--env-kwargs", r.env_kwargs,
            "--num-envs", str(r.num_envs),
            "--chunk-steps", str(r.chunk_steps), "--seed", str(cfg.seed * 1000 + i + 1), "--exit-with-learner"]
    return spawn_role(args, endpoint, stdout=None, stderr=None)


def _ingest(loop: _Loop, chunk: Any) -> None:
    learner = loop.state.learner
    nxt, nxt_c = chunk.next_observations()
    learner.observe(obs=chunk.obs[:-1], critic_obs=chunk.critic_obs[:-1], action=chunk.action,
                    reward=chunk.reward, terminated=chunk.terminated, next_obs=nxt, next_critic_obs=nxt_c)
    learner.env_steps += chunk.steps * chunk.num_envs
    loop.window.add_steps(chunk.terms)
    loop.window.add_episodes(chunk.episode_return, chunk.episode_length)
    loop.state.chunks_used += 1
    loop.owe(float(chunk.steps))


def run(cfg: TrainCfg, *, callbacks: Sequence[Callback] = (), stop: threading.Event | None = None,
        session: Any = None, endpoint: str = "") -> TrainState:
    """Train until ``total_updates`` (or ``stop``); see the module docstring.

    Args:
        cfg: the run's config (with ``resume``, the saved one is used; see `prepare_run`).
        callbacks: called after every logged row.
        stop: set to end the run early (default: SIGINT / SIGTERM); a checkpoint is written on the way out.
        session: Zenoh session for worker mode (default: start a router on ``rollout.listen`` and join it).
        endpoint: with ``session``, the router endpoint local workers connect to.
    """
    from ddc.runtime.role import stop_event

    cfg = prepare_run(cfg)
    stop = stop_event(stop)
    if cfg.device == "cpu" and cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device {cfg.device}: torch sees no CUDA device")
    learner = build_learner(cfg, _env_dims(cfg))
    state = TrainState(cfg=cfg, learner=learner, run_dir=cfg.run_dir)
    if cfg.resume and (ckpt := latest_checkpoint(cfg.run_dir)) is not None:
        payload = load_checkpoint(ckpt, cfg.device)
        learner.load_state_dict(payload["learner"])
        torch.set_rng_state(payload["torch_rng"].cpu())
        state.policy_version = int(payload["policy_version"])
        state.mean_return = float(payload["mean_return"])
        log.info("resumed %s at update %d", ckpt, learner.updates)
    elif cfg.init_from is not None:
        warm_start(learner, cfg.init_from)
    if cfg.probe_every > 0:
        from ddc.trainer.probe import ValidationProbe

        callbacks = [*callbacks, ValidationProbe(cfg.probe_every, clips=cfg.probe_clips, split=cfg.probe_split)]
    loop = _Loop(state, callbacks, None)
    try:
        if cfg.rollout.workers < 0:
            _train_in_process(loop, stop)
        elif session is not None:
            _train_over_zenoh(loop, stop, session, endpoint)
        else:
            with _own_router(cfg.rollout.listen) as (own, own_endpoint):
                _train_over_zenoh(loop, stop, own, own_endpoint)
    finally:
        loop.finish()
    return state


class _own_router:
    """A router on ``listen`` (or a free loopback port) and a session joined to it, for the learner."""

    def __init__(self, listen: str) -> None:
        from ddc.runtime.session import free_tcp_endpoint

        self.endpoint = listen or free_tcp_endpoint()

    def __enter__(self) -> Any:
        from ddc.runtime.session import ZenohCfg, open_session, start_router, wait_for_endpoint

        self.router = start_router(self.endpoint)
        connect = self.endpoint.replace("0.0.0.0", "127.0.0.1")
        if not wait_for_endpoint(connect, 20.0):
            self.router.close()
            raise RuntimeError(f"the learner's router did not come up on {self.endpoint}")
        self.session = open_session(ZenohCfg(connect=(connect,)))
        return self.session, connect

    def __exit__(self, *exc: object) -> None:
        self.session.close()
        self.router.close()


def mean_recent_return(run_dir: pathlib.Path, rows: int = 3) -> float:
    """Mean of the last ``rows`` finite episode returns in a run's curves.csv (NaN if none)."""
    data = Curves(run_dir).read()
    if not data:
        return math.nan
    r = data["episode_return"]
    r = r[np.isfinite(r)]
    return float(r[-rows:].mean()) if r.size else math.nan


def evaluate(learner: Learner, env_spec: str, *, num_envs: int = 16, seed: int = 12345) -> float:
    """Mean undiscounted return of the deterministic actor over the first episode of ``num_envs`` fresh envs."""
    env = make_env(env_spec, num_envs)
    try:
        obs, _ = env.reset(seed)
        total = np.zeros(num_envs)
        active = np.ones(num_envs, bool)
        while active.any():
            res = env.step(learner.act(obs, deterministic=True))
            total += np.where(active, res.reward, 0.0)
            active &= ~(res.terminated | res.truncated)
            obs = res.obs
        return float(total.mean())
    finally:
        env.close()
