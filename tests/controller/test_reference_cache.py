"""Per-clip work is done once per clip, whatever the number of envs: the balance controller's reference
tables (no LRU thrash when K envs exceed its cache) and the lockstep loop's resolved references."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from ddc.controller import balance
from ddc.controller.balance import BalanceController
from ddc.controller.config import ControlCfg
from ddc.controller.loops import LockstepLoop, make_core
from ddc.motions.reference import Reference


def bent(i: int, frames: int = 8) -> Reference:
    ref = Reference.hold(frames=frames)
    jp = ref.joint_pos.copy()
    jp[:, 3] += 0.01 * i
    return Reference(joint_pos=jp, joint_vel=ref.joint_vel, root_quat=ref.root_quat, root_pos=ref.root_pos,
                     support=ref.support, clip_id=f"bent{i}")


def test_tables_of_live_references_are_never_recomputed(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []
    real = balance.reference_table

    def counting(reference: Reference, **kw: object) -> balance.ReferenceTable:
        calls.append(reference.clip_id)
        return real(reference, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(balance, "reference_table", counting)
    ctl = BalanceController(table_cache=4)
    refs = [bent(i) for i in range(10)]  # more envs' clips than the cache size
    for _ in range(3):  # three ticks, the envs in turn (the order an LRU of 4 would thrash on)
        tables = [ctl.table(r) for r in refs]
    assert sorted(calls) == sorted(r.clip_id for r in refs)  # each once
    np.testing.assert_array_equal(tables[3].com_in_sole, real(refs[3]).com_in_sole)
    del refs, tables
    gc.collect()
    ctl.table(bent(99))
    assert len(ctl._tables) <= 4 + 1  # the tables of references gone are dropped


def test_the_lockstep_loop_resolves_each_clip_once() -> None:
    resolved: list[str] = []

    def resolve(clip: str) -> Reference:
        resolved.append(clip)
        return bent(int(clip[1:]))

    loop = LockstepLoop(lambda k: make_core(ControlCfg(mode="lockstep", policy="hold"), k), resolve)
    a, b = loop.reference("c1"), loop.reference("c1")
    assert a is b and resolved == ["c1"]
    loop.reference("c2")
    assert resolved == ["c1", "c2"]
