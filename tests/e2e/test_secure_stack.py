"""A secured stack end to end: ``ddc secure init`` certificates, ``ddc launch`` with ``[zenoh] security`` — a
TLS-only router with client certificates and access control, a real sim and controller as clients — and
sessions of this test with other roles' certificates: the controller's commands reach a viewer; a scorer's
forged commands and statuses reach no one, though the scorer may publish episodes; a stranger cannot join.
(Every topic from every role: tests/e2e/test_acl.py.)"""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from ddc.robot import g1
from ddc.runtime.security import issue_certificates, write_security_dir
from ddc.runtime.session import ZenohCfg, free_tcp_port, open_session, wait_for_endpoint
from ddc.runtime.topics import Node
from ddc.schemas.build import lowcmd_from_targets
from ddc.schemas.messages import ControlStatus, Episode, LowCmd, LowState

pytestmark = [pytest.mark.e2e,
              pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")]
MARK = 0xBAD0BAD


class Counter:
    def __init__(self) -> None:
        self.items: list[object] = []
        self.lock = threading.Lock()

    def __call__(self, msg: object) -> None:
        with self.lock:
            self.items.append(msg)

    def snapshot(self) -> list[object]:
        with self.lock:
            return list(self.items)


def client(endpoint: str, config: pathlib.Path) -> ZenohCfg:
    return ZenohCfg(mode="client", connect=(endpoint,), listen=(), config_file=config)


def wait(cond: object, timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():  # type: ignore[operator]
            return True
        time.sleep(0.05)
    return bool(cond())  # type: ignore[operator]


def test_only_the_controller_may_command_the_robot(tmp_path: pathlib.Path) -> None:
    sec = tmp_path / "sec"
    write_security_dir(sec, ("control", "sim", "viewer", "scorer"))
    endpoint = f"tls/localhost:{free_tcp_port()}"
    stack = tmp_path / "secure.toml"
    stack.write_text(f"""name = "secure"
[zenoh]
endpoint = "{endpoint}"
security = "sec"

[[role]]
name = "sim"
argv = ["ddc", "sim", "--mode", "realtime"]

[[role]]
name = "control"
argv = ["ddc", "control", "--mode", "realtime", "--policy", "hold", "--autostart", "--safety.ramp-time", "0.5"]
""")
    launcher = subprocess.Popen([sys.executable, "-m", "ddc", "launch", str(stack), "--duration", "120"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        assert wait_for_endpoint(endpoint, 60.0), "the secured router did not come up"
        with open_session(client(endpoint, sec / "viewer.json5")) as viewer_s, \
                open_session(client(endpoint, sec / "scorer.json5")) as scorer_s:
            viewer, scorer = Node(viewer_s, robot="g1"), Node(scorer_s, robot="g1")
            cmds, states, statuses, episodes = Counter(), Counter(), Counter(), Counter()
            viewer.subscribe("lowcmd", cmds)
            viewer.subscribe("lowstate", states)
            viewer.subscribe("control_status", statuses)
            Node(viewer_s, robot="elsewhere").subscribe("episode", episodes)
            # the real sim and controller, both TLS clients with their certificates, close the loop
            assert wait(lambda: len(cmds.snapshot()) > 50 and len(states.snapshot()) > 50, 90.0), \
                f"no loop through the secured router: {len(cmds.snapshot())} commands, {len(states.snapshot())} states"
            # the scorer forges commands (valid CRC, a marked reserve word) and a controller status, and
            # publishes an episode for a robot nobody runs (which it may)
            z = np.zeros(g1.NUM_DOF)
            forged = lowcmd_from_targets(z, z, np.full(g1.NUM_DOF, 500.0), z, z, mode_machine=0,
                                         reserve=np.array([0, 0, MARK, 0], np.uint32))
            for _ in range(50):
                scorer.publish("lowcmd", forged)
                scorer.publish("control_status", ControlStatus(
                    time=0.0, mode="damping", fault="forged-by-scorer", fault_time=0.0, last_state_time=0.0,
                    fault_counts=np.zeros(3, np.int64), state_drops=np.zeros(4, np.int64), states_received=0,
                    commands_sent=0, policy_steps=0, frame=0, episode_id=""))
                Node(scorer_s, robot="elsewhere").publish("episode", Episode(
                    episode_id="from-scorer", clip_id="hold", seed=0, support_side="left", start_frame=0))
                time.sleep(0.02)
            time.sleep(1.0)
            seen = [c for c in cmds.snapshot() if isinstance(c, LowCmd)]
            assert len(seen) > 50
            assert not any(int(c.reserve[2]) == MARK for c in seen), "a forged command got through"
            assert not any(getattr(s, "fault", "") == "forged-by-scorer" for s in statuses.snapshot())
            assert statuses.snapshot(), "the controller's own statuses arrive"
            # the scorer is connected and may publish what it is allowed to: its episodes arrive
            assert any(getattr(e, "episode_id", "") == "from-scorer" for e in episodes.snapshot())
            assert all(isinstance(s, LowState) for s in states.snapshot())

        # a stranger — a certificate from another CA — never gets a byte
        stranger = tmp_path / "stranger"
        issue_certificates(stranger, ["viewer"])
        (stranger / "viewer.json5").write_text((sec / "viewer.json5").read_text().replace(str(sec.resolve()),
                                                                                          str(stranger.resolve())))
        got = Counter()
        try:
            with open_session(client(endpoint, stranger / "viewer.json5")) as s:
                Node(s, robot="g1").subscribe("lowstate", got)
                time.sleep(2.0)
        except Exception:  # refusing the connection outright is the expected outcome
            pass
        assert got.snapshot() == []
    finally:
        launcher.terminate()
        out, _ = launcher.communicate(timeout=60)
    assert launcher.returncode == 0, out[-3000:]
