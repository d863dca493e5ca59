"""Running benchmark trials through the real path: a lockstep sim worker and the controller process,
over Zenoh, the policy behind the controller's runner interface.

A `TrialRunner` owns one pair of processes for one (policy, protocol): ``ddc sim --mode lockstep`` with
K envs and ``ddc control --mode lockstep --policy P --protocol X``, on a Zenoh router (its own, or one
it is pointed at). `TrialRunner.run` plays up to K (clip, seed) episodes at once — one `Episode` per
env, each starting from the clip's first frame — collects every env's `SimTruth` for the clip's length,
and turns them into `Trial`s for the metric suite. The scorer never sees anything the controller
computes: it grades only the simulator's true state.

Each env's trajectory depends only on its own episode (the lockstep stamps make the command sequence
independent of message timing), so a trial's result does not depend on which other trials share its
batch, on how many workers there are, or on the machine's load.

With ``in_process=True`` the runner drives the same two cores in its own process instead (`LocalPair`:
the sim worker's `SimBatch` and the controller's `LockstepLoop`, fed the same `Episode` messages): the
results are the same, bit for bit (checked on the test split for ``playback`` and ``balance``), without
process start-up or Zenoh hops (``ddc score worker --executor-kwargs '{"in_process": true}'``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import signal
import subprocess
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ddc.robot.g1 import CONTROL_PERIOD, PHYSICS_PERIOD
from ddc.scorer.trial import Trial

if TYPE_CHECKING:
    from ddc.motions.dataset import ClipEpisode
    from ddc.schemas.messages import Episode

PROTOCOL_SEEDS: dict[str, tuple[int, ...]] = {"clean": (0,), "noisy": tuple(range(10))}
"""The benchmark's protocols: clean K = 1 (deterministic), noisy K = 10 (seeds 0–9)."""


def nominal_base_height() -> float:
    """Pelvis height of the nominal stand (default pose, feet flat): the fall rule's reference."""
    from ddc.robot.plant import stand_qpos

    return float(stand_qpos()[2])


def config_hash(protocol: str, num_envs: int, extra: dict[str, Any] | None = None,
                noise: Sequence[str] = ()) -> str:
    """Hash of everything that changes a trial's outcome besides policy, clip and seed (``noise``: the
    noisy protocol's overrides, `controller.noise.noise_cfg`)."""
    from ddc.controller.noise import noise_cfg
    from ddc.scorer.metrics import DEFAULT_CFG, FALL_RULE

    payload = {"protocol": protocol, "noise": vars(noise_cfg(noise)) if protocol == "noisy" else None,
               "metrics": vars(DEFAULT_CFG), "fall_rule": FALL_RULE, "dt": CONTROL_PERIOD, "physics_dt": PHYSICS_PERIOD,
               **(extra or {})}
    del num_envs  # batch size does not change results (see module docstring)
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _wait(cond: Any, timeout: float, poll: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(poll)
    return bool(cond())


@dataclass
class _Collect:
    """SimTruth per (env, episode), deduplicated by tick."""

    want: dict[int, str] = field(default_factory=dict)
    frames: dict[int, int] = field(default_factory=dict)
    truths: dict[int, dict[int, Any]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __call__(self, batch: Any) -> None:
        items = batch.unbatch()
        with self.lock:
            for env, truth in enumerate(items):
                if self.want.get(env) != truth.episode_id:
                    continue
                tick = int(truth.tick)
                if tick < self.frames[env]:
                    self.truths[env].setdefault(tick, truth)

    def done(self) -> bool:
        with self.lock:
            return all(len(self.truths[e]) >= self.frames[e] for e in self.want)

    def finished_envs(self) -> list[int]:
        """The envs that have every tick of their episode."""
        with self.lock:
            return [e for e in self.want if len(self.truths[e]) >= self.frames[e]]


def episode_message(ep: ClipEpisode, *, env: int, seed: int, episode_id: str) -> Episode:
    """The `Episode` message that starts clip ``ep`` from its first frame in env ``env``."""
    from ddc.schemas.messages import Episode

    return Episode(episode_id=episode_id, clip_id=ep.clip_id, seed=int(seed), support_side=ep.support_side,
                   start_frame=0, init_qpos=ep.init_qpos, init_qvel=ep.init_qvel, env=env)


class LocalPair:
    """The lockstep sim core and the controller core in this process, wired as the two processes are over
    Zenoh (the same `SimBatch` and `LockstepLoop` the nodes drive, fed the same messages): a trial's result
    is the same as through the processes, without process start-up or Zenoh hops."""

    def __init__(self, policy: str, protocol: str, num_envs: int, motions_dir: str | None = None,
                 noise: Sequence[str] = ()) -> None:
        from ddc.controller.config import ControlCfg
        from ddc.controller.loops import lockstep_loop
        from ddc.controller.noise import noise_cfg
        from ddc.sim_worker.batch import SimBatch
        from ddc.sim_worker.config import SimCfg, env_cfg

        cfg = ControlCfg(mode="lockstep", policy=policy, protocol=protocol,  # type: ignore[arg-type]
                         noise=noise_cfg(noise), motions=motions_dir or "")
        self.sims = SimBatch(env_cfg(SimCfg(mode="lockstep", num_envs=num_envs)), num_envs)
        self.loop = lockstep_loop(cfg)

    def play(self, episodes: Sequence[Episode], on_truth: Callable[[Any], None], done: Callable[[], bool]) -> None:
        """Start ``episodes`` (one per env) and step the pair, truth batches to ``on_truth``, until ``done``."""
        from ddc.runtime.lockstep import Verdict

        due = False
        for ep in episodes:  # the sim worker's and the controller's subscriptions, in turn
            due = self.sims.reset(ep.env, ep.init_qpos, ep.init_qvel, episode_id=ep.episode_id) or due
            self.loop.on_episode(ep)
        while due and not done():
            on_truth(self.sims.truth())  # truth first, as the sim worker publishes it
            answer = self.loop.on_states(self.sims.lowstate())
            if answer is None or answer.cmds is None:
                raise RuntimeError("the controller core did not answer a state batch")
            due = self.sims.step(answer.cmds) is Verdict.APPLY
        if not done():
            raise RuntimeError("the in-process pair stopped before its episodes finished")

    def close(self) -> None:
        self.sims.close()


class TrialRunner:
    """One lockstep sim worker + one controller process for a (policy, protocol), K envs (or, with
    ``in_process``, the same two cores in this process: `LocalPair`)."""

    def __init__(self, policy: str, protocol: str = "clean", *, num_envs: int = 8, endpoint: str | None = None,
                 motions_dir: str | None = None, timeout_s: float = 600.0, noise: Sequence[str] = (),
                 in_process: bool = False, pace: float = 0.0) -> None:
        if protocol not in PROTOCOL_SEEDS:
            raise ValueError(f"unknown protocol {protocol!r}: expected one of {sorted(PROTOCOL_SEEDS)}")
        self.policy = policy
        self.protocol = protocol
        self.noise = tuple(noise)
        self.num_envs = num_envs
        self.motions_dir = motions_dir
        self.timeout_s = timeout_s
        self.pace = pace
        self.robot = f"score-{uuid.uuid4().hex[:8]}"
        self._endpoint = endpoint
        self._router: Any = None
        self._session: Any = None
        self._node: Any = None
        self._procs: list[subprocess.Popen[bytes]] = []
        self._logs: list[Any] = []
        self._collect = _Collect()
        self._episodes = 0
        self._clips: dict[str, ClipEpisode] = {}
        self.in_process = in_process
        self._local: LocalPair | None = None

    # -- lifetime -------------------------------------------------------------------------------
    def __enter__(self) -> TrialRunner:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def role_argvs(self) -> list[list[str]]:
        """The ``ddc`` arguments of the sim worker and the controller this runner starts."""
        common = ["--mode", "lockstep", "--robot", self.robot]
        return [
            ["sim", *common, "--num-envs", str(self.num_envs)] + (["--pace", str(self.pace)] if self.pace else []),
            ["control", *common, "--policy", self.policy, "--protocol", self.protocol, "--report-every", "0"]
            + [f"--noise={item}" for item in self.noise]
            + (["--motions", self.motions_dir] if self.motions_dir else []),
        ]

    def start(self) -> None:
        if self.in_process:
            self._local = LocalPair(self.policy, self.protocol, self.num_envs, self.motions_dir, self.noise)
            return
        from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, open_session, start_router, wait_for_endpoint
        from ddc.runtime.spawn import spawn_role
        from ddc.runtime.topics import Node, list_alive

        if self._endpoint is None:
            self._endpoint = free_tcp_endpoint()
            self._router = start_router(self._endpoint)
            if not wait_for_endpoint(self._endpoint, 30.0):
                raise RuntimeError("the scorer's Zenoh router did not come up")
        argvs = self.role_argvs()
        for argv in argvs:
            log = tempfile.TemporaryFile()  # noqa: SIM115 - a file, not a pipe: a chatty child never blocks
            self._logs.append(log)
            self._procs.append(spawn_role(argv, self._endpoint, stdout=log))
        self._session = open_session(ZenohCfg(connect=(self._endpoint,)))
        self._node = Node(self._session, robot=self.robot)
        self._node.subscribe("truth_batch", self._collect)

        def up() -> bool:
            self._check_procs()
            ids = {(r, i) for r, i in list_alive(self._session, timeout_s=0.3)}
            return {("sim", self.robot), ("control", self.robot)} <= ids

        if not _wait(up, 120.0, poll=0.1):
            raise RuntimeError(f"sim worker / controller for {self.policy} did not come up")

    def pids(self) -> list[int]:
        """Process ids of the sim worker and the controller (none in process)."""
        return [p.pid for p in self._procs]

    def _check_procs(self) -> None:
        for name, proc, log in zip(("sim worker", "controller"), self._procs, self._logs):
            if proc.poll() is not None:
                log.seek(0)
                err = log.read().decode(errors="replace")[-2000:]
                raise RuntimeError(f"{name} process for {self.policy} exited with {proc.returncode}:\n{err}")

    def close(self) -> None:
        if self._local is not None:
            self._local.close()
            self._local = None
        if self._node is not None:
            from ddc.schemas.messages import Operator

            with contextlib.suppress(Exception):
                self._node.publish("operator", Operator(action="shutdown", source="scorer"))
        for proc in self._procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        self._procs.clear()
        for log in self._logs:
            log.close()
        self._logs.clear()
        if self._node is not None:
            self._node.close()
            self._node = None
        if self._session is not None:
            self._session.close()
            self._session = None
        if self._router is not None:
            self._router.close()
            self._router = None

    # -- trials ---------------------------------------------------------------------------------
    def episode(self, clip_id: str) -> ClipEpisode:
        if clip_id not in self._clips:
            from ddc.motions.dataset import episode_data

            self._clips[clip_id] = episode_data(clip_id, self.motions_dir)
        return self._clips[clip_id]

    def run(self, jobs: Sequence[tuple[str, int]],
            on_trial: Callable[[int, Trial], None] | None = None) -> list[Trial]:
        """Play the (clip_id, seed) jobs, up to K at a time; one `Trial` per job, in order. ``on_trial(i,
        trial)`` is called for each job as soon as its trial is complete (an env whose clip is shorter than
        its batch's longest finishes first)."""
        out: list[Trial] = []
        for i in range(0, len(jobs), self.num_envs):
            def batch_trial(j: int, trial: Trial, base: int = i) -> None:
                if on_trial is not None:
                    on_trial(base + j, trial)

            out += self._run_batch(jobs[i : i + self.num_envs], batch_trial)
        return out

    def _trial(self, env: int, job: tuple[str, int], ep: ClipEpisode) -> Trial:
        truths = [self._collect.truths[env][t] for t in range(ep.num_frames)]
        return Trial.from_truths(truths, ep.ref_keypoint_pos, support_side=ep.support_side, ss_window=ep.ss_window,
                                 nominal_base_height=nominal_base_height(), clip_id=job[0], seed=int(job[1]),
                                 policy=self.policy)

    def _run_batch(self, jobs: Sequence[tuple[str, int]],
                   on_trial: Callable[[int, Trial], None] | None = None) -> list[Trial]:
        assert (self._node is not None or self._local is not None) and 0 < len(jobs) <= self.num_envs
        padded = list(jobs) + [jobs[-1]] * (self.num_envs - len(jobs))  # every env gets an episode
        eps = [self.episode(c) for c, _ in padded]
        c = self._collect
        with c.lock:
            c.want.clear()
            for env, ((clip_id, seed), ep) in enumerate(zip(padded, eps)):
                self._episodes += 1
                c.want[env] = f"{clip_id}#{seed}#{self._episodes}"
                c.frames[env] = ep.num_frames
                c.truths[env] = {}
        msgs = [episode_message(ep, env=env, seed=seed, episode_id=c.want[env])
                for env, ((_, seed), ep) in enumerate(zip(padded, eps))]
        trials: dict[int, Trial] = {}

        def emit_finished() -> None:  # each trial as soon as its env has every tick
            for env in c.finished_envs():
                if env < len(jobs) and env not in trials:
                    trials[env] = self._trial(env, jobs[env], eps[env])
                    if on_trial is not None:
                        on_trial(env, trials[env])

        if self._local is not None:
            self._local.play(msgs, c, c.done)
        else:
            for msg in msgs:
                self._node.publish("episode", msg)

            def finished() -> bool:
                self._check_procs()
                emit_finished()
                return c.done()

            if not _wait(finished, self.timeout_s, poll=0.02):
                raise RuntimeError(f"trials {list(jobs)} did not finish within {self.timeout_s:.0f} s")
        emit_finished()
        return [trials[env] for env in range(len(jobs))]


def policy_hash(policy: str) -> str:
    """Stable identity of a policy: the built-in's name, or the hash of the ONNX file's bytes."""
    import pathlib

    path = pathlib.Path(policy)
    if path.is_file():
        return "onnx:" + hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    return f"builtin:{policy}"


class TrialExecutor:
    """The scoring workers' executor: runs batches of `ScoreJob`s through `TrialRunner`s (one per
    (policy, protocol), kept alive across batches) and returns one JSON-able result per job."""

    def __init__(self, num_envs: int = 8, motions_dir: str | None = None, in_process: bool = False,
                 endpoint: str | None = None, pace: float = 0.0) -> None:
        self.num_envs = num_envs
        self.motions_dir = motions_dir or None
        self.endpoint = endpoint or None
        self.pace = pace
        self.in_process = in_process
        self.runners: dict[tuple[str, str, tuple[str, ...]], TrialRunner] = {}
        self._hashes: dict[str, str] = {}

    def runner(self, policy: str, protocol: str, noise: tuple[str, ...] = ()) -> TrialRunner:
        key = (policy, protocol, noise)
        if key not in self.runners:
            r = TrialRunner(policy, protocol, num_envs=self.num_envs, motions_dir=self.motions_dir, noise=noise,
                            in_process=self.in_process, endpoint=self.endpoint, pace=self.pace)
            r.start()
            self.runners[key] = r
        return self.runners[key]

    streams_results = True
    """The scoring worker may pass ``on_result``: each trial's result goes out as soon as it is scored."""

    def __call__(self, jobs: Sequence[Any],
                 on_result: Callable[[int, dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
        from ddc.scorer.metrics import score_trial
        from ddc.scorer.report import json_safe

        out: dict[int, dict[str, Any]] = {}
        groups: dict[tuple[str, str, tuple[str, ...]], list[int]] = {}
        for i, job in enumerate(jobs):
            noise = tuple(json.loads(job.payload_json or "{}").get("noise", ()))
            groups.setdefault((job.policy, job.protocol, noise), []).append(i)
        for (policy, protocol, noise), idx in groups.items():
            for i in idx:
                self._check_clip(jobs[i])
            runner = self.runner(policy, protocol, noise)

            def scored(j: int, trial: Trial, idx: list[int] = idx, runner: TrialRunner = runner) -> None:
                ep = runner.episode(trial.clip_id)
                out[idx[j]] = {"metrics": json_safe(score_trial(trial).to_dict()), "clip_class": ep.clip_class,
                               "support_side": ep.support_side, "clip_sha256": self._clip_hash(trial.clip_id)}
                if on_result is not None:
                    on_result(idx[j], out[idx[j]])

            runner.run([(jobs[i].clip_id, int(jobs[i].seed)) for i in idx], on_trial=scored)
        return [out[i] for i in range(len(jobs))]

    def _clip_hash(self, clip_id: str) -> str:
        if clip_id not in self._hashes:
            from ddc.scorer.clips import clip_file_hash

            self._hashes[clip_id] = clip_file_hash(clip_id, self.motions_dir)
        return self._hashes[clip_id]

    def _check_clip(self, job: Any) -> None:
        """Refuse a job whose clip file (by its payload's ``clip_sha256``) is not the one this worker has:
        a worker with another motion set never answers for this one."""
        want = json.loads(job.payload_json or "{}").get("clip_sha256")
        if want and want != self._clip_hash(job.clip_id):
            raise ValueError(f"clip {job.clip_id!r}: this worker's file (sha256 {self._clip_hash(job.clip_id)[:12]}) "
                             f"is not the job's (sha256 {want[:12]}): another motion set")

    def close(self) -> None:
        for r in self.runners.values():
            r.close()
        self.runners.clear()


def make_executor(num_envs: int = 8, motions_dir: str | None = None, in_process: bool = False,
                  endpoint: str | None = None, pace: float = 0.0) -> TrialExecutor:
    """Factory for ``ddc score worker --executor ddc.scorer.runner:make_executor``.

    Args:
        num_envs: envs per lockstep sim worker.
        motions_dir: the motion set (None: the default build).
        in_process: run the sim and controller cores in the worker's process (`LocalPair`) instead of two
            role processes.
        endpoint: the Zenoh router the sim workers and controllers join (None: a private one per runner).
            The scoring run's own router lets ``ddc score --rrd/--serve`` stream the robots.
        pace: cap the sim workers at this multiple of real time (0: as fast as possible).
    """
    return TrialExecutor(num_envs=num_envs, motions_dir=motions_dir, in_process=in_process, endpoint=endpoint,
                         pace=pace)
