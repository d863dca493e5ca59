"""``ddc control`` — the G1 LowCmd loop over Zenoh (against a sim worker or the robot's bridge)."""

from __future__ import annotations

from typing import Any

from ddc import verbs
from ddc.controller.config import ControlCfg

PROG = "ddc control"
DESCRIPTION = ("The G1 LowCmd loop: waits for a valid LowState, copies mode_machine, ramps to the default pose, "
               "holds, runs the policy on an explicit start (operator `start` or --autostart), and goes to damping "
               "on faults (stale state, NaN/Inf, tilt beyond --safety.max-tilt).")


def _check(cfg: ControlCfg) -> None:
    from ddc.controller.policies import load_policy

    load_policy(cfg.policy, balance=cfg.balance)  # fail fast, before any session: a bad ONNX contract is clear


def _run(cfg: ControlCfg, session: Any) -> Any:
    from ddc.controller.node import run

    return run(cfg, session)


def _argv(argv: list[str] | None) -> list[str] | None:
    from ddc.controller.noise import expand_noise_flags

    try:
        return None if argv is None else expand_noise_flags(argv)
    except ValueError as exc:
        raise verbs.UsageError(str(exc), prog=PROG) from None


def parse(argv: list[str]) -> Any:
    """The parsed command line (`runtime.role.RoleArgs` of `ControlCfg`); raises `verbs.UsageError`."""
    from ddc.runtime.role import parse_role

    return parse_role(ControlCfg, _argv(argv), prog=PROG, description=DESCRIPTION)


def main(argv: list[str] | None = None) -> int:
    from ddc.runtime.role import role_main

    return verbs.guard(PROG, lambda: role_main(_argv(argv), prog=PROG, description=DESCRIPTION, cfg_cls=ControlCfg,
                                               run=_run, check=_check))
