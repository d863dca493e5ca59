"""Start and stop one ``ddc <role>`` OS process wired to a Zenoh router — what tools and tests do when they
own a small stack themselves (the bench, the scorer's trial runner and workers, end-to-end tests). Stacks
described in a file go through ``ddc launch`` instead, which adds supervision and restarts.

A spawned role dies with its parent, however the parent dies (SIGKILL included): `spawn_role` passes the
parent's pid in ``DDC_PARENT_PID``, and the child's ``ddc`` entry point (`watch_parent`) takes it out of
its environment (so its own children get their own, not its) and watches it; once the parent is gone the
child SIGKILLs its own process group — itself and everything it started in that group. A child that
spawned roles itself (a scoring worker's sim and controller) is their parent in turn, so whole trees go.
A parent-death signal (``PR_SET_PDEATHSIG``) is not used here because Linux sends it when the spawning
*thread* ends, and roles are spawned from worker threads that end long before the process does."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, MutableMapping, Sequence
from typing import IO, Any

from ddc.runtime.session import ENV_CONNECT, ENV_LISTEN, ENV_MODE

LOOPBACK_LISTEN = "tcp/127.0.0.1:0"
ENV_PARENT_PID = "DDC_PARENT_PID"
"""Set by `spawn_role` to the spawning process's pid; read (and removed) by `watch_parent`."""
PARENT_POLL_S = 0.2
"""How often a spawned role checks that its parent is alive."""


def peer_env(endpoint: str, *, listen: str = LOOPBACK_LISTEN, base: Mapping[str, str] | None = None,
             extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` (default: this process's environment) with the peer wiring: connect to ``endpoint``, listen on
    ``listen`` (a free loopback port by default), unbuffered output, then ``extra``."""
    env = dict(os.environ if base is None else base)
    env.update({ENV_CONNECT: endpoint, ENV_LISTEN: listen, ENV_MODE: "peer", "PYTHONUNBUFFERED": "1",
                ENV_PARENT_PID: str(os.getpid())})
    env.update(extra or {})
    return env


def spawn_role(args: Sequence[str], endpoint: str, *, stdout: int | IO[Any] | None = subprocess.DEVNULL,
               stderr: int | IO[Any] | None = subprocess.STDOUT, text: bool = False,
               env: Mapping[str, str] | None = None) -> subprocess.Popen[Any]:
    """``python -m ddc ARGS...`` as a peer of the router at ``endpoint``, in its own process group (so
    `stop_role` reaches its children too). ``env`` adds variables to `peer_env`'s."""
    return subprocess.Popen([sys.executable, "-m", "ddc", *args], env=peer_env(endpoint, extra=env),
                            stdin=subprocess.DEVNULL, stdout=stdout, stderr=stderr, text=text,
                            start_new_session=True)


def stop_role(proc: subprocess.Popen[Any], timeout_s: float = 20.0) -> int:
    """SIGTERM to the process group, SIGKILL if it has not exited after ``timeout_s``; the exit code."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        return proc.wait(timeout=10.0)


def kill_role(proc: subprocess.Popen[Any], sig: int = signal.SIGKILL, timeout_s: float = 30.0) -> int:
    """Send ``sig`` to the process group at once (a crash, for fault tests); the exit code."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, sig)
    return proc.wait(timeout=timeout_s)


def watch_parent(environ: MutableMapping[str, str] | None = None) -> threading.Thread | None:
    """If this process was started by `spawn_role`, watch that parent from a daemon thread and SIGKILL this
    process group when it is gone. Removes ``DDC_PARENT_PID`` from ``environ`` (default ``os.environ``),
    so children of this process do not watch the wrong parent. None when there is nothing to watch."""
    environ = os.environ if environ is None else environ
    value = environ.pop(ENV_PARENT_PID, None)
    if not value or not value.isdigit():
        return None
    parent = int(value)

    def gone() -> bool:
        return os.getppid() != parent  # reparented: the parent exited, however it died

    if gone():  # died before we got here
        _kill_own_group()
    thread = threading.Thread(target=_watch, args=(gone,), name="ddc-parent-watch", daemon=True)
    thread.start()
    return thread


def _watch(gone: Callable[[], bool]) -> None:
    while not gone():
        time.sleep(PARENT_POLL_S)
    _kill_own_group()


def _kill_own_group() -> None:
    pgid = os.getpgid(0)
    if pgid == os.getpid():  # our own group (spawn_role's new session): take our children with us
        os.killpg(pgid, signal.SIGKILL)
    os.kill(os.getpid(), signal.SIGKILL)
