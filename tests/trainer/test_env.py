"""The G1 training environment on a real (tiny) motion set: shapes, the controller's own observations,
the LowCmd / LowState-equivalent sim path, randomization in the plant, determinism, terminations."""

from __future__ import annotations

import dataclasses
import pathlib

import mujoco
import numpy as np
import pytest

from ddc.controller.core import proprio_of
from ddc.controller.obs import ACTOR_LAYOUT, ObservationBuilder, Privileged, actor_mask
from ddc.robot import g1
from ddc.robot.rotations import quat_wxyz_to_matrix
from ddc.schemas.build import lowcmd_from_targets
from ddc.trainer import rewards as R
from ddc.trainer.env import EnvTrainCfg, G1TrainEnv, _Plant, env_steps_per_second, make_env, rollout_speed
from ddc.trainer.randomization import DomainRandCfg, ObsNoiseCfg, PushCfg

CLEAN = dict(domain=DomainRandCfg(enabled=False), push=PushCfg(enabled=False), noise=ObsNoiseCfg(enabled=False))


def env_of(motions: str, k: int = 2, seed: int = 0, **changes: object) -> G1TrainEnv:
    return G1TrainEnv(EnvTrainCfg(motions=motions, num_envs=k, **changes), seed=seed)  # type: ignore[arg-type]


def test_shapes_and_finite_values(motions: str) -> None:
    env = env_of(motions, 3)
    obs, critic = env.reset(0)
    assert (env.obs_dim, env.critic_dim, env.action_dim) == (463, 593, 29)
    assert obs.shape == (3, 463) and critic.shape == (3, 593) and obs.dtype == critic.dtype == np.float32
    for _ in range(5):
        r = env.step(env.playback_actions())
        for name in ("obs", "final_obs"):
            assert getattr(r, name).shape == (3, 463)
        for name in ("critic_obs", "final_critic_obs"):
            assert getattr(r, name).shape == (3, 593)
        assert r.reward.shape == r.terminated.shape == r.truncated.shape == (3,)
        assert np.isfinite(r.obs).all() and np.isfinite(r.critic_obs).all() and np.isfinite(r.reward).all()
        assert set(r.terms) == set(R.PAPER_TERMS)
        np.testing.assert_allclose(sum(r.terms.values()), r.reward, rtol=1e-5, atol=1e-7)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 29), np.float32))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full((3, 29), np.nan, np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        env_of(motions, 1).step(np.zeros((1, 29), np.float32))


def test_prepare_tracks_builds_every_clip_once(motions: str) -> None:
    env = env_of(motions, 1)
    n = env.prepare_tracks()
    assert n == len(env.clip_ids) > 1 and set(env._tracks) == set(env.clip_ids)
    first = {c: env.track(c) for c in env.clip_ids}
    assert env.prepare_tracks() == n and all(env.track(c) is first[c] for c in env.clip_ids)  # cached


def test_actor_is_the_controllers_observation_of_the_lowstate(motions: str) -> None:
    env = env_of(motions, 2, **CLEAN)
    env.reset(3)
    a = env.playback_actions()
    r = env.step(a)
    for i in range(2):
        sim = env._plants[i].sim
        proprio = proprio_of(sim.lowstate())  # what the deployed controller reads
        track = env.track(env.clips[i])
        b = ObservationBuilder(reference=track.reference)
        b.yaw_offset = env._builders[i].yaw_offset  # anchored at the episode start, as the controller does
        b.record_action(a[i])
        frame = int(env.frames[i])
        np.testing.assert_array_equal(b.actor(proprio, frame), r.obs[i])
        truth = sim.truth()
        foot_rot = quat_wxyz_to_matrix(np.asarray(truth.foot_quat))
        centre = R.support_centre(np.asarray(truth.foot_pos)[None], foot_rot[None], track.support[frame][None])[0]
        priv = Privileged(base_pos=np.asarray(truth.base_pos), base_quat=np.asarray(truth.base_quat),
                          base_lin_vel=np.asarray(truth.base_lin_vel), com_pos=np.asarray(truth.com_pos),
                          com_vel=np.asarray(truth.com_vel), body_pos=np.asarray(truth.body_pos),
                          body_quat=np.asarray(truth.body_quat), support_center=centre)
        np.testing.assert_allclose(b.critic(proprio, frame, priv), r.critic_obs[i], atol=2e-5)


def test_command_and_fast_physics_match_the_lowcmd_path(motions: str) -> None:
    env = env_of(motions, 1, **CLEAN)
    env.reset(0)
    track = env.track(env.clips[0])
    fast, slow = _Plant(env.cfg.plant), _Plant(env.cfg.plant, fast=False)
    frame = 100
    for p in (fast, slow):
        p.reset(track.qpos[frame], track.qvel[frame])
    z = np.zeros(g1.NUM_DOF)
    for k in range(10):
        q = track.reference.joint_pos[frame + k] + 0.01 * np.sin(k)
        fast.command(q, z)
        fast.advance()
        cmd = lowcmd_from_targets(q, z, g1.KP, g1.KD, z, mode_machine=slow.sim.cfg.mode_machine)
        assert slow.sim.control_tick(cmd)  # the sim worker's lockstep path: CRC, mode_machine, motor model
    np.testing.assert_array_equal(fast.data.qpos, slow.data.qpos)
    np.testing.assert_array_equal(fast.data.qvel, slow.data.qvel)


def test_randomization_reaches_the_plant(motions: str) -> None:
    env = env_of(motions, 2, push=PushCfg(enabled=False), noise=ObsNoiseCfg(enabled=False))
    env.reset(5)
    for i, p in enumerate(env._plants):
        s = env.samples[i]
        assert s is not None
        np.testing.assert_allclose(p.model.geom_friction[p.contact_geoms, 0], s.friction)
        np.testing.assert_allclose(p.model.geom_solref[p.contact_geoms, 1], s.dampratio)
        nominal = p._nominal
        np.testing.assert_allclose(p.model.body_mass[p.links], nominal["mass"][p.links] * s.link_mass_scale)
        assert p.model.body_mass[p.root] == nominal["mass"][p.root]  # the base is not scaled
        np.testing.assert_allclose(p.model.body_ipos[p.root], nominal["ipos"][p.root] + s.base_com_offset)
        assert p.model.body_subtreemass[p.root] == pytest.approx(p.model.body_mass[1:].sum())
        # the encoder bias: the reported joint positions are the true ones plus the bias
        reported = env._proprios(np.array([i]))[0].q
        np.testing.assert_allclose(reported - p.data.qpos[p.index.qpos_adr], s.joint_bias, atol=1e-6)
    assert env.samples[0].friction != env.samples[1].friction  # type: ignore[union-attr]


def test_observation_noise_is_bounded_per_term(motions: str) -> None:
    clean, _ = env_of(motions, 2, **CLEAN).reset(11)
    noisy, _ = env_of(motions, 2, **{**CLEAN, "noise": ObsNoiseCfg()}).reset(11)
    diff = np.abs(noisy - clean)
    sl = ACTOR_LAYOUT.slices()
    for term, amp in ObsNoiseCfg().terms().items():
        assert diff[:, sl[term]].max() <= amp * (1 + 1e-5)
        assert diff[:, sl[term]].max() > 0.5 * amp
    assert diff[:, sl["future_command"]].max() == 0.0


def test_observation_variants_zero_their_blocks(motions: str) -> None:
    full, full_critic = env_of(motions, 1, **CLEAN).reset(2)
    for variant in ("no_future", "static_com", "no_com"):
        obs, critic = env_of(motions, 1, obs_variant=variant, **CLEAN).reset(2)
        mask = actor_mask(variant)
        np.testing.assert_array_equal(obs, full * mask)
        assert np.all(full[:, mask == 0] != 0) or variant == "no_future"
        np.testing.assert_array_equal(critic, full_critic)  # the critic sees everything


def test_same_seed_same_trajectory(motions: str) -> None:
    def run(seed: int) -> list[np.ndarray]:
        env = env_of(motions, 2, seed=seed)
        out = list(env.reset())
        rng = np.random.default_rng(0)
        for _ in range(40):
            r = env.step((env.playback_actions() + rng.normal(0, 0.1, (2, 29))).astype(np.float32))
            out += [r.obs, r.critic_obs, r.reward, r.terminated, r.truncated]
        return out

    a, b, c = run(4), run(4), run(5)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_a_pushed_over_robot_terminates(motions: str) -> None:
    env = env_of(motions, 2, start_frame=0, **CLEAN)
    env.reset(0)
    env.push_now(0, [0.0, 3.0, 0.0])  # a hard sideways shove on env 0 only
    tick = 0
    while tick < 150:
        tick += 1
        r = env.step(env.playback_actions())
        assert not r.terminated[1] and not r.truncated.any()
        if r.terminated[0]:
            break
    else:
        pytest.fail("the shoved robot never fell")
    # it goes down or is flung off its reference (3 m/s moves it half a metre in a fraction of a second)
    assert r.info["ended_fall"][0] + r.info["ended_blowup"][0] >= 1.0 and r.info["ended_unstable"][0] == 0.0
    assert r.info["episode_length"][0] == tick
    assert not np.array_equal(r.final_obs[0], r.obs[0])  # env 0 was reset; final_obs is its last state
    np.testing.assert_array_equal(r.final_obs[1], r.obs[1])
    assert env.ticks[0] == 0 and env.ticks[1] == tick


def test_a_full_episode_truncates_and_does_not_terminate(motions: str) -> None:
    # the last frame held in double support, the robot on the gantry so that PD playback cannot topple it
    # (on its own it leans forward and is off its reference within ~60 ticks): the 500-tick limit ends it
    env = env_of(motions, 1, start_frame=10_000, **CLEAN)
    env.reset(0)
    env.set_band(0, True)
    for tick in range(1, 501):
        r = env.step(env.playback_actions())
        assert not r.terminated[0], f"terminated at tick {tick}: {r.info}"
        if tick < 500:
            assert not r.truncated[0]
    assert r.truncated[0] and r.info["episode_length"][0] == 500.0
    assert env.ticks[0] == 0  # auto-reset


def test_unstable_physics_terminates_with_clean_observations(motions: str, tmp_path: pathlib.Path,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to MUJOCO_LOG.TXT in the working directory
    env = env_of(motions, 1, **CLEAN)
    env.reset(0)
    env._plants[0].data.qvel[:] = 1e12  # blow the physics up
    mujoco.mj_step1(env._plants[0].model, env._plants[0].data)
    r = env.step(np.zeros((1, 29), np.float32))
    assert r.terminated[0] and r.info["ended_unstable"][0] == 1.0
    assert np.isfinite(r.final_obs).all() and np.isfinite(r.final_critic_obs).all() and np.isfinite(r.obs).all()


def test_factory_and_speed_probe(motions: str) -> None:
    env = make_env(num_envs=2, seed=1, motions=motions, ablation="no_ttb")
    assert env.num_envs == 2 and env.cfg.rewards.ttb == 0.0 and env.cfg.motions == motions
    assert "ttb" not in env.cfg.rewards.enabled()
    assert env_steps_per_second(env, 3) > 0
    speed = rollout_speed(env, 3, rounds=1)
    assert speed["ratio"] > 0 and abs(sum(v for k, v in speed.items() if k.startswith("share_")) - 1.0) < 1e-9
    with pytest.raises(ValueError, match="unknown ablation"):
        make_env(1, 0, motions=motions, ablation="nope")
    with pytest.raises(ValueError, match="no train clips"):
        make_env(1, 0, cfg=dataclasses.replace(EnvTrainCfg(), classes=("P0F0",)), motions=motions)


def test_factory_overrides_reach_nested_groups_and_reject_unknown_names(motions: str) -> None:
    env = make_env(num_envs=1, seed=0, motions=motions, ablation="no_jerk", overrides={
        "random_start": False, "classes": ["P2F0"], "rewards": {"alive": 50.0, "rate_units": "range"},
        "push": {"enabled": False}})
    c = env.cfg
    assert (c.random_start, c.classes, c.rewards.alive, c.rewards.rate_units, c.push.enabled) == (
        False, ("P2F0",), 50.0, "range", False)
    assert c.rewards.jerk == 0.0 and c.rewards.mos == -20.0  # the ablation still applies; the rest is default
    env.reset(0)
    r = env.step(env.playback_actions())
    assert r.terms["alive"][0] == pytest.approx(50.0 * c.rewards.dt)
    with pytest.raises(ValueError, match=r"rewards\.'alvie'"):
        make_env(1, 0, motions=motions, overrides={"rewards": {"alvie": 1.0}})
    with pytest.raises(ValueError, match="rate_units"):
        make_env(1, 0, motions=motions, overrides={"rewards": {"rate_units": "rad"}})


def test_body_velocities_match_mujoco_and_the_clip(motions: str) -> None:
    env = env_of(motions, 1, **CLEAN)
    env.reset(1)
    for _ in range(3):
        env.step(env.playback_actions())
    p, t = env._plants[0], env.truth()
    res = np.zeros(6)
    for j, body in enumerate([*p.critic_bodies, *p.feet][: len(g1.CRITIC_BODIES)]):
        mujoco.mj_objectVelocity(p.model, p.data, mujoco.mjtObj.mjOBJ_XBODY, int(body), res, 0)
        np.testing.assert_allclose(t.body_lin_vel[0, j], res[3:], atol=1e-9)  # at the body origin, world
        np.testing.assert_allclose(t.body_ang_vel[0, j], res[:3], atol=1e-9)
    track = env.track(env.clips[0])
    clip_root = env._motions.clip(env.clips[0]).derived
    # two central differences (world-frame increments here, body-frame ones rotated there) agree to O(dt²);
    # a frame mix-up would be off by the order of the angular velocity itself
    w = clip_root.root_ang_vel_world
    err = np.abs(track.body_ang_vel[:, R.ROOT] - w).max()
    assert np.abs(w).max() > 0.2 and err < 0.05 * np.abs(w).max()
    np.testing.assert_allclose(track.body_lin_vel[:, R.ROOT], clip_root.root_lin_vel, atol=1e-9)
