"""``ddc sim`` — a MuJoCo sim worker over Zenoh (realtime or lockstep)."""

from __future__ import annotations

import argparse
import logging
import sys

from ddc.cfgcli import add_config_args, config_from_args
from ddc.sim_worker.config import SimCfg


def build_parser() -> argparse.ArgumentParser:
    from ddc.runtime.session import add_zenoh_args

    parser = argparse.ArgumentParser(
        prog="ddc sim",
        description="MuJoCo sim worker playing the G1 behind LowCmd/LowState over Zenoh. "
        "realtime: like the robot (500 Hz LowState, CRC and mode_machine checks, damping when the "
        "controller is silent); lockstep: K envs, one control tick per command batch, deterministic.",
    )
    add_config_args(parser, SimCfg)
    add_zenoh_args(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        cfg = config_from_args(SimCfg, args)
    except ValueError as exc:
        print(f"ddc sim: {exc}", file=sys.stderr)
        return 2
    from ddc.runtime.session import open_session, zenoh_cfg_from_args
    from ddc.sim_worker.node import run

    with open_session(zenoh_cfg_from_args(args)) as session:
        stats = run(cfg, session)
    print(stats.summary(), flush=True)
    return 0
