"""The role-spawning helper: the peer wiring it hands a child, and that stopping escalates to SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

from ddc.runtime.session import ENV_CONNECT, ENV_LISTEN, ENV_MODE, zenoh_cfg_from_env
from ddc.runtime.spawn import kill_role, peer_env, spawn_role, stop_role


def test_peer_env_wires_a_peer_to_the_router() -> None:
    env = peer_env("tcp/127.0.0.1:7001", base={"KEEP": "1", ENV_MODE: "router"}, extra={"X": "y"})
    assert env[ENV_CONNECT] == "tcp/127.0.0.1:7001" and env[ENV_MODE] == "peer"
    assert env["KEEP"] == "1" and env["X"] == "y" and env["PYTHONUNBUFFERED"] == "1"
    cfg = zenoh_cfg_from_env(env=env)
    assert cfg.mode == "peer" and cfg.connect == ("tcp/127.0.0.1:7001",) and cfg.listen == (env[ENV_LISTEN],)


def test_spawned_role_runs_the_ddc_entry_point() -> None:
    proc = spawn_role(["--help"], "tcp/127.0.0.1:7001", stdout=subprocess.PIPE, text=True)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0 and "score" in out


def _stubborn() -> subprocess.Popen[bytes]:
    code = ("import signal, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
            "print('ready', flush=True); time.sleep(120)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, start_new_session=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == b"ready"
    return proc


def test_stop_escalates_to_sigkill_when_sigterm_is_ignored() -> None:
    assert stop_role(_stubborn(), timeout_s=0.5) == -signal.SIGKILL


def test_stop_of_a_polite_process_is_sigterm_and_stopping_twice_is_harmless() -> None:
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"], start_new_session=True)
    assert stop_role(proc, timeout_s=20) == -signal.SIGTERM
    assert stop_role(proc) == -signal.SIGTERM
    assert kill_role(_stubborn(), signal.SIGKILL) == -signal.SIGKILL


def test_watch_parent_takes_the_pid_out_of_the_environment() -> None:
    from ddc.runtime.spawn import ENV_PARENT_PID, watch_parent

    assert peer_env("tcp/127.0.0.1:7001", base={})[ENV_PARENT_PID] == str(os.getpid())
    assert watch_parent({}) is None  # not spawned: nothing to watch
    env = {ENV_PARENT_PID: str(os.getppid()), "OTHER": "1"}
    thread = watch_parent(env)  # our real parent is alive: the watcher runs and does nothing
    assert thread is not None and thread.is_alive() and thread.daemon
    assert ENV_PARENT_PID not in env and env["OTHER"] == "1"  # our children must not watch our parent
