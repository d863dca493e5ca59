"""Tiny roles for the launcher end-to-end tests, run as ``python launcher_roles.py <role> ...``.

They stand in for the real sim / controller so the launcher tests depend on nothing but
``ddc.runtime``: ``sim`` and ``ctrl`` exchange ``LowState``/``LowCmd``-named messages over real Zenoh
through :class:`ddc.runtime.Node` with a small JSON codec (the real msgpack codec is tested on its own);
``crash`` exits with a code; ``tree`` spawns a grandchild and records both PIDs.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

if __package__ in (None, ""):  # run as a script: make the project's ``tests`` package importable
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))

from tests.support.fake_wire import FakeLowCmd, FakeLowState, JsonCodec


def _write(path: pathlib.Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)  # readers never see a half-written file


def _stop_event() -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def sim(out: pathlib.Path, robot: str) -> int:
    """Publish states until a command echoing one of them comes back; then exit 0."""
    from ddc.runtime import Node, open_session

    stop = _stop_event()
    got = threading.Event()
    with open_session() as session, Node(session, robot=robot, codec=JsonCodec()) as node:
        node.subscribe("lowcmd", lambda cmd: (_write(out / "sim.ok", str(cmd.tick)), got.set()))
        tick = 0
        while not stop.is_set() and not got.is_set():
            node.publish("lowstate", FakeLowState(tick=tick))
            tick += 1
            time.sleep(0.02)
    print(f"sim: command received after {tick} states", flush=True)
    return 0 if got.is_set() else 1


def ctrl(out: pathlib.Path, robot: str) -> int:
    """Answer every state with a command of the same tick until stopped."""
    from ddc.runtime import Node, open_session

    stop = _stop_event()
    with open_session() as session, Node(session, robot=robot, codec=JsonCodec()) as node:

        def on_state(state: FakeLowState) -> None:
            if not (out / "ctrl.ok").exists():
                _write(out / "ctrl.ok", str(state.tick))
            node.publish("lowcmd", FakeLowCmd(tick=state.tick))

        node.subscribe("lowstate", on_state)
        node.declare_alive("ctrl", "0")
        stop.wait()
    print("ctrl: stopped", flush=True)
    return 0


def crash(out: pathlib.Path, code: int) -> int:
    """Record one start, then fail."""
    with (out / "starts").open("a") as f:
        f.write(f"{os.getpid()}\n")
    print(f"crash: exiting with {code}", file=sys.stderr, flush=True)
    return code


def tree(out: pathlib.Path, ignore_stop: bool) -> int:
    """Spawn a grandchild, record both PIDs, wait (forever if told to ignore SIGINT/SIGTERM)."""
    if ignore_stop:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        stop = threading.Event()
    else:
        stop = _stop_event()
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\ntime.sleep(600)",
        ]
    )
    _write(out / f"pids.{os.getpid()}", f"{os.getpid()}\n{child.pid}\n")
    print(f"tree: role {os.getpid()} grandchild {child.pid}", flush=True)
    stop.wait()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("role", choices=("sim", "ctrl", "crash", "tree"))
    parser.add_argument("--out", type=pathlib.Path, required=True)
    parser.add_argument("--robot", default="g1")
    parser.add_argument("--code", type=int, default=3)
    parser.add_argument("--ignore-stop", action="store_true")
    args = parser.parse_args(argv)
    if args.role == "sim":
        return sim(args.out, args.robot)
    if args.role == "ctrl":
        return ctrl(args.out, args.robot)
    if args.role == "crash":
        return crash(args.out, args.code)
    return tree(args.out, args.ignore_stop)


if __name__ == "__main__":
    sys.exit(main())
