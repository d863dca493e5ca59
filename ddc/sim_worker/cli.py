"""``ddc sim`` — a MuJoCo sim worker over Zenoh (realtime or lockstep)."""

from __future__ import annotations

from typing import Any

from ddc.sim_worker.config import SimCfg

PROG = "ddc sim"
DESCRIPTION = ("MuJoCo sim worker playing the G1 behind LowCmd/LowState over Zenoh. realtime: like the robot "
               "(500 Hz LowState, CRC and mode_machine checks, damping when the controller is silent); lockstep: "
               "K envs, one control tick per command batch, deterministic. --dds: the robot on its own DDS topics "
               "rt/lowstate / rt/lowcmd (for ddc bridge or Unitree SDK programs).")


def _run(cfg: SimCfg, session: Any) -> Any:
    if cfg.dds:
        from ddc.sim_worker.dds import run as run_dds

        return run_dds(cfg, session)
    from ddc.sim_worker.node import run

    return run(cfg, session)


def parse(argv: list[str]) -> Any:
    """The parsed command line (`runtime.role.RoleArgs` of `SimCfg`); raises `verbs.UsageError`."""
    from ddc.runtime.role import parse_role

    return parse_role(SimCfg, argv, prog=PROG, description=DESCRIPTION)


def _check(cfg: SimCfg) -> None:
    """A hosted MJCF (``--plant.mjcf``) is loaded and its names mapped before anything starts: a model
    that is not a G1 is a usage error in one line, not a traceback."""
    if cfg.plant.mjcf:
        from ddc.robot import plant
        from ddc.sim_worker.config import env_cfg

        plant.PlantIndex.of(plant.build_model(env_cfg(cfg).plant))


def main(argv: list[str] | None = None) -> int:
    from ddc.runtime.role import role_main

    return role_main(argv, prog=PROG, description=DESCRIPTION, cfg_cls=SimCfg, run=_run, check=_check)
