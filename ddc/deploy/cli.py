"""``ddc bridge`` — the robot's DDS topics (rt/lowstate, rt/lowcmd) to Zenoh and back."""

from __future__ import annotations

from typing import Any

from ddc.deploy.bridge import BridgeCfg


def _run(cfg: BridgeCfg, session: Any) -> Any:
    from ddc.deploy.bridge import run

    return run(cfg, session)


PROG = "ddc bridge"
DESCRIPTION = ("Bridge a G1 (or a simulator speaking its protocol) to the project: DDS rt/lowstate -> Zenoh "
               "ddc/<robot>/lowstate (CRC, mode_machine, values and freshness checked) and Zenoh ddc/<robot>/lowcmd "
               "-> DDS rt/lowcmd (mode_machine echo checked, CRC computed); every drop counted with its reason.")


def parse(argv: list[str]) -> Any:
    """The parsed command line (`runtime.role.RoleArgs` of `BridgeCfg`); raises `verbs.UsageError`."""
    from ddc.runtime.role import parse_role

    return parse_role(BridgeCfg, argv, prog=PROG, description=DESCRIPTION)


def main(argv: list[str] | None = None) -> int:
    from ddc.runtime.role import role_main

    return role_main(argv, prog=PROG, description=DESCRIPTION, cfg_cls=BridgeCfg, run=_run)
