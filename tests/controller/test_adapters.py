"""Other methods' policies behind the runner interface: loading ``MODULE:FACTORY`` / ``PATH.py:FACTORY``,
the worked legs-only example's observation and action mapping, and the errors a user gets."""

from __future__ import annotations

import pathlib

import mujoco
import numpy as np
import pytest

from ddc.controller.adapters import (
    LEGGED_GYM_LEG_ORDER,
    AdapterError,
    LegsOnlyOnnx,
    is_adapter_spec,
    load_adapter,
    projected_gravity,
)
from ddc.controller.obs import Proprio
from ddc.controller.policies import StepInput, load_policy
from ddc.deploy.export import Affine, write_onnx
from ddc.motions.reference import Reference
from ddc.robot import g1, kinematics

GRAVITY_Z = 3 + 2  # obs index of the projected gravity's z
PREV_ACTION = 3 + 3 + 12 + 12  # first obs index of the previous action


def write_linear(path: pathlib.Path, w: np.ndarray, b: np.ndarray) -> pathlib.Path:
    """``action = obs @ w + b`` as an ONNX graph with a dynamic batch axis (through the one ONNX writer)."""
    return write_onnx(path, [Affine(w, b)], in_dim=w.shape[0], out_dim=w.shape[1], batch_dim="K")


def adapter_file(tmp_path: pathlib.Path, model: pathlib.Path, body: str | None = None) -> pathlib.Path:
    src = tmp_path / "my_adapter.py"
    src.write_text(body or ("from ddc.controller.adapters import LegsOnlyOnnx\n\n"
                            f"def make():\n    return LegsOnlyOnnx({str(model)!r}, kp=80.0, kd=3.0)\n"))
    return src


def step(quat: np.ndarray, ref: Reference, frame: int = 0, env: int = 0) -> StepInput:
    proprio = Proprio(q=g1.DEFAULT_POSE.copy(), dq=np.zeros(g1.NUM_DOF), gyro=np.zeros(3), quat=quat)
    return StepInput(proprio=proprio, reference=ref, frame=frame, obs=None, env=env)


@pytest.fixture
def gravity_model(tmp_path: pathlib.Path) -> pathlib.Path:
    """Every leg action = the projected gravity's z (−1 upright) + the previous action of joint 0."""
    w = np.zeros((44, 12))
    w[GRAVITY_Z, :] = 1.0
    w[PREV_ACTION, 0] = 1.0
    return write_linear(tmp_path / "legs.onnx", w, np.zeros(12))


def test_adapter_file_spec_loads_and_maps_actions_to_the_29_motors(tmp_path: pathlib.Path,
                                                                   gravity_model: pathlib.Path) -> None:
    policy = load_policy(f"{adapter_file(tmp_path, gravity_model)}:make")
    assert isinstance(policy, LegsOnlyOnnx)
    ref_pose = g1.DEFAULT_POSE.copy()
    ref_pose[g1.JOINT_INDEX["left_shoulder_pitch_joint"]] = 0.3
    ref = Reference.hold(ref_pose, frames=10)
    legs = [g1.JOINT_INDEX[n] for n in LEGGED_GYM_LEG_ORDER]
    others = [i for i in range(g1.NUM_DOF) if i not in legs]
    upright = np.array([1.0, 0.0, 0.0, 0.0])

    targets, actions = policy.act([step(upright, ref)])
    t = targets[0]
    lo, hi = kinematics.joint_limits()
    np.testing.assert_allclose(t.q[legs], np.clip(g1.DEFAULT_POSE[legs] - 0.25, lo[legs], hi[legs]))
    np.testing.assert_allclose(t.q[others], ref_pose[others])  # the upper body follows the reference
    np.testing.assert_allclose(t.kp[legs], 80.0)
    np.testing.assert_allclose(t.kd[legs], 3.0)
    np.testing.assert_allclose(t.kp[others], g1.KP[others])
    np.testing.assert_allclose(actions[0], (t.q - g1.DEFAULT_POSE) / g1.ACTION_SCALE)

    # the previous action is in the next observation: joint 0 sees −1 (gravity) + −1 (its last action)
    targets, _ = policy.act([step(upright, ref, frame=1)])
    assert targets[0].q[legs[0]] == pytest.approx(max(g1.DEFAULT_POSE[legs[0]] - 0.5, lo[legs[0]]))
    policy.reset(0)  # a new episode forgets it
    targets, _ = policy.act([step(upright, ref, frame=0)])
    np.testing.assert_allclose(targets[0].q[legs], t.q[legs])


def test_module_spec_and_identity(gravity_model: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
                                  tmp_path: pathlib.Path) -> None:
    pkg = tmp_path / "site"
    pkg.mkdir()
    (pkg / "method_x.py").write_text("from ddc.controller.adapters import LegsOnlyOnnx\n"
                                     f"def make():\n    return LegsOnlyOnnx({str(gravity_model)!r})\n")
    monkeypatch.syspath_prepend(str(pkg))
    policy = load_policy("method_x:make")
    assert policy.name == "legs-only:legs" and policy.identity().startswith("legs-only:")
    other = write_linear(tmp_path / "other.onnx", np.zeros((44, 12)), np.ones(12))
    assert LegsOnlyOnnx(other).identity() != policy.identity()  # the weights identify the policy


def test_projected_gravity_is_world_down_in_the_base_frame() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)  # an independent implementation: MuJoCo's
        down = rot.reshape(3, 3).T @ np.array([0.0, 0.0, -1.0])
        np.testing.assert_allclose(projected_gravity(quat), down, atol=1e-12)


def test_spec_recognition() -> None:
    assert is_adapter_spec("my_pkg.adapters:make") and is_adapter_spec("/a/b/adapter.py:make")
    for text in ("balance", "policy.onnx", "C:/models/x.onnx", "a.b:", ":make", "a b:make"):
        assert not is_adapter_spec(text), text


def test_clear_errors(tmp_path: pathlib.Path, gravity_model: pathlib.Path) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_adapter(f"{tmp_path / 'missing.py'}:make")
    with pytest.raises(AdapterError, match="no callable 'nope'"):
        load_adapter(f"{adapter_file(tmp_path, gravity_model)}:nope")
    with pytest.raises(AdapterError, match="cannot be imported"):
        load_adapter("no_such_module_here:make")
    bad = tmp_path / "bad.py"
    bad.write_text("def make():\n    return object()\n")
    with pytest.raises(AdapterError, match="lacks"):
        load_adapter(f"{bad}:make")
    wrong = write_linear(tmp_path / "wrong.onnx", np.zeros((40, 12)), np.zeros(12))
    with pytest.raises(AdapterError, match=r"expected obs \(K, 44\)"):
        LegsOnlyOnnx(wrong)
    with pytest.raises(AdapterError, match="12 G1 joints"):
        LegsOnlyOnnx(gravity_model, joint_order=("left_knee_joint", "no_such_joint"))
    with pytest.raises(ValueError, match="MODULE:FACTORY"):
        load_policy("not-a-policy")


def test_non_finite_actions_reach_the_safety_layer(tmp_path: pathlib.Path) -> None:
    nan_model = write_linear(tmp_path / "nan.onnx", np.zeros((44, 12)), np.full(12, np.nan))
    targets, actions = LegsOnlyOnnx(nan_model).act([step(np.array([1.0, 0, 0, 0]), Reference.hold())])
    assert np.isnan(actions[0]).any() and np.isnan(targets[0].q).any()  # core damps an env on these


def test_scorer_identity_changes_with_the_adapter_source(tmp_path: pathlib.Path,
                                                         gravity_model: pathlib.Path) -> None:
    from ddc.scorer.cli import policy_identity

    src = adapter_file(tmp_path, gravity_model)
    name, phash, arg = policy_identity(f"{src}:make")
    assert name == "legs-only:legs" and arg == f"{src.resolve()}:make"
    src.write_text(src.read_text() + "\n# retuned\n")
    assert policy_identity(f"{src}:make")[1] != phash
