"""``ddc launch`` end to end: real processes, real Zenoh on loopback, real signals.

Every stack runs on its own free router port, so these tests may run in parallel with each other and
with anything else. Waits poll generously (a loaded 2-core box is slow); nothing asserts on speed.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import pytest

from tests.e2e.stackutil import wait_until

pytestmark = pytest.mark.e2e

REPO = pathlib.Path(__file__).resolve().parents[2]
ROLES = pathlib.Path(__file__).resolve().with_name("launcher_roles.py")


def is_alive(pid: int) -> bool:
    """Running (zombies count as dead: nobody may reap them in a container without an init)."""
    try:
        stat = pathlib.Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    state = stat.rsplit(")", 1)[1].split()[0]
    return state not in ("Z", "X")


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str | list):
        return json.dumps(v)  # JSON strings/arrays of strings are valid TOML
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def write_stack(
    path: pathlib.Path, roles: list[dict[str, Any]], *, router: bool = True, **top: Any
) -> pathlib.Path:
    lines = [f"{k} = {toml_value(v)}" for k, v in {"name": path.stem, **top}.items()]
    lines += ["[zenoh]", f"router = {toml_value(router)}", 'endpoint = "tcp/127.0.0.1:0"']
    for r in roles:
        lines.append("[[role]]")
        lines += [f"{k} = {toml_value(v)}" for k, v in r.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def helper(role: str, out: pathlib.Path, *extra: str) -> list[str]:
    return ["python", str(ROLES), role, "--out", str(out), *extra]


class Launch:
    """One ``python -m ddc launch`` process with its output in a file."""

    def __init__(self, stack: pathlib.Path, *args: str) -> None:
        self.log = stack.with_suffix(".log")
        self._log_file = self.log.open("wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ddc", "launch", str(stack), *args],
            cwd=REPO,
            stdin=subprocess.DEVNULL,
            stdout=self._log_file,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    @property
    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def wait(self, timeout_s: float = 60.0) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"launcher still running after {timeout_s} s; output:\n{self.output}")

    def started_pids(self) -> dict[str, int]:
        """role -> pid of its latest start, from the launcher's own log lines."""
        return {m[0]: int(m[1]) for m in re.findall(r"started '([\w.-]+)' pid (\d+)", self.output)}

    def watchdog_pid(self) -> int | None:
        m = re.search(r"watchdog pid (\d+)", self.output)
        return int(m.group(1)) if m else None

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        self._log_file.close()


@pytest.fixture
def launches() -> Iterator[list[Launch]]:
    """Launches started by a test; anything left behind is SIGKILLed afterwards, pass or fail."""
    started: list[Launch] = []
    yield started
    for launch in started:
        pids = list(launch.started_pids().values())
        launch.close()
        for pid in pids:
            if is_alive(pid):
                os.kill(pid, signal.SIGKILL)


def recorded_pids(out: pathlib.Path) -> list[int]:
    return [int(x) for f in out.glob("pids.*") if not f.name.endswith(".tmp") for x in f.read_text().split()]


def assert_all_dead(pids: list[int], what: str, output: str) -> None:
    assert wait_until(lambda: not any(is_alive(p) for p in pids), timeout_s=20.0), (
        f"{what} still alive: {[p for p in pids if is_alive(p)]}\n{output}"
    )


# ---------------------------------------------------------------------------------------------


def test_two_roles_exchange_messages_both_ways(tmp_path: pathlib.Path, launches: list[Launch]) -> None:
    stack = write_stack(
        tmp_path / "pingpong.toml",
        [
            {
                "name": "sim",
                "argv": helper("sim", tmp_path),
                "publishes": ["lowstate:LowState"],
                "subscribes": ["lowcmd:LowCmd"],
            },
            {
                "name": "ctrl",
                "argv": helper("ctrl", tmp_path),
                "required": False,
                "publishes": ["lowcmd:LowCmd"],
                "subscribes": ["lowstate:LowState"],
            },
        ],
    )
    launch = Launch(stack)
    launches.append(launch)
    rc = launch.wait()
    out = launch.output
    assert rc == 0, out
    assert (tmp_path / "ctrl.ok").exists(), out  # sim -> ctrl (LowState)
    assert (tmp_path / "sim.ok").exists(), out  # ctrl -> sim (LowCmd): sim exits 0 only then
    assert "[sim] sim: command received" in out
    assert "[ctrl] ctrl: stopped" in out  # stopped by the launcher once the required sim completed
    assert re.search(r"sim\s+\d+\s+1\s+0\s+0\s+completed", out), out
    assert re.search(r"ctrl\s+\d+\s+1\s+0\s+\S+\s+stopped", out), out
    assert_all_dead(list(launch.started_pids().values()), "roles", out)


def test_on_failure_restarts_up_to_max_restarts(tmp_path: pathlib.Path, launches: list[Launch]) -> None:
    stack = write_stack(
        tmp_path / "crashy.toml",
        [
            {
                "name": "crash",
                "argv": helper("crash", tmp_path, "--code", "3"),
                "restart": "on-failure",
                "max_restarts": 2,
                "backoff_s": 0.05,
            }
        ],
        router=False,
    )
    launch = Launch(stack)
    launches.append(launch)
    rc = launch.wait()
    out = launch.output
    assert rc == 1, out  # a required role failed for good
    assert len((tmp_path / "starts").read_text().split()) == 3, out  # first start + 2 restarts
    assert "restart 2/2" in out and "no restarts left" in out
    assert "[crash] crash: exiting with 3" in out
    assert re.search(r"crash\s+\d+\s+3\s+2\s+3\s+failed", out), out


def test_always_restarts_a_clean_exit_and_optional_roles_do_not_stop_the_stack(
    tmp_path: pathlib.Path, launches: list[Launch]
) -> None:
    stack = write_stack(
        tmp_path / "always.toml",
        [
            {
                "name": "flaky",
                "argv": helper("crash", tmp_path, "--code", "0"),
                "restart": "always",
                "max_restarts": 1,
                "backoff_s": 0.05,
                "required": False,
            },
            {"name": "steady", "argv": helper("tree", tmp_path / "steady"), "required": True},
        ],
        router=False,
    )
    (tmp_path / "steady").mkdir()
    launch = Launch(stack, "--duration", "3")
    launches.append(launch)
    rc = launch.wait()
    out = launch.output
    assert rc == 0, out
    assert len((tmp_path / "starts").read_text().split()) == 2, out
    assert re.search(r"flaky\s+\d+\s+2\s+1\s+0\s+completed", out), out
    assert "--duration 3 s elapsed" in out


def _tree_stack(tmp_path: pathlib.Path, **tree_opts: Any) -> pathlib.Path:
    return write_stack(
        tmp_path / "tree.toml",
        [
            {"name": "tree1", "argv": helper("tree", tmp_path), **tree_opts},
            {"name": "tree2", "argv": helper("tree", tmp_path), **tree_opts},
            {"name": "ctrl", "argv": helper("ctrl", tmp_path), "required": False},
        ],
        grace_s=5.0,
    )


def _wait_for_tree(launch: Launch, tmp_path: pathlib.Path) -> list[int]:
    assert wait_until(lambda: len(recorded_pids(tmp_path)) == 4 and "router" in launch.started_pids()), (
        launch.output
    )
    assert wait_until(lambda: len(launch.started_pids()) == 4), launch.output
    pids = recorded_pids(tmp_path) + list(launch.started_pids().values())
    assert all(is_alive(p) for p in pids), launch.output
    return pids


def test_sigterm_stops_every_process_of_the_stack(tmp_path: pathlib.Path, launches: list[Launch]) -> None:
    launch = Launch(_tree_stack(tmp_path))
    launches.append(launch)
    pids = _wait_for_tree(launch, tmp_path)
    watchdog = launch.watchdog_pid()
    assert watchdog is not None and is_alive(watchdog)
    os.kill(launch.proc.pid, signal.SIGTERM)
    rc = launch.wait()
    out = launch.output
    assert rc == 0, out  # a clean shutdown after SIGTERM is a success
    assert "stopping: SIGTERM received" in out
    # the grandchildren ignore SIGINT: the launcher's sweep of each process group must get them
    assert_all_dead([*pids, watchdog], "processes of the stack", out)
    assert out.count(" stopped") >= 4, out  # router, tree1, tree2, ctrl


def test_sigkill_on_the_launcher_leaves_no_orphans(tmp_path: pathlib.Path, launches: list[Launch]) -> None:
    launch = Launch(_tree_stack(tmp_path))
    launches.append(launch)
    pids = _wait_for_tree(launch, tmp_path)
    watchdog = launch.watchdog_pid()
    assert watchdog is not None
    os.kill(launch.proc.pid, signal.SIGKILL)  # no handler runs: only pdeathsig and the watchdog remain
    launch.proc.wait()
    assert_all_dead([*pids, watchdog], "processes of the stack", launch.output)


def test_pdeathsig_kills_the_roles_without_the_watchdog(
    tmp_path: pathlib.Path, launches: list[Launch]
) -> None:
    launch = Launch(_tree_stack(tmp_path), "--no-watchdog")
    launches.append(launch)
    _wait_for_tree(launch, tmp_path)
    assert launch.watchdog_pid() is None
    children = list(launch.started_pids().values())  # router and roles, the launcher's own children
    os.kill(launch.proc.pid, signal.SIGKILL)
    launch.proc.wait()
    assert_all_dead(children, "direct children", launch.output)
    for pid in recorded_pids(tmp_path):  # grandchildren: only the watchdog would have got them
        if is_alive(pid):
            os.kill(pid, signal.SIGKILL)


def test_a_role_that_ignores_its_stop_signal_is_killed(
    tmp_path: pathlib.Path, launches: list[Launch]
) -> None:
    stack = write_stack(
        tmp_path / "stubborn.toml",
        [{"name": "stubborn", "argv": helper("tree", tmp_path, "--ignore-stop")}],
        router=False,
        grace_s=0.5,
    )
    launch = Launch(stack)
    launches.append(launch)
    assert wait_until(lambda: len(recorded_pids(tmp_path)) == 2), launch.output
    pids = recorded_pids(tmp_path)
    os.kill(launch.proc.pid, signal.SIGINT)
    rc = launch.wait()
    out = launch.output
    assert rc == 3, out  # nothing failed, but the stop was not clean
    assert "still running after 0.5 s: SIGKILL" in out
    assert re.search(r"stubborn\s+\d+\s+1\s+0\s+SIGKILL\s+killed", out), out
    assert_all_dead(pids, "stubborn role and its grandchild", out)


def test_mismatched_stack_is_refused_with_exit_code_2(tmp_path: pathlib.Path, launches: list[Launch]) -> None:
    stack = write_stack(
        tmp_path / "mismatch.toml",
        [
            {"name": "sim", "argv": helper("sim", tmp_path), "publishes": ["lowstate:LowState"]},
            {"name": "control", "argv": helper("ctrl", tmp_path), "subscribes": ["lowstate:LowStateBatch"]},
        ],
    )
    launch = Launch(stack)
    launches.append(launch)
    rc = launch.wait()
    out = launch.output
    assert rc == 2, out
    assert re.search(r"topic 'lowstate'.*LowStateBatch.*LowState\b", out), out
    assert "started" not in out and not (tmp_path / "ctrl.ok").exists()


def test_router_only_serves_roles_started_by_hand(tmp_path: pathlib.Path) -> None:
    from ddc.runtime.session import ENV_CONNECT, free_tcp_endpoint, probe_endpoint

    endpoint = free_tcp_endpoint()
    router = subprocess.Popen(
        [sys.executable, "-m", "ddc", "launch", "--router-only", "--router-endpoint", endpoint],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    env = {**os.environ, ENV_CONNECT: endpoint, "PYTHONPATH": str(REPO)}
    roles: list[subprocess.Popen[bytes]] = []
    try:
        assert wait_until(lambda: probe_endpoint(endpoint) or router.poll() is not None), (
            "router never listened"
        )
        assert router.poll() is None
        roles = [
            subprocess.Popen(
                [sys.executable, str(ROLES), name, "--out", str(tmp_path)], env=env, start_new_session=True
            )
            for name in ("ctrl", "sim")
        ]
        assert roles[1].wait(timeout=60) == 0  # sim got a LowCmd back through the router-found peer
        assert (tmp_path / "ctrl.ok").exists()
        roles[0].send_signal(signal.SIGINT)
        assert roles[0].wait(timeout=60) == 0
        router.send_signal(signal.SIGINT)
        assert router.wait(timeout=60) == 0
        assert b"listening on " + endpoint.encode() in (router.stdout.read() if router.stdout else b"")
    finally:
        for p in [*roles, router]:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_a_program_that_cannot_start_fails_the_stack(tmp_path: pathlib.Path, launches: list[Launch]) -> None:
    stack = write_stack(
        tmp_path / "missing.toml",
        [
            {
                "name": "ghost",
                "argv": [str(tmp_path / "no-such-program")],
                "restart": "on-failure",
                "max_restarts": 1,
                "backoff_s": 0.05,
            }
        ],
        router=False,
    )
    launch = Launch(stack)
    launches.append(launch)
    rc = launch.wait()
    out = launch.output
    assert rc == 1, out
    assert out.count("could not start") == 2, out
    assert re.search(r"ghost\s+-\s+2\s+1\s+127\s+failed", out), out
