"""The lockstep protocol's two state machines, on their own (no Zenoh, no physics)."""

from __future__ import annotations

import numpy as np
import pytest

from ddc.runtime.lockstep import ControlSync, SimSync, Verdict
from ddc.schemas.build import lockstep_stamp


def reserve(pairs: list[tuple[int, int]]) -> np.ndarray:
    return np.stack([lockstep_stamp(t, e) for t, e in pairs])


# -- sim side ---------------------------------------------------------------------------------------

def test_k1_each_episode_publishes_and_commands_must_echo_the_current_stamp() -> None:
    s = SimSync(1)
    assert s.on_episode(0)  # the only env: publish at once
    assert s.epochs == [1] and s.ticks == [0]
    assert s.judge(reserve([(0, 1)])) is Verdict.APPLY
    s.advance()
    assert s.judge(reserve([(0, 1)])) is Verdict.STALE  # the answer to the previous state
    assert s.judge(reserve([(1, 0)])) is Verdict.STALE  # right tick, older epoch
    assert s.judge(reserve([(1, 1)])) is Verdict.APPLY
    assert [list(w[:2]) for w in s.stamps()] == [[1, 1]]


def test_resets_are_batch_synchronous_for_k_envs() -> None:
    s = SimSync(3)
    assert not s.on_episode(2)
    assert not s.on_episode(0)
    assert s.epochs == [1, 0, 1]
    assert s.on_episode(1)  # the last env got its episode: the K first states go out
    assert s.epochs == [1, 1, 1] and s.ticks == [0, 0, 0]
    assert not s.on_episode(1)  # the next round starts from scratch


def test_reset_mid_batch_supersedes_the_commands_in_flight() -> None:
    s = SimSync(2)
    s.on_episode(0)
    s.on_episode(1)
    for _ in range(5):
        s.advance()
    in_flight = reserve([(5, 1), (5, 1)])  # computed from the states of tick 5
    assert s.judge(in_flight) is Verdict.APPLY
    # a new round of episodes arrives before that answer: env 1 first (not yet complete) ...
    assert not s.on_episode(1)
    assert s.judge(in_flight) is Verdict.STALE  # env 1's stamp is of its old epoch
    assert s.on_episode(0)
    assert s.judge(in_flight) is Verdict.STALE
    assert s.judge(reserve([(0, 2), (0, 2)])) is Verdict.APPLY


def test_operator_reset_is_a_new_epoch_for_every_env_and_clears_a_half_done_round() -> None:
    s = SimSync(2)
    assert not s.on_episode(0)  # half a round
    s.advance()
    s.on_reset_all()
    assert s.epochs == [2, 1] and s.ticks == [0, 0]
    assert not s.on_episode(1)  # the half round was cleared: env 1 alone does not complete one


def test_wrong_batch_size_and_bad_env() -> None:
    s = SimSync(2)
    assert s.judge(reserve([(0, 0)])) is Verdict.BATCH_SIZE
    assert s.judge(reserve([(0, 0)] * 3)) is Verdict.BATCH_SIZE
    assert s.judge(reserve([(0, 0)] * 2)) is Verdict.APPLY
    with pytest.raises(ValueError, match="env 2"):
        s.on_episode(2)
    with pytest.raises(ValueError, match="at least one"):
        SimSync(0)


def test_stamps_wrap_like_the_32_bit_reserve_words() -> None:
    s = SimSync(1)
    s.ticks[0] = 2**32 + 3
    assert s.judge(reserve([(3, 0)])) is Verdict.APPLY


# -- controller side --------------------------------------------------------------------------------

def test_a_state_of_a_newer_epoch_waits_for_its_episode() -> None:
    c: ControlSync[str, str] = ControlSync()
    assert c.ready([0, 0])  # the boot states of a fresh worker: epoch 0 needs no episode
    assert not c.ready([1, 0])
    assert not c.offer("batch-a", [1, 0])
    assert c.release() is None
    c.on_episode(0, "ep0")
    assert c.release() == "batch-a" and c.waiting is None
    assert c.take([1, 0]) == [(0, "ep0")]
    assert c.take([1, 0]) == []  # applied once only


def test_an_episode_is_never_applied_to_a_state_of_the_episode_before_it() -> None:
    c: ControlSync[str, str] = ControlSync()
    c.on_episode(0, "first")
    assert c.take([1]) == [(0, "first")]
    c.on_episode(0, "second")  # arrives while states of epoch 1 are still coming
    assert c.ready([1])
    assert c.take([1]) == []  # a state of "first"'s epoch: "second" waits
    assert c.take([2]) == [(0, "second")]


def test_superseded_episodes_of_the_same_env() -> None:
    c: ControlSync[str, str] = ControlSync()
    c.on_episode(0, "a")  # epoch 1
    c.on_episode(0, "b")  # epoch 2: the worker reset the env twice before the controller answered
    assert c.ready([2])
    assert c.take([2]) == [(0, "b")]  # a was superseded: never started
    assert c.take([1]) == []  # and is gone


def test_k_envs_start_only_their_own_episodes() -> None:
    c: ControlSync[str, str] = ControlSync()
    for env in range(3):
        c.on_episode(env, f"ep{env}")
    assert c.take([1, 1]) == [(0, "ep0"), (1, "ep1")]  # env 2 is not in a 2-env batch
    assert c.take([1, 1, 1]) == [(2, "ep2")]


def test_operator_reset_announces_an_epoch_without_an_episode() -> None:
    c: ControlSync[str, str] = ControlSync()
    assert not c.ready([1, 1])
    c.on_reset_all(2)
    assert c.ready([1, 1]) and c.take([1, 1]) == []


def test_a_newer_held_batch_replaces_the_older() -> None:
    c: ControlSync[str, str] = ControlSync()
    assert not c.offer("old", [1])
    assert not c.offer("new", [1])
    c.on_episode(0, "ep")
    assert c.release() == "new" and c.release() is None


def test_a_batch_that_can_be_answered_supersedes_a_held_one() -> None:
    c: ControlSync[str, str] = ControlSync()
    assert not c.offer("held", [1])
    assert c.offer("boot", [0])  # answerable now: the held one is dropped
    c.on_episode(0, "ep")
    assert c.release() is None
