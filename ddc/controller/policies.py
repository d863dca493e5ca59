"""Policy runners behind one interface: ONNX (with its contract checked), and the built-ins ``hold``
(default pose) and ``playback`` (reference joint targets through PD).

A runner maps a batch of K envs' observations to joint-level targets. Learned policies consume the
463-d actor observation and return actions ``a``; the runner turns them into ``q* = default + scale · a``
with the contract's gains. Runners that need more than the observation (``playback`` reads the
reference, a model-based controller reads the proprioception) get a `StepInput` per env.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from ddc.controller.contract import ContractError, check_contract, check_graph
from ddc.controller.obs import Proprio
from ddc.controller.safety import MotorTargets
from ddc.motions.reference import Reference
from ddc.robot import g1

if TYPE_CHECKING:
    from ddc.controller.balance import BalanceCfg


@dataclass(frozen=True)
class StepInput:
    """Everything a runner may read for one env at one control tick."""

    proprio: Proprio
    reference: Reference
    frame: int
    obs: npt.NDArray[np.float32] | None
    """The actor observation (None if the runner said it needs none)."""
    env: int = 0
    """Which env of the controller this step belongs to (for runners that keep per-env state)."""


class Policy(Protocol):
    name: str
    needs_obs: bool
    """Whether the controller must build the actor observation for this runner."""

    def reset(self, env: int = 0) -> None: ...

    def act(self, steps: list[StepInput]) -> tuple[list[MotorTargets], npt.NDArray[np.float64]]:
        """Targets for each env, and the raw actions (K, 29) the observation's ``prev_action`` records."""
        ...

    def identity(self) -> str:
        """A stable hash of what the policy is (weights for ONNX), for result keys."""
        ...


def targets_from_actions(actions: npt.NDArray[np.float64]) -> list[MotorTargets]:
    """``q* = default + scale · a`` with the default gains, per env."""
    q = g1.DEFAULT_POSE + g1.ACTION_SCALE * actions
    return [MotorTargets.pose(qi) for qi in q]


class HoldPolicy:
    """Hold the default pose."""

    name = "hold"
    needs_obs = False

    def reset(self, env: int = 0) -> None:
        pass

    def act(self, steps: list[StepInput]) -> tuple[list[MotorTargets], npt.NDArray[np.float64]]:
        actions = np.zeros((len(steps), g1.NUM_DOF))
        return targets_from_actions(actions), actions

    def identity(self) -> str:
        return "builtin:hold"


class PlaybackPolicy:
    """Reference joint positions and velocities through the default PD: what a naive tracker does."""

    name = "playback"
    needs_obs = False

    def reset(self, env: int = 0) -> None:
        pass

    def act(self, steps: list[StepInput]) -> tuple[list[MotorTargets], npt.NDArray[np.float64]]:
        out: list[MotorTargets] = []
        actions = np.zeros((len(steps), g1.NUM_DOF))
        for i, s in enumerate(steps):
            f = s.reference.clamp(s.frame)
            q = s.reference.joint_pos[f]
            actions[i] = (q - g1.DEFAULT_POSE) / g1.ACTION_SCALE
            base = MotorTargets.pose(q)
            out.append(MotorTargets(q=base.q, dq=s.reference.joint_vel[f].copy(), kp=base.kp, kd=base.kd,
                                    tau=base.tau, enable=True))
        return out, actions

    def identity(self) -> str:
        return "builtin:playback"


class OnnxPolicy:
    """An exported actor: ``obs (K, 463) float32 → action (K, 29)``, run with onnxruntime.

    The model's metadata must carry the project's contract (`contract.contract_metadata`); a mismatch
    raises `ContractError` naming the fields, before anything runs.
    """

    needs_obs = True

    def __init__(self, path: str | pathlib.Path, *, threads: int = 1) -> None:
        import onnxruntime as ort

        self.path = pathlib.Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"ONNX policy {self.path} does not exist")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=opts,
                                                providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own types for unreadable / invalid files
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ContractError(f"{self.path}: not a loadable ONNX model ({first[:200]})", ["file"]) from None
        meta = dict(self.session.get_modelmeta().custom_metadata_map)
        check_contract(meta, source=str(self.path))
        check_graph([(i.name, i.shape) for i in self.session.get_inputs()],
                    [(o.name, o.shape) for o in self.session.get_outputs()], source=str(self.path))
        self.metadata = meta
        self.name = self.path.stem
        self.input_name = self.session.get_inputs()[0].name
        self.output_name = self.session.get_outputs()[0].name
        self.kp = np.asarray(json.loads(meta["kp"]))
        self.kd = np.asarray(json.loads(meta["kd"]))
        self._hash = hashlib.sha256(self.path.read_bytes()).hexdigest()[:16]

    def reset(self, env: int = 0) -> None:
        pass

    def run(self, obs: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
        """Raw network actions for a batch of observations."""
        out = self.session.run([self.output_name], {self.input_name: np.ascontiguousarray(obs, np.float32)})[0]
        return np.asarray(out, dtype=np.float64).reshape(obs.shape[0], g1.NUM_DOF)

    def act(self, steps: list[StepInput]) -> tuple[list[MotorTargets], npt.NDArray[np.float64]]:
        obs = np.stack([s.obs for s in steps if s.obs is not None])
        actions = self.run(obs)
        q = g1.DEFAULT_POSE + g1.ACTION_SCALE * actions
        z = np.zeros(g1.NUM_DOF)
        return [MotorTargets(q=qi, dq=z, kp=self.kp, kd=self.kd, tau=z, enable=True) for qi in q], actions

    def identity(self) -> str:
        return f"onnx:{self._hash}"


def _balance(cfg: BalanceCfg | None = None) -> Policy:
    from ddc.controller.balance import BalanceController

    return BalanceController(cfg)  # type: ignore[return-value]


BUILTIN: dict[str, object] = {"hold": HoldPolicy, "playback": PlaybackPolicy, "balance": _balance}
"""Built-in runners by name: each a zero-argument factory."""


def load_policy(name_or_path: str, *, balance: BalanceCfg | None = None) -> Policy:
    """A built-in by name (``hold``, ``playback``, ``balance``), an ONNX file with the project's contract, or
    another method's adapter, ``MODULE:FACTORY`` / ``PATH.py:FACTORY`` (`controller.adapters`).
    ``balance`` configures the built-in ``balance`` controller (default gains when None)."""
    from ddc.controller.adapters import is_adapter_spec, load_adapter

    if name_or_path == "balance":
        return _balance(balance)
    if name_or_path in BUILTIN:
        return BUILTIN[name_or_path]()  # type: ignore[operator,no-any-return]
    if name_or_path.endswith(".onnx") or pathlib.Path(name_or_path).is_file():
        return OnnxPolicy(name_or_path)
    if is_adapter_spec(name_or_path):
        return load_adapter(name_or_path)
    raise ValueError(f"unknown policy {name_or_path!r}: expected one of {sorted(BUILTIN)}, a path to an .onnx "
                     "file, or an adapter MODULE:FACTORY / PATH.py:FACTORY")
