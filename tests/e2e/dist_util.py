"""Helpers for the distributed-scoring e2e tests: a router in the test process, the coordinator and the
workers as real processes (``tests.e2e.dist_roles``), job sets, and a network namespace standing in for
a second machine."""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator, Sequence
from typing import Any

from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, start_router, wait_for_endpoint
from ddc.schemas.score import ScoreJob
from ddc.scorer.distributed import write_jobs
from tests.e2e.stackutil import WAIT_S, wait_until

REPO = pathlib.Path(__file__).resolve().parents[2]
EXECUTOR = "tests.support.dist_executor:execute"


def make_jobs(n: int, log: pathlib.Path, *, sleep_s: float = 0.05, jitter_s: float = 0.0,
              policy_hash: str = "p" * 16, config_hash: str = "c" * 12, seeds: int = 1) -> list[ScoreJob]:
    """``n`` clips x ``seeds`` seeds of one policy; each execution logs to ``log``."""
    payload = {"log": str(log), "sleep_s": sleep_s, "jitter_s": jitter_s}
    return [
        ScoreJob.create(policy_hash=policy_hash, policy="policies/test.onnx", clip_id=f"clip_{i:03d}", seed=s,
                        config_hash=config_hash, protocol="clean", payload=payload)
        for i in range(n)
        for s in range(seeds)
    ]


class Proc:
    """A role process with its output collected on a thread."""

    def __init__(self, name: str, argv: Sequence[str], env: dict[str, str]) -> None:
        self.name = name
        self.popen = subprocess.Popen(list(argv), cwd=REPO, env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True, start_new_session=True)
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(self.popen.stdout or []), daemon=True).start()

    @property
    def pid(self) -> int:
        return self.popen.pid

    def output(self) -> str:
        return f"--- {self.name} (rc {self.popen.poll()}) ---\n" + "".join(self.lines[-200:])

    def signal(self, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.popen.pid, sig)

    def wait(self, timeout: float = WAIT_S) -> int:
        return self.popen.wait(timeout=timeout)

    def stop(self, timeout: float = 20.0) -> None:
        if self.popen.poll() is None:
            self.signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.popen.wait(timeout=10)


class DistStack:
    """A router (listening on loopback, plus ``extra_listen``), and coordinator / worker processes."""

    def __init__(self, tmp: pathlib.Path, extra_listen: Sequence[str] = ()) -> None:
        self.tmp = tmp
        self.endpoint = free_tcp_endpoint()
        self.router = start_router(ZenohCfg(mode="router", listen=(self.endpoint, *extra_listen), connect=()))
        assert wait_for_endpoint(self.endpoint, 20.0)
        for ep in extra_listen:
            assert wait_for_endpoint(ep, 20.0), ep
        self.procs: list[Proc] = []

    def _env(self) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("DDC_ZENOH_")}
        env.update(PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
        return env

    def _role(self, name: str, role: str, args: Sequence[str], prefix: Sequence[str] = (),
              connect: str | None = None, mode: str = "peer", listen: str = "tcp/127.0.0.1:0",
              env: dict[str, str] | None = None) -> Proc:
        argv = [*prefix, sys.executable, "-m", "tests.e2e.dist_roles", role, *args,
                "--zenoh.mode", mode, "--zenoh.connect", connect or self.endpoint, "--log-level", "INFO"]
        if mode != "client":
            argv += ["--zenoh.listen", listen]
        proc = Proc(name, argv, {**self._env(), **(env or {})})
        self.procs.append(proc)
        return proc

    def coordinator(self, name: str, jobs: Sequence[ScoreJob], store: pathlib.Path, *args: str) -> Proc:
        jobs_file = self.tmp / f"{name}.jobs.jsonl"
        write_jobs(jobs_file, jobs)
        return self._role(name, "coordinator", ["--jobs", str(jobs_file), "--store", str(store),
                                                "--summary", str(self.summary_path(name)), "--no-progress",
                                                "--coordinator-id", name, *args])

    def summary_path(self, name: str) -> pathlib.Path:
        return self.tmp / f"{name}.summary.json"

    def summary(self, name: str) -> dict[str, Any]:
        return json.loads(self.summary_path(name).read_text())  # type: ignore[no-any-return]

    def worker(self, name: str, *args: str, executor: str = EXECUTOR, **role: Any) -> Proc:
        return self._role(name, "worker", ["--executor", executor, "--worker-id", name, "--heartbeat-s", "0.3",
                                           *args], **role)

    def wait_up(self, *workers: Proc, timeout_s: float = WAIT_S) -> None:
        """Wait until every worker has joined the network (it logs so right after its liveliness token)."""
        def all_up() -> bool:
            return all(f"scoring worker {w.name} up" in "".join(w.lines) for w in workers)

        assert wait_until(all_up, timeout_s), self.outputs()

    def outputs(self) -> str:
        return "\n".join(p.output() for p in self.procs)

    def close(self) -> None:
        for p in self.procs:
            p.stop()
        self.router.close()


@contextlib.contextmanager
def dist_stack(tmp: pathlib.Path, extra_listen: Sequence[str] = ()) -> Iterator[DistStack]:
    s = DistStack(tmp, extra_listen)
    try:
        yield s
    finally:
        s.close()


# --------------------------------------------------------------------------------------------
# A network namespace as a second machine
# --------------------------------------------------------------------------------------------


def netns_unavailable() -> str | None:
    """Why a test-made network namespace cannot be used here, or None if it can."""
    if os.geteuid() != 0:
        return "needs root to create a network namespace"
    if shutil.which("ip") is None:
        return "`ip` (iproute2) is not installed"
    probe = f"ddcprobe{os.getpid() % 100000}"
    try:
        made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"`ip netns add` failed: {exc}"
    if made.returncode != 0:
        return f"`ip netns add` failed: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True, timeout=10)
    return None


class NetNs:
    """A network namespace joined to this one by a veth pair on a private /30: ``host_ip`` here,
    ``ns_ip`` inside. Only addresses of that /30 are configured; nothing else is routed."""

    def __init__(self) -> None:
        tag = os.getpid() % 10000
        self.name = f"ddcscore{tag}"
        self.host_if, self.ns_if = f"ddsv{tag}a", f"ddsv{tag}b"
        third = 100 + tag % 150
        self.host_ip, self.ns_ip = f"10.210.{third}.1", f"10.210.{third}.2"
        self._made = False

    def _ip(self, *args: str) -> None:
        subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)

    def create(self) -> None:
        self._made = True
        self._ip("netns", "add", self.name)
        self._ip("link", "add", self.host_if, "type", "veth", "peer", "name", self.ns_if)
        self._ip("link", "set", self.ns_if, "netns", self.name)
        self._ip("addr", "add", f"{self.host_ip}/30", "dev", self.host_if)
        self._ip("link", "set", self.host_if, "up")
        self._ip("netns", "exec", self.name, "ip", "addr", "add", f"{self.ns_ip}/30", "dev", self.ns_if)
        self._ip("netns", "exec", self.name, "ip", "link", "set", self.ns_if, "up")
        self._ip("netns", "exec", self.name, "ip", "link", "set", "lo", "up")

    def exec_prefix(self) -> list[str]:
        return ["ip", "netns", "exec", self.name]

    def destroy(self) -> None:
        if not self._made:
            return
        for args in (("link", "del", self.host_if), ("netns", "del", self.name)):
            with contextlib.suppress(subprocess.SubprocessError, OSError):
                subprocess.run(["ip", *args], capture_output=True, timeout=10)
