"""The one ONNX writer: an MLP described layer by layer (numpy weights) -> an ONNX graph with metadata.

Everything in the project that writes an ONNX policy goes through `write_onnx`: the trainer's actor export
(`export_actor`; ``ddc export CKPT`` through `ddc.trainer.export`), the bench's random MLPs and the tests' linear
policies. Writing the graph from the weights (rather than tracing torch) keeps the file's ops few and
known (MatMul, Add, Sub, Div, Mul, LayerNormalization, Sigmoid, Elu, Relu, Tanh; opset 17) and keeps
torch out of every writer but the trainer's.

The exported actor is the *deployed* policy: ``b * tanh(mean(normalize(obs)))`` — the observation
normalizer baked in, the deterministic mean action, the per-joint bound — with input ``obs (batch, 463)``
and output ``action (batch, 29)``, plus the controller's contract (`ddc.controller.contract`) and the
training step / reward (``step``, ``train_reward``, read by ``ddc score sweep``) in its metadata.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

EXPORT_VERSION = 1
"""Version of the exported actor's graph convention (metadata ``ddc_export_version``)."""

Arr = npt.NDArray[Any]


@dataclass(frozen=True)
class Affine:
    """``x @ weight + bias``; ``weight`` is ``(in, out)``."""

    weight: Arr
    bias: Arr | None = None


@dataclass(frozen=True)
class LayerNorm:
    """Layer normalization over the last axis, with learned ``scale`` and ``bias``."""

    scale: Arr
    bias: Arr
    eps: float = 1e-5


@dataclass(frozen=True)
class Activation:
    """An element-wise nonlinearity."""

    kind: Literal["silu", "elu", "relu", "tanh"]


@dataclass(frozen=True)
class Normalize:
    """``(x - mean) / std`` (an observation normalizer)."""

    mean: Arr
    std: Arr


@dataclass(frozen=True)
class Scale:
    """``x * factor`` (per-dimension)."""

    factor: Arr


Layer = Affine | LayerNorm | Activation | Normalize | Scale


def write_onnx(
    path: str | pathlib.Path,
    layers: Sequence[Layer],
    *,
    in_dim: int,
    out_dim: int,
    metadata: Mapping[str, str] | None = None,
    input_name: str = "obs",
    output_name: str = "action",
    batch_dim: str = "batch",
) -> pathlib.Path:
    """Write the feed-forward net ``layers`` as an ONNX model (float32, dynamic batch axis ``batch_dim``).

    Args:
        path: output file (its folder is created).
        layers: applied in order to the input ``(batch, in_dim)``.
        in_dim: input width; out_dim: output width (checked against the layers).
        metadata: string key/values attached as the model's ``metadata_props``.

    Returns:
        The path written.
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes: list[Any] = []
    inits: list[Any] = []
    x = input_name
    width = in_dim

    def const(name: str, arr: Arr) -> str:
        inits.append(numpy_helper.from_array(np.ascontiguousarray(arr, np.float32), name))
        return name

    def vec(arr: Arr, what: str, i: int) -> Arr:
        a = np.asarray(arr, np.float32).reshape(-1)
        if a.shape != (width,):
            raise ValueError(f"layer {i} ({what}): {a.shape[0]} values for width {width}")
        return a

    for i, layer in enumerate(layers):
        y = f"h{i}"
        if isinstance(layer, Affine):
            w = np.asarray(layer.weight, np.float32)
            if w.ndim != 2 or w.shape[0] != width:
                raise ValueError(f"layer {i} (Affine): weight {w.shape} does not take width {width}")
            if layer.bias is None:
                nodes.append(helper.make_node("MatMul", [x, const(f"W{i}", w)], [y]))
            else:
                b = np.asarray(layer.bias, np.float32).reshape(-1)
                if b.shape != (w.shape[1],):
                    raise ValueError(f"layer {i} (Affine): bias {b.shape} for {w.shape[1]} outputs")
                nodes.append(helper.make_node("MatMul", [x, const(f"W{i}", w)], [f"{y}_mm"]))
                nodes.append(helper.make_node("Add", [f"{y}_mm", const(f"b{i}", b)], [y]))
            width = int(w.shape[1])
        elif isinstance(layer, LayerNorm):
            s, b = vec(layer.scale, "LayerNorm scale", i), vec(layer.bias, "LayerNorm bias", i)
            nodes.append(helper.make_node("LayerNormalization", [x, const(f"ln_s{i}", s), const(f"ln_b{i}", b)],
                                          [y], axis=-1, epsilon=float(layer.eps)))
        elif isinstance(layer, Normalize):
            m, sd = vec(layer.mean, "Normalize mean", i), vec(layer.std, "Normalize std", i)
            if not (sd > 0).all():
                raise ValueError(f"layer {i} (Normalize): std must be positive")
            nodes.append(helper.make_node("Sub", [x, const(f"mean{i}", m)], [f"{y}_c"]))
            nodes.append(helper.make_node("Div", [f"{y}_c", const(f"std{i}", sd)], [y]))
        elif isinstance(layer, Scale):
            nodes.append(helper.make_node("Mul", [x, const(f"scale{i}", vec(layer.factor, "Scale", i))], [y]))
        elif isinstance(layer, Activation):
            if layer.kind == "silu":
                nodes.append(helper.make_node("Sigmoid", [x], [f"{y}_sig"]))
                nodes.append(helper.make_node("Mul", [x, f"{y}_sig"], [y]))
            else:
                op = {"elu": "Elu", "relu": "Relu", "tanh": "Tanh"}.get(layer.kind)
                if op is None:
                    raise ValueError(f"layer {i}: unknown activation {layer.kind!r}")
                nodes.append(helper.make_node(op, [x], [y]))
        else:
            raise TypeError(f"layer {i}: {type(layer).__name__} is not an export layer")
        x = y
    if width != out_dim:
        raise ValueError(f"the layers end at width {width}, expected out_dim {out_dim}")
    nodes.append(helper.make_node("Identity", [x], [output_name]))
    graph = helper.make_graph(
        nodes, "actor",
        [helper.make_tensor_value_info(input_name, TensorProto.FLOAT, [batch_dim, in_dim])],
        [helper.make_tensor_value_info(output_name, TensorProto.FLOAT, [batch_dim, out_dim])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="ddc")
    model.ir_version = 8  # what onnxruntime of any recent release reads
    if metadata:
        helper.set_model_props(model, {str(k): str(v) for k, v in metadata.items()})
    onnx.checker.check_model(model)
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(out))
    return out


# --------------------------------------------------------------------------------------------------
# the trainer's actor
# --------------------------------------------------------------------------------------------------


def actor_layers(actor: Any, obs_mean: Arr, obs_std: Arr) -> list[Layer]:
    """The deployed actor (`ddc.trainer.nets.Actor`) as export layers: normalize, trunk, mean, tanh, bound."""
    from torch import nn

    def np32(t: Any) -> Arr:
        return np.asarray(t.detach().float().cpu().numpy(), np.float32)

    layers: list[Layer] = [Normalize(np.asarray(obs_mean, np.float32), np.asarray(obs_std, np.float32))]
    for m in actor.trunk:
        if isinstance(m, nn.Linear):
            layers.append(Affine(np32(m.weight).T, np32(m.bias)))
        elif isinstance(m, nn.LayerNorm):
            layers.append(LayerNorm(np32(m.weight), np32(m.bias), float(m.eps)))
        elif isinstance(m, nn.SiLU):
            layers.append(Activation("silu"))
        else:
            raise TypeError(f"cannot export actor layer {type(m).__name__}")
    layers += [Affine(np32(actor.mean.weight).T, np32(actor.mean.bias)), Activation("tanh"),
               Scale(np32(actor.bound))]
    return layers


def export_actor(
    learner: Any,
    path: str | pathlib.Path,
    *,
    step: int | None = None,
    train_reward: float | None = None,
    layout: Any = None,
    extra: Mapping[str, str] | None = None,
    input_mask: Arr | None = None,
) -> pathlib.Path:
    """Write a learner's (`ddc.trainer.sac.Learner`) deterministic actor with the controller's contract.

    Args:
        learner: the learner (actor, observation normalizer).
        path: the ``.onnx`` to write.
        step: training step recorded as ``step`` (default: the learner's update count).
        train_reward: mean training episode return recorded as ``train_reward`` (omitted if None / NaN).
        layout: observation layout of the contract (default: the controller's actor layout). The contract is
            attached only when the actor's input width equals the layout's (the G1 actor); a test task's
            actor gets the training metadata alone.
        extra: more metadata.
        input_mask: (obs_dim,) factors the observation is multiplied by before the normalizer: an
            observation ablation's mask (`ddc.controller.obs.actor_mask`), so the controller feeds the
            full observation and the graph sees what the actor was trained on.
    """
    from ddc.controller.contract import contract_metadata
    from ddc.controller.obs import ACTOR_LAYOUT

    layout = ACTOR_LAYOUT if layout is None else layout
    spec = learner.spec
    meta: dict[str, str] = {"ddc_export_version": str(EXPORT_VERSION),
                            "step": str(learner.updates if step is None else int(step)),
                            "env_steps": str(int(learner.env_steps))}
    if train_reward is not None and np.isfinite(train_reward):
        meta["train_reward"] = repr(float(train_reward))
    if spec.obs_dim == layout.dim:
        meta = contract_metadata(layout, **meta)
    meta.update(extra or {})
    layers = actor_layers(learner.actor, learner.obs_norm.mean.float().cpu().numpy(),
                          learner.obs_norm.std().cpu().numpy())
    if input_mask is not None:
        layers.insert(0, Scale(np.asarray(input_mask, np.float32)))
    return write_onnx(path, layers, in_dim=spec.obs_dim, out_dim=spec.action_dim, metadata=meta)
