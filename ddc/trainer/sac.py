"""The learner: asymmetric distributional soft actor-critic (FastSAC), with its replay on the learner's device.

One update (`Learner.update`):

1. sample a batch uniformly from the replay; normalize actor and critic observations with the running
   statistics (`nets.Normalizer`, one per observation, updated as transitions arrive);
2. critic: the next action ``a' ~ pi(s')`` and its log-probability; each target critic's distribution of
   ``Z(s', a')``; per sample the one with the smaller mean (clipped double Q); its atoms shifted to
   ``r + gamma * m * (z - alpha * log pi(a'|s'))`` and projected back onto the support (C51), with the
   bootstrap mask ``m = 0`` only where the episode *terminated* (a truncated episode bootstraps from its
   final observation); cross-entropy of both critics against it;
3. actor: minimize ``alpha * log pi(a|s) - min(Q1, Q2)(s, a)`` with the critics' expected values;
4. temperature: ``log alpha`` descends ``-log alpha * (log pi + target_entropy)``, target entropy
   ``-ratio * action_dim``;
5. Polyak-average the target critics with ``tau``.

The forward passes run under bf16 autocast on CUDA (losses in float32). Every random draw (replay indices,
actor noise) comes from the learner's own `torch.Generator`, saved in the checkpoint, so a resumed learner
makes the bit-identical next update.
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from ddc.trainer.config import NetCfg, SacCfg
from ddc.trainer.nets import Actor, ActorSpec, Normalizer, TwinCritic, project_distribution

CHECKPOINT_VERSION = 1


class Replay:
    """A ring buffer of transitions on one device; observations stored raw (normalized at sample time)."""

    FIELDS = ("obs", "critic_obs", "next_obs", "next_critic_obs", "action", "reward", "terminated")

    def __init__(self, capacity: int, obs_dim: int, critic_dim: int, action_dim: int, device: torch.device) -> None:
        self.capacity = capacity
        self.device = device
        f32 = torch.float32
        self.data: dict[str, torch.Tensor] = {
            "obs": torch.zeros(capacity, obs_dim, dtype=f32, device=device),
            "critic_obs": torch.zeros(capacity, critic_dim, dtype=f32, device=device),
            "next_obs": torch.zeros(capacity, obs_dim, dtype=f32, device=device),
            "next_critic_obs": torch.zeros(capacity, critic_dim, dtype=f32, device=device),
            "action": torch.zeros(capacity, action_dim, dtype=f32, device=device),
            "reward": torch.zeros(capacity, dtype=f32, device=device),
            "terminated": torch.zeros(capacity, dtype=f32, device=device),
        }
        self.pos = 0
        self.size = 0

    def add(self, batch: dict[str, torch.Tensor]) -> None:
        """Append ``N`` transitions (each field's first axis), overwriting the oldest when full."""
        n = batch["reward"].shape[0]
        if n > self.capacity:  # keep only the newest that fit
            batch = {k: v[-self.capacity :] for k, v in batch.items()}
            n = self.capacity
        idx = (torch.arange(n, device=self.device) + self.pos) % self.capacity
        for k in self.FIELDS:
            self.data[k][idx] = batch[k].to(self.device, torch.float32).reshape(n, *self.data[k].shape[1:])
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
        """``batch_size`` transitions drawn uniformly with replacement."""
        idx = torch.randint(0, self.size, (batch_size,), generator=generator, device=self.device)
        return {k: v[idx] for k, v in self.data.items()}


def resolve_bound(action_bound: str, action_dim: int) -> npt.NDArray[np.float32]:
    """The per-dimension action bound ``b`` (env units) of `SacCfg.action_bound`."""
    if action_bound != "joint_limits":
        return np.full(action_dim, float(action_bound), np.float32)
    from ddc.robot import g1, kinematics

    if action_dim != g1.NUM_DOF:
        raise ValueError(f"action_bound 'joint_limits' is for the G1's {g1.NUM_DOF} joints, the env has "
                         f"{action_dim} actions: give a number (--sac.action-bound 1.0)")
    from ddc.trainer.rewards import action_reach

    return action_reach(*kinematics.joint_limits()).astype(np.float32)


class Learner:
    """FastSAC's networks, optimizers, temperature, normalizers and replay; see the module docstring."""

    def __init__(
        self,
        net: NetCfg,
        sac: SacCfg,
        *,
        obs_dim: int,
        critic_dim: int,
        action_dim: int,
        device: str | torch.device = "cpu",
        seed: int = 0,
        bound: npt.NDArray[np.float32] | None = None,
    ) -> None:
        self.net_cfg, self.sac_cfg = net, sac
        self.device = torch.device(device)
        self.obs_dim, self.critic_dim, self.action_dim = obs_dim, critic_dim, action_dim
        torch.manual_seed(seed)  # network initialization
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        b = resolve_bound(sac.action_bound, action_dim) if bound is None else np.asarray(bound, np.float32)
        self.spec = ActorSpec(obs_dim=obs_dim, action_dim=action_dim, width=net.actor_width,
                              layer_norm=net.layer_norm, log_std_min=net.log_std_min, log_std_max=net.log_std_max)
        self.actor = Actor(self.spec, torch.as_tensor(b)).to(self.device)
        def critic() -> TwinCritic:
            return TwinCritic(critic_dim, action_dim, net.critic_width, net.num_atoms, net.layer_norm).to(self.device)

        self.critic = critic()
        self.critic_target = critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.obs_norm = Normalizer(obs_dim).to(self.device)
        self.critic_norm = Normalizer(critic_dim).to(self.device)
        self.log_alpha = torch.tensor(float(np.log(sac.init_alpha)), device=self.device, requires_grad=True)
        self.target_entropy = -sac.target_entropy_ratio * action_dim
        # fused Adam: one kernel for all tensors (per-tensor steps dominate small nets' updates)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=sac.lr_actor, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=sac.lr_critic, fused=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=sac.lr_alpha)
        self.atoms = torch.linspace(net.v_min, net.v_max, net.num_atoms, device=self.device)
        self.replay = Replay(sac.buffer_size, obs_dim, critic_dim, action_dim, self.device)
        self.updates = 0
        self.env_steps = 0
        self.use_bf16 = sac.bf16 and self.device.type == "cuda"
        self.anchor: tuple[Actor, Normalizer] | None = None

    def set_anchor(self) -> None:
        """Freeze a copy of the current actor and its normalizer as the behaviour-cloning anchor of
        `SacCfg.anchor_weight` (called after a warm start, before the first update)."""
        actor, norm = copy.deepcopy(self.actor), copy.deepcopy(self.obs_norm)
        actor.requires_grad_(False)
        self.anchor = (actor, norm)

    # -- acting --------------------------------------------------------------------------------------

    @property
    def bound(self) -> torch.Tensor:
        """Per-dimension action bound (env units)."""
        b: torch.Tensor = self.actor.bound
        return b

    @torch.no_grad()
    def act(self, obs: npt.NDArray[np.float32], *, deterministic: bool = False) -> npt.NDArray[np.float32]:
        """Actions in env units for a batch of actor observations (sampled unless ``deterministic``)."""
        x = self.obs_norm(torch.as_tensor(obs, dtype=torch.float32, device=self.device))
        if deterministic:
            a = self.actor.deterministic(x)
        else:
            y, _ = self.actor.sample(x, self.generator)
            a = self.bound * y
        return a.cpu().numpy().astype(np.float32)

    # -- experience ----------------------------------------------------------------------------------

    def observe(
        self,
        *,
        obs: npt.NDArray[np.float32],
        critic_obs: npt.NDArray[np.float32],
        action: npt.NDArray[np.float32],
        reward: npt.NDArray[np.float32],
        terminated: npt.NDArray[np.bool_],
        next_obs: npt.NDArray[np.float32],
        next_critic_obs: npt.NDArray[np.float32],
    ) -> None:
        """Fold ``N`` transitions (leading axes flattened) into the normalizers and the replay.

        ``action`` is in env units; the replay keeps it squashed (``action / b`` in [-1, 1]) for the critic.
        """
        dev = self.device

        def t(x: npt.NDArray[Any], dim: int | None) -> torch.Tensor:
            arr = torch.from_numpy(np.array(x, dtype=np.float32)).to(dev)  # a copy: wire arrays are read-only
            return arr.reshape(-1, dim) if dim is not None else arr.reshape(-1)

        o, c = t(obs, self.obs_dim), t(critic_obs, self.critic_dim)
        self.obs_norm.update(o)
        self.critic_norm.update(c)
        a = (t(action, self.action_dim) / self.bound).clamp(-1.0, 1.0)
        self.replay.add({
            "obs": o, "critic_obs": c, "next_obs": t(next_obs, self.obs_dim),
            "next_critic_obs": t(next_critic_obs, self.critic_dim), "action": a,
            "reward": t(reward, None), "terminated": t(terminated, None),
        })

    # -- the update ----------------------------------------------------------------------------------

    def _autocast(self) -> contextlib.AbstractContextManager[Any]:
        if self.use_bf16:
            return torch.autocast(device_type="cuda", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _expected(self, logits: torch.Tensor) -> torch.Tensor:
        return (torch.softmax(logits.float(), dim=-1) * self.atoms).sum(-1)

    def _clip(self, params: Iterator[nn.Parameter]) -> None:
        if self.sac_cfg.max_grad_norm > 0:
            nn.utils.clip_grad_norm_(list(params), self.sac_cfg.max_grad_norm)

    def update(self) -> dict[str, float]:
        """One gradient update of critics, actor, temperature and targets; returns scalar diagnostics."""
        cfg = self.sac_cfg
        batch = self.replay.sample(cfg.batch_size, self.generator)
        reward = batch["reward"] * cfg.reward_scale
        obs_n = self.obs_norm(batch["obs"])
        next_obs_n = self.obs_norm(batch["next_obs"])
        cobs_n = self.critic_norm(batch["critic_obs"])
        next_cobs_n = self.critic_norm(batch["next_critic_obs"])
        alpha = self.log_alpha.detach().exp()

        # -- critic: projected distributional target with the entropy bonus
        with torch.no_grad(), self._autocast():
            next_y, next_logp = self.actor.sample(next_obs_n, self.generator)
            t1, t2 = self.critic_target(next_cobs_n, next_y)
        with torch.no_grad():
            p1, p2 = torch.softmax(t1.float(), -1), torch.softmax(t2.float(), -1)
            v1, v2 = (p1 * self.atoms).sum(-1), (p2 * self.atoms).sum(-1)
            next_p = torch.where((v1 <= v2)[:, None], p1, p2)
            discount = cfg.gamma * (1.0 - batch["terminated"])
            shift = reward - discount * alpha * next_logp.float()
            target = project_distribution(next_p, self.atoms, shift, discount)
        with self._autocast():
            q1, q2 = self.critic(cobs_n, batch["action"])
        critic_loss = -(target * torch.log_softmax(q1.float(), -1)).sum(-1).mean() \
            - (target * torch.log_softmax(q2.float(), -1)).sum(-1).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self._clip(self.critic.parameters())
        self.critic_opt.step()

        q_mean = float(torch.minimum(self._expected(q1.detach()), self._expected(q2.detach())).mean())
        if self.updates < cfg.actor_delay:  # a warm-started actor waits for the critics
            self._update_targets()
            waiting = {"critic_loss": float(critic_loss.detach()), "actor_loss": math.nan, "alpha": float(alpha),
                       "entropy": math.nan, "q_mean": q_mean}
            return waiting | ({"anchor_dev": 0.0} if self.anchor is not None else {})

        # -- actor and temperature (the critics' weights are constants here)
        self.critic.requires_grad_(False)
        with self._autocast():
            mean, log_std = self.actor(obs_n)
            y, logp = self.actor.sample_from(mean, log_std, self.generator)
            a1, a2 = self.critic(cobs_n, y)
        logp = logp.float()
        q = torch.minimum(self._expected(a1), self._expected(a2))
        actor_loss = (alpha * logp - q).mean()
        anchor_dev = math.nan
        if self.anchor is not None:
            dev = self._anchor_deviation(mean, log_std, batch["obs"])
            anchor_dev = float(dev.detach())
            if cfg.anchor_weight > 0:
                actor_loss = actor_loss + cfg.anchor_weight * dev
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.critic.requires_grad_(True)
        self._clip(self.actor.parameters())
        self.actor_opt.step()
        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()

        self._update_targets()
        out = {
            "critic_loss": float(critic_loss.detach()),
            "actor_loss": float(actor_loss.detach()),
            "alpha": float(alpha),
            "entropy": float(-logp.detach().mean()),
            "q_mean": q_mean,
        }
        if self.anchor is not None:
            out["anchor_dev"] = anchor_dev
        return out

    def _anchor_deviation(self, mean: torch.Tensor, log_std: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """Mean over the batch of Σ (tanh μ(s) − tanh μ₀(s))² + Σ (log σ(s) − log σ₀(s))², (μ, σ) the actor's
        (its forward pass of this update), (μ₀, σ₀) the frozen anchor's on the raw observations ``obs``
        through its own normalizer: the mean and the exploration noise both stay near the warm start."""
        assert self.anchor is not None
        anchor, anchor_norm = self.anchor
        with torch.no_grad(), self._autocast():
            mean0, log_std0 = anchor(anchor_norm(obs))
        dev = (torch.tanh(mean.float()) - torch.tanh(mean0.float())).square().sum(-1)
        dev = dev + (log_std.float() - log_std0.float()).square().sum(-1)
        return dev.mean()

    @torch.no_grad()
    def _update_targets(self) -> None:
        """Polyak-average the critics into their targets; one update done."""
        for p, tp in zip(self.critic.parameters(), self.critic_target.parameters()):
            tp.lerp_(p, self.sac_cfg.tau)
        self.updates += 1

    # -- weights for rollout workers and export ----------------------------------------------------

    def actor_weights(self) -> dict[str, npt.NDArray[np.float32]]:
        """The actor's parameters plus ``obs_mean`` / ``obs_std`` (float32 numpy), for workers and export."""
        out = {k: v.detach().float().cpu().numpy().copy() for k, v in self.actor.state_dict().items()}
        out["obs_mean"] = self.obs_norm.mean.float().cpu().numpy().copy()
        out["obs_std"] = self.obs_norm.std().cpu().numpy().copy()
        return out

    # -- checkpoints ---------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed learner needs to make the bit-identical next update, except the replay."""
        return {
            "version": CHECKPOINT_VERSION,
            "actor_spec": self.spec.to_json(),
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "obs_norm": self.obs_norm.state_dict(),
            "critic_norm": self.critic_norm.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "generator": self.generator.get_state(),
            "updates": self.updates,
            "env_steps": self.env_steps,
            "anchor": None if self.anchor is None else {"actor": self.anchor[0].state_dict(),
                                                        "obs_norm": self.anchor[1].state_dict()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore `state_dict` (raises ValueError on another checkpoint version or architecture)."""
        if state.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"checkpoint version {state.get('version')!r}, this learner reads {CHECKPOINT_VERSION}")
        if ActorSpec.from_json(state["actor_spec"]) != self.spec:
            raise ValueError(f"checkpoint actor {state['actor_spec']} differs from this learner's "
                             f"{self.spec.to_json()}")
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.obs_norm.load_state_dict(state["obs_norm"])
        self.critic_norm.load_state_dict(state["critic_norm"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        self.generator.set_state(state["generator"].cpu())
        self.updates = int(state["updates"])
        self.env_steps = int(state["env_steps"])
        self.anchor = None
        if state.get("anchor") is not None:
            self.set_anchor()
            assert self.anchor is not None
            self.anchor[0].load_state_dict(state["anchor"]["actor"])
            self.anchor[1].load_state_dict(state["anchor"]["obs_norm"])
