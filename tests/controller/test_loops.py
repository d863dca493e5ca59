"""The controller's loop cores on their own (no Zenoh): `LockstepLoop` against the sim core `SimBatch`
in this process, and `RealtimeLoop` on a clock the test drives."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ddc.controller.config import ControlCfg
from ddc.controller.loops import LockstepLoop, RealtimeLoop, make_core
from ddc.controller.safety import Mode, SafetyCfg
from ddc.motions.reference import Reference
from ddc.robot import g1, plant
from ddc.runtime.lockstep import Verdict
from ddc.schemas.messages import NV, Episode, Operator
from ddc.sim_worker.batch import SimBatch
from ddc.sim_worker.env import SimEnv


def bend(frames: int = 30) -> Reference:
    """A hold reference whose left knee bends over the clip (so playback moves the robot)."""
    ref = Reference.hold(frames=frames)
    jp = ref.joint_pos.copy()
    jp[:, 3] += np.linspace(0.0, 0.5, frames)
    return Reference(joint_pos=jp, joint_vel=ref.joint_vel, root_quat=ref.root_quat, root_pos=ref.root_pos,
                     support=ref.support, clip_id="bend")


REFS = {"bend": bend(), "short": bend(12), "hold": Reference.hold()}


def loop(policy: str = "playback") -> LockstepLoop:
    cfg = ControlCfg(mode="lockstep", policy=policy)
    return LockstepLoop(lambda k: make_core(cfg, k), REFS.__getitem__)


def episode(env: int, clip: str = "bend", x: float = 0.0, name: str = "") -> Episode:
    qpos = plant.stand_qpos()
    qpos[0] = x
    return Episode(episode_id=name or f"{clip}@{env}", clip_id=clip, seed=0, support_side="left", start_frame=0,
                   init_qpos=qpos, init_qvel=np.zeros(NV), env=env)


def play(sims: SimBatch, ctl: LockstepLoop, ticks: int, *, episodes_first: bool = True,
         eps: list[Episode] | None = None) -> list[np.ndarray]:
    """Start an episode in each env and step the pair ``ticks`` times; each env's qpos after every tick."""
    eps = eps or [episode(i, x=0.2 * i) for i in range(sims.num_envs)]
    for ep in eps:
        sims.reset(ep.env, ep.init_qpos, ep.init_qvel, episode_id=ep.episode_id)
    if episodes_first:
        for ep in eps:
            assert ctl.on_episode(ep) is None
        answer = ctl.on_states(sims.lowstate())
    else:  # the states overtake the episodes: the batch waits, the last episode releases it
        assert ctl.on_states(sims.lowstate()) is None
        answer = None
        for ep in eps:
            answer = ctl.on_episode(ep) or answer
    out = []
    for _ in range(ticks):
        assert answer is not None and answer.cmds is not None
        assert sims.step(answer.cmds) is Verdict.APPLY
        out.append(np.stack([e.data.qpos.copy() for e in sims.envs]))
        answer = ctl.on_states(sims.lowstate())
    return out


def test_k1_and_k3_give_env_0_the_same_trajectory() -> None:
    one = play(SimBatch(num_envs=1), loop(), 12)
    three = play(SimBatch(num_envs=3), loop(), 12)
    for a, b in zip(one, three):
        np.testing.assert_array_equal(a[0], b[0])
    assert three[-1][0, 7 + 3] - three[0][0, 7 + 3] > 0.01  # the left knee follows the bend


def test_the_order_of_episodes_and_states_does_not_matter() -> None:
    first = play(SimBatch(num_envs=2), loop(), 8, episodes_first=True)
    later = play(SimBatch(num_envs=2), loop(), 8, episodes_first=False)
    for a, b in zip(first, later):
        np.testing.assert_array_equal(a, b)


def test_commands_echo_the_stamps_and_time_is_simulated() -> None:
    sims, ctl = SimBatch(num_envs=2), loop()
    play(sims, ctl, 3)
    answer = ctl.on_states(sims.lowstate())
    assert answer is not None and answer.cmds is not None
    assert list(answer.cmds.reserve[:, 0]) == [3, 3] and list(answer.cmds.reserve[:, 1]) == [1, 1]
    assert answer.now == pytest.approx(4 * g1.CONTROL_PERIOD)
    assert ctl.core is not None and ctl.core.modes() == ["policy", "policy"]


def test_a_second_round_of_episodes_starts_every_env_afresh() -> None:
    sims, ctl = SimBatch(num_envs=2), loop()
    play(sims, ctl, 5)
    again = play(sims, ctl, 5, eps=[episode(i, x=0.2 * i, name=f"again{i}") for i in range(2)])
    fresh = play(SimBatch(num_envs=2), loop(), 5)
    for a, b in zip(again, fresh):
        np.testing.assert_array_equal(a, b)  # nothing of the first episode leaks into the second
    assert ctl.core is not None and [s.episode_id for s in ctl.core.slots] == ["again0", "again1"]


def test_a_stale_answer_after_a_reset_is_refused_by_the_sim() -> None:
    sims, ctl = SimBatch(num_envs=1), loop()
    play(sims, ctl, 2)
    answer = ctl.on_states(sims.lowstate())
    sims.reset(0, plant.stand_qpos())  # the scorer started a new episode before that answer arrived
    assert answer is not None and answer.cmds is not None
    assert sims.step(answer.cmds) is Verdict.STALE


def free_run(sims: SimBatch, ctl: LockstepLoop, eps: list[Episode], limit: int = 200) -> int:
    """The two nodes' message loop without Zenoh: episodes in, then states and commands ping-pong for as
    long as each side answers (at most ``limit`` exchanges); the number of exchanges."""
    due = False
    answer = None
    for ep in eps:
        due = sims.reset(ep.env, ep.init_qpos, ep.init_qvel, episode_id=ep.episode_id) or due
        answer = ctl.on_episode(ep) or answer
    n = 0
    while due and n < limit:
        answer = ctl.on_states(sims.lowstate())
        if answer is None:  # the controller did not answer: the sim waits for a command, nothing ticks
            break
        assert answer.cmds is not None
        due = sims.step(answer.cmds) is Verdict.APPLY
        n += 1
    return n


def test_a_finished_pair_stops_stepping_until_the_next_episodes() -> None:
    sims, ctl = SimBatch(num_envs=2), loop()
    first = [episode(0, "bend", name="a0"), episode(1, "short", x=0.2, name="a1")]
    assert free_run(sims, ctl, first) == 30  # the longer clip's 30 frames, then nothing
    assert sims.ticks_applied == 30 and ctl.answered == 30 and ctl.finished == 1
    assert [int(t) for t in sims.lowstate().reserve[:, 0]] == [30, 30]
    # a new round of episodes wakes the pair; a start frame shortens the episode by as many frames
    later = [dataclasses.replace(episode(i, "bend", x=0.2 * i, name=f"b{i}"), start_frame=20) for i in range(2)]
    assert free_run(sims, ctl, later) == 10
    assert sims.ticks_applied == 40 and ctl.answered == 40 and ctl.finished == 2
    assert sims.stale == 0


def test_held_stands_and_operator_resets_are_open_ended() -> None:
    sims, ctl = SimBatch(num_envs=2), loop()
    eps = [episode(0, "hold"), episode(1, "short", x=0.2)]
    assert free_run(sims, ctl, eps, limit=50) == 50  # one env holds the stand: the batch runs on
    assert ctl.finished == 0
    sims2, ctl2 = SimBatch(num_envs=1), loop()
    assert free_run(sims2, ctl2, [episode(0, "short")]) == 12
    sims2.reset_all()  # an operator reset starts an epoch without an episode: no end
    ctl2.on_reset_all()
    n = 0
    answer = ctl2.on_states(sims2.lowstate())
    while answer is not None and answer.cmds is not None and n < 40:
        assert sims2.step(answer.cmds) is Verdict.APPLY
        answer, n = ctl2.on_states(sims2.lowstate()), n + 1
    assert n == 40 and ctl2.finished == 1


# -- realtime --------------------------------------------------------------------------------------

def test_realtime_autostart_policy_and_stale_damping() -> None:
    env = SimEnv()
    core = make_core(ControlCfg(policy="hold", safety=SafetyCfg(ramp_time=0.1)), 1)
    rt = RealtimeLoop(core, REFS.__getitem__, autostart=True)
    now = 0.0
    out = rt.step(now, rt.on_states([env.lowstate()]))
    assert out.cmd is not None and out.policy_ran
    for _ in range(20):  # 0.2 s of 500 Hz states: the ramp ends, autostart starts the policy
        now += 0.01
        out = rt.step(now, rt.on_states([env.lowstate(), env.lowstate()]))
    assert core.mode() is Mode.POLICY and rt.superseded == 20 and rt.states_received == 41
    quiet = rt.step(now + 0.001, None)  # no state, nothing due: nothing sent
    assert quiet.cmd is None and not quiet.policy_ran
    late = now + core.safety_cfg.stall_hold + 0.002  # longer than the short-stall hold
    out = rt.step(late, None)
    assert core.mode() is Mode.DAMPING and out.cmd is not None and core.faults() == {"stale_state": 1}
    assert np.all(out.cmd.kp[: g1.NUM_DOF] == 0)


def test_realtime_short_stall_holds_the_last_targets_and_resumes_without_a_ramp() -> None:
    env = SimEnv()
    core = make_core(ControlCfg(policy="playback", safety=SafetyCfg(ramp_time=0.0, stall_hold=0.15)), 1,
                     REFS["bend"])
    rt = RealtimeLoop(core, REFS.__getitem__, autostart=True)
    now = 0.0
    for _ in range(6):  # the policy runs and walks along the bending reference
        out = rt.step(now, rt.on_states([env.lowstate()]))
        now += g1.CONTROL_PERIOD
    assert core.mode() is Mode.POLICY and out.policy_ran
    last_q, steps, frame = np.array(out.cmd.q), core.policy_steps, core.slots[0].frame
    silent = now + 3 * g1.CONTROL_PERIOD + 0.002  # a stall, shorter than stall_hold
    out = rt.step(silent, None)
    assert core.mode() is Mode.POLICY and core.slots[0].safety.stalled and core.faults() == {}
    assert out.cmd is not None and np.array_equal(out.cmd.q, last_q)  # the last targets stay in force
    assert core.policy_steps == steps and core.slots[0].frame == frame  # the policy paused on the old state
    modes_before = len(core.transitions())
    out = rt.step(silent + 0.05, rt.on_states([env.lowstate()]))  # 0.13 s after the last state: it resumes
    assert out.policy_ran and core.policy_steps == steps + 1 and core.slots[0].frame == frame + 1
    assert core.mode() is Mode.POLICY and len(core.transitions()) == modes_before  # no damping, no ramp
    assert not core.slots[0].safety.stalled and core.slots[0].safety.stalls == 1
    assert not np.array_equal(out.cmd.q, last_q)  # the reference moved on
    with pytest.raises(ValueError, match="stall_hold"):
        SafetyCfg(stall_hold=0.01)


def test_realtime_validates_before_superseding() -> None:
    """A bad state arriving after a good one never hides it: invalid and superseded are counted apart."""
    env = SimEnv()
    core = make_core(ControlCfg(policy="hold"), 1)
    rt = RealtimeLoop(core, REFS.__getitem__)
    good = env.lowstate()
    bad = good.replace_unchecked(crc=good.crc ^ 1)
    assert rt.on_states([good, bad, bad]) is good and rt.chosen == 0
    assert core.drops.crc == 2 and rt.superseded == 0
    env.step(2)
    newer = env.lowstate()
    assert rt.on_states([good, newer, bad]) is newer and rt.chosen == 1
    assert core.drops.crc == 3 and rt.superseded == 1 and rt.states_received == 6
    assert rt.on_states([bad, bad]) is None and rt.chosen == -1 and core.drops.crc == 5
    out = rt.step(0.0, newer)
    assert out.cmd is not None and core.drops.crc == 5  # the chosen state is not checked twice
    # raw payloads: decoded newest first, only as far back as the newest valid one
    from ddc.schemas import codec

    decoded: list[bytes] = []

    def decode(b: bytes) -> object:
        decoded.append(b)
        try:
            return codec.decode(b)
        except codec.SchemaError:
            return None

    raw = [codec.encode(good), b"garbage-old", codec.encode(newer), b"garbage", codec.encode(bad)]
    assert rt.on_states(raw, decode=decode).tick == newer.tick and rt.chosen == 2  # type: ignore[union-attr]
    assert decoded == raw[2:][::-1] and rt.superseded == 3 and core.drops.crc == 6
    with pytest.raises(ValueError, match="decode"):
        rt.on_states([b"x"])
    rt.lookback = 4  # at most the 4 newest are examined: a flood's cost per wake-up is bounded
    decoded.clear()
    bads = [codec.encode(bad.replace_unchecked(tick=1000 + i)) for i in range(6)]
    assert rt.on_states([codec.encode(good)] + bads, decode=decode) is None
    assert len(decoded) == 4 and core.drops.crc == 10 and rt.superseded == 3 + 3
    # a replayed payload (byte for byte one looked at moments ago) is refused without a decode
    decoded.clear()
    again = codec.encode(newer)
    assert rt.on_states([bads[-1], bads[-1], again], decode=decode) is None  # newer itself was seen above
    assert decoded == [] and core.drops.repeated == 3 and core.drops.crc == 10


def test_realtime_rejects_bad_episodes_with_a_status_and_goes_on(tmp_path, monkeypatch) -> None:
    from ddc.controller.loops import control_status, realtime_loop

    monkeypatch.setenv("DDC_CACHE", str(tmp_path / "cache"))  # no default motion set built here
    rt = RealtimeLoop(make_core(ControlCfg(policy="hold"), 1), REFS.__getitem__)
    env = SimEnv()
    rt.step(0.0, env.lowstate())
    too_far = Episode(episode_id="late", clip_id="bend", seed=0, support_side="left", start_frame=30)
    assert rt.on_control(0.01, [episode(0, "no-such-clip", name="ghost"), episode(1, "bend"), too_far])
    assert rt.rejects.count == 3 and rt.core.slots[0].reference.clip_id != "bend"
    status = control_status(rt.core, 1, 0.02, rejects=rt.rejects)
    assert status.episodes_rejected == 3 and "'late'" in status.rejected and "start frame 30" in status.rejected
    assert rt.on_control(0.03, [episode(0, "bend")]) and rt.core.slots[0].reference.clip_id == "bend"
    # a missing motion set (given or the default one): refused, never built inside the loop
    for motions in (str(tmp_path / "no-set"), ""):
        real = realtime_loop(ControlCfg(policy="hold", motions=motions))
        assert real.on_control(0.0, [episode(0, "p1f1_000", name="e1")])
        assert real.rejects.count == 1 and "'e1'" in real.rejects.last, real.rejects.last
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("*.npz"))


def test_lockstep_rejects_an_unknown_clip_and_keeps_waiting() -> None:
    sims = SimBatch(num_envs=1)
    ctl = loop()
    assert ctl.on_states(sims.lowstate()) is not None
    sims.reset(0, plant.stand_qpos(), np.zeros(NV), episode_id="x")
    assert ctl.on_episode(episode(0, "no-such-clip")) is None and ctl.rejects.count == 1
    assert ctl.on_states(sims.lowstate()) is None  # still waits for a usable episode of the new epoch
    assert ctl.on_episode(episode(0, "bend")) is not None


def test_realtime_operator_messages() -> None:
    core = make_core(ControlCfg(policy="hold", safety=SafetyCfg(ramp_time=0.0)), 1)
    rt = RealtimeLoop(core, REFS.__getitem__)
    env = SimEnv()
    rt.step(0.0, env.lowstate())
    assert core.mode() is Mode.HOLD  # no autostart: waits for the operator
    assert rt.on_control(0.01, [Operator(action="start", source="test")])
    rt.step(0.02, env.lowstate())
    assert core.mode() is Mode.POLICY
    assert rt.on_control(0.03, [episode(0, "bend")])
    assert core.slots[0].reference.clip_id == "bend"
    assert not rt.on_control(0.04, [Operator(action="stop", source="test"), Operator(action="shutdown", source="t")])
    assert core.mode() is not Mode.POLICY
