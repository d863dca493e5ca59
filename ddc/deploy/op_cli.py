"""``ddc op`` — operator commands to a running robot stack over Zenoh (the ``operator`` role).

    ddc op start | stop | damp | estop | band-on | band-off | reset | shutdown   [--robot g1]
    ddc op keys        keyboard: s start, x stop, d damp, SPACE or e e-stop, b/B band off/on, q quit

``estop`` latches damping in the bridge (see ``ddc.deploy.bridge``); ``damp`` sends the controller to
damping until the next ``start``. In a secured stack run it with the operator certificate
(``--zenoh-config <security folder>/operator.json5``): no other role may publish operator commands.
"""

from __future__ import annotations

import argparse
import getpass
import sys
import time
from typing import Any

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


def main(argv: list[str] | None = None) -> int:
    from ddc.runtime.session import add_zenoh_args, open_session, zenoh_cfg_from_args

    parser = argparse.ArgumentParser(prog="ddc op", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("action", choices=(*ACTIONS, "keys"), help="what to send (keys: keyboard mode)")
    parser.add_argument("--robot", default="g1", help="robot name in the topic keys (default: g1)")
    parser.add_argument("--source", default="", help="who sends it, for the logs (default: the user name)")
    add_zenoh_args(parser)
    args = parser.parse_args(argv)
    source = args.source or f"ddc op ({getpass.getuser()})"
    with open_session(zenoh_cfg_from_args(args)) as session:
        if args.action == "keys":
            return _keys(session, args.robot, source)
        send(session, args.robot, args.action, source)
    print(f"sent {args.action} to {args.robot}")
    return 0
