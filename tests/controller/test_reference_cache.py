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


def _clip(frames: int = 40) -> object:
    from ddc.motions.clip import Clip

    t = np.linspace(0.0, 1.0, frames)[:, None]
    rng = np.random.default_rng(3)
    joint_pos = Reference.hold(frames=frames).joint_pos + 0.2 * np.sin(6.0 * t + rng.uniform(0, 3, 29))
    root_quat = np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1))
    root_pos = np.tile([0.0, 0.0, 0.78], (frames, 1)) + 0.01 * t
    support = np.ones((frames, 2), dtype=np.uint8)
    support[10:30, 1] = 0
    return Clip(root_pos=root_pos, root_quat=root_quat, joint_pos=joint_pos, support=support, ss_window=(10, 30),
                meta={"clip_id": "c0", "side": "left"})


def test_the_lockstep_reference_equals_the_clips_own_without_deriving_it(monkeypatch: pytest.MonkeyPatch) -> None:
    from ddc.controller import loops
    from ddc.motions import dataset

    clip = _clip()

    class Set:
        def clip(self, clip_id: str) -> object:
            assert clip_id == "c0"
            return clip

    monkeypatch.setattr(dataset, "open_motion_set", lambda motions_dir=None: Set())
    fast = loops.tracked_reference("c0")
    assert "derived" not in vars(clip)  # the forward kinematics of every frame never ran
    own = _clip().reference()  # type: ignore[attr-defined]
    for name in ("joint_pos", "joint_vel", "root_quat", "root_pos", "support"):
        a, b = getattr(fast, name), getattr(own, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name
    assert (fast.clip_id, fast.ss_window) == (own.clip_id, own.ss_window)
    assert np.abs(fast.joint_vel).max() > 0.1  # a moving clip: the velocities are not trivially zero
    assert loops.tracked_reference("hold").clip_id == "hold"
