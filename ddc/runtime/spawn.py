"""Start and stop one ``ddc <role>`` OS process wired to a Zenoh router — what tools and tests do when they
own a small stack themselves (the bench, the scorer's trial runner and workers, end-to-end tests). Stacks
described in a file go through ``ddc launch`` instead, which adds supervision and restarts."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import Mapping, Sequence
from typing import IO, Any

from ddc.runtime.session import ENV_CONNECT, ENV_LISTEN, ENV_MODE

LOOPBACK_LISTEN = "tcp/127.0.0.1:0"


def peer_env(endpoint: str, *, listen: str = LOOPBACK_LISTEN, base: Mapping[str, str] | None = None,
             extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` (default: this process's environment) with the peer wiring: connect to ``endpoint``, listen on
    ``listen`` (a free loopback port by default), unbuffered output, then ``extra``."""
    env = dict(os.environ if base is None else base)
    env.update({ENV_CONNECT: endpoint, ENV_LISTEN: listen, ENV_MODE: "peer", "PYTHONUNBUFFERED": "1"})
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
