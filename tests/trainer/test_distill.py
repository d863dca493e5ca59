"""The behaviour-cloning warm start (`ddc.trainer.distill`): the teacher's labels are its exact commands in
the actor's action language, the DAgger schedule, the regression, and a tiny end-to-end run that exports."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest
import torch

from ddc.controller.balance import BalanceCfg
from ddc.controller.safety import MotorTargets
from ddc.robot import g1
from ddc.trainer import distill as D
from ddc.trainer.env import EnvTrainCfg, G1TrainEnv
from ddc.trainer.randomization import DomainRandCfg, ObsNoiseCfg, PushCfg

CLEAN = dict(domain=DomainRandCfg(enabled=False), push=PushCfg(enabled=False), noise=ObsNoiseCfg(enabled=False))


def test_teacher_cfg_has_the_default_gains_everywhere() -> None:
    cfg = D.teacher_cfg()
    stance, swing = cfg.gains((True, False)), cfg.gains((False, True))
    for kp, kd in (stance, swing, cfg.gains((True, True))):
        np.testing.assert_allclose(kp, g1.KP)
        np.testing.assert_allclose(kd, g1.KD)
    assert cfg.dcm_gain == BalanceCfg().dcm_gain  # only the gains and the hip strategy change
    assert (cfg.hip_strategy, cfg.hip_excess_max) == (D.TEACHER_HIP_STRATEGY, D.TEACHER_HIP_EXCESS_MAX)
    run = D.DistillCfg(teacher_hip_strategy=0.3, teacher_hip_excess_max=0.05).teacher()
    assert (run.hip_strategy, run.hip_excess_max) == (0.3, 0.05)
    np.testing.assert_allclose(run.gains((True, False))[0], g1.KP)


def test_pose_action_reproduces_the_command_torque() -> None:
    rng = np.random.default_rng(0)
    for gains in ("default", "stiff"):
        kp = g1.KP if gains == "default" else 3.0 * g1.KP
        kd = g1.KD if gains == "default" else 2.0 * g1.KD
        t = MotorTargets(q=rng.normal(0, 0.5, 29), dq=rng.normal(0, 1, 29), kp=kp.copy(), kd=kd.copy(),
                         tau=rng.normal(0, 5, 29), enable=True)
        q, dq = rng.normal(0, 0.5, 29), rng.normal(0, 2, 29)
        a = D.pose_action(t, q, dq)
        q_star = g1.DEFAULT_POSE + g1.ACTION_SCALE * a
        want = t.kp * (t.q - q) + t.kd * (t.dq - dq) + t.tau
        np.testing.assert_allclose(g1.KP * (q_star - q) - g1.KD * dq, want, atol=1e-9)
        if gains == "default":  # then the action does not depend on the state: exact over the whole hold
            np.testing.assert_allclose(D.pose_action(t, q + 0.3, dq - 1.0), a, atol=1e-9)


def test_teacher_labels_drive_the_env_as_its_own_commands(motions: str) -> None:
    """Two copies of the env from one state: one applies the teacher's command with its gains and
    torques through the sim's motor model, the other the pose action of the same command. After 10 ticks
    the robots agree to float32 rounding (the stock balance gains would not: a different command)."""
    cfg = EnvTrainCfg(motions=motions, num_envs=1, random_start=False, **CLEAN)  # type: ignore[arg-type]
    a_env, b_env = G1TrainEnv(cfg, seed=1), G1TrainEnv(cfg, seed=1)
    a_env.reset(1)
    b_env.reset(1)
    ta, tb = D.Teacher(), D.Teacher()
    a_env._plants[0].set_ctrl = lambda ctrl: None  # type: ignore[method-assign]  # the motor model writes it
    for _ in range(10):
        step = a_env.step_inputs()
        targets, _ = ta.controller.compute(step[0])
        a_env._plants[0].sim.apply_targets(targets.q, targets.dq, targets.kp, targets.kd, targets.tau)
        a_env.step(np.zeros((1, 29)))
        b_env.step(tb.actions(b_env.step_inputs()))
    qa, qb = a_env._plants[0].data.qpos.copy(), b_env._plants[0].data.qpos.copy()
    assert np.abs(qa - qb).max() < 1e-3
    assert np.abs(qa - a_env._track[0].qpos[0]).max() > 1e-3  # the robot moved: the check is not vacuous


def test_pose_teacher_sends_what_the_actor_could_send(motions: str) -> None:
    """`PoseTeacher` is the imitation ceiling: its action is the teacher's label clipped to the actor's
    bound, its command the default-gain pose target of that action clamped to the joint limits — and where
    the label is inside the bound (most joints, most ticks) it is the teacher's own label."""
    from ddc.robot.kinematics import joint_limits
    from ddc.trainer.sac import resolve_bound

    cfg = EnvTrainCfg(motions=motions, num_envs=2, random_start=False, **CLEAN)  # type: ignore[arg-type]
    env = G1TrainEnv(cfg, seed=2)
    env.reset(2)
    pose, teacher = D.PoseTeacher(), D.Teacher()
    bound = resolve_bound("joint_limits", 29)
    lo, hi = joint_limits()
    inside = 0
    for _ in range(8):
        steps = env.step_inputs()
        targets, actions = pose.act(steps)
        labels = teacher.actions(steps)
        assert np.all(np.abs(actions) <= bound + 1e-6)
        free = np.abs(labels) < bound
        np.testing.assert_allclose(actions[free], labels[free], atol=1e-9)
        inside += int(free.sum())
        for t, a in zip(targets, actions):
            np.testing.assert_allclose(t.q, np.clip(g1.DEFAULT_POSE + g1.ACTION_SCALE * a, lo, hi), atol=1e-12)
            np.testing.assert_allclose(t.kp, g1.KP)
            assert not t.tau.any() and not t.dq.any()
        env.step(actions)
    assert inside > 8 * 2 * 20  # the comparison is not vacuous
    assert pose.name == D.POSE_TEACHER_NAME and pose.identity().startswith("builtin:balance-pose:")


def test_beta_schedule_and_dataset_cap() -> None:
    cfg = D.DistillCfg(beta=0.6, beta_decay=0.5)
    assert [D.beta_of(cfg, i) for i in range(4)] == [1.0, 0.6, 0.3, 0.15]
    data = D.Dataset(3, 2, cap=5)
    for k in range(3):
        data.add(np.full((2, 3), k, np.float32), np.full((2, 2), k, np.float32))
    assert len(data) == 5 and data.obs[0, 0] == 0 and data.obs[-1, 0] == 2
    for bad in (dict(beta=1.5), dict(iterations=0), dict(epochs=0.0), dict(name="a/b"),
                dict(teacher_hip_strategy=1.5), dict(teacher_hip_excess_max=-0.01)):
        with pytest.raises(ValueError):
            D.DistillCfg(**bad)  # type: ignore[arg-type]


def test_fit_learns_a_known_map() -> None:
    """Labels from a fixed linear map of the observations inside the bound: the regression gets them."""
    from ddc.trainer.config import NetCfg, SacCfg
    from ddc.trainer.sac import Learner

    torch.manual_seed(0)
    torch.set_num_threads(1)  # as the trainer tests' runs do (threads=1): two threads on a loaded 2-core box crawl
    rng = np.random.default_rng(0)
    learner = Learner(NetCfg(actor_width=64, critic_width=16, num_atoms=11), SacCfg(batch_size=8, buffer_size=8,
                      action_bound="2.0"), obs_dim=6, critic_dim=4, action_dim=3, seed=0)
    w = rng.normal(0, 0.3, (6, 3))
    obs = (rng.normal(0, 1, (2000, 6)) * [1, 5, 0.1, 1, 2, 1] + 3).astype(np.float32)
    act = np.tanh(((obs - 3) / [1, 5, 0.1, 1, 2, 1]) @ w).astype(np.float32)
    data = D.Dataset(6, 3, cap=10_000)
    data.add(obs, act)
    gen = torch.Generator().manual_seed(0)
    before = float(((act - learner.act(obs, deterministic=True)) ** 2).mean())
    D.fit(learner, data, epochs=1.0, batch_size=256, lr=1e-3, generator=gen)
    loss = D.fit(learner, data, epochs=30.0, batch_size=256, lr=1e-3, generator=gen)
    after = float(((act - learner.act(obs, deterministic=True)) ** 2).mean())
    assert after < 0.05 * before and loss < 0.01
    np.testing.assert_allclose(learner.obs_norm.mean.numpy(), obs.mean(0), rtol=1e-4)  # normalizer from the data


def test_tiny_run_writes_a_run_that_exports(motions: str, tmp_path: pathlib.Path) -> None:
    from ddc.controller.policies import OnnxPolicy
    from ddc.trainer.export import export_checkpoint
    from ddc.trainer.run import learner_from_checkpoint

    cfg = D.DistillCfg(name="bc", runs_dir=tmp_path, motions=motions, num_envs=2, iterations=2, ticks=8,
                       actor_width=32, batch_size=16, threads=1, progress=False)
    result = D.run(cfg)
    assert result.checkpoint.is_file() and len(result.rows) == 2
    assert [r["beta"] for r in result.rows] == [1.0, 0.5]
    assert result.rows[-1]["samples"] == 2 * 2 * 8
    assert (tmp_path / "bc" / "curves.csv").is_file() and (tmp_path / "bc" / "curves.png").is_file()
    _, tcfg, payload = learner_from_checkpoint(result.checkpoint)
    assert tcfg.net.actor_width == 32 and payload["distill"]["iteration"] == 1.0
    onnx = export_checkpoint(result.checkpoint, tmp_path / "bc.onnx")
    policy = OnnxPolicy(onnx)  # the controller's loader: metadata and graph shapes checked
    assert policy.run(np.zeros((1, 463), np.float32)).shape == (1, 29)
    with pytest.raises(FileExistsError):
        D.run(cfg)  # never overwrites a run
    with pytest.raises(FileNotFoundError):
        D.run(dataclasses.replace(cfg, name="nothing", resume=True))

    # --resume: one more iteration on top of the two, from the saved actor, data and random streams
    first_updates = learner_from_checkpoint(result.checkpoint)[0].updates
    more = D.run(dataclasses.replace(cfg, iterations=3, resume=True))
    assert [r["iteration"] for r in more.rows] == [2.0]
    assert more.rows[0]["samples"] == 3 * 2 * 8 and more.rows[0]["env_steps"] == 3 * 2 * 8
    assert more.rows[0]["update"] > first_updates and more.rows[0]["beta"] == 0.25
    run_dir = tmp_path / "bc"
    assert len(list((run_dir / "checkpoints").glob("ckpt_*.pt"))) == 3
    newest = D.data_file(run_dir, int(more.rows[0]["update"]))
    assert list(run_dir.glob("distill_data_*.npz")) == [newest]  # only the newest data is kept
    assert len((run_dir / "curves.csv").read_text().splitlines()) == 1 + 3
    done = D.run(dataclasses.replace(cfg, iterations=3, resume=True))  # nothing left to do
    assert done.rows == [] and done.checkpoint == more.checkpoint

    # a resume that cannot be trusted stops before it trains
    again = dataclasses.replace(cfg, iterations=4, resume=True)
    hidden = newest.with_suffix(".hidden")
    newest.rename(hidden)
    with pytest.raises(FileNotFoundError, match="is missing"):
        D.run(again)
    with np.load(hidden) as z:
        np.savez(newest, obs=z["obs"][:-1], act=z["act"][:-1])  # one sample short of the checkpoint's count
    with pytest.raises(ValueError, match="holds"):
        D.run(again)
    hidden.replace(newest)
    payload = torch.load(more.checkpoint, weights_only=True)
    del payload["distill_rng"]
    torch.save(payload, more.checkpoint)  # a checkpoint from before --resume
    with pytest.raises(ValueError, match="not a resumable"):
        D.run(again)
    assert len(list((run_dir / "checkpoints").glob("ckpt_*.pt"))) == 3  # nothing was written
