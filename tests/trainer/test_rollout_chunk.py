"""Rollout chunks and policy weights on the wire: built from a real VecEnv, through the codec, back into
transitions (episode ends included); a worker's actor rebuilt from published weights acts like the learner's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from ddc.schemas import codec
from ddc.schemas.spec import SchemaError
from ddc.schemas.train import PolicyWeights, RolloutChunk
from ddc.trainer.config import NetCfg, SacCfg
from ddc.trainer.rollout import ChunkBuilder, PolicyActor, weights_message
from ddc.trainer.sac import Learner
from ddc.trainer.tasks import PendulumEnv


def _chunk(steps: int = 7) -> tuple[RolloutChunk, list]:  # type: ignore[type-arg]
    env = PendulumEnv(3, task="swingup", episode_steps=3)  # episodes end inside the chunk
    obs, cobs = env.reset(5)
    builder = ChunkBuilder("w9", env.num_envs)
    builder.start(obs, cobs)
    results = []
    rng = np.random.default_rng(0)
    for _ in range(steps):
        a = rng.uniform(-2, 2, (3, 1)).astype(np.float32)
        res = env.step(a)
        builder.add(a, res)
        results.append(res)
    return builder.build(policy_version=4), results


def test_chunk_round_trips_and_rebuilds_each_transitions_next_observation() -> None:
    chunk, results = _chunk()
    back = codec.decode(codec.encode(chunk), expect=RolloutChunk)
    assert back == chunk
    back.check_consistent()
    assert back.steps == 7 and back.num_envs == 3 and back.policy_version == 4
    nxt, nxt_c = back.next_observations()
    for t, res in enumerate(results):
        np.testing.assert_array_equal(nxt[t], res.final_obs)  # the pre-reset observation where one ended
        np.testing.assert_array_equal(nxt_c[t], res.final_critic_obs)
        np.testing.assert_array_equal(back.obs[t + 1], res.obs)
    assert back.truncated.sum() == 2 * 3 and len(back.episode_return) == 6  # steps 3 and 6 end every env
    np.testing.assert_allclose(back.episode_return, [sum(r.reward[k] for r in results[:3]) for k in range(3)]
                               + [sum(r.reward[k] for r in results[3:6]) for k in range(3)], rtol=1e-5)
    assert set(back.terms) == {"upright", "velocity", "effort"}


def test_inconsistent_chunk_is_rejected_naming_the_field() -> None:
    chunk, _ = _chunk()
    bad = dataclasses.replace(chunk, final_index=chunk.final_index[:-1], final_obs=chunk.final_obs[:-1],
                              final_critic_obs=chunk.final_critic_obs[:-1], episode_return=chunk.episode_return[:-1],
                              episode_length=chunk.episode_length[:-1])
    with pytest.raises(SchemaError) as err:
        bad.check_consistent()
    assert err.value.field == "final_index"
    short = dataclasses.replace(chunk, obs=chunk.obs[:-1], critic_obs=chunk.critic_obs[:-1])
    with pytest.raises(SchemaError, match="rows"):
        short.check_consistent()


def test_published_weights_rebuild_the_learners_actor() -> None:
    learner = Learner(NetCfg(actor_width=32, critic_width=16, num_atoms=11), SacCfg(batch_size=4, buffer_size=8,
                      action_bound="2.0"), obs_dim=3, critic_dim=4, action_dim=1, seed=2)
    learner.obs_norm.update(torch.randn(100, 3) * 4 + 1)
    msg = codec.decode(codec.encode(weights_message(learner, version=3)), expect=PolicyWeights)
    actor = PolicyActor(msg, seed=0)
    assert actor.version == 3
    obs = np.random.default_rng(1).normal(size=(8, 3)).astype(np.float32)
    with torch.no_grad():
        x = (torch.from_numpy(obs) - actor.mean) / actor.std
        np.testing.assert_allclose(actor.actor.deterministic(x).numpy(), learner.act(obs, deterministic=True),
                                   atol=1e-6)
    sampled = actor.act(obs)
    assert sampled.shape == (8, 1) and np.abs(sampled).max() <= 2.0
