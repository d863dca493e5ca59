"""FastSAC's networks: observation normalizer, tanh-squashed Gaussian actor, distributional critic.

Both MLPs are tapered (``w, w/2, w/4``), each hidden linear layer followed by layer norm (optional) and
SiLU. The actor's mean action ``b * tanh(mean)`` is what deploys (`ddc.deploy.export`); the critic maps
(privileged observation, squashed action in [-1, 1]) to logits over the value atoms.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn


class Normalizer(nn.Module):
    """Running mean / variance of observations (Chan's parallel update), applied as ``(x - mean) / std``.

    Statistics are float64 buffers (so they checkpoint with the module); ``update`` takes a batch.
    """

    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor

    def __init__(self, dim: int, eps: float = 1e-4) -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self._cache: tuple[torch.Tensor, torch.Tensor] | None = None

    @torch.no_grad()
    def reset(self) -> None:
        """Forget every batch: the identity transform again (mean 0, variance 1, count 0)."""
        self.mean.zero_()
        self.var.fill_(1.0)
        self.count.zero_()
        self._cache = None

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold a batch ``(N, dim)`` into the statistics."""
        x = x.reshape(-1, self.mean.shape[0]).to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        b_mean = x.mean(0)
        b_var = x.var(0, unbiased=False)
        total = self.count + n
        delta = b_mean - self.mean
        self.mean.add_(delta * n / total)
        m2 = self.var * self.count + b_var * n + delta.square() * self.count * n / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)
        self._cache = None

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        self._cache = None
        super()._load_from_state_dict(*args, **kwargs)

    def _stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        cache = self._cache
        if cache is None or cache[0].device != self.mean.device:
            cache = (self.mean.to(torch.float32), torch.sqrt(self.var + self.eps).to(torch.float32))
            self._cache = cache
        return cache

    def std(self) -> torch.Tensor:
        """Per-dimension standard deviation used for normalization (float32)."""
        return self._stats()[1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self._stats()
        return (x - mean) / std


def _mlp(in_dim: int, width: int, layer_norm: bool) -> tuple[nn.Sequential, int]:
    layers: list[nn.Module] = []
    dim = in_dim
    for w in (width, width // 2, width // 4):
        layers.append(nn.Linear(dim, w))
        if layer_norm:
            layers.append(nn.LayerNorm(w))
        layers.append(nn.SiLU())
        dim = w
    return nn.Sequential(*layers), dim


@dataclass(frozen=True)
class ActorSpec:
    """What it takes to rebuild an actor (travels with published weights and checkpoints)."""

    obs_dim: int
    action_dim: int
    width: int
    layer_norm: bool
    log_std_min: float
    log_std_max: float

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> ActorSpec:
        return cls(**json.loads(text))


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy on normalized observations; actions ``b * tanh(u)``.

    ``bound`` (``b``, per action dimension, env units) is a buffer so that it exports and checkpoints with
    the weights; log-probabilities are those of the squashed action ``tanh(u)`` in [-1, 1].
    """

    bound: torch.Tensor

    def __init__(self, spec: ActorSpec, bound: torch.Tensor) -> None:
        super().__init__()
        self.spec = spec
        self.trunk, last = _mlp(spec.obs_dim, spec.width, spec.layer_norm)
        self.mean = nn.Linear(last, spec.action_dim)
        self.log_std = nn.Linear(last, spec.action_dim)
        self.register_buffer("bound", bound.to(torch.float32).reshape(spec.action_dim).clone())

    def forward(self, obs_n: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, log_std) of the pre-squash Gaussian for normalized observations."""
        h = self.trunk(obs_n)
        lo, hi = self.spec.log_std_min, self.spec.log_std_max
        log_std = lo + 0.5 * (hi - lo) * (torch.tanh(self.log_std(h)) + 1.0)
        return self.mean(h), log_std

    def sample(
        self, obs_n: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterized squashed sample ``y = tanh(u)`` in [-1, 1] and its log-probability ``(B,)``."""
        mean, log_std = self(obs_n)
        return self.sample_from(mean, log_std, generator)

    def sample_from(
        self, mean: torch.Tensor, log_std: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """`sample` from this actor's pre-squash Gaussian ``(mean, log_std)`` already computed."""
        std = log_std.exp()
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        u = mean + std * noise
        y = torch.tanh(u)
        # log N(u) - sum log(1 - tanh(u)^2), the latter in the stable form 2 (log 2 - u - softplus(-2u))
        log_prob = (-0.5 * noise.square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_prob = log_prob - (2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))).sum(-1)
        return y, log_prob

    def deterministic(self, obs_n: torch.Tensor) -> torch.Tensor:
        """The deployed action in env units: ``b * tanh(mean)``."""
        mean, _ = self(obs_n)
        return self.bound * torch.tanh(mean)


class Critic(nn.Module):
    """One distributional Q-network: (normalized critic obs, squashed action) -> logits over the atoms."""

    def __init__(self, critic_dim: int, action_dim: int, width: int, num_atoms: int, layer_norm: bool) -> None:
        super().__init__()
        self.trunk, last = _mlp(critic_dim + action_dim, width, layer_norm)
        self.head = nn.Linear(last, num_atoms)

    def forward(self, cobs_n: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(torch.cat([cobs_n, action], dim=-1)))


class TwinCritic(nn.Module):
    """The two Q-networks of clipped double Q-learning."""

    def __init__(self, critic_dim: int, action_dim: int, width: int, num_atoms: int, layer_norm: bool) -> None:
        super().__init__()
        self.q1 = Critic(critic_dim, action_dim, width, num_atoms, layer_norm)
        self.q2 = Critic(critic_dim, action_dim, width, num_atoms, layer_norm)

    def forward(self, cobs_n: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.q1(cobs_n, action), self.q2(cobs_n, action)


def project_distribution(
    probs: torch.Tensor, atoms: torch.Tensor, shift: torch.Tensor, discount: torch.Tensor
) -> torch.Tensor:
    """C51 projection of the distribution of ``shift + discount * Z`` back onto the atom support.

    Args:
        probs: ``(B, N)`` probabilities of ``Z`` on ``atoms``.
        atoms: ``(N,)`` evenly spaced support ``v_min .. v_max``.
        shift: ``(B,)`` or ``(B, N)`` added to every atom (reward, minus the entropy term).
        discount: ``(B,)`` gamma times the bootstrap mask (0 where the episode terminated).

    Returns:
        ``(B, N)`` probabilities on ``atoms`` (each row sums to 1; mass beyond the support lands on its ends).
    """
    n = atoms.shape[0]
    v_min, v_max = atoms[0], atoms[-1]
    delta = (v_max - v_min) / (n - 1)
    if shift.dim() == 1:
        shift = shift[:, None]
    tz = (shift + discount[:, None] * atoms[None, :]).clamp(v_min, v_max)
    b = ((tz - v_min) / delta).clamp(0, n - 1)
    lower = b.floor().long()
    upper = b.ceil().long()
    # where b is integral, lower == upper: give the whole mass to that atom
    w_upper = b - lower.to(b.dtype)
    w_lower = 1.0 - w_upper
    out = torch.zeros_like(probs)
    out.scatter_add_(1, lower, probs * w_lower)
    out.scatter_add_(1, upper, probs * w_upper)
    return out
