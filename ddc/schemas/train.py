"""Wire messages of distributed training: rollout chunks (worker -> learner) and policy weights
(learner -> workers). Arrays travel as dtype + shape + bytes through the one codec; never pickled.

A chunk covers ``T`` vector steps of a worker's ``K`` envs. Observations are sent once per step, not twice:
``obs`` / ``critic_obs`` have ``T + 1`` rows, row ``t + 1`` being what step ``t`` returned (after any
auto-reset). Where an episode ended at step ``t`` in env ``k`` (terminated or truncated), the last observation
of that episode is in ``final_obs`` / ``final_critic_obs`` at the position of ``t * K + k`` in ``final_index``;
the learner rebuilds each transition's next observation from these (`RolloutChunk.next_observations`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from ddc.schemas.spec import (
    Message,
    SchemaError,
    array_map_spec,
    array_spec,
    int_spec,
    register_message,
    str_spec,
)

__all__ = ["PolicyWeights", "RolloutChunk"]


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class RolloutChunk(Message):
    """``T`` vector steps of ``K`` envs from one rollout worker, acted by policy ``policy_version``."""

    NAME: ClassVar[str] = "ddc.RolloutChunk"
    VERSION: ClassVar[int] = 1

    worker: str = field(metadata=str_spec())
    """Id of the worker that collected it (its key chunk in ``ddc/train/rollout/<worker>``)."""
    seq: int = field(metadata=int_spec("<i8", lo=0))
    """Chunk number within this worker's life (gaps: chunks lost)."""
    policy_version: int = field(metadata=int_spec("<i8", lo=0))
    """Version of the published weights that acted (`PolicyWeights.version`)."""
    obs: NDArray[np.float32] = field(metadata=array_spec("<f4", ("T1", "K", "O"), finite=True))
    """Actor observations, ``T + 1`` rows: before step 0, then after each step."""
    critic_obs: NDArray[np.float32] = field(metadata=array_spec("<f4", ("T1", "K", "C"), finite=True))
    """Critic (privileged) observations, likewise."""
    action: NDArray[np.float32] = field(metadata=array_spec("<f4", ("T", "K", "A"), finite=True))
    """Actions applied, in the env's units."""
    reward: NDArray[np.float32] = field(metadata=array_spec("<f4", ("T", "K"), finite=True))
    """Weighted total reward per step."""
    terms: dict[str, NDArray[np.float32]] = field(metadata=array_map_spec(dtype="<f4", finite=True))
    """Per-term weighted rewards ``(T, K)`` (``StepResult.terms``), for logging."""
    terminated: NDArray[np.bool_] = field(metadata=array_spec("|b1", ("T", "K")))
    """The episode ended with no future value (no bootstrap)."""
    truncated: NDArray[np.bool_] = field(metadata=array_spec("|b1", ("T", "K")))
    """The episode was cut by a time limit (bootstrapped)."""
    final_index: NDArray[np.int32] = field(metadata=array_spec("<i4", ("D",)))
    """Flat indices ``t * K + k`` of the steps that ended an episode, ascending."""
    final_obs: NDArray[np.float32] = field(metadata=array_spec("<f4", ("D", "O"), finite=True))
    """Last actor observation of each ended episode (before the auto-reset)."""
    final_critic_obs: NDArray[np.float32] = field(metadata=array_spec("<f4", ("D", "C"), finite=True))
    """Likewise for the critic."""
    episode_return: NDArray[np.float32] = field(metadata=array_spec("<f4", ("D",), finite=True))
    """Undiscounted return of each ended episode."""
    episode_length: NDArray[np.int32] = field(metadata=array_spec("<i4", ("D",)))
    """Length (steps) of each ended episode."""

    def check_consistent(self) -> None:
        """Cross-field rules the field specs cannot state (``T + 1`` observation rows, ``final_index`` = the
        ended steps, term shapes); the learner calls it on receipt. Raises `SchemaError` naming the field.

        Kept out of construction so every field-valid chunk still round-trips through the codec's sweeps.
        """
        t, k = self.reward.shape
        if self.obs.shape[0] != t + 1 or self.critic_obs.shape[0] != t + 1:
            raise SchemaError(f"RolloutChunk.obs: {self.obs.shape[0]} rows for {t} steps, expected {t + 1}",
                              field="obs")
        done = (self.terminated | self.truncated).reshape(-1)
        want = np.flatnonzero(done).astype(np.int32)
        if self.final_index.shape != want.shape or not np.array_equal(self.final_index, want):
            raise SchemaError("RolloutChunk.final_index: not the ended steps of terminated | truncated",
                              field="final_index")
        for name, arr in self.terms.items():
            if arr.shape != (t, k):
                raise SchemaError(f"RolloutChunk.terms[{name!r}]: shape {arr.shape}, expected {(t, k)}",
                                  field="terms")

    @property
    def steps(self) -> int:
        """``T``, vector steps in the chunk."""
        return int(self.reward.shape[0])

    @property
    def num_envs(self) -> int:
        """``K``, envs of the worker."""
        return int(self.reward.shape[1])

    def next_observations(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Each transition's next (actor, critic) observation ``(T, K, ·)``: the episode's final observation
        where it ended, else the next row."""
        t, k = self.reward.shape
        nxt = self.obs[1:].reshape(t * k, -1).copy()
        nxt_c = self.critic_obs[1:].reshape(t * k, -1).copy()
        nxt[self.final_index] = self.final_obs
        nxt_c[self.final_index] = self.final_critic_obs
        return nxt.reshape(t, k, -1), nxt_c.reshape(t, k, -1)


@register_message
@dataclass(frozen=True, kw_only=True, eq=False)
class PolicyWeights(Message):
    """The learner's actor (with its observation normalizer and action bound), for rollout workers."""

    NAME: ClassVar[str] = "ddc.PolicyWeights"
    VERSION: ClassVar[int] = 1

    version: int = field(metadata=int_spec("<i8", lo=0))
    """Publication number (0 = the initial actor); chunks carry it back as their ``policy_version``."""
    update: int = field(metadata=int_spec("<i8", lo=0))
    """Gradient updates done when these weights were taken."""
    layout: str = field(metadata=str_spec())
    """JSON of the actor's architecture (``ddc.trainer.nets.ActorSpec``), to rebuild it."""
    weights: dict[str, NDArray[np.float32]] = field(metadata=array_map_spec(dtype="<f4", finite=True))
    """Named float32 tensors: the actor's parameters, ``obs_mean`` / ``obs_std`` and ``action_bound``."""
