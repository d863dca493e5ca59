"""`LocalPair`: the scorer's trial runner driving the sim and controller cores in process — a trial does not
depend on the batch it shares, and a reused pair plays a new round exactly like a fresh one."""

from __future__ import annotations

import numpy as np

from ddc.robot import plant
from ddc.schemas.messages import NV, Episode, SimTruthBatch
from ddc.scorer.runner import LocalPair

TICKS = 25


def episodes(k: int, tag: str) -> list[Episode]:
    out = []
    for env in range(k):
        q = plant.stand_qpos()
        q[0] = 0.3 * env
        q[7 + 3] += 0.2 * (env + 1)  # each env starts with a different left knee: the robots move
        out.append(Episode(episode_id=f"{tag}{env}", clip_id="hold", seed=0, support_side="left", start_frame=0,
                           init_qpos=q, init_qvel=np.zeros(NV), env=env))
    return out


def play(pair: LocalPair, eps: list[Episode]) -> list[SimTruthBatch]:
    got: list[SimTruthBatch] = []
    pair.play(eps, got.append, lambda: len(got) >= TICKS)
    return got


def test_env_0_plays_the_same_in_a_batch_of_one_or_three() -> None:
    one = play(LocalPair("playback", "clean", 1), episodes(1, "a"))
    three = play(LocalPair("playback", "clean", 3), episodes(3, "a"))
    assert len(one) == len(three) == TICKS
    for a, b in zip(one, three):
        np.testing.assert_array_equal(a.qpos[0], b.qpos[0])
        assert a.episode_id[0] == b.episode_id[0] == "a0" and int(a.tick[0]) == int(b.tick[0])
    assert not np.allclose(one[0].qpos[0], one[-1].qpos[0])  # it moved: the comparison means something
    assert [int(t.tick[0]) for t in one] == list(range(TICKS))


def test_a_reused_pair_plays_a_new_round_like_a_fresh_one() -> None:
    pair = LocalPair("playback", "clean", 2)
    play(pair, episodes(2, "first"))
    again = play(pair, episodes(2, "second"))
    fresh = play(LocalPair("playback", "clean", 2), episodes(2, "second"))
    for a, b in zip(again, fresh):
        np.testing.assert_array_equal(a.qpos, b.qpos)
        assert a.episode_id == b.episode_id
