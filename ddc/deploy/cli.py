"""``ddc bridge`` — the robot's DDS topics (rt/lowstate, rt/lowcmd) to Zenoh and back."""

from __future__ import annotations

from typing import Any

from ddc.deploy.bridge import BridgeCfg


def _run(cfg: BridgeCfg, session: Any) -> Any:
    from ddc.deploy.bridge import run

    return run(cfg, session)


def main(argv: list[str] | None = None) -> int:
    from ddc.runtime.role import role_main

    return role_main(
        argv,
        prog="ddc bridge",
        description="Bridge a G1 (or a simulator speaking its protocol) to the project: DDS rt/lowstate -> Zenoh "
        "ddc/<robot>/lowstate (CRC, mode_machine, values and freshness checked) and Zenoh ddc/<robot>/lowcmd -> "
        "DDS rt/lowcmd (mode_machine echo checked, CRC computed); every drop counted with its reason.",
        cfg_cls=BridgeCfg,
        run=_run,
    )
