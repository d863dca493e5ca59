"""``ddc control`` — the G1 LowCmd loop over Zenoh (against a sim worker or the robot's bridge)."""

from __future__ import annotations

import argparse
import logging
import sys

from ddc.cfgcli import add_config_args, config_from_args
from ddc.controller.config import ControlCfg


def build_parser() -> argparse.ArgumentParser:
    from ddc.runtime.session import add_zenoh_args

    parser = argparse.ArgumentParser(
        prog="ddc control",
        description="The G1 LowCmd loop: waits for a valid LowState, copies mode_machine, ramps to the "
        "default pose, holds, runs the policy on an explicit start (operator `start` or --autostart), "
        "and goes to damping on faults (stale state, NaN/Inf, tilt > 1 rad).",
    )
    add_config_args(parser, ControlCfg)
    add_zenoh_args(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        cfg = config_from_args(ControlCfg, args)
        from ddc.controller.policies import load_policy

        load_policy(cfg.policy)  # fail fast, before any session: a bad ONNX contract is a clear error
    except (ValueError, FileNotFoundError) as exc:
        print(f"ddc control: {exc}", file=sys.stderr)
        return 2
    from ddc.controller.node import run
    from ddc.runtime.session import open_session, zenoh_cfg_from_args

    with open_session(zenoh_cfg_from_args(args)) as session:
        stats = run(cfg, session)
    print(stats.summary(), flush=True)
    return 0
