"""The lockstep protocol as two small, pure state machines — one per side, no Zenoh, no physics.

A lockstep sim worker runs K envs; each env's `LowState` carries a stamp in its reserve words (control
tick, episode epoch: `schemas.build.lockstep_stamp`) and the controller echoes the stamp in its
`LowCmd`. The rules, which make every trajectory depend only on the commands, never on message timing:

- **Epochs.** Each reset of an env (an `Episode` for it, or an operator ``reset`` of all envs) starts a
  new epoch of that env and sets its tick to 0.
- **Batch-synchronous resets** (sim side, `SimSync`): after an `Episode` the worker publishes the next
  states only once *every* env has received its new episode, so the controller never answers a batch in
  which some env is still in its old episode. An operator ``reset`` resets every env at once.
- **Stale commands** (sim side): a `LowCmdBatch` advances the K envs only if its size is K and every
  env's stamp equals that env's current (tick, epoch); anything else was computed from a superseded state
  (or for another worker) and is dropped and counted.
- **Episodes before states** (controller side, `ControlSync`): a state batch whose epoch for some env is
  newer than the episodes the controller has seen for it waits until that episode arrives; an episode is
  applied with the first state of its epoch and never to a state of the episode before it; of several
  episodes for the same epoch the newest wins, and older queued ones are superseded.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np
import numpy.typing as npt

from ddc.schemas.build import LOCKSTEP_EPOCH_WORD, LOCKSTEP_TICK_WORD, lockstep_stamp

__all__ = ["ControlSync", "SimSync", "Verdict"]

T = TypeVar("T")
E = TypeVar("E")
Epochs = Sequence[int] | npt.NDArray[np.uint32]
"""Per env: the epoch a state batch is stamped with (its reserve words' epoch column)."""


class Verdict(enum.Enum):
    """What the sim side does with a command batch."""

    APPLY = "apply"
    """Every stamp matches: advance the K envs one control tick."""
    BATCH_SIZE = "batch_size"
    """The batch is for another number of envs: dropped."""
    STALE = "stale"
    """Some env's stamp is not its current (tick, epoch): computed from a superseded state, dropped."""


@dataclass
class SimSync:
    """The sim worker's side of the protocol for K envs: epochs, ticks, batch-synchronous resets."""

    num_envs: int
    epochs: list[int] = field(init=False)
    """Per env: resets so far (the epoch its states are stamped with)."""
    ticks: list[int] = field(init=False)
    """Per env: control ticks since its last reset."""
    _pending: set[int] = field(init=False, default_factory=set)

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise ValueError(f"SimSync needs at least one env, got {self.num_envs}")
        self.epochs = [0] * self.num_envs
        self.ticks = [0] * self.num_envs

    def on_episode(self, env: int) -> bool:
        """Env ``env`` was reset to a new episode. True when every env has its new episode since the last
        publication: the K first states may go out now."""
        if not 0 <= env < self.num_envs:
            raise ValueError(f"episode for env {env}, but this batch has {self.num_envs} envs")
        self.epochs[env] += 1
        self.ticks[env] = 0
        self._pending.add(env)
        if len(self._pending) == self.num_envs:
            self._pending.clear()
            return True
        return False

    def on_reset_all(self) -> None:
        """Every env was reset at once (operator ``reset``): a new epoch for all; publish at once."""
        for i in range(self.num_envs):
            self.epochs[i] += 1
            self.ticks[i] = 0
        self._pending.clear()

    def judge(self, reserve: npt.NDArray[np.uint32]) -> Verdict:
        """The verdict on a command batch with reserve words ``reserve`` (K, 4)."""
        reserve = np.asarray(reserve)
        if reserve.ndim != 2 or reserve.shape[0] != self.num_envs:
            return Verdict.BATCH_SIZE
        ticks = reserve[:, LOCKSTEP_TICK_WORD]
        epochs = reserve[:, LOCKSTEP_EPOCH_WORD]
        for t, ep, cur_t, cur_ep in zip(ticks, epochs, self.ticks, self.epochs):
            if int(t) != cur_t & 0xFFFFFFFF or int(ep) != cur_ep & 0xFFFFFFFF:
                return Verdict.STALE
        return Verdict.APPLY

    def advance(self) -> None:
        """The K envs advanced one control tick."""
        for i in range(self.num_envs):
            self.ticks[i] += 1

    def stamps(self) -> list[npt.NDArray[np.uint32]]:
        """The reserve words of the K current states."""
        return [lockstep_stamp(t, e) for t, e in zip(self.ticks, self.epochs)]


@dataclass
class ControlSync(Generic[T, E]):
    """The controller's side: which episode each env's state belongs to.

    ``T`` is whatever the caller holds while a state batch waits (e.g. the `LowStateBatch`), ``E`` the
    episode (e.g. `schemas.messages.Episode`); the machine never looks inside either.
    """

    seen: dict[int, int] = field(default_factory=dict)
    """Per env: epochs announced so far (episodes received plus operator resets)."""
    _queued: dict[int, list[tuple[int, E]]] = field(default_factory=dict)
    waiting: T | None = None
    """A state batch held until the episode it depends on arrives (at most one: a newer batch replaces it)."""
    waiting_epochs: tuple[int, ...] = ()

    def on_episode(self, env: int, episode: E) -> None:
        """An episode for ``env``: it starts the env's next epoch."""
        self.seen[env] = self.seen.get(env, 0) + 1
        self._queued.setdefault(env, []).append((self.seen[env], episode))

    def on_reset_all(self, num_envs: int) -> None:
        """The worker reset every env (operator ``reset``): a new epoch each, with no new episode."""
        for i in range(num_envs):
            self.seen[i] = self.seen.get(i, 0) + 1

    def ready(self, epochs: Epochs) -> bool:
        """Whether a state batch stamped with ``epochs`` may be answered (its episodes have all arrived)."""
        return all(int(e) <= self.seen.get(i, 0) for i, e in enumerate(epochs))

    def take(self, epochs: Epochs) -> list[tuple[int, E]]:
        """The (env, episode) pairs to start with a batch stamped ``epochs`` (call once `ready`): per env the
        newest episode of exactly that epoch; queued episodes of that epoch or older are done with."""
        due: list[tuple[int, E]] = []
        k = len(epochs)
        for env, queued in self._queued.items():
            if env >= k:
                continue
            state_epoch = int(epochs[env])
            now = [ep for epoch, ep in queued if epoch == state_epoch]
            if now:
                due.append((env, now[-1]))
            queued[:] = [(epoch, ep) for epoch, ep in queued if epoch > state_epoch]
        return due

    def offer(self, item: T, epochs: Epochs) -> bool:
        """A new state batch stamped ``epochs``: True if it may be answered now (a held older batch is
        then superseded); otherwise it is held, replacing an older held one, until an episode releases it."""
        if self.ready(epochs):
            self.waiting, self.waiting_epochs = None, ()
            return True
        self.waiting = item
        self.waiting_epochs = tuple(int(e) for e in epochs)
        return False

    def release(self) -> T | None:
        """The held batch if it is ready now (it is then no longer held), else None."""
        if self.waiting is None or not self.ready(self.waiting_epochs):
            return None
        item, self.waiting, self.waiting_epochs = self.waiting, None, ()
        return item
