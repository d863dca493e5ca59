"""``ddc control`` — the G1 LowCmd loop over Zenoh (against a sim worker or the robot's bridge)."""

from __future__ import annotations

from typing import Any

from ddc.controller.config import ControlCfg


def _check(cfg: ControlCfg) -> None:
    from ddc.controller.policies import load_policy

    load_policy(cfg.policy)  # fail fast, before any session: a bad ONNX contract is a clear error


def _run(cfg: ControlCfg, session: Any) -> Any:
    from ddc.controller.node import run

    return run(cfg, session)


def main(argv: list[str] | None = None) -> int:
    from ddc.runtime.role import role_main

    return role_main(
        argv,
        prog="ddc control",
        description="The G1 LowCmd loop: waits for a valid LowState, copies mode_machine, ramps to the default "
        "pose, holds, runs the policy on an explicit start (operator `start` or --autostart), and goes to "
        "damping on faults (stale state, NaN/Inf, tilt > 1 rad).",
        cfg_cls=ControlCfg,
        run=_run,
        check=_check,
    )
