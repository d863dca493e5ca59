"""Configuration of a training run (`ddc train`): one frozen, nested `TrainCfg`, with presets as factories.

Presets:

- `cpu_cfg` (the default): sized for a 2-core laptop from measured update times (see `cpu_cfg`);
- `paper_cfg`: the paper's Appendix "Training Hyperparameters" (8192 envs, batch 8192, 4 updates per
  env step, 512 / 768 wide networks, 501 atoms on [-20, 20]).

Every knob is reachable from the command line (``--sac.batch-size 512``, ``--rollout.num-envs 16``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from ddc import verbs

DEFAULT_ENV = "ddc.trainer.env:make_env"
"""The G1 training environment's factory (``MODULE:FACTORY`` returning a `VecEnv`)."""
PENDULUM_ENV = "ddc.trainer.tasks:make_pendulum"
"""The known-solution pendulum swing-up task (tests, benches)."""


@dataclass(frozen=True, kw_only=True)
class NetCfg:
    """Actor and critic networks (FastSAC): tapered MLPs ``w, w/2, w/4`` with layer norm and SiLU."""

    actor_width: int = 512
    """Width of the actor's first hidden layer (then /2, /4)."""
    critic_width: int = 768
    """Width of each critic's first hidden layer (then /2, /4)."""
    num_atoms: int = 501
    """Atoms of the distributional value (C51-style categorical support)."""
    v_min: float = -20.0
    """Lowest atom of the value support."""
    v_max: float = 20.0
    """Highest atom of the value support."""
    layer_norm: bool = True
    """Layer norm after every hidden linear layer."""
    log_std_min: float = -5.0
    """Lower clamp of the actor's log standard deviation (pre-squash)."""
    log_std_max: float = 2.0
    """Upper clamp of the actor's log standard deviation (pre-squash)."""

    def __post_init__(self) -> None:
        if self.actor_width < 4 or self.critic_width < 4:
            raise ValueError("network widths must be at least 4")
        if self.num_atoms < 2 or not self.v_min < self.v_max:
            raise ValueError("num_atoms >= 2 and v_min < v_max are required")


@dataclass(frozen=True, kw_only=True)
class SacCfg:
    """The asymmetric distributional soft actor-critic update."""

    gamma: float = 0.99
    """Discount."""
    tau: float = 0.05
    """Target-network smoothing (Polyak) per update."""
    lr_actor: float = 3e-4
    """Actor learning rate (Adam)."""
    lr_critic: float = 3e-4
    """Critic learning rate (Adam)."""
    lr_alpha: float = 3e-4
    """Temperature learning rate (Adam, on log alpha)."""
    batch_size: int = 8192
    """Transitions per update, sampled uniformly from the replay."""
    updates_per_step: float = 4.0
    """Gradient updates per vector env step (one step of all K envs of a worker)."""
    target_entropy_ratio: float = 0.5
    """Target entropy = -ratio * action_dim (entropy measured on the squashed actions in [-1, 1])."""
    reward_scale: float = 1.0
    """Rewards are multiplied by this in the critic's target (keep returns / (1 - gamma) inside the atoms)."""
    init_alpha: float = 0.001
    """Initial temperature."""
    buffer_size: int = 8192 * 384
    """Replay capacity in transitions (paper: 384 per env x 8192 envs), kept on the learner's device."""
    learning_starts: int = 10
    """Vector env steps collected before the first update."""
    max_grad_norm: float = 0.0
    """Clip each network's gradient norm to this (0: no clipping)."""
    actor_delay: int = 0
    """Updates at the start of a run in which only the critics (and their targets) learn: a warm-started
    actor (``--init-from``) is kept as it is until the critics have learnt its values."""
    anchor_weight: float = 0.0
    """Weight λ of a behaviour-cloning anchor in the actor's loss (not in the paper; 0 = off): λ · (Σ
    (tanh μ(s) − tanh μ₀(s))² + Σ (log σ(s) − log σ₀(s))²), toward the warm-start actor (μ₀, σ₀)
    (``--init-from``), kept frozen with its own normalizer. It keeps a distilled actor near what it knows
    while a young critic's action gradients are still unreliable (without it the fine-tune collapses;
    docs/training.md §7)."""
    action_bound: str = "joint_limits"
    """Per-dimension bound b of the squashed action ``a = b * tanh(u)`` in the env's units: ``joint_limits``
    (G1: per joint, the largest |limit - default| / ACTION_SCALE, so every joint can reach both of its URDF
    limits; the controller clamps targets beyond a limit), or a number (the same b for every dimension)."""
    bf16: bool = True
    """bf16 autocast for the forward passes on CUDA (ignored on CPU, where bf16 is slower)."""

    def __post_init__(self) -> None:
        if not 0 < self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError("0 < gamma <= 1 and 0 < tau <= 1 are required")
        if self.batch_size < 1 or self.updates_per_step <= 0 or self.buffer_size < self.batch_size:
            raise ValueError("batch_size >= 1, updates_per_step > 0 and buffer_size >= batch_size are required")
        if not (math.isfinite(self.anchor_weight) and self.anchor_weight >= 0):
            raise ValueError(f"anchor_weight must be finite and ≥ 0, got {self.anchor_weight}")
        if self.action_bound != "joint_limits":
            try:
                bound = float(self.action_bound)
            except ValueError:
                raise ValueError(
                    f"action_bound must be 'joint_limits' or a number, got {self.action_bound!r}"
                ) from None
            if not bound > 0:
                raise ValueError(f"action_bound must be positive, got {bound}")


@dataclass(frozen=True, kw_only=True)
class RolloutCfg:
    """Where experience comes from: rollout worker processes over Zenoh, or the env in this process."""

    env: str = DEFAULT_ENV
    """Env factory ``MODULE:FACTORY``; called as ``FACTORY(num_envs=K, **env_kwargs)``, returns a `VecEnv`."""
    env_kwargs: str = ""
    """Extra keyword arguments of the env factory, a JSON object, e.g. ``{"motions": "cache/set",
    "ablation": "no_ttb"}`` for the G1 env (`ddc.trainer.ablations` names the ablations)."""
    num_envs: int = 8192
    """Envs K per worker (in-process: the one env)."""
    workers: int = 1
    """Local rollout worker processes `ddc train` starts (each K envs); 0 starts none and waits for
    `ddc train worker` processes started elsewhere; -1 steps the env inside the learner (no Zenoh)."""
    chunk_steps: int = 8
    """Vector env steps per rollout chunk a worker publishes."""
    max_policy_lag: int = 8
    """Chunks whose acting policy is more than this many published versions old are dropped (counted)."""
    publish_every: int = 20
    """The learner publishes the actor's weights every this many updates."""
    listen: str = ""
    """Zenoh endpoint of the learner's router (default: a free loopback port); e.g. tcp/0.0.0.0:7447 so that
    workers on other machines can join with --zenoh.connect tcp/<this-host>:7447."""

    def __post_init__(self) -> None:
        if ":" not in self.env:
            raise ValueError(f"rollout.env must be MODULE:FACTORY, got {self.env!r}")
        if self.num_envs < 1 or self.chunk_steps < 1 or self.workers < -1:
            raise ValueError("num_envs >= 1, chunk_steps >= 1 and workers >= -1 are required")
        if self.max_policy_lag < 0 or self.publish_every < 1:
            raise ValueError("max_policy_lag >= 0 and publish_every >= 1 are required")


@dataclass(frozen=True, kw_only=True)
class TrainCfg:
    """A training run: networks, update, rollouts and the run folder."""

    name: str = "default"
    """Run name: everything goes to ``<runs_dir>/<name>/``."""
    runs_dir: pathlib.Path = pathlib.Path("runs")
    """Folder of all runs."""
    resume: bool = False
    """Continue the run in ``<runs_dir>/<name>/`` from its latest checkpoint (with its saved config)."""
    seed: int = 42
    """Seed of networks, replay sampling, action noise and the envs."""
    device: str = "cpu"
    """Torch device of the learner, its networks and its replay (``cpu``, ``cuda``, ``cuda:1``)."""
    threads: int = 0
    """Torch intra-op threads on CPU (0: torch's default)."""
    total_updates: int = 400_000
    """Stop after this many gradient updates."""
    checkpoint_every: int = 2000
    """Write a checkpoint every this many updates (and at the end)."""
    log_every: int = 200
    """Append a row to curves.csv (and the live Rerun stream) every this many updates."""
    plot_every: int = 10
    """Redraw curves.png every this many logged rows."""
    rerun: bool = False
    """Stream the curves live to a Rerun viewer (spawned) as well."""
    progress: bool = True
    """Show a tqdm progress bar with ETA on stderr."""
    probe_every: int = 0
    """Every this many updates (checked at each logged row), export the actor and score it through the scorer
    on ``probe_clips`` clips of ``probe_split`` (clean); Perfect goes to curves (``val_perfect``). 0: off."""
    probe_clips: int = 3
    """Clips of the validation probe."""
    probe_split: Literal["train", "val", "test"] = "val"
    """Split of the validation probe (select on val; report on test)."""
    init_from: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """Start the actor and its observation normalizer from this checkpoint (e.g. the last one of a ``ddc train
    distill`` run; the actor widths must match), the critics, temperature and optimizers fresh. Ignored when
    resuming (the run's own checkpoint wins)."""
    net: NetCfg = field(default_factory=NetCfg)
    """Networks."""
    sac: SacCfg = field(default_factory=SacCfg)
    """The update."""
    rollout: RolloutCfg = field(default_factory=RolloutCfg)
    """Experience collection."""

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ValueError(f"run name must be a non-empty single path component, got {self.name!r}")
        if self.probe_every < 0 or self.probe_clips < 1:
            raise ValueError("probe_every >= 0 and probe_clips >= 1 are required")
        if self.total_updates < 0 or self.checkpoint_every < 1 or self.log_every < 1 or self.plot_every < 1:
            raise ValueError("total_updates >= 0 and checkpoint_every, log_every, plot_every >= 1 are required")

    @property
    def run_dir(self) -> pathlib.Path:
        """``<runs_dir>/<name>``."""
        return self.runs_dir / self.name


def paper_cfg(**overrides: Any) -> TrainCfg:
    """The paper's configuration (Appendix "Training Hyperparameters"): 8192 envs, batch 8192, 4 updates per
    env step, 512 / 768 wide nets, 501 atoms on [-20, 20], replay 384 per env, 4e5 iterations, on CUDA.

    Chunks of one vector step: 8192 envs x (463 + 593) floats is ~35 MB of observations per step already.
    """
    cfg = TrainCfg(device="cuda", rollout=RolloutCfg(chunk_steps=1))
    return dataclasses.replace(cfg, **overrides)


def cpu_cfg(**overrides: Any) -> TrainCfg:
    """The laptop preset (the default): sized from update times measured on this 2-core CPU.

    Measurements (docs/training.md) (torch 2.13 CPU, 2 cores, machine idle): paper nets at batch 1024 ≈ 0.36 s per
    update, 256-wide nets with 101 atoms at batch 256 ≈ 27 ms. ``ddc bench train`` here (machine shared, load
    ≈ 16): paper nets at batch 1024 4.3 s, 256 / 256 wide with 101 atoms at batch 512 2.0 s — the same order
    of ratio. So: 256 / 256 wide, 101 atoms, batch 256 (≈ 30 updates/s on an idle machine), one update per
    vector step of 32 envs (≈ 1000 env steps/s, about what one core's G1 physics gives), a 65k-transition
    replay (≈ 0.55 GB at the G1's dimensions).
    """
    cfg = TrainCfg(
        net=NetCfg(actor_width=256, critic_width=256, num_atoms=101),
        sac=SacCfg(batch_size=256, updates_per_step=1.0, buffer_size=32 * 2048),
        rollout=RolloutCfg(num_envs=32, chunk_steps=8, publish_every=20),
        total_updates=200_000,
        checkpoint_every=2000,
        log_every=200,
    )
    return dataclasses.replace(cfg, **overrides)


PRESETS = {"cpu": cpu_cfg, "paper": paper_cfg}
"""Preset factories by name."""


def cfg_to_dict(cfg: TrainCfg) -> dict[str, Any]:
    """The resolved config as plain JSON-able data."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, pathlib.Path):
            return str(v)
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        return v

    out: dict[str, Any] = conv(cfg)
    return out


def cfg_from_dict(data: dict[str, Any]) -> TrainCfg:
    """Inverse of `cfg_to_dict` (unknown keys are an error: a config of another version)."""
    sub = {"net": NetCfg, "sac": SacCfg, "rollout": RolloutCfg}
    kwargs: dict[str, Any] = {}
    names = {f.name for f in dataclasses.fields(TrainCfg)}
    for k, v in data.items():
        if k not in names:
            raise ValueError(f"saved config has an unknown field {k!r}")
        if k in sub:
            kwargs[k] = sub[k](**v)
        elif k == "runs_dir" or (k == "init_from" and v is not None):
            kwargs[k] = pathlib.Path(v)
        else:
            kwargs[k] = v
    return TrainCfg(**kwargs)


def save_cfg(cfg: TrainCfg, path: pathlib.Path) -> None:
    """Write the resolved config as JSON."""
    path.write_text(json.dumps(cfg_to_dict(cfg), indent=2) + "\n")


def load_cfg(path: pathlib.Path) -> TrainCfg:
    """Read a config written by `save_cfg`."""
    return cfg_from_dict(json.loads(path.read_text()))
