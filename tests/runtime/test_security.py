"""Secured stacks: the access-control list derived from the topic registry, the certificate folder, and
how stack files and the launcher use it. (The end-to-end check is tests/e2e/test_secure_stack.py.)"""

from __future__ import annotations

import json
import pathlib
import shutil
import subprocess

import pytest

from ddc.runtime import cli as launch_cli
from ddc.runtime.launcher import role_env
from ddc.runtime.security import (
    SecurityError,
    access_control,
    role_config,
    topic_permissions,
    write_security_dir,
)
from ddc.runtime.session import ENV_CONFIG, ENV_MODE, zenoh_config
from ddc.runtime.stack import StackError, parse_stack
from ddc.runtime.topics import ROLES, TOPICS

needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")


def test_every_topic_names_known_writers_and_readers() -> None:
    for name, topic in TOPICS.items():
        assert topic.writers, f"{name} has no writer"
        assert topic.readers, f"{name} has no reader"
        assert set(topic.writers) <= set(ROLES) and set(topic.readers) <= set(ROLES), name
    perms = topic_permissions()
    assert len(perms) == sum(t.kind == "pubsub" for t in TOPICS.values())  # one key pattern per topic
    # docs/protocols.md §6, spelled out
    assert perms["ddc/*/lowcmd"][0] == ("control", "bridge")
    assert perms["ddc/*/lowstate"][0] == ("sim", "bridge")
    assert perms["ddc/*/operator"][0] == ("operator", "launcher")
    assert perms["ddc/*/episode"][0] == ("scorer", "trainer")
    assert perms["ddc/train/policy"][0] == ("trainer",)
    assert perms["ddc/score/job"][0] == ("scorer",)
    assert perms["ddc/train/rollout/*"][1] == ("trainer",)


def _granted(acl: dict, verb: str, topic: str) -> set[str]:
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    return {n for p in acl["policies"] if p["rules"] == [f"{verb}_{topic}"] for s in p["subjects"] for n in subjects[s]}


def test_acl_denies_by_default_and_grants_each_topic_to_its_roles_only() -> None:
    acl = access_control(["control", "sim", "viewer"])
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["publish_lowcmd"]["key_exprs"] == ["ddc/*/lowcmd"]
    assert rules["publish_lowcmd"]["flows"] == ["ingress"] and "put" in rules["publish_lowcmd"]["messages"]
    assert _granted(acl, "publish", "lowcmd") == {"control"}  # bridge has no certificate here
    assert _granted(acl, "publish", "lowstate") == {"sim"}
    assert _granted(acl, "deliver", "lowstate") == {"control", "sim", "viewer"}
    assert _granted(acl, "publish", "operator") == set()  # no operator: nobody may send operator commands
    assert "publish_operator" not in rules
    assert all(r["permission"] == "allow" for r in acl["rules"])
    with pytest.raises(SecurityError, match="unknown role"):
        access_control(["sim", "hacker"])


@needs_openssl
def test_security_folder_holds_certificates_and_loadable_configs(tmp_path: pathlib.Path) -> None:
    sec = tmp_path / "sec"
    paths = write_security_dir(sec, ("control", "sim"))
    assert set(paths) == {"router", "control", "sim"}
    for name in ("router", "control", "sim"):
        cert = subprocess.run(["openssl", "x509", "-in", str(sec / f"{name}.pem"), "-noout", "-subject"],
                              capture_output=True, text=True, check=True).stdout
        assert f"CN = {name}" in cert or f"CN={name}" in cert
        verify = subprocess.run(["openssl", "verify", "-CAfile", str(sec / "ca.pem"), str(sec / f"{name}.pem")],
                                capture_output=True, text=True)
        assert verify.returncode == 0, verify.stderr
    assert (sec / "ca.key.pem").stat().st_mode & 0o077 == 0  # private keys are not world-readable
    router = json.loads(paths["router"].read_text())
    assert router["access_control"]["default_permission"] == "deny"
    assert json.loads(paths["sim"].read_text())["transport"]["link"]["tls"]["connect_certificate"].endswith("sim.pem")
    from ddc.runtime.session import ZenohCfg

    zenoh_config(ZenohCfg(mode="client", connect=("tls/localhost:7447",), listen=(), config_file=paths["sim"]))
    zenoh_config(ZenohCfg(mode="router", listen=("tls/localhost:7447",), config_file=paths["router"]))
    before = (sec / "ca.pem").read_bytes()
    write_security_dir(sec, ("control", "sim", "viewer"))  # adding a role keeps the CA
    assert (sec / "ca.pem").read_bytes() == before and (sec / "viewer.pem").is_file()


def test_errors_name_what_is_missing(tmp_path: pathlib.Path) -> None:
    with pytest.raises(SecurityError, match="no certificate for role 'sim'"):
        role_config(tmp_path, "sim")
    with pytest.raises(SecurityError, match="letters, digits"):
        write_security_dir(tmp_path / "x", ("bad name",))
    with pytest.raises(SecurityError, match="'router' is the router"):
        write_security_dir(tmp_path / "y", ("router",))


def _secure_stack(tmp_path: pathlib.Path, endpoint: str = "tls/localhost:7447", **zenoh: object) -> object:
    data = {"name": "s", "zenoh": {"endpoint": endpoint, "security": "sec", **zenoh},
            "role": [{"name": "sim", "argv": ["ddc", "sim"]}]}
    return parse_stack(data, path=tmp_path / "s.toml")


@needs_openssl
def test_a_secured_stack_runs_its_roles_as_clients_with_their_certificates(tmp_path: pathlib.Path) -> None:
    with pytest.raises(StackError, match="lacks"):
        _secure_stack(tmp_path)
    write_security_dir(tmp_path / "sec", ("sim",))
    stack = _secure_stack(tmp_path)
    env = role_env(stack, stack.role("sim"), endpoint="tls/localhost:7447", base={})  # type: ignore[attr-defined]
    assert env[ENV_MODE] == "client" and env[ENV_CONFIG] == str((tmp_path / "sec" / "sim.json5").resolve())
    with pytest.raises(StackError, match="tls/ endpoint"):
        _secure_stack(tmp_path, endpoint="tcp/127.0.0.1:7447")
    bare = parse_stack({"name": "b", "role": [{"name": "sim", "argv": ["ddc", "sim"]}]})
    assert ENV_CONFIG not in role_env(bare, bare.role("sim"), endpoint="tcp/127.0.0.1:7447", base={})


def test_router_only_with_a_missing_config_exits_2(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = launch_cli.main(["--router-only", "--router-config", str(tmp_path / "nope.json5")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err


def test_a_port_0_endpoint_keeps_its_protocol_when_given_a_free_port() -> None:
    from ddc.runtime.launcher import _free_port_endpoint

    ep = _free_port_endpoint("tls/localhost:0", "localhost")
    proto_host, _, port = ep.rpartition(":")
    assert proto_host == "tls/localhost" and int(port) > 0
    assert _free_port_endpoint("tcp/:0", "").startswith("tcp/127.0.0.1:")
