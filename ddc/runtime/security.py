"""TLS with mutual authentication, and access control, for a stack's Zenoh network (DESIGN §10).

A secured stack has one router that listens only on ``tls/`` endpoints and requires a client certificate
signed by the stack's own CA (mTLS); every role is a Zenoh *client* of it (so all traffic passes the
router, where access control is enforced — peers would link directly and bypass it). Each role's
certificate carries its role as the common name, and the router's access-control list is derived from
the topic registry (`runtime.topics`):

- everything is denied unless a rule allows it (``default_permission: deny``): a certificate from the CA
  whose name is not a known role can connect but can do nothing;
- every known role may declare subscribers/queryables/liveliness and receive data on ``ddc/**``, and may
  publish on every registry topic except the command topics;
- only the command writers (``control`` and the real-robot ``bridge``) may publish ``lowcmd`` /
  ``lowcmd_batch``: a sim, a viewer or a scorer cannot move the robot, even by mistake;
- only the ``operator`` role (``ddc op``) may publish ``operator`` (start, stop, damp, e-stop, ...).

`issue_certificates` makes the CA and the role certificates with the ``openssl`` command-line tool (EC
P-256; the CA key never needs to leave the machine that runs it); `write_security_dir` writes them plus
``router.json5`` and one ``<role>.json5`` per role, which every process takes as its Zenoh config file
(``--zenoh-config`` / ``DDC_ZENOH_CONFIG``, or a stack file's ``[zenoh] security``). ``ddc secure init``
is the command line.
"""

from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import tempfile
from collections.abc import Iterable, Sequence
from typing import Any

DEFAULT_ROLES: tuple[str, ...] = ("control", "bridge", "sim", "scorer", "viewer", "trainer", "operator")
"""Roles that get a certificate by default (``router`` always gets one)."""
COMMAND_WRITERS: tuple[str, ...] = ("control", "bridge")
"""The roles that may publish joint commands."""
COMMAND_TOPICS: tuple[str, ...] = ("lowcmd", "lowcmd_batch")
"""Registry topics that carry joint commands."""
OPERATOR_WRITERS: tuple[str, ...] = ("operator",)
"""The roles that may publish operator commands."""
OPERATOR_TOPICS: tuple[str, ...] = ("operator",)
"""Registry topics that carry operator commands."""
ROUTER = "router"

_MESSAGES_NOT_DATA = ("declare_subscriber", "declare_queryable", "query", "reply", "liveliness_token",
                      "declare_liveliness_subscriber", "liveliness_query")


class SecurityError(RuntimeError):
    """Certificates that cannot be made, or a security folder that lacks what a role needs."""


def _role_name_ok(name: str) -> bool:
    return bool(name) and all(c.isalnum() or c in "-_" for c in name)


def topic_key_patterns() -> tuple[list[str], list[str]]:
    """(data topics anyone may publish, command topics) as key expressions, from the topic registry
    (operator topics are in neither: see `operator_key_patterns`)."""
    from ddc.runtime.topics import TOPICS

    data: list[str] = []
    commands: list[str] = []
    for name, topic in TOPICS.items():
        if topic.kind != "pubsub" or name in OPERATOR_TOPICS:
            continue
        pattern = topic.render_fields(dict.fromkeys(topic.fields, "*"), wildcards=True)
        (commands if name in COMMAND_TOPICS else data).append(pattern)
    return sorted(set(data)), sorted(set(commands))


def operator_key_patterns() -> list[str]:
    """The operator topics as key expressions."""
    from ddc.runtime.topics import TOPICS

    return sorted({TOPICS[n].render_fields(dict.fromkeys(TOPICS[n].fields, "*"), wildcards=True)
                   for n in OPERATOR_TOPICS})


def access_control(roles: Iterable[str], command_writers: Sequence[str] = COMMAND_WRITERS,
                   operator_writers: Sequence[str] = OPERATOR_WRITERS) -> dict[str, Any]:
    """The router's ``access_control`` block (Zenoh 1.x ACL) for these role certificates."""
    roles = sorted(set(roles) | set(command_writers) | set(operator_writers))
    data, commands = topic_key_patterns()
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {"id": "declare", "permission": "allow", "flows": ["ingress", "egress"],
             "messages": list(_MESSAGES_NOT_DATA), "key_exprs": ["ddc/**"]},
            {"id": "receive", "permission": "allow", "flows": ["egress"], "messages": ["put", "delete"],
             "key_exprs": ["ddc/**"]},
            {"id": "publish", "permission": "allow", "flows": ["ingress"], "messages": ["put", "delete"],
             "key_exprs": data},
            {"id": "command", "permission": "allow", "flows": ["ingress"], "messages": ["put", "delete"],
             "key_exprs": commands},
            {"id": "operate", "permission": "allow", "flows": ["ingress"], "messages": ["put", "delete"],
             "key_exprs": operator_key_patterns()},
        ],
        "subjects": [
            {"id": "roles", "cert_common_names": roles},
            {"id": "command_writers", "cert_common_names": sorted(set(command_writers))},
            {"id": "operator_writers", "cert_common_names": sorted(set(operator_writers))},
        ],
        "policies": [
            {"id": "every_role", "rules": ["declare", "receive", "publish"], "subjects": ["roles"]},
            {"id": "commands", "rules": ["command"], "subjects": ["command_writers"]},
            {"id": "operators", "rules": ["operate"], "subjects": ["operator_writers"]},
        ],
    }


def _tls(folder: pathlib.Path, name: str, *, listen: bool) -> dict[str, Any]:
    side = "listen" if listen else "connect"
    return {
        "root_ca_certificate": str(folder / "ca.pem"),
        "enable_mtls": True,
        "verify_name_on_connect": True,
        f"{side}_private_key": str(folder / f"{name}.key.pem"),
        f"{side}_certificate": str(folder / f"{name}.pem"),
    }


def router_config(folder: pathlib.Path, roles: Iterable[str],
                  command_writers: Sequence[str] = COMMAND_WRITERS) -> dict[str, Any]:
    """The router's Zenoh config (TLS listener with mTLS, access control); endpoints come from the caller."""
    folder = folder.resolve()
    return {"mode": "router", "transport": {"link": {"tls": _tls(folder, ROUTER, listen=True)}},
            "access_control": access_control(roles, command_writers)}


def role_config(folder: pathlib.Path, role: str) -> dict[str, Any]:
    """A role's Zenoh config: a client that presents its certificate and checks the router's."""
    folder = folder.resolve()
    for suffix in (".pem", ".key.pem"):
        if not (folder / f"{role}{suffix}").is_file():
            raise SecurityError(f"{folder} has no certificate for role {role!r} ({role}{suffix}); "
                                f"issue one with `ddc secure init {folder} --role {role}`")
    return {"mode": "client", "transport": {"link": {"tls": _tls(folder, role, listen=False)}}}


def _openssl(*args: str, cwd: pathlib.Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise SecurityError("the openssl command is needed to issue certificates (apt-get install openssl)")
    proc = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SecurityError(f"openssl {args[0]} failed: {proc.stderr.strip()[-500:]}")


def issue_certificates(folder: pathlib.Path, names: Iterable[str], *, hosts: Sequence[str] = ("localhost",),
                       ips: Sequence[str] = ("127.0.0.1",), days: int = 825) -> list[pathlib.Path]:
    """A CA (made once, reused) and, per name, a key + certificate with that common name, valid for server
    and client use on ``hosts`` / ``ips``. Existing certificates are kept; returns the new ones."""
    folder.mkdir(parents=True, exist_ok=True)
    names = list(dict.fromkeys(names))
    bad = [n for n in names if not _role_name_ok(n)]
    if bad:
        raise SecurityError(f"role names must be letters, digits, '-' or '_': {bad}")
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    if not (folder / "ca.pem").is_file():
        _openssl("req", "-x509", *ec, "-keyout", "ca.key.pem", "-out", "ca.pem", "-days", str(days),
                 "-subj", "/CN=ddc-stack-ca", cwd=folder)
    sans = ",".join([*(f"DNS:{h}" for h in hosts), *(f"IP:{ip}" for ip in ips)])
    made = []
    with tempfile.TemporaryDirectory() as tmp:
        ext = pathlib.Path(tmp) / "ext.cnf"
        ext.write_text(f"[ext]\nsubjectAltName={sans}\nbasicConstraints=CA:FALSE\n"
                       "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth,clientAuth\n")
        for name in names:
            if (folder / f"{name}.pem").is_file():
                continue
            csr = pathlib.Path(tmp) / f"{name}.csr"
            _openssl("req", *ec, "-keyout", f"{name}.key.pem", "-out", str(csr), "-subj", f"/CN={name}", cwd=folder)
            _openssl("x509", "-req", "-in", str(csr), "-CA", "ca.pem", "-CAkey", "ca.key.pem", "-CAcreateserial",
                     "-out", f"{name}.pem", "-days", str(days), "-extfile", str(ext), "-extensions", "ext",
                     cwd=folder)
            (folder / f"{name}.key.pem").chmod(0o600)
            made.append(folder / f"{name}.pem")
    (folder / "ca.key.pem").chmod(0o600)
    return made


def write_security_dir(folder: pathlib.Path, roles: Sequence[str] = DEFAULT_ROLES, *,
                       command_writers: Sequence[str] = COMMAND_WRITERS, hosts: Sequence[str] = ("localhost",),
                       ips: Sequence[str] = ("127.0.0.1",)) -> dict[str, pathlib.Path]:
    """Certificates plus ``router.json5`` and ``<role>.json5`` for each role; the paths by name."""
    roles = list(dict.fromkeys(roles))
    if ROUTER in roles:
        raise SecurityError("'router' is the router's own certificate, not a role")
    issue_certificates(folder, [ROUTER, *roles], hosts=hosts, ips=ips)
    paths = {ROUTER: folder / "router.json5"}
    paths[ROUTER].write_text(json.dumps(router_config(folder, roles, command_writers), indent=2) + "\n")
    for role in roles:
        paths[role] = folder / f"{role}.json5"
        paths[role].write_text(json.dumps(role_config(folder, role), indent=2) + "\n")
    return paths
