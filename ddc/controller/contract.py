"""The sim-to-deploy contract an ONNX policy carries in its metadata, and its check on load.

`robot/` is the single source of truth for joint order, gains, default pose and action scale; the
observation layout comes from `controller.obs`. Export writes them with `contract_metadata`; the
controller reads them back with `check_contract`, which names every field that differs — a mismatched
policy never runs silently.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

import numpy as np

from ddc.controller.obs import ACTOR_LAYOUT, ObsLayout
from ddc.robot import g1

CONTRACT_VERSION = 1
ACTION_DIM = g1.NUM_DOF


class ContractError(ValueError):
    """An ONNX policy's metadata disagrees with this robot/controller; ``.fields`` names what differs."""

    def __init__(self, message: str, fields: list[str]) -> None:
        super().__init__(message)
        self.fields = fields


def contract_metadata(layout: ObsLayout = ACTOR_LAYOUT, **extra: str) -> dict[str, str]:
    """The metadata (string → string) export writes into an ONNX policy."""
    meta = {
        "ddc_contract_version": str(CONTRACT_VERSION),
        "joint_names": json.dumps(list(g1.JOINT_NAMES)),
        "kp": json.dumps([float(x) for x in g1.KP]),
        "kd": json.dumps([float(x) for x in g1.KD]),
        "default_pose": json.dumps([float(x) for x in g1.DEFAULT_POSE]),
        "action_scale": json.dumps([float(x) for x in g1.ACTION_SCALE]),
        "obs_layout": layout.to_json(),
        "obs_dim": str(layout.dim),
        "action_dim": str(ACTION_DIM),
    }
    meta.update(extra)
    return meta


def check_contract(meta: Mapping[str, str], layout: ObsLayout = ACTOR_LAYOUT, *, source: str = "policy") -> None:
    """Raise `ContractError` naming every field of ``meta`` that differs from this controller."""
    expected = contract_metadata(layout)
    problems: list[str] = []
    fields: list[str] = []
    for key in expected:
        if key not in meta:
            problems.append(f"{key}: missing")
            fields.append(key)
    for key in ("kp", "kd", "default_pose", "action_scale"):
        if key in fields:
            continue
        try:
            got = np.asarray(json.loads(meta[key]), dtype=np.float64)
        except (ValueError, TypeError):
            problems.append(f"{key}: not a JSON list of numbers")
            fields.append(key)
            continue
        want = np.asarray(json.loads(expected[key]))
        if got.shape != want.shape:
            problems.append(f"{key}: {got.size} values, expected {want.size}")
            fields.append(key)
        elif not np.allclose(got, want, rtol=0, atol=1e-6):
            i = int(np.argmax(np.abs(got - want)))
            problems.append(f"{key}: joint {g1.JOINT_NAMES[i]} is {got[i]:.6g}, expected {want[i]:.6g}")
            fields.append(key)
    if "joint_names" not in fields:
        try:
            names = json.loads(meta["joint_names"])
        except ValueError:
            names = None
        if names != list(g1.JOINT_NAMES):
            diff = "not a list" if not isinstance(names, list) else _first_difference(names)
            problems.append(f"joint_names: {diff}")
            fields.append("joint_names")
    if "obs_layout" not in fields:
        try:
            got_layout = ObsLayout.from_json(meta["obs_layout"])
        except (ValueError, KeyError, TypeError):
            problems.append("obs_layout: unreadable")
            fields.append("obs_layout")
        else:
            if got_layout != layout:
                problems.append(
                    f"obs_layout: policy has {got_layout.name} v{got_layout.version} ({got_layout.dim} dims), "
                    f"controller builds {layout.name} v{layout.version} ({layout.dim} dims)"
                    + _layout_difference(got_layout, layout)
                )
                fields.append("obs_layout")
    for key in ("ddc_contract_version", "obs_dim", "action_dim"):
        if key not in fields and meta[key] != expected[key]:
            problems.append(f"{key}: {meta[key]!r}, expected {expected[key]!r}")
            fields.append(key)
    if problems:
        raise ContractError(f"{source} does not match this controller:\n  " + "\n  ".join(problems), fields)


def check_graph(
    inputs: Sequence[tuple[str, Sequence[object]]],
    outputs: Sequence[tuple[str, Sequence[object]]],
    layout: ObsLayout = ACTOR_LAYOUT,
    *,
    source: str = "policy",
) -> None:
    """Raise `ContractError` unless the graph maps one ``(batch, obs_dim)`` input to one ``(batch, 29)`` output.

    ``inputs`` / ``outputs`` are (name, shape) pairs as onnxruntime reports them; a symbolic or unknown
    dimension (a string or None) is accepted only on the batch axis.
    """

    def shape_ok(shape: Sequence[object], width: int) -> bool:
        return len(shape) == 2 and shape[1] == width and (not isinstance(shape[0], int) or shape[0] >= 1)

    problems: list[str] = []
    fields: list[str] = []
    for what, got, width in (("input", inputs, layout.dim), ("output", outputs, ACTION_DIM)):
        if len(got) != 1:
            problems.append(f"graph {what}s: {len(got)}, expected 1")
            fields.append(f"graph_{what}")
        elif not shape_ok(list(got[0][1]), width):
            problems.append(f"graph {what} {got[0][0]!r} has shape {list(got[0][1])}, expected [batch, {width}]")
            fields.append(f"graph_{what}")
    if problems:
        raise ContractError(f"{source}: " + "; ".join(problems), fields)


def _first_difference(names: list[object]) -> str:
    if len(names) != len(g1.JOINT_NAMES):
        return f"{len(names)} joints, expected {len(g1.JOINT_NAMES)}"
    for i, (got, want) in enumerate(zip(names, g1.JOINT_NAMES)):
        if got != want:
            return f"index {i} is {got!r}, expected {want!r}"
    return "differs"


def _layout_difference(got: ObsLayout, want: ObsLayout) -> str:
    for i, (a, b) in enumerate(zip(got.terms, want.terms)):
        if a != b:
            return f"; first difference at term {i}: {a} vs {b}"
    if len(got.terms) != len(want.terms):
        return f"; {len(got.terms)} terms vs {len(want.terms)}"
    return ""
