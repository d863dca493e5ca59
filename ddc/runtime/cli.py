"""``ddc launch STACK.toml``: parse the command line and hand over to :mod:`ddc.runtime.launcher`."""

from __future__ import annotations

import pathlib
import sys
from dataclasses import dataclass, field
from typing import Annotated

from ddc import verbs
from ddc.runtime.launcher import EXIT_BAD_STACK, LaunchCfg, run, run_router
from ddc.runtime.stack import StackError, load_stack

PROG = "ddc launch"
DESCRIPTION = """\
Start every role of a stack file as its own process, supervise, stop cleanly.

exit codes: 0 clean (roles completed, or stopped by Ctrl-C / SIGTERM / --duration and exited in time); \
1 a required role or the router failed for good; 2 bad stack file, bad wiring (e.g. message-type mismatch on \
a topic), a role command line that does not parse (--check) or a bad command line; 3 no failure, but some \
process had to be SIGKILLed after the grace period.

router only: `ddc launch --router-only [--router-endpoint tcp/127.0.0.1:7447]` runs the rendezvous router \
that roles started by hand connect to (DDC_ZENOH_CONNECT, default tcp/127.0.0.1:7447)."""


@dataclass(frozen=True, kw_only=True)
class LaunchArgs:
    """``ddc launch``'s command line."""

    stack: Annotated[pathlib.Path | None, verbs.POSITIONAL, verbs.OPT_STACK] = None
    """Stack TOML file (see stacks/)."""
    launch: Annotated[LaunchCfg, verbs.FLATTEN] = field(default_factory=LaunchCfg)
    """How to launch it."""


def parse(argv: list[str]) -> LaunchArgs:
    """The parsed command line; raises `verbs.UsageError`."""
    return verbs.parse(LaunchArgs, argv, prog=PROG, description=DESCRIPTION)


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    """Entry point of ``ddc launch``; returns the exit code."""
    try:
        args = parse(argv)
    except verbs.UsageError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_STACK
    cfg = args.launch
    if cfg.router_only:
        if cfg.router_config is not None and not cfg.router_config.is_file():
            print(f"{PROG}: error: router config {cfg.router_config} does not exist", file=sys.stderr)
            return EXIT_BAD_STACK
        return run_router(cfg.router_endpoint, config_file=cfg.router_config)
    if args.stack is None:
        print(f"{PROG}: error: a stack file is required (or --router-only); see {PROG} --help", file=sys.stderr)
        return EXIT_BAD_STACK
    try:
        stack = load_stack(args.stack)
    except StackError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_STACK
    return run(cfg, stack)


if __name__ == "__main__":
    sys.exit(main())
