"""ONNX policies carry the robot contract; a mismatch is a clear error naming the field."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from ddc.controller.contract import ContractError, check_contract, contract_metadata
from ddc.controller.obs import ACTOR_LAYOUT, CRITIC_LAYOUT, ObsLayout
from ddc.controller.policies import OnnxPolicy, load_policy
from ddc.deploy.export import Activation, Affine, write_onnx
from ddc.robot import g1


def write_linear_policy(path: pathlib.Path, meta: dict[str, str], weight: np.ndarray | None = None) -> None:
    """An ONNX actor ``tanh(obs @ W)`` with the given metadata (through the one ONNX writer)."""
    rng = np.random.default_rng(0)
    w = rng.normal(scale=0.01, size=(ACTOR_LAYOUT.dim, g1.NUM_DOF)).astype(np.float32) if weight is None else weight
    write_onnx(path, [Affine(w), Activation("tanh")], in_dim=w.shape[0], out_dim=w.shape[1], metadata=meta)


def test_layouts_have_the_paper_dimensions() -> None:
    assert ACTOR_LAYOUT.dim == 463 and CRITIC_LAYOUT.dim == 593
    s = ACTOR_LAYOUT.slices()
    assert s["dyn_com"] == slice(0, 4)
    assert s["future_command"].stop - s["future_command"].start == 290
    assert ObsLayout.from_json(ACTOR_LAYOUT.to_json()) == ACTOR_LAYOUT


def test_matching_contract_runs(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "ok.onnx"
    write_linear_policy(path, contract_metadata())
    policy = load_policy(str(path))
    assert isinstance(policy, OnnxPolicy)
    obs = np.random.default_rng(1).normal(size=(3, ACTOR_LAYOUT.dim)).astype(np.float32)
    out = policy.run(obs)
    assert out.shape == (3, g1.NUM_DOF)
    assert policy.identity().startswith("onnx:")


@pytest.mark.parametrize(
    ("field", "mutate"),
    [
        ("joint_names", lambda m: m.update(joint_names=json.dumps(list(reversed(g1.JOINT_NAMES))))),
        ("kp", lambda m: m.update(kp=json.dumps([60.0] * 29))),
        ("default_pose", lambda m: m.update(default_pose=json.dumps([0.0] * 29))),
        ("action_scale", lambda m: m.update(action_scale=json.dumps([0.25] * 28))),
        ("obs_layout", lambda m: m.update(obs_layout=CRITIC_LAYOUT.to_json())),
        ("kd", lambda m: m.pop("kd")),
    ],
)
def test_mismatch_names_the_field(tmp_path: pathlib.Path, field: str, mutate) -> None:  # type: ignore[no-untyped-def]
    meta = contract_metadata()
    mutate(meta)
    with pytest.raises(ContractError) as err:
        check_contract(meta)
    assert field in err.value.fields
    assert field in str(err.value)
    path = tmp_path / "bad.onnx"
    write_linear_policy(path, meta)
    with pytest.raises(ContractError):
        OnnxPolicy(path)


def test_missing_policy_file_is_a_clear_error(tmp_path: pathlib.Path) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        OnnxPolicy(tmp_path / "nope.onnx")
    with pytest.raises(ValueError, match="unknown policy"):
        load_policy("no-such-builtin")


@pytest.mark.parametrize(("in_dim", "out_dim", "field"), [(ACTOR_LAYOUT.dim - 1, g1.NUM_DOF, "graph_input"),
                                                          (ACTOR_LAYOUT.dim, 12, "graph_output")])
def test_wrong_graph_shape_is_refused_despite_good_metadata(tmp_path: pathlib.Path, in_dim: int, out_dim: int,
                                                            field: str) -> None:
    path = tmp_path / "shape.onnx"
    w = np.zeros((in_dim, out_dim), np.float32)
    write_linear_policy(path, contract_metadata(), weight=w)
    with pytest.raises(ContractError) as err:
        OnnxPolicy(path)
    assert err.value.fields == [field]
    got, want = (in_dim, ACTOR_LAYOUT.dim) if field == "graph_input" else (out_dim, g1.NUM_DOF)
    assert f"'batch', {got}]" in str(err.value) and f"expected [batch, {want}]" in str(err.value)
    assert "\n" not in str(err.value)  # one line


def test_corrupt_file_is_a_one_line_error(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "corrupt.onnx"
    write_linear_policy(path, contract_metadata())
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 3])
    with pytest.raises(ContractError) as err:
        OnnxPolicy(path)
    assert err.value.fields == ["file"] and "not a loadable ONNX model" in str(err.value)
    assert "\n" not in str(err.value)
