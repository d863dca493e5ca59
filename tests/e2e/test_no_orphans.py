"""No leaked processes: a ``ddc`` process that spawned roles is SIGKILLed (no chance to clean up) and, a few
seconds later, none of its children is left — they watch their parent and take their own process groups
with them. Tried on two trees: a plain Python parent that spawns a sim, and ``ddc bench loop``, whose
children are a real lockstep sim and controller."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.e2e


def _children(pid: int) -> list[int]:
    """The live ``python -m ddc ...`` children of ``pid`` (not helpers a library may run, e.g. ldconfig)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z" and b"ddc" in argv[:3]:
            out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait(cond: object, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():  # type: ignore[operator]
            return True
        time.sleep(0.1)
    return bool(cond())  # type: ignore[operator]


def _kill_and_check(parent: subprocess.Popen[str], children: list[int]) -> None:
    assert children and all(_alive(c) for c in children)
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=10)
    time.sleep(5.0)
    left = [c for c in children if _alive(c)]
    for c in left:  # do not leak them into the rest of the test run either
        os.killpg(c, signal.SIGKILL)
    assert not left, f"children {left} outlived their SIGKILLed parent by 5 s"


def test_a_spawned_role_dies_with_its_sigkilled_parent() -> None:
    code = ("import time\nfrom ddc.runtime.spawn import spawn_role\n"
            "p = spawn_role(['sim', '--mode', 'lockstep'], 'tcp/127.0.0.1:9')\n"
            "print(p.pid, flush=True)\ntime.sleep(300)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    child = int(parent.stdout.readline())
    assert _wait(lambda: _alive(child), 10.0)
    time.sleep(2.0)  # the child is past its imports and into its loop
    _kill_and_check(parent, [child])


def test_a_sigkilled_bench_leaves_no_sim_or_controller() -> None:
    parent = subprocess.Popen([sys.executable, "-m", "ddc", "bench", "loop", "--seconds", "60"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
    try:
        # its first stage: a realtime controller answering this process's LowStates for --seconds
        assert _wait(lambda: len(_children(parent.pid)) >= 1, 120.0), "bench loop spawned no role"
        children = _children(parent.pid)
        _kill_and_check(parent, children)
    finally:
        if parent.poll() is None:
            parent.kill()
