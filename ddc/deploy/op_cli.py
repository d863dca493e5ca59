"""``ddc op`` — operator commands to a running robot stack over Zenoh (the ``operator`` role).

    ddc op start | stop | damp | estop | band-on | band-off | reset | shutdown   [--robot g1]
    ddc op keys        keyboard: s start, x stop, d damp, SPACE or e e-stop, b/B band off/on, q quit

``estop`` latches damping in the bridge (see ``ddc.deploy.bridge``) and in the controller (until
``reset``); ``damp`` sends the controller to damping until the next ``start``; ``reset`` also clears the
controller's latched faults and refused starts (then it ramps and holds). In a secured stack run it
with the operator certificate (``--zenoh.config-file <security folder>/operator.json5``): no other role
may publish operator commands.
"""

from __future__ import annotations

import getpass
import sys
import time
from dataclasses import dataclass
from typing import Annotated, Any

from ddc import verbs

ACTIONS = ("start", "stop", "damp", "estop", "band-on", "band-off", "reset", "shutdown")
"""Command-line spellings of the operator actions (``band-on`` is the message's ``band_on``)."""
KEYS = {"s": "start", "x": "stop", "d": "damp", " ": "estop", "e": "estop", "b": "band_off", "B": "band_on"}
"""Keyboard mode: key -> action."""


def send(session: Any, robot: str, action: str, source: str) -> None:
    """Publish one `Operator` message to ``robot``."""
    from ddc.runtime.topics import Node
    from ddc.schemas.messages import Operator

    node = Node(session, robot=robot)
    try:
        node.publish("operator", Operator(action=action.replace("-", "_"), source=source))  # type: ignore[arg-type]
        time.sleep(0.2)  # let it leave before the session closes
    finally:
        node.close()


def _keys(session: Any, robot: str, source: str) -> int:
    import termios
    import tty

    if not sys.stdin.isatty():
        print("ddc op keys needs a terminal", file=sys.stderr)
        return 2
    print("keys: " + ", ".join(f"{'SPACE' if k == ' ' else k} {a}" for k, a in KEYS.items()) + ", q quit")
    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        while True:
            ch = sys.stdin.read(1)
            if ch in ("q", "\x03", ""):
                return 0
            action = KEYS.get(ch)
            if action:
                send(session, robot, action, source)
                print(f"-> {action}", flush=True)
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


@dataclass(frozen=True, kw_only=True)
class OpCfg:
    """An operator command to a running robot stack."""

    action: Annotated[str, verbs.POSITIONAL, verbs.DOC_DEFAULT] = ""
    """What to send: start, stop, damp, estop, band-on, band-off, reset, shutdown, or keys (keyboard mode)."""
    robot: str = "g1"
    """Robot name in the topic keys."""
    source: Annotated[str, verbs.DOC_DEFAULT] = ""
    """Who sends it, for the logs (default: the user name)."""


def parse(argv: list[str]) -> Any:
    """The parsed command line (`runtime.role.RoleArgs` of `OpCfg`); raises `verbs.UsageError`."""
    from ddc.runtime.role import parse_role

    args = parse_role(OpCfg, argv, prog="ddc op", description=__doc__ or "")
    if args.cfg.action not in (*ACTIONS, "keys"):
        raise verbs.UsageError(f"name the action to send: one of {', '.join(ACTIONS)}, or keys", prog="ddc op")
    return args


@verbs.entry("ddc op")
def main(argv: list[str]) -> int:
    from ddc.runtime.session import open_session

    args = parse(argv)
    cfg = args.cfg
    source = cfg.source or f"ddc op ({getpass.getuser()})"
    with open_session(args.zenoh) as session:
        if cfg.action == "keys":
            return _keys(session, cfg.robot, source)
        send(session, cfg.robot, cfg.action, source)
    print(f"sent {cfg.action} to {cfg.robot}")
    return 0
