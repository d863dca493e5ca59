"""Helpers for end-to-end tests: a router in the test process, roles as real OS processes, and a
typed Zenoh node for the test itself to drive and observe them."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, open_session, start_router, wait_for_endpoint
from ddc.runtime.spawn import kill_role, spawn_role, stop_role
from ddc.runtime.topics import Node

WAIT_S = 60.0


def wait_until(cond: Callable[[], bool], timeout_s: float = WAIT_S, poll_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(poll_s)
    return cond()


class Stack:
    """A router on a free port, role processes connected to it, and a test node."""

    def __init__(self) -> None:
        self.endpoint = free_tcp_endpoint()
        self.router = start_router(self.endpoint)
        assert wait_for_endpoint(self.endpoint, 20.0)
        self.session = open_session(ZenohCfg(connect=(self.endpoint,)))
        self.procs: dict[str, subprocess.Popen[str]] = {}
        self.outputs: dict[str, list[str]] = {}

    def node(self, robot: str) -> Node:
        return Node(self.session, robot=robot)

    def start(self, name: str, *args: str) -> subprocess.Popen[str]:
        proc = spawn_role(args, self.endpoint, stdout=subprocess.PIPE, text=True)
        lines: list[str] = []
        self.outputs[name] = lines
        threading.Thread(target=lambda: lines.extend(proc.stdout or []), daemon=True).start()
        self.procs[name] = proc
        return proc

    def output(self, name: str) -> str:
        return "".join(self.outputs.get(name, []))

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        kill_role(self.procs[name], sig)

    def stop(self, name: str, timeout: float = 30.0) -> int:
        return stop_role(self.procs[name], timeout)

    def close(self) -> None:
        for name in list(self.procs):
            if self.procs[name].poll() is None:
                self.stop(name)
        self.session.close()
        self.router.close()


@contextlib.contextmanager
def stack() -> Iterator[Stack]:
    s = Stack()
    try:
        yield s
    finally:
        s.close()


class Latest:
    """Keeps the last message (and all of them, if asked) a subscription delivered."""

    def __init__(self, keep: bool = False) -> None:
        self.last: Any = None
        self.all: list[Any] = []
        self.keep = keep
        self.count = 0
        self.lock = threading.Lock()

    def __call__(self, msg: Any) -> None:
        with self.lock:
            self.last = msg
            self.count += 1
            if self.keep:
                self.all.append(msg)
