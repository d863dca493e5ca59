"""``ddc sim`` — a MuJoCo sim worker over Zenoh (realtime or lockstep)."""

from __future__ import annotations

from typing import Any

from ddc.sim_worker.config import SimCfg


def _run(cfg: SimCfg, session: Any) -> Any:
    if cfg.dds:
        from ddc.sim_worker.dds import run as run_dds

        return run_dds(cfg, session)
    from ddc.sim_worker.node import run

    return run(cfg, session)


def main(argv: list[str] | None = None) -> int:
    from ddc.runtime.role import role_main

    return role_main(
        argv,
        prog="ddc sim",
        description="MuJoCo sim worker playing the G1 behind LowCmd/LowState over Zenoh. realtime: like the "
        "robot (500 Hz LowState, CRC and mode_machine checks, damping when the controller is silent); "
        "lockstep: K envs, one control tick per command batch, deterministic. --dds: the robot on its own "
        "DDS topics rt/lowstate / rt/lowcmd (for ddc bridge or Unitree SDK programs).",
        cfg_cls=SimCfg,
        run=_run,
    )
