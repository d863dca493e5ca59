"""Least-privilege access control at a real TLS router: every registered topic is published from every
role's certificate (and a stranger's); a reader of each topic receives exactly the puts of that topic's
writers, a role that may not read it receives nothing. Raw Zenoh puts with a "topic|role" payload, so
the check is the router's, not any decoder's."""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys
import threading
import time
from typing import Any

import pytest

from ddc.runtime.security import issue_certificates, role_config, write_security_dir
from ddc.runtime.session import ZenohCfg, free_tcp_port, open_session, wait_for_endpoint
from ddc.runtime.topics import ROLES, TOPICS

pytestmark = [pytest.mark.e2e,
              pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")]

STRANGER = "stranger"
PUBSUB = [t for t in TOPICS.values() if t.kind == "pubsub"]


def _concrete_key(topic: Any) -> str:
    return str(topic.render_fields({f: "w0" for f in topic.fields if f != "robot"}, robot="g1"))


def _pattern(topic: Any) -> str:
    return str(topic.render_fields(dict.fromkeys(topic.fields, "*"), wildcards=True))


def test_every_topic_is_writable_only_by_its_writers_and_readable_only_by_its_readers(tmp_path: pathlib.Path) -> None:
    sec = tmp_path / "sec"
    write_security_dir(sec, ROLES)
    issue_certificates(sec, [STRANGER])  # signed by the stack's CA, but a name the list does not know
    (sec / f"{STRANGER}.json5").write_text((sec / "viewer.json5").read_text().replace("viewer", STRANGER))
    role_config(sec, STRANGER)
    endpoint = f"tls/localhost:{free_tcp_port()}"
    router = subprocess.Popen([sys.executable, "-m", "ddc", "launch", "--router-only", "--router-endpoint", endpoint,
                               "--router-config", str(sec / "router.json5")],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    received: dict[tuple[str, str], set[str]] = {}  # (topic, receiving role) -> "sender" roles seen
    lock = threading.Lock()
    sessions: dict[str, Any] = {}
    try:
        assert wait_for_endpoint(endpoint, 60.0), "the secured router did not come up"
        for role in (*ROLES, STRANGER):
            sessions[role] = open_session(ZenohCfg(mode="client", connect=(endpoint,), listen=(),
                                                   config_file=sec / f"{role}.json5"))
        # every role subscribes to every topic; the router decides what it gets
        subs = []
        for topic in PUBSUB:
            for role, session in sessions.items():
                def on_sample(sample: Any, topic: str = topic.name, role: str = role) -> None:
                    t, sender = sample.payload.to_bytes().decode().split("|")
                    assert t == topic
                    with lock:
                        received.setdefault((topic, role), set()).add(sender)
                subs.append(session.declare_subscriber(_pattern(topic), on_sample))
        time.sleep(2.0)  # declarations reach the router
        for _ in range(3):  # a few rounds: a put that is allowed arrives even if one is lost at start-up
            for topic in PUBSUB:
                for role, session in sessions.items():
                    session.put(_concrete_key(topic), f"{topic.name}|{role}".encode())
            time.sleep(0.5)
        time.sleep(2.0)
        with lock:
            got = {k: set(v) for k, v in received.items()}
        wrong = []
        for topic in PUBSUB:
            for role in (*ROLES, STRANGER):
                expect = set(topic.writers) - {role} if role in topic.readers else set()
                # a session's own puts reach its own subscribers locally, without the router: not a forgery
                seen = got.get((topic.name, role), set()) - {role}
                if seen != expect:
                    wrong.append(f"{topic.name} read by {role}: from {sorted(seen)}, expected {sorted(expect)}")
        assert not wrong, "\n".join(wrong)
        # the test can fail: the reader of lowcmd really did receive the controller's puts
        assert got[("lowcmd", "viewer")] - {"viewer"} == {"control", "bridge"}
    finally:
        for s in sessions.values():
            s.close()
        router.terminate()
        out, _ = router.communicate(timeout=30)
    assert router.returncode == 0, out[-2000:]
