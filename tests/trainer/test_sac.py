"""The learner's parts on constructed inputs: C51 projection and bootstrap masking, normalizer, squashed
log-probabilities, one update on CUDA, and bit-identical updates after a checkpoint round trip."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
import torch

from ddc.trainer.config import NetCfg, SacCfg
from ddc.trainer.nets import Actor, ActorSpec, Normalizer, project_distribution
from ddc.trainer.run import latest_checkpoint, load_checkpoint, run
from ddc.trainer.sac import Learner, resolve_bound
from tests.trainer.conftest import pendulum_cfg

ATOMS = torch.linspace(-10.0, 10.0, 21)  # spacing 1


def _delta(value: float) -> torch.Tensor:
    p = torch.zeros(1, 21)
    p[0, int(round(value + 10))] = 1.0
    return p


def test_terminated_target_is_the_reward_alone() -> None:
    # terminated: discount 0 -> all mass at r, whatever the next distribution
    out = project_distribution(_delta(7.0), ATOMS, torch.tensor([2.5]), torch.tensor([0.0]))
    np.testing.assert_allclose(out[0, 12].item(), 0.5, atol=1e-6)  # 2.5 splits between atoms 2 and 3
    np.testing.assert_allclose(out[0, 13].item(), 0.5, atol=1e-6)
    assert math.isclose(float((out * ATOMS).sum()), 2.5, abs_tol=1e-6)


def test_truncated_target_bootstraps_the_next_value() -> None:
    # not terminated: r + gamma z; next value 4 -> 1 + 0.5 * 4 = 3 exactly on an atom
    out = project_distribution(_delta(4.0), ATOMS, torch.tensor([1.0]), torch.tensor([0.5]))
    assert out[0, 13].item() == pytest.approx(1.0)
    # mass is conserved and the mean is shift + discount * mean for a spread distribution inside the support
    p = torch.softmax(torch.randn(5, 21) * 0.3, dim=1) * 0 + torch.softmax(-(ATOMS / 3.0) ** 2, 0)[None]
    shift, disc = torch.tensor([0.3, -1.2, 0.0, 2.0, 0.7]), torch.tensor([0.9, 0.5, 0.99, 0.0, 0.3])
    out = project_distribution(p, ATOMS, shift, disc)
    np.testing.assert_allclose(out.sum(1).numpy(), 1.0, atol=1e-6)
    want = shift + disc * (p * ATOMS).sum(1)
    np.testing.assert_allclose((out * ATOMS).sum(1).numpy(), want.numpy(), atol=2e-3)


def test_mass_beyond_the_support_lands_on_its_end() -> None:
    out = project_distribution(_delta(9.0), ATOMS, torch.tensor([5.0]), torch.tensor([1.0]))
    assert out[0, -1].item() == pytest.approx(1.0)


def test_normalizer_matches_numpy_over_batches() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, size=(1000, 4)) * np.array([1, 10, 0.1, 1])
    norm = Normalizer(4)
    for part in np.array_split(x, 7):
        norm.update(torch.as_tensor(part))
    np.testing.assert_allclose(norm.mean.numpy(), x.mean(0), rtol=1e-10)
    np.testing.assert_allclose(norm.var.numpy(), x.var(0), rtol=1e-10)
    y = norm(torch.as_tensor(x, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(y.mean(0), 0.0, atol=1e-4)
    np.testing.assert_allclose(y.std(0), np.sqrt(x.var(0) / (x.var(0) + norm.eps)), rtol=1e-4)


def test_squashed_log_prob_matches_the_change_of_variables() -> None:
    spec = ActorSpec(obs_dim=5, action_dim=3, width=16, layer_norm=True, log_std_min=-5, log_std_max=2)
    actor = Actor(spec, torch.ones(3))
    obs = torch.randn(64, 5)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        y, logp = actor.sample(obs, g)
        mean, log_std = actor(obs)
    u = torch.atanh(y.clamp(-1 + 1e-6, 1 - 1e-6)).double()
    ref = torch.distributions.Normal(mean.double(), log_std.exp().double()).log_prob(u).sum(-1)
    ref = ref - torch.log(1 - torch.tanh(u) ** 2).sum(-1)
    ok = (y.abs() < 0.999).all(-1)  # atanh is ill-conditioned at the ends
    np.testing.assert_allclose(logp[ok].double().numpy(), ref[ok].numpy(), atol=1e-3)


def test_joint_limit_bound_reaches_both_limits_of_every_joint() -> None:
    from ddc.robot import g1, kinematics

    b = resolve_bound("joint_limits", g1.NUM_DOF)
    lo, hi = kinematics.joint_limits()
    reach_hi, reach_lo = g1.DEFAULT_POSE + g1.ACTION_SCALE * b, g1.DEFAULT_POSE - g1.ACTION_SCALE * b
    assert (reach_hi >= hi - 1e-6).all() and (reach_lo <= lo + 1e-6).all()
    with pytest.raises(ValueError, match="give a number"):
        resolve_bound("joint_limits", 3)


def _filled_learner(device: str, seed: int = 0) -> Learner:
    learner = Learner(NetCfg(actor_width=32, critic_width=32, num_atoms=21), SacCfg(batch_size=64, buffer_size=512,
                      action_bound="1.5"), obs_dim=6, critic_dim=9, action_dim=2, device=device, seed=seed)
    rng = np.random.default_rng(seed)
    n = 300
    def f32(*shape: int) -> np.ndarray:
        return rng.normal(size=shape).astype(np.float32)

    learner.observe(obs=f32(n, 6), critic_obs=f32(n, 9), action=rng.uniform(-1.5, 1.5, (n, 2)).astype(np.float32),
                    reward=f32(n), terminated=rng.random(n) < 0.1, next_obs=f32(n, 6), next_critic_obs=f32(n, 9))
    return learner


def _params(learner: Learner) -> list[torch.Tensor]:
    return [p.detach().cpu().clone() for m in (learner.actor, learner.critic, learner.critic_target)
            for p in m.parameters()] + [learner.log_alpha.detach().cpu().clone()]


def test_resumed_learner_makes_the_bit_identical_next_update(tmp_path: pathlib.Path) -> None:
    a = _filled_learner("cpu")
    for _ in range(5):
        a.update()
    path = tmp_path / "state.pt"
    torch.save(a.state_dict(), path)
    b = _filled_learner("cpu", seed=99)  # other init, other generator state: the checkpoint must set them
    b.replay = a.replay  # the replay is not part of a checkpoint
    b.load_state_dict(torch.load(path, weights_only=True))
    da, db = a.update(), b.update()
    assert da == db
    for pa, pb in zip(_params(a), _params(b)):
        assert torch.equal(pa, pb)
    assert a.updates == b.updates == 6


def test_run_resumes_from_its_latest_checkpoint(tmp_path: pathlib.Path) -> None:
    first = run(pendulum_cfg(tmp_path, total_updates=200, checkpoint_every=100))
    ckpt = latest_checkpoint(tmp_path / "pend")
    assert ckpt is not None and ckpt.name == "ckpt_000000200.pt"
    saved = load_checkpoint(ckpt)["learner"]
    with pytest.raises(FileExistsError, match="--resume"):
        run(pendulum_cfg(tmp_path, total_updates=300))
    resumed = run(pendulum_cfg(tmp_path, total_updates=300, resume=True, seed=777))
    assert resumed.cfg.seed == 3  # the saved config is in force
    assert resumed.learner.updates == 300 and resumed.learner.env_steps > first.learner.env_steps
    rows = (tmp_path / "pend" / "curves.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["100", "200", "300"]
    # the resumed run started from the checkpoint's weights, not from a fresh init
    fresh = run(pendulum_cfg(tmp_path, name="fresh", total_updates=0)).learner
    w = saved["actor"]["mean.weight"]
    assert not torch.equal(w, fresh.actor.state_dict()["mean.weight"])


def test_actor_delay_keeps_the_actor_and_temperature_while_the_critics_learn() -> None:
    import dataclasses

    a = _filled_learner("cpu")
    a.sac_cfg = dataclasses.replace(a.sac_cfg, actor_delay=3)
    actor0 = [p.detach().clone() for p in a.actor.parameters()]
    critic0 = [p.detach().clone() for p in a.critic.parameters()]
    alpha0 = a.log_alpha.detach().clone()
    for _ in range(3):
        out = a.update()
        assert math.isnan(out["actor_loss"]) and math.isfinite(out["critic_loss"])
    assert all(torch.equal(p, q) for p, q in zip(a.actor.parameters(), actor0))
    assert torch.equal(a.log_alpha.detach(), alpha0)
    assert not all(torch.equal(p, q) for p, q in zip(a.critic.parameters(), critic0))
    assert math.isfinite(a.update()["actor_loss"])  # the 4th update moves the actor
    assert not all(torch.equal(p, q) for p, q in zip(a.actor.parameters(), actor0))


def _anchored_deviation(weight: float, updates: int = 60) -> tuple[float, Learner]:
    import dataclasses

    a = _filled_learner("cpu")
    a.sac_cfg = dataclasses.replace(a.sac_cfg, anchor_weight=weight, lr_actor=3e-3)
    a.set_anchor()
    out: dict[str, float] = {}
    for _ in range(updates):
        out = a.update()
    return out["anchor_dev"], a


def test_anchor_holds_the_actor_near_its_warm_start_and_survives_a_checkpoint(tmp_path: pathlib.Path) -> None:
    free, _ = _anchored_deviation(0.0)  # measured, not applied
    held, a = _anchored_deviation(100.0)
    assert free > 0 and held < 0.1 * free
    # the frozen anchor is the actor as it was: the deviation is measured against it, not the moving actor
    first = _filled_learner("cpu")
    first.set_anchor()
    assert first.update()["anchor_dev"] == 0.0
    # checkpointed: a resumed learner keeps the anchor (not the current actor) and makes the same update
    path = tmp_path / "state.pt"
    torch.save(a.state_dict(), path)
    b = _filled_learner("cpu", seed=99)
    b.sac_cfg = a.sac_cfg
    b.replay = a.replay
    b.load_state_dict(torch.load(path, weights_only=True))
    assert b.anchor is not None
    assert b.update() == a.update()
    plain = _filled_learner("cpu")
    assert "anchor_dev" not in plain.update()
    with pytest.raises(ValueError, match="anchor_weight"):
        SacCfg(anchor_weight=-1.0)


def test_init_from_loads_the_actor_and_normalizer_only(tmp_path: pathlib.Path) -> None:
    src = run(pendulum_cfg(tmp_path, name="src", total_updates=100, checkpoint_every=100))
    ckpt = latest_checkpoint(tmp_path / "src")
    assert ckpt is not None
    warm = run(pendulum_cfg(tmp_path, name="warm", total_updates=0, seed=11, init_from=ckpt)).learner
    for k, v in src.learner.actor.state_dict().items():
        assert torch.equal(warm.actor.state_dict()[k], v)
    assert torch.equal(warm.obs_norm.mean, src.learner.obs_norm.mean)
    fresh = run(pendulum_cfg(tmp_path, name="fresh2", total_updates=0, seed=11)).learner
    for k, v in fresh.critic.state_dict().items():  # the critics start fresh (this seed's init)
        assert torch.equal(warm.critic.state_dict()[k], v)
    assert warm.anchor is None  # no anchor unless asked for
    anchored_cfg = pendulum_cfg(tmp_path, name="anchored", total_updates=0, init_from=ckpt)
    import dataclasses

    anchored_cfg = dataclasses.replace(anchored_cfg, sac=dataclasses.replace(anchored_cfg.sac, anchor_weight=1.0))
    anchored = run(anchored_cfg).learner
    assert anchored.anchor is not None
    for k, v in src.learner.actor.state_dict().items():
        assert torch.equal(anchored.anchor[0].state_dict()[k], v)
    with pytest.raises(FileNotFoundError, match="init-from"):
        run(pendulum_cfg(tmp_path, name="bad", total_updates=0, init_from=tmp_path / "nope.pt"))
    wide = pendulum_cfg(tmp_path, name="wide", total_updates=0, init_from=ckpt)
    wide = dataclasses_replace_net(wide, actor_width=64)
    with pytest.raises(ValueError, match="actor-width"):
        run(wide)


def dataclasses_replace_net(cfg, **net):  # type: ignore[no-untyped-def]
    import dataclasses

    return dataclasses.replace(cfg, net=dataclasses.replace(cfg.net, **net))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_update_runs_on_cuda_with_bf16() -> None:
    learner = _filled_learner("cuda")
    assert learner.use_bf16 and learner.replay.data["obs"].device.type == "cuda"
    before = _params(learner)
    diag = [learner.update() for _ in range(3)][-1]
    assert all(math.isfinite(v) for v in diag.values())
    assert any(not torch.equal(x, y) for x, y in zip(before, _params(learner)))
    act = learner.act(np.zeros((4, 6), np.float32))
    assert act.shape == (4, 2) and np.abs(act).max() <= 1.5
