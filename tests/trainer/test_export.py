"""Export: the ONNX actor equals torch's deterministic action to 1e-5, carries the controller's contract and
the training step / reward, and the controller loads it; ``ddc export CKPT`` on a checkpoint."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import numpy as np
import onnx
import torch

from ddc.controller.obs import ACTOR_LAYOUT
from ddc.controller.policies import OnnxPolicy, load_policy
from ddc.deploy.export import export_actor
from ddc.robot import g1
from ddc.trainer.config import NetCfg, SacCfg
from ddc.trainer.run import latest_checkpoint, run
from ddc.trainer.sac import Learner
from tests.trainer.conftest import pendulum_cfg


def _g1_learner() -> Learner:
    learner = Learner(NetCfg(actor_width=64, critic_width=32, num_atoms=11), SacCfg(batch_size=8, buffer_size=64),
                      obs_dim=ACTOR_LAYOUT.dim, critic_dim=20, action_dim=g1.NUM_DOF, seed=1)
    rng = np.random.default_rng(0)
    # non-trivial normalizer statistics and weights
    learner.obs_norm.update(torch.as_tensor(rng.normal(0.5, 3.0, (256, ACTOR_LAYOUT.dim))))
    with torch.no_grad():
        for p in learner.actor.parameters():
            p.add_(torch.randn_like(p) * 0.2)
    learner.updates = 1234
    return learner


def test_onnx_actor_equals_torch_and_the_controller_loads_it(tmp_path: pathlib.Path) -> None:
    learner = _g1_learner()
    path = export_actor(learner, tmp_path / "actor.onnx", train_reward=12.5)
    policy = load_policy(str(path))  # the controller's own loader: contract + graph shapes checked
    assert isinstance(policy, OnnxPolicy)
    obs = np.random.default_rng(2).normal(0.5, 3.0, (17, ACTOR_LAYOUT.dim)).astype(np.float32)
    got = policy.run(obs)
    with torch.no_grad():
        want = learner.actor.deterministic(learner.obs_norm(torch.as_tensor(obs))).double().numpy()
    # 1e-5 on the network's squashed output tanh(mean) in [-1, 1]; the bound (up to ~12) only scales it
    bound = learner.bound.numpy().astype(np.float64)
    np.testing.assert_allclose(got / bound, want / bound, atol=1e-5, rtol=0)
    np.testing.assert_allclose(got, want, atol=1e-5 * bound.max(), rtol=0)
    assert np.abs(got).max() > 0.1  # the comparison is not between zeros
    np.testing.assert_allclose(learner.act(obs, deterministic=True), want, atol=1e-6)
    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert meta["step"] == "1234" and float(meta["train_reward"]) == 12.5
    from ddc.scorer.sweep import checkpoint_meta

    assert checkpoint_meta(path) == (1234, 12.5)


def test_ddc_export_writes_a_checkpoints_actor(tmp_path: pathlib.Path) -> None:
    run(pendulum_cfg(tmp_path, total_updates=20, checkpoint_every=20, log_every=10))
    ckpt = latest_checkpoint(tmp_path / "pend")
    assert ckpt is not None
    out = tmp_path / "pend.onnx"
    proc = subprocess.run([sys.executable, "-m", "ddc", "export", str(ckpt), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    import onnxruntime as ort

    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    obs = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    got = sess.run(None, {"obs": obs})[0]
    from ddc.trainer.run import learner_from_checkpoint

    learner, _, _ = learner_from_checkpoint(ckpt)
    np.testing.assert_allclose(got, learner.act(obs, deterministic=True), atol=1e-5)
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert meta["step"] == "20" and "obs_layout" not in meta  # a 3-d pendulum actor gets no G1 contract
    bad = subprocess.run([sys.executable, "-m", "ddc", "export", str(tmp_path / "nope.pt")], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and "does not exist" in bad.stderr


def test_validation_probe_exports_the_actor_and_records_perfect(tmp_path: pathlib.Path) -> None:
    from ddc.trainer.config import TrainCfg
    from ddc.trainer.probe import ValidationProbe
    from ddc.trainer.run import TrainState

    calls: list[tuple[str, str, int]] = []

    def fake_score(onnx: pathlib.Path, split: str, clips: int, out: pathlib.Path) -> float:
        load_policy(str(onnx))  # what the scorer's controller would load, contract and shapes checked
        calls.append((onnx.name, split, clips))
        return 40.0

    learner = _g1_learner()
    state = TrainState(cfg=TrainCfg(runs_dir=tmp_path, name="g"), learner=learner, run_dir=tmp_path / "g",
                       mean_return=3.5)
    probe = ValidationProbe(1000, clips=2, score=fake_score)
    probe(state)
    learner.updates += 10
    probe(state)  # same period of 1000 updates: no second probe
    assert calls == [("probe_000001234.onnx", "val", 2)]
    assert state.extra == {"val_perfect": 40.0}
    rows = (tmp_path / "g" / "probe" / "probe.csv").read_text().splitlines()
    assert rows == ["update,env_steps,train_reward,val_perfect", "1234,0,3.5,40"]
