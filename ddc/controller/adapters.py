"""Policies of other methods behind the controller's runner interface, without editing this project.

A policy argument of the form ``MODULE:FACTORY`` (an importable module) or ``PATH.py:FACTORY`` (a file) names a
zero-argument factory that returns a `policies.Policy`: ``name``, ``needs_obs``, ``reset(env)``,
``act(steps) -> (targets, actions)`` and ``identity()``. ``ddc control --policy``, ``ddc score --policy`` and
the scoring workers all accept it; each controller process imports the module itself, so the module must be
importable (or the file readable) wherever the controller runs.

`LegsOnlyOnnx` is the worked example: a convention common to locomotion policies trained in legged_gym-style
frameworks — 12 leg joints in the policy's own order, a short observation without the dynamic CoM, and
actions that are offsets from the policy's default leg angles. It builds that observation from the
`LowState` proprioception and the reference, runs the network with onnxruntime, and maps the actions back
to the G1's 29 motors (the upper body follows the reference). Write yours the same way::

    # my_method/ddc_adapter.py
    from ddc.controller.adapters import LegsOnlyOnnx

    def make():
        return LegsOnlyOnnx("/models/my_policy.onnx", obs_scale_dq=0.05, action_scale=0.25)

    # ddc score --policy my_method/ddc_adapter.py:make --split test --protocol clean
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import math
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ddc.controller.policies import Policy, StepInput
from ddc.controller.safety import MotorTargets
from ddc.robot import g1

Array = npt.NDArray[np.float64]

_REQUIRED = ("name", "needs_obs", "reset", "act", "identity")


class AdapterError(ValueError):
    """An adapter spec that cannot be loaded, or an object that is not a policy runner."""


def is_adapter_spec(text: str) -> bool:
    """``MODULE:FACTORY`` or ``PATH.py:FACTORY`` (a Windows-style drive colon is not one)."""
    head, sep, tail = text.rpartition(":")
    return bool(sep and head and tail.isidentifier() and (head.endswith(".py") or _is_module_name(head)))


def _is_module_name(text: str) -> bool:
    return all(part.isidentifier() for part in text.split("."))


def _import(head: str) -> Any:
    if head.endswith(".py"):
        path = pathlib.Path(head).expanduser().resolve()
        if not path.is_file():
            raise FileNotFoundError(f"policy adapter file {path} does not exist")
        name = f"ddc_adapter_{hashlib.sha256(str(path).encode()).hexdigest()[:12]}"
        if name in sys.modules:
            return sys.modules[name]
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            raise AdapterError(f"cannot import policy adapter file {path}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
        return module
    try:
        return importlib.import_module(head)
    except ModuleNotFoundError as exc:
        raise AdapterError(f"policy adapter module {head!r} cannot be imported: {exc}") from exc


def load_adapter(spec: str) -> Policy:
    """Import ``MODULE:FACTORY`` / ``PATH.py:FACTORY``, call the factory, check the result is a runner."""
    head, _, attr = spec.rpartition(":")
    module = _import(head)
    factory = getattr(module, attr, None)
    if factory is None or not callable(factory):
        raise AdapterError(f"policy adapter {spec!r}: {head} has no callable {attr!r}")
    policy = factory()
    missing = [a for a in _REQUIRED if not hasattr(policy, a)]
    if missing:
        raise AdapterError(f"policy adapter {spec!r} returned {type(policy).__name__}, which lacks {missing} "
                           f"(a runner needs {list(_REQUIRED)}; see ddc.controller.policies.Policy)")
    return policy  # type: ignore[no-any-return]


def adapter_file_hash(spec: str) -> str:
    """Hash of the adapter's source file, so two different adapters never share a result key."""
    head, _, _ = spec.rpartition(":")
    if head.endswith(".py"):
        return hashlib.sha256(pathlib.Path(head).expanduser().read_bytes()).hexdigest()[:16]
    module = importlib.import_module(head)
    source = getattr(module, "__file__", None)
    return hashlib.sha256(pathlib.Path(source).read_bytes()).hexdigest()[:16] if source else "nofile"


# --------------------------------------------------------------------------------------------
# The worked example: a legs-only policy with its own observation and action convention
# --------------------------------------------------------------------------------------------

LEGGED_GYM_LEG_ORDER: tuple[str, ...] = tuple(
    f"{side}_{j}_joint" for side in ("left", "right")
    for j in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
)
"""The 12 leg joints in the order such policies use (here the same as the Unitree order, but an adapter
must never assume that: it maps by name)."""


def projected_gravity(quat_wxyz: Array) -> Array:
    """The world's −z axis in the base frame, from a w x y z orientation."""
    w, x, y, z = quat_wxyz
    return np.array([2.0 * (w * y - x * z), -2.0 * (w * x + y * z), -(w * w - x * x - y * y + z * z)])


class LegsOnlyOnnx:
    """A 12-joint legs-only ONNX actor: ``obs (K, 44) → action (K, 12)``.

    Observation, per env: base angular velocity × `obs_scale_gyro` (3), projected gravity (3), leg joint
    positions minus `default_legs` (12), leg joint velocities × `obs_scale_dq` (12), the previous action
    (12), and the reference's phase as sin/cos of 2π·frame/T (2). Action: leg targets
    ``q* = default_legs + action_scale · a`` with the policy's own gains; the other 17 motors follow the
    reference with the G1's default gains. Nothing here reads simulator truth.
    """

    needs_obs = False
    obs_dim = 44

    def __init__(self, path: str | pathlib.Path, *, joint_order: Sequence[str] = LEGGED_GYM_LEG_ORDER,
                 default_legs: Sequence[float] | None = None, kp: Sequence[float] | float = 100.0,
                 kd: Sequence[float] | float = 2.0, action_scale: float = 0.25, obs_scale_gyro: float = 0.25,
                 obs_scale_dq: float = 0.05) -> None:
        import onnxruntime as ort

        self.path = pathlib.Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"adapter policy {self.path} does not exist")
        unknown = [n for n in joint_order if n not in g1.JOINT_NAMES]
        if len(joint_order) != 12 or unknown:
            raise AdapterError(f"joint_order must name 12 G1 joints; unknown: {unknown}, got {len(joint_order)}")
        self.idx = np.array([g1.JOINT_NAMES.index(n) for n in joint_order])
        self.default_legs = (g1.DEFAULT_POSE[self.idx] if default_legs is None
                             else np.asarray(default_legs, dtype=np.float64))
        self.kp = np.broadcast_to(np.asarray(kp, dtype=np.float64), (12,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, dtype=np.float64), (12,)).copy()
        self.action_scale = float(action_scale)
        self.obs_scale_gyro, self.obs_scale_dq = float(obs_scale_gyro), float(obs_scale_dq)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        self.session = ort.InferenceSession(str(self.path), sess_options=opts, providers=["CPUExecutionProvider"])
        inp, out = self.session.get_inputs()[0], self.session.get_outputs()[0]
        if inp.shape[-1] != self.obs_dim or out.shape[-1] != 12:
            raise AdapterError(f"{self.path}: expected obs (K, {self.obs_dim}) -> action (K, 12), "
                               f"the model has {inp.name} {inp.shape} -> {out.name} {out.shape}")
        self.input_name, self.output_name = inp.name, out.name
        self.name = f"legs-only:{self.path.stem}"
        self._hash = hashlib.sha256(self.path.read_bytes()).hexdigest()[:16]
        self._last: dict[int, Array] = {}

    def reset(self, env: int = 0) -> None:
        self._last.pop(env, None)

    def observation(self, step: StepInput) -> Array:
        p, ref = step.proprio, step.reference
        phase = 2.0 * math.pi * step.frame / max(ref.num_frames, 1)
        return np.concatenate([
            p.gyro * self.obs_scale_gyro,
            projected_gravity(p.quat),
            p.q[self.idx] - self.default_legs,
            p.dq[self.idx] * self.obs_scale_dq,
            self._last.get(step.env, np.zeros(12)),
            [math.sin(phase), math.cos(phase)],
        ])

    def act(self, steps: list[StepInput]) -> tuple[list[MotorTargets], Array]:
        obs = np.stack([self.observation(s) for s in steps]).astype(np.float32)
        raw = self.session.run([self.output_name], {self.input_name: obs})[0]
        legs = np.asarray(raw, dtype=np.float64).reshape(len(steps), 12)
        targets, actions = [], np.zeros((len(steps), g1.NUM_DOF))
        for i, s in enumerate(steps):
            # a non-finite action passes through: the controller's safety layer damps that env and says why
            self._last[s.env] = legs[i].copy()
            q = s.reference.joint_pos[s.reference.clamp(s.frame)].copy()
            q[self.idx] = self.default_legs + self.action_scale * legs[i]
            base = MotorTargets.pose(q)
            kp, kd = base.kp.copy(), base.kd.copy()
            kp[self.idx], kd[self.idx] = self.kp, self.kd
            targets.append(MotorTargets(q=base.q, dq=np.zeros(g1.NUM_DOF), kp=kp, kd=kd, tau=base.tau, enable=True))
            actions[i] = (base.q - g1.DEFAULT_POSE) / g1.ACTION_SCALE  # what prev_action would record
        return targets, actions

    def identity(self) -> str:
        return f"legs-only:{self._hash}"
