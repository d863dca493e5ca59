"""The contract between a batched training environment and the learner (rsl_rl's VecEnv, in numpy).

The learner (`ddc.trainer.sac`), the rollout workers and the tests' small known-solution tasks all talk
to an environment only through this protocol, so the G1 environment (`ddc.trainer.env`) and a pendulum
are interchangeable behind it.

Conventions:

- ``K = num_envs`` envs step together; every array's first axis is the env.
- Observations are float32: the actor sees ``obs`` (``obs_dim``), the critic ``critic_obs``
  (``critic_dim``, privileged; may equal ``obs`` for a simple task).
- Actions are float32 ``(K, action_dim)`` in the environment's own units (for the G1: the controller's
  ``a``, with ``q* = default + ACTION_SCALE · a``). Squashing/bounds are the learner's business.
- Auto-reset: an env whose episode ended (terminated or truncated) is reset inside `step`; the returned
  ``obs`` / ``critic_obs`` are then the first observation of its new episode, and ``final_obs`` /
  ``final_critic_obs`` hold the last observation of the episode that ended (what a truncated episode
  bootstraps from). For envs that did not end, ``final_*`` equal ``obs`` / ``critic_obs``.
- ``terminated``: the episode ended in a state with no future (fall, tracking blow-up): no bootstrap.
  ``truncated``: time limit or end of the reference: bootstrap from ``final_critic_obs``.
- ``reward`` is the weighted sum of ``terms`` (each already multiplied by its weight), per env.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]
B = npt.NDArray[np.bool_]


@dataclass
class StepResult:
    """What one `VecEnv.step` returns for the K envs."""

    obs: F32
    """(K, obs_dim) actor observation after the step (after auto-reset where an episode ended)."""
    critic_obs: F32
    """(K, critic_dim) privileged critic observation, likewise."""
    reward: F32
    """(K,) weighted total reward of the step."""
    terminated: B
    """(K,) the episode ended with no future value (no bootstrap)."""
    truncated: B
    """(K,) the episode was cut by a time limit (bootstrap from ``final_critic_obs``)."""
    final_obs: F32
    """(K, obs_dim) the observation the step reached, before any auto-reset."""
    final_critic_obs: F32
    """(K, critic_dim) likewise for the critic."""
    terms: dict[str, F32] = field(default_factory=dict)
    """Per-term weighted rewards (K,), for logging; they sum to ``reward``."""
    info: dict[str, npt.NDArray[np.float64]] = field(default_factory=dict)
    """Per-env extras, e.g. ``episode_return`` / ``episode_length`` (valid where an episode ended)."""


class VecEnv(Protocol):
    """K environments stepped together."""

    num_envs: int
    obs_dim: int
    critic_dim: int
    action_dim: int

    def reset(self, seed: int) -> tuple[F32, F32]:
        """Seed the envs' random streams and start every env's episode: (obs, critic_obs)."""
        ...

    def step(self, actions: F32) -> StepResult:
        """Apply (K, action_dim) actions for one control step."""
        ...

    def close(self) -> None:
        """Release what the envs hold (threads, MuJoCo data)."""
        ...
