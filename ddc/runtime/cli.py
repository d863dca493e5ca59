"""``ddc launch STACK.toml``: parse the command line and hand over to :mod:`ddc.runtime.launcher`."""

from __future__ import annotations

import argparse
import pathlib
import sys

from ddc.cfgcli import add_config_args, config_from_args
from ddc.runtime.launcher import EXIT_BAD_STACK, LaunchCfg, run, run_router
from ddc.runtime.stack import StackError, load_stack

_EPILOG = """\
exit codes:
  0  clean (roles completed, or were stopped by Ctrl-C / SIGTERM / --duration and exited in time)
  1  a required role or the router failed for good
  2  bad stack file, bad wiring (e.g. message-type mismatch on a topic) or bad command line
  3  no failure, but some process had to be SIGKILLed after the grace period

router only: `ddc launch --router-only [--router-endpoint tcp/127.0.0.1:7447]` runs the rendezvous
router that roles started by hand connect to (DDC_ZENOH_CONNECT, default tcp/127.0.0.1:7447).
"""


def build_parser() -> argparse.ArgumentParser:
    """The ``ddc launch`` argument parser (options from :class:`LaunchCfg`)."""
    parser = argparse.ArgumentParser(
        prog="ddc launch",
        description="Start every role of a stack file as its own process, supervise, stop cleanly.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("stack", nargs="?", type=pathlib.Path, help="stack TOML file (see stacks/)")
    add_config_args(parser, LaunchCfg)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ddc launch``; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(LaunchCfg, args)
    except ValueError as exc:
        print(f"ddc launch: error: {exc}", file=sys.stderr)
        return EXIT_BAD_STACK
    if cfg.router_only:
        if cfg.router_config is not None and not cfg.router_config.is_file():
            print(f"ddc launch: error: router config {cfg.router_config} does not exist", file=sys.stderr)
            return EXIT_BAD_STACK
        return run_router(cfg.router_endpoint, config_file=cfg.router_config)
    if args.stack is None:
        parser.print_usage(sys.stderr)
        print("ddc launch: error: a stack file is required (or --router-only)", file=sys.stderr)
        return EXIT_BAD_STACK
    try:
        stack = load_stack(args.stack)
    except StackError as exc:
        print(f"ddc launch: error: {exc}", file=sys.stderr)
        return EXIT_BAD_STACK
    return run(cfg, stack)


if __name__ == "__main__":
    sys.exit(main())
