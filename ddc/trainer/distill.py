"""``ddc train distill``: warm-start the actor by behaviour cloning the ``balance`` controller (DAgger).

The paper's method is distillation-free; on a 2-core CPU its sample budget is out of reach (docs/training.md
§7), and the issue allows a warm start by behaviour cloning from ``balance`` reported as its own row. This
module is that warm start. A policy trained here is a *distilled* policy and is scored and named as one.

**The teacher speaks the student's action language exactly.** The deployed actor commands
``q* = default + ACTION_SCALE · a`` with the robot's default gains (robot.md §8). The ``balance`` controller
(`controller.balance`) sends posture targets, feed-forward torques and its own (stiffer) gains. With its
gains set to the default ones (`teacher_cfg`) its command ``kp (q_t − q) + kd (dq_t − dq) + τ`` equals the
default-gain PD ``kp (q* − q) − kd dq`` for ``q* = q_t + (kd dq_t + τ) / kp`` at every instant of the
20 ms hold, so the label is the teacher's own command, not an approximation (`pose_action`; its general
form handles any gains at the tick's first instant). Measured in the training env on the 90-clip set
(8 envs, 500 ticks, no randomization): the stock ``balance`` survives 189 ticks on average, the default-gain
teacher (stock hip strategy) 253, the stock one converted to default-gain targets 81.

**Except at the joint limits — the ceiling of imitation.** A deployed target is clamped to its joint's
limit (`controller.safety.clamp_to_limits`), and the actor's ``b·tanh`` cannot leave that range either.
With the default ankle gain (28.5 N·m/rad) a torque-controlled stance ankle's ``q* = q + τ/kp`` leaves
the ±0.26 rad roll range whenever the ankle pushes hard: measured on 16 test clips from frame 0 with no
randomization, the labels of ankle roll, waist roll and waist pitch are out of range on 6–16 % of ticks,
and the clamped teacher survives 137 ticks on average against 175 unclamped. `PoseTeacher` flies exactly
what a perfect student could (its labels, clipped and clamped): on test-90 (v3) it scores 14.4 % Perfect
against the unclamped teacher's 40 %. The teacher's hip strategy (`TEACHER_HIP_STRATEGY`,
`TEACHER_HIP_EXCESS_MAX`) raises that ceiling to 38.9 % on val-90 and 33.3 % on test-90 (v3).

**DAgger** (Ross et al. 2011). Iteration 0 rolls out the teacher; each later iteration rolls out, per env
and per episode, the teacher with probability ``β_i = beta · beta_decay^i`` and the current student
otherwise. Every visited state is labelled with the teacher's action (the teacher runs alongside in every
env, its estimator fed by the same LowStates), the labels clipped to the actor's bound, aggregated, and
the actor's mean ``b · tanh(μ(x))`` regressed onto them (MSE in action units) through the observation
normalizer, refitted on all data. The env is the training env (`G1TrainEnv`: randomization, pushes,
observation noise as DESIGN §8), so the student learns from noisy observations what the teacher did
with clean encoders.

Output: a run folder like ``ddc train``'s (``config.json``, ``checkpoints/ckpt_<n>.pt``, ``curves.csv`` /
``curves.png`` with the student's and the teacher's episode lengths per iteration), so ``ddc export``,
``ddc score sweep`` and ``ddc train --init-from`` take it unchanged. Each iteration also keeps the
aggregated data (``distill_data_<n>.npz``, the newest only) and the random streams in the checkpoint, so
``--resume`` continues a run that was stopped.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import pathlib
import time
from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np
import numpy.typing as npt
import torch

from ddc import verbs
from ddc.controller.balance import BalanceCfg, BalanceController
from ddc.controller.policies import StepInput, targets_from_actions
from ddc.controller.safety import MotorTargets
from ddc.robot import g1
from ddc.trainer.config import TrainCfg, cpu_cfg, save_cfg
from ddc.trainer.env import EnvTrainCfg, G1TrainEnv

log = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]


TEACHER_HIP_STRATEGY = 1.0
"""The teacher's `BalanceCfg.hip_strategy` (stock ``balance``: 0): with the default gains the stance
ankle saturates at its joint limits, and the hip strategy asks the upper body (the horizontal force, i.e.
angular momentum) for what the foot cannot deliver. Chosen on val-90 of the v3 set with the deployable
`PoseTeacher` (docs/training.md §7)."""
TEACHER_HIP_EXCESS_MAX = 0.25
"""The teacher's `BalanceCfg.hip_excess_max` (m; stock: 0.03). `PoseTeacher` on val-90, Perfect % /
MoS_ml: stock hip 0 13.3 / −0.667; hip 0.5 at 0.03 21.1; hip 1 at 0.03 26.7, 0.06 34.4, 0.10 40.0 /
−0.346, 0.15 37.8 / −0.235, 0.25 38.9 / −0.106 (one clip below 0.10, margins three times wider)."""


def teacher_cfg(base: BalanceCfg | None = None) -> BalanceCfg:
    """``balance`` with the robot's default gains on every joint (stance, swing, waist, arms), so that its
    command is a default-gain pose target (see the module docstring); ``base`` defaults to the stock
    `BalanceCfg` with `TEACHER_HIP_STRATEGY` and `TEACHER_HIP_EXCESS_MAX`."""
    kp, kd = g1.KP, g1.KD
    leg, waist, arm = list(g1.LEFT_LEG), list(g1.WAIST), list(g1.LEFT_ARM)

    def t(a: Array, idx: list[int]) -> tuple[float, ...]:
        return tuple(float(x) for x in a[idx])

    base = base or BalanceCfg(hip_strategy=TEACHER_HIP_STRATEGY, hip_excess_max=TEACHER_HIP_EXCESS_MAX)
    return dataclasses.replace(base, kp_stance=t(kp, leg), kd_stance=t(kd, leg), kp_swing=t(kp, leg),
                               kd_swing=t(kd, leg), kp_waist=t(kp, waist), kd_waist=t(kd, waist),
                               kp_arm=t(kp, arm), kd_arm=t(kd, arm))


def teacher_policy() -> BalanceController:
    """The teacher as a controller runner (an adapter: ``ddc score --policy
    ddc.trainer.distill:teacher_policy`` scores it like any policy)."""
    controller = BalanceController(teacher_cfg())
    controller.name = TEACHER_NAME
    return controller


TEACHER_NAME = "balance-default-gains"
"""The teacher's policy name in score reports (next to the stock ``balance``)."""

POSE_TEACHER_NAME = "balance-default-gains-pose"
"""The deployable teacher's policy name in score reports (`PoseTeacher`)."""


class PoseTeacher:
    """The teacher restricted to what the actor can command: each tick its command becomes the label
    (`pose_action`), clipped to the actor's bound (``b`` of ``action_bound = joint_limits``, the range of
    ``b·tanh``), sent as a default-gain pose target clamped to the joint limits — exactly the command the
    controller makes of a policy action that equals the label. The ceiling of imitation: a student that
    matched every label would fly this. A `policies.Policy` runner: ``ddc score --policy
    ddc.trainer.distill:pose_teacher_policy``."""

    name = POSE_TEACHER_NAME
    needs_obs = False

    def __init__(self, cfg: BalanceCfg | None = None) -> None:
        from ddc.trainer.sac import resolve_bound

        self.teacher = Teacher(cfg)
        self.bound = resolve_bound("joint_limits", g1.NUM_DOF).astype(np.float64)

    def reset(self, env: int = 0) -> None:
        self.teacher.reset(env)

    def identity(self) -> str:
        return self.teacher.controller.identity().replace("builtin:balance:", "builtin:balance-pose:")

    def act(self, steps: list[StepInput]) -> tuple[list[MotorTargets], Array]:
        actions = np.clip(self.teacher.actions(steps), -self.bound, self.bound)
        return targets_from_actions(actions), actions


def pose_teacher_policy() -> PoseTeacher:
    """`PoseTeacher` as a controller runner (``--policy ddc.trainer.distill:pose_teacher_policy``)."""
    return PoseTeacher()


def pose_action(targets: MotorTargets, q: Array, dq: Array) -> Array:
    """The actor action ``a`` whose default-gain PD command equals ``targets``' command at the state
    (``q``, ``dq``: encoder readings): ``q* = q + (kp_t (q_t − q) + kd_t (dq_t − dq) + τ + kd dq) / kp``,
    ``a = (q* − default) / ACTION_SCALE``. With default gains in ``targets`` the result does not depend on
    the state (``q* = q_t + (kd dq_t + τ) / kp``)."""
    tau = targets.kp * (targets.q - q) + targets.kd * (targets.dq - dq) + targets.tau
    q_star = q + (tau + g1.KD * dq) / g1.KP
    return np.asarray((q_star - g1.DEFAULT_POSE) / g1.ACTION_SCALE)


class Teacher:
    """The default-gain ``balance`` controller labelling K envs (one estimator per env)."""

    def __init__(self, cfg: BalanceCfg | None = None) -> None:
        self.controller = BalanceController(cfg or teacher_cfg())

    def actions(self, steps: list[StepInput]) -> Array:
        """(K, 29) the teacher's actions for the envs' current steps (advances its estimators)."""
        out = np.empty((len(steps), g1.NUM_DOF))
        for k, step in enumerate(steps):
            targets, _ = self.controller.compute(step)
            out[k] = pose_action(targets, step.proprio.q, step.proprio.dq)
        return out

    def reset(self, envs: npt.ArrayLike) -> None:
        for i in np.asarray(envs, np.int64).reshape(-1):
            self.controller.reset(int(i))


@dataclass(frozen=True, kw_only=True)
class DistillCfg:
    """A DAgger run distilling the default-gain ``balance`` controller into the actor network."""

    name: str = "distill"
    """Run name: everything goes to ``<runs_dir>/<name>/``."""
    runs_dir: pathlib.Path = pathlib.Path("runs")
    """Folder of all runs."""
    motions: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Motion set folder (its train split is used); default: the 900-clip set in the cache."""
    num_envs: int = 16
    """Envs stepped together."""
    iterations: int = 10
    """DAgger iterations (iteration 0: the teacher acts everywhere)."""
    ticks: int = 500
    """Control ticks per env per iteration."""
    beta: float = 0.5
    """Probability that an episode of iteration 1 is acted by the teacher (iteration 0: 1)."""
    beta_decay: float = 0.5
    """β of iteration i ≥ 1 is ``beta · beta_decay^(i−1)``."""
    epochs: float = 4.0
    """Passes over the aggregated data per iteration."""
    max_samples: int = 400_000
    """Keep at most this many samples (the oldest go first)."""
    batch_size: int = 1024
    """Regression minibatch."""
    lr: float = 1e-3
    """Adam learning rate of the regression."""
    actor_width: int = 512
    """Actor width (the paper's 512; the trunk is width, width/2, width/4)."""
    teacher_hip_strategy: float = TEACHER_HIP_STRATEGY
    """The teacher's hip strategy (`BalanceCfg.hip_strategy`: the share of the CoP the stance foot cannot
    deliver that the upper body is asked for; 0 is the stock ``balance``)."""
    teacher_hip_excess_max: float = TEACHER_HIP_EXCESS_MAX
    """Cap (m) on the CoP excess the teacher's hip strategy takes over (`BalanceCfg.hip_excess_max`)."""
    seed: int = 0
    """Seed of the envs, the per-episode teacher/student draw, the networks and the minibatches."""
    threads: int = 0
    """Torch intra-op threads (0: torch's default)."""
    env: EnvTrainCfg = field(default_factory=EnvTrainCfg)
    """The training env (randomization, pushes, noise, terminations); ``motions`` and ``num_envs`` above win."""
    progress: bool = True
    """Show a tqdm progress bar on stderr."""
    resume: bool = False
    """Continue the run ``<runs_dir>/<name>/`` after its last iteration, up to ``iterations`` in all: the
    actor, its normalizer, the aggregated data (``distill_data_<n>.npz`` beside checkpoint ``n``, the newest
    kept) and the random streams come back; the episodes that were in flight start over."""

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ValueError(f"run name must be a non-empty single path component, got {self.name!r}")
        if min(self.num_envs, self.iterations, self.ticks, self.batch_size, self.max_samples, self.actor_width) < 1:
            raise ValueError("num_envs, iterations, ticks, batch_size, max_samples and actor_width must be ≥ 1")
        if not (0.0 <= self.beta <= 1.0 and 0.0 <= self.beta_decay <= 1.0):
            raise ValueError("beta and beta_decay must lie in [0, 1]")
        if not self.epochs > 0 or not self.lr > 0:
            raise ValueError("epochs and lr must be positive")
        if not 0.0 <= self.teacher_hip_strategy <= 1.0 or not self.teacher_hip_excess_max >= 0.0:
            raise ValueError(f"teacher_hip_strategy must lie in [0, 1] and teacher_hip_excess_max be ≥ 0, got "
                             f"{self.teacher_hip_strategy} and {self.teacher_hip_excess_max}")

    def teacher(self) -> BalanceCfg:
        """The teacher's full `BalanceCfg` (default gains, this run's hip strategy)."""
        return teacher_cfg(BalanceCfg(hip_strategy=self.teacher_hip_strategy,
                                      hip_excess_max=self.teacher_hip_excess_max))

    def train_cfg(self) -> TrainCfg:
        """The `TrainCfg` written with the checkpoints (what ``ddc export`` and ``--init-from`` read)."""
        base = cpu_cfg()
        kwargs = json.dumps({"motions": self.motions} if self.motions else {})
        return dataclasses.replace(base, name=self.name, runs_dir=self.runs_dir, seed=self.seed,
                                   net=dataclasses.replace(base.net, actor_width=self.actor_width),
                                   rollout=dataclasses.replace(base.rollout, num_envs=self.num_envs,
                                                               env_kwargs=kwargs))


def beta_of(cfg: DistillCfg, iteration: int) -> float:
    """The teacher's share of episodes in an iteration (1 at iteration 0)."""
    return 1.0 if iteration == 0 else cfg.beta * cfg.beta_decay ** (iteration - 1)


class Dataset:
    """Aggregated (observation, label) pairs, oldest dropped beyond a cap."""

    def __init__(self, obs_dim: int, action_dim: int, cap: int) -> None:
        self.obs = np.zeros((0, obs_dim), np.float32)
        self.act = np.zeros((0, action_dim), np.float32)
        self.cap = cap

    def add(self, obs: npt.NDArray[np.float32], act: npt.NDArray[np.float32]) -> None:
        self.obs = np.concatenate([self.obs, obs])[-self.cap:]
        self.act = np.concatenate([self.act, act])[-self.cap:]

    def __len__(self) -> int:
        return len(self.obs)


@dataclass
class DistillResult:
    run_dir: pathlib.Path
    checkpoint: pathlib.Path
    student_length: float
    """Mean episode length (ticks) of the student's episodes in the last iteration (NaN if none ended)."""
    teacher_length: float
    rows: list[dict[str, float]]

    def summary(self) -> str:
        return (f"ddc train distill: {len(self.rows)} iterations, last student episode length "
                f"{self.student_length:.1f} ticks (teacher {self.teacher_length:.1f}); {self.checkpoint}")


WARM_LOG_STD = math.log(0.1)
"""The pre-squash log std the regression also fits, for a SAC fine-tune's first exploration."""
LOG_STD_WEIGHT = 1e-3


def fit(learner: Any, data: Dataset, *, epochs: float, batch_size: int, lr: float,
        generator: torch.Generator) -> float:
    """Regress the actor's deterministic action onto the labels (normalizer refreshed from all data first);
    returns the mean loss of the last epoch."""
    x = torch.from_numpy(data.obs)
    y = torch.from_numpy(data.act)
    norm = learner.obs_norm
    norm.reset()
    norm.update(x)
    actor = learner.actor
    opt = torch.optim.Adam(actor.parameters(), lr=lr)
    n = len(data)
    steps = max(1, int(math.ceil(epochs * n / batch_size)))
    per_epoch = max(1, n // batch_size)
    losses: list[float] = []
    for _ in range(steps):
        idx = torch.randint(0, n, (min(batch_size, n),), generator=generator)
        mean, log_std = actor(norm(x[idx]))
        loss = (actor.bound * torch.tanh(mean) - y[idx]).square().mean()
        # the exploration noise a SAC fine-tune (``ddc train --init-from``) starts from: small, not the
        # untrained head's; the deployed (deterministic) action does not read it
        loss = loss + LOG_STD_WEIGHT * (log_std - WARM_LOG_STD).square().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(loss.item())
        if len(losses) > per_epoch:
            losses.pop(0)
    learner.updates += steps
    return float(np.mean(losses))


def run(cfg: DistillCfg) -> DistillResult:
    """The DAgger loop (see the module docstring)."""
    from ddc.trainer.curves import Curves
    from ddc.trainer.run import latest_checkpoint, write_checkpoint
    from ddc.trainer.sac import Learner

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    tcfg = cfg.train_cfg()
    run_dir = tcfg.run_dir
    last = latest_checkpoint(run_dir)
    if last is not None and not cfg.resume:
        raise FileExistsError(f"run folder {run_dir} already has checkpoints: pick another --name, or --resume")
    if cfg.resume and last is None:
        raise FileNotFoundError(f"--resume: {run_dir} has no checkpoint to continue from")
    run_dir.mkdir(parents=True, exist_ok=True)
    if last is None:
        save_cfg(tcfg, run_dir / "config.json")
        (run_dir / "distill.json").write_text(json.dumps({"distill": dataclasses.asdict(cfg),
                                                          "teacher": dataclasses.asdict(cfg.teacher())},
                                                         indent=2, default=str) + "\n")
    env = G1TrainEnv(dataclasses.replace(cfg.env, num_envs=cfg.num_envs, motions=cfg.motions or cfg.env.motions),
                     seed=cfg.seed)
    learner = Learner(tcfg.net, dataclasses.replace(tcfg.sac, buffer_size=tcfg.sac.batch_size), obs_dim=env.obs_dim,
                      critic_dim=env.critic_dim, action_dim=env.action_dim, seed=cfg.seed)
    bound = learner.bound.numpy().astype(np.float32)
    teacher = Teacher(cfg.teacher())
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0xDA66E5]))
    gen = torch.Generator().manual_seed(cfg.seed)
    data = Dataset(env.obs_dim, env.action_dim, cfg.max_samples)
    start, env_steps, wall0, ckpt = 0, 0, 0.0, run_dir
    if last is not None:
        start, env_steps, wall0 = _restore(last, run_dir, learner, rng, gen, data)
        ckpt = last
        log.info("distill: resuming %s after iteration %d (%d samples)", run_dir, start - 1, len(data))
    curves = Curves(run_dir, plot_every=1)
    bar = _bar(cfg, done=start)
    obs, _ = env.reset(cfg.seed + start)  # a resumed run starts its episodes over
    teacher_acts = np.ones(cfg.num_envs, bool)
    rows: list[dict[str, float]] = []
    t_start = time.perf_counter()
    for it in range(start, cfg.iterations):
        beta = beta_of(cfg, it)
        if it > 0:  # this iteration's draw: episodes in flight switch at once (their teacher keeps labelling)
            teacher_acts = rng.random(cfg.num_envs) < beta
        lengths: dict[bool, list[float]] = {True: [], False: []}
        obs_buf = np.empty((cfg.ticks, cfg.num_envs, env.obs_dim), np.float32)
        act_buf = np.empty((cfg.ticks, cfg.num_envs, env.action_dim), np.float32)
        for t in range(cfg.ticks):
            label = teacher.actions(env.step_inputs())
            action = label
            if not teacher_acts.all():
                student = learner.act(obs, deterministic=True).astype(np.float64)
                action = np.where(teacher_acts[:, None], label, student)
            obs_buf[t] = obs
            act_buf[t] = np.clip(label, -bound, bound)
            r = env.step(action)
            done = np.flatnonzero(r.terminated | r.truncated)
            for i in done:
                lengths[bool(teacher_acts[i])].append(float(r.info["episode_length"][i]))
            if done.size:
                teacher.reset(done)
                teacher_acts[done] = rng.random(done.size) < beta
            obs = r.obs
            bar.update(1)
        env_steps += cfg.ticks * cfg.num_envs
        data.add(obs_buf.reshape(-1, env.obs_dim), act_buf.reshape(-1, env.action_dim))
        loss = fit(learner, data, epochs=cfg.epochs, batch_size=cfg.batch_size, lr=cfg.lr, generator=gen)
        row = {"update": float(learner.updates), "env_steps": float(env_steps),
               "wall_s": wall0 + time.perf_counter() - t_start, "iteration": float(it), "beta": beta,
               "samples": float(len(data)), "bc_loss": loss,
               "student_episode_length": _mean(lengths[False]), "teacher_episode_length": _mean(lengths[True]),
               "student_episodes": float(len(lengths[False])), "teacher_episodes": float(len(lengths[True]))}
        curves.append(row)
        rows.append(row)
        saved = _save_data(run_dir, data, learner.updates)  # first: a checkpoint never lacks its data
        ckpt = write_checkpoint(run_dir, learner, tcfg, policy_version=it, mean_return=-loss,
                                extra={"distill": {k: float(v) for k, v in row.items()},
                                       "distill_rng": rng.bit_generator.state, "distill_gen": gen.get_state()})
        for old in run_dir.glob("distill_data_*.npz"):
            if old != saved:
                old.unlink()
        bar.set_postfix_str(f"it {it} loss {loss:.3g} student {row['student_episode_length']:.0f} "
                            f"teacher {row['teacher_episode_length']:.0f} ticks")
        log.info("distill iteration %d: beta %.3f, %d samples, loss %.4g, student %.1f ticks (%d episodes), "
                 "teacher %.1f ticks (%d)", it, beta, len(data), loss, row["student_episode_length"],
                 len(lengths[False]), row["teacher_episode_length"], len(lengths[True]))
    bar.close()
    curves.plot()
    env.close()
    end = rows[-1] if rows else {"student_episode_length": math.nan, "teacher_episode_length": math.nan}
    return DistillResult(run_dir=run_dir, checkpoint=ckpt, student_length=end["student_episode_length"],
                         teacher_length=end["teacher_episode_length"], rows=rows)


def data_file(run_dir: pathlib.Path, updates: int) -> pathlib.Path:
    """The aggregated (observation, label) pairs as of the checkpoint at ``updates`` (for ``--resume``; only
    the newest is kept)."""
    return run_dir / f"distill_data_{updates:09d}.npz"


def _save_data(run_dir: pathlib.Path, data: Dataset, updates: int) -> pathlib.Path:
    path = data_file(run_dir, updates)
    tmp = path.with_suffix(".tmp")
    with tmp.open("wb") as f:
        np.savez(f, obs=data.obs, act=data.act)
    tmp.replace(path)
    return path


def _restore(ckpt: pathlib.Path, run_dir: pathlib.Path, learner: Any, rng: np.random.Generator,
             gen: torch.Generator, data: Dataset) -> tuple[int, int, float]:
    """Load a run's last checkpoint and data into the fresh objects; (next iteration, env steps, wall s)."""
    from ddc.trainer.run import load_checkpoint

    payload = load_checkpoint(ckpt)
    if "distill_rng" not in payload:
        raise ValueError(f"--resume: {ckpt} is not a resumable distill checkpoint (written before --resume)")
    learner.load_state_dict(payload["learner"])
    rng.bit_generator.state = payload["distill_rng"]
    gen.set_state(payload["distill_gen"])
    path = data_file(run_dir, learner.updates)
    if not path.is_file():
        raise FileNotFoundError(f"--resume: {path.name}, the data of {ckpt.name}, is missing")
    with np.load(path) as z:
        obs, act = z["obs"], z["act"]
    row = payload["distill"]
    if len(obs) != int(row["samples"]) or obs.shape[1] != data.obs.shape[1] or act.shape[1] != data.act.shape[1]:
        raise ValueError(f"--resume: {path.name} holds {obs.shape} / {act.shape}, the checkpoint "
                         f"{int(row['samples'])} samples of {data.obs.shape[1]} / {data.act.shape[1]} dims")
    data.obs, data.act = obs[-data.cap:], act[-data.cap:]
    return int(row["iteration"]) + 1, int(row["env_steps"]), float(row["wall_s"])


def _mean(x: list[float]) -> float:
    return float(np.mean(x)) if x else math.nan


def _bar(cfg: DistillCfg, done: int = 0) -> Any:
    from tqdm import tqdm

    return tqdm(total=cfg.iterations * cfg.ticks, initial=min(done, cfg.iterations) * cfg.ticks, unit="tick",
                desc=f"distill {cfg.name}", disable=not cfg.progress, dynamic_ncols=True)
