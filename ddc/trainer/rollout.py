"""Rollouts over Zenoh: the worker (`ddc train worker`) and the learner's side of the exchange.

Protocol (keys from the topic registry, messages from `ddc.schemas.train`):

- the learner publishes `PolicyWeights` on ``ddc/train/policy``: version 0 before the first update, then every
  ``publish_every`` updates, and again at once whenever a new worker's liveliness token
  (``ddc/alive/train_worker/<id>``) appears, so a late worker gets the current weights without waiting;
- a worker declares its subscriber, *then* its token (so the re-publish it triggers finds the subscriber),
  waits for weights, steps its K envs with the stochastic actor and publishes a `RolloutChunk` on
  ``ddc/train/rollout/<id>`` every ``chunk_steps`` vector steps, picking up newer weights between chunks;
- the learner drops (and counts) chunks acted by a policy more than ``max_policy_lag`` versions old, and
  chunks that fail `RolloutChunk.check_consistent`.

A worker that dies (SIGKILL included) loses only the chunk it was filling: everything published is already
with the learner, which goes on with the other workers. With ``exit_with_learner`` a worker exits when the
learner's token (``ddc/alive/trainer/<run>``) disappears (how local workers die with their learner).
"""

from __future__ import annotations

import importlib
import json
import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from ddc.schemas.train import PolicyWeights, RolloutChunk
from ddc.trainer.nets import Actor, ActorSpec
from ddc.trainer.vecenv import StepResult, VecEnv

log = logging.getLogger(__name__)

WORKER_ROLE = "train_worker"
TRAINER_ROLE = "trainer"


def load_env_factory(spec: str) -> Any:
    """The callable named by ``MODULE:FACTORY``."""
    module, _, name = spec.partition(":")
    if not module or not name:
        raise ValueError(f"env factory must be MODULE:FACTORY, got {spec!r}")
    try:
        factory = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot load env factory {spec!r}: {exc}") from exc
    return factory


def env_kwargs(text: str) -> dict[str, Any]:
    """The env factory's extra keyword arguments from their JSON object text (``""``: none)."""
    if not text:
        return {}
    try:
        kwargs = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"env kwargs must be a JSON object, got {text!r}: {exc}") from None
    if not isinstance(kwargs, dict):
        raise ValueError(f"env kwargs must be a JSON object, got {text!r}")
    return kwargs


def make_env(spec: str, num_envs: int, kwargs: str = "") -> VecEnv:
    """``FACTORY(num_envs=K, **kwargs)`` of the env factory ``MODULE:FACTORY`` (``kwargs``: JSON text)."""
    env: VecEnv = load_env_factory(spec)(num_envs=num_envs, **env_kwargs(kwargs))
    return env


class PolicyActor:
    """A worker's copy of the learner's actor, rebuilt from `PolicyWeights`; samples actions in env units."""

    def __init__(self, msg: PolicyWeights, *, seed: int = 0) -> None:
        self.spec = ActorSpec.from_json(msg.layout)
        w = {k: torch.from_numpy(np.array(v)) for k, v in msg.weights.items()}
        self.actor = Actor(self.spec, w["bound"])
        self.actor.load_state_dict({k: v for k, v in w.items() if k not in ("obs_mean", "obs_std")})
        self.actor.eval()
        self.mean, self.std = w["obs_mean"], w["obs_std"]
        self.version = msg.version
        self.generator = torch.Generator()
        self.generator.manual_seed(seed)

    def load(self, msg: PolicyWeights) -> None:
        """Take newer weights (same architecture)."""
        if ActorSpec.from_json(msg.layout) != self.spec:
            raise ValueError(f"published actor {msg.layout} differs from this worker's {self.spec.to_json()}")
        w = {k: torch.from_numpy(np.array(v)) for k, v in msg.weights.items()}
        self.actor.load_state_dict({k: v for k, v in w.items() if k not in ("obs_mean", "obs_std")})
        self.mean, self.std = w["obs_mean"], w["obs_std"]
        self.version = msg.version

    @torch.no_grad()
    def act(self, obs: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        x = (torch.from_numpy(np.ascontiguousarray(obs, np.float32)) - self.mean) / self.std
        y, _ = self.actor.sample(x, self.generator)
        return (self.actor.bound * y).numpy().astype(np.float32)


def weights_message(learner: Any, version: int) -> PolicyWeights:
    """`PolicyWeights` of a `ddc.trainer.sac.Learner`'s current actor."""
    return PolicyWeights(version=version, update=learner.updates, layout=learner.spec.to_json(),
                         weights=learner.actor_weights())


# --------------------------------------------------------------------------------------------------
# chunk building (worker side)
# --------------------------------------------------------------------------------------------------


class ChunkBuilder:
    """Collects ``T`` steps of a VecEnv into one `RolloutChunk` (and tracks episode returns / lengths)."""

    def __init__(self, worker: str, num_envs: int) -> None:
        self.worker = worker
        self.num_envs = num_envs
        self.seq = 0
        self.ep_return = np.zeros(num_envs, np.float64)
        self.ep_length = np.zeros(num_envs, np.int64)
        self._reset_rows()

    def _reset_rows(self) -> None:
        self.obs: list[npt.NDArray[np.float32]] = []
        self.cobs: list[npt.NDArray[np.float32]] = []
        self.actions: list[npt.NDArray[np.float32]] = []
        self.results: list[StepResult] = []
        self.ep_done: list[tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]] = []

    def start(self, obs: npt.NDArray[np.float32], cobs: npt.NDArray[np.float32]) -> None:
        """The observation the first step of the chunk acts on."""
        self.obs, self.cobs = [obs], [cobs]

    def add(self, action: npt.NDArray[np.float32], res: StepResult) -> None:
        self.actions.append(action)
        self.results.append(res)
        self.obs.append(res.obs)
        self.cobs.append(res.critic_obs)
        self.ep_return += res.reward
        self.ep_length += 1
        done = res.terminated | res.truncated
        self.ep_done.append((self.ep_return[done].copy(), self.ep_length[done].copy()))
        self.ep_return[done] = 0.0
        self.ep_length[done] = 0

    def build(self, policy_version: int) -> RolloutChunk:
        """The chunk of the steps added since `start`; the next chunk starts from the last observation."""
        rs = self.results
        term = np.stack([r.terminated for r in rs]).astype(bool)
        trunc = np.stack([r.truncated for r in rs]).astype(bool)
        done = (term | trunc).reshape(-1)
        k = self.num_envs
        rows = np.flatnonzero(done)
        final_obs = np.stack([r.final_obs for r in rs]).reshape(len(rs) * k, -1)[rows]
        final_cobs = np.stack([r.final_critic_obs for r in rs]).reshape(len(rs) * k, -1)[rows]
        names = sorted(rs[0].terms)
        chunk = RolloutChunk(
            worker=self.worker, seq=self.seq, policy_version=policy_version,
            obs=np.stack(self.obs).astype(np.float32), critic_obs=np.stack(self.cobs).astype(np.float32),
            action=np.stack(self.actions).astype(np.float32),
            reward=np.stack([r.reward for r in rs]).astype(np.float32),
            terms={n: np.stack([r.terms[n] for r in rs]).astype(np.float32) for n in names},
            terminated=term, truncated=trunc, final_index=rows.astype(np.int32),
            final_obs=final_obs.astype(np.float32), final_critic_obs=final_cobs.astype(np.float32),
            episode_return=np.concatenate([e[0] for e in self.ep_done]).astype(np.float32),
            episode_length=np.concatenate([e[1] for e in self.ep_done]).astype(np.int32),
        )
        self.seq += 1
        last = (self.obs[-1], self.cobs[-1])
        self._reset_rows()
        self.start(*last)
        return chunk


# --------------------------------------------------------------------------------------------------
# the worker
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class WorkerCfg:
    """A rollout worker: K envs stepped with the learner's latest actor, chunks streamed to the learner."""

    id: str = "w0"
    """Worker id: its key chunk in ``ddc/train/rollout/<id>`` and its liveliness id."""
    env: str = "ddc.trainer.env:make_env"
    """Env factory ``MODULE:FACTORY`` (called as ``FACTORY(num_envs=K, **env_kwargs)``)."""
    env_kwargs: str = ""
    """Extra keyword arguments of the env factory, a JSON object, e.g. ``{"motions": "cache/set",
    "ablation": "no_ttb"}`` for the G1 env."""
    num_envs: int = 32
    """Envs K."""
    chunk_steps: int = 8
    """Vector steps per published chunk."""
    seed: int = 0
    """Seed of the envs (``env.reset(seed)``) and of the action noise."""
    exit_with_learner: bool = False
    """Exit when the learner's liveliness token disappears (local workers of `ddc train`)."""
    max_chunks: int = 0
    """Stop after publishing this many chunks (0: until stopped)."""
    threads: int = 1
    """Torch threads for the actor."""
    connect: tuple[str, ...] = ()
    """Zenoh endpoints to connect to (default: DDC_ZENOH_CONNECT or the local router)."""

    def __post_init__(self) -> None:
        if self.num_envs < 1 or self.chunk_steps < 1 or self.max_chunks < 0:
            raise ValueError("num_envs >= 1, chunk_steps >= 1 and max_chunks >= 0 are required")


@dataclass
class WorkerStats:
    """What a worker did."""

    chunks: int = 0
    steps: int = 0
    weights_received: int = 0
    last_version: int = -1
    versions: list[int] = field(default_factory=list)

    def summary(self) -> str:
        return (f"train worker: {self.chunks} chunks, {self.steps} vector steps, {self.weights_received} weight "
                f"updates received, last policy version {self.last_version}")


def run_worker(cfg: WorkerCfg, session: Any, stop: threading.Event | None = None) -> WorkerStats:
    """Collect and publish chunks until ``stop``, ``max_chunks`` or (with ``exit_with_learner``) the
    learner's exit."""
    from ddc.runtime.role import stop_event
    from ddc.runtime.topics import Node

    stop = stop_event(stop)
    stats = WorkerStats()
    latest: list[PolicyWeights | None] = [None]
    got = threading.Event()
    learner_seen = threading.Event()
    lock = threading.Lock()

    def on_weights(msg: PolicyWeights) -> None:
        # the latest arrival wins, even with a lower version: a learner resumed from an older checkpoint
        # publishes lower versions than this worker has seen
        with lock:
            latest[0] = msg
        got.set()

    def on_trainer(role: str, id: str, alive: bool) -> None:
        if alive:
            learner_seen.set()
        elif cfg.exit_with_learner and learner_seen.is_set():
            log.info("learner %s went away: exiting", id)
            stop.set()

    torch.set_num_threads(cfg.threads)
    env = make_env(cfg.env, cfg.num_envs, cfg.env_kwargs)
    node = Node(session)
    try:
        node.subscribe("policy", on_weights)
        node.watch_alive(TRAINER_ROLE, on_trainer)
        node.declare_alive(WORKER_ROLE, cfg.id)
        while not got.wait(0.1):
            if stop.is_set():
                return stats
        with lock:
            first = latest[0]
        assert first is not None
        actor = PolicyActor(first, seed=cfg.seed)
        loaded = first
        stats.weights_received = 1
        print(f"worker {cfg.id}: got weights version {first.version} (update {first.update})", flush=True)
        obs, cobs = env.reset(cfg.seed)
        builder = ChunkBuilder(cfg.id, cfg.num_envs)
        builder.start(obs, cobs)
        while not stop.is_set():
            with lock:
                newest = latest[0]
            if newest is not None and newest is not loaded:
                actor.load(newest)
                loaded = newest
                stats.weights_received += 1
            version = actor.version
            for _ in range(cfg.chunk_steps):
                action = actor.act(obs)
                res = env.step(action)
                builder.add(action, res)
                obs, cobs = res.obs, res.critic_obs
            node.publish("rollout", builder.build(version), worker=cfg.id)
            stats.chunks += 1
            stats.steps += cfg.chunk_steps
            stats.last_version = version
            if cfg.max_chunks and stats.chunks >= cfg.max_chunks:
                break
    finally:
        node.close()
        env.close()
    return stats


# --------------------------------------------------------------------------------------------------
# the learner's side
# --------------------------------------------------------------------------------------------------


@dataclass
class WorkerRecord:
    """What the learner knows about one worker."""

    chunks: int = 0
    lost: int = 0
    last_seq: int = -1
    last_version: int = -1
    alive: bool = False


class RolloutServer:
    """The learner's end: receives chunks into a queue, publishes weights, tracks workers' liveliness."""

    def __init__(self, session: Any, run_name: str) -> None:
        from ddc.runtime.topics import Node

        self.node = Node(session)
        self.queue: queue.Queue[RolloutChunk] = queue.Queue()
        self.workers: dict[str, WorkerRecord] = {}
        self.new_worker = threading.Event()
        self._lock = threading.Lock()
        self.node.subscribe("rollout", self.queue.put, worker="*")
        self.node.watch_alive(WORKER_ROLE, self._on_worker)
        self.node.declare_alive(TRAINER_ROLE, run_name)

    def _on_worker(self, role: str, id: str, alive: bool) -> None:
        with self._lock:
            rec = self.workers.setdefault(id, WorkerRecord())
            rec.alive = alive
        if alive:
            self.new_worker.set()

    def publish(self, msg: PolicyWeights) -> None:
        self.node.publish("policy", msg)

    def get(self, timeout: float) -> RolloutChunk | None:
        try:
            return self.queue.get(timeout=timeout) if timeout > 0 else self.queue.get_nowait()
        except queue.Empty:
            return None

    def record(self, chunk: RolloutChunk) -> None:
        """Account a received chunk (sequence gaps count as lost chunks)."""
        with self._lock:
            rec = self.workers.setdefault(chunk.worker, WorkerRecord(alive=True))
            if chunk.seq > rec.last_seq + 1 and rec.last_seq >= 0:
                rec.lost += chunk.seq - rec.last_seq - 1
            rec.last_seq = max(rec.last_seq, chunk.seq)
            rec.chunks += 1
            rec.last_version = chunk.policy_version

    def snapshot(self) -> dict[str, dict[str, Any]]:
        with self._lock:
            return {k: dict(vars(v)) for k, v in sorted(self.workers.items())}

    def alive_count(self) -> int:
        with self._lock:
            return sum(r.alive for r in self.workers.values())

    def close(self) -> None:
        self.node.close()


def wait_until(predicate: Any, timeout_s: float, poll_s: float = 0.05) -> bool:
    """Poll ``predicate()`` until true or ``timeout_s``."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if predicate():
            return True
        time.sleep(poll_s)
    return bool(predicate())
