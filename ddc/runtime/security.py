"""TLS with mutual authentication, and access control, for a stack's Zenoh network (docs/protocols.md §6).

A secured stack has one router that listens only on ``tls/`` endpoints and requires a client certificate
signed by the stack's own CA (mTLS); every role is a Zenoh *client* of it (so all traffic passes the
router, where access control is enforced — peers would link directly and bypass it). Each role's
certificate carries its role as the common name, and the router's access-control list is derived from
the topic registry (`runtime.topics`):

- everything is denied unless a rule allows it (``default_permission: deny``): a certificate from the CA
  whose name is not a known role can connect but can do nothing;
- least privilege per key, from each registry topic's ``writers`` and ``readers``: only its writers may
  put on a topic's keys (and answer queries on them), only its readers receive its data (and may query
  it). So only ``sim``/``bridge`` publish ``lowstate``, only ``control``/``bridge`` ``lowcmd``, only the
  ``operator`` (and the ``launcher``) ``operator``, only ``scorer``/``trainer`` ``episode``, only the
  ``scorer`` (coordinator) jobs, only the ``trainer`` policy weights — a viewer can look, not touch;
- declaring interest (subscribers, queryables, liveliness tokens and their subscribers) carries no data
  and is open to every known role on ``ddc/**``.

`issue_certificates` makes the CA and the role certificates with the ``openssl`` command-line tool (EC
P-256; the CA key never needs to leave the machine that runs it); `write_security_dir` writes them plus
``router.json5`` and one ``<role>.json5`` per role, which every process takes as its Zenoh config file
(``--zenoh.config-file`` / ``DDC_ZENOH_CONFIG``, or a stack file's ``[zenoh] security``). ``ddc secure init``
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

from ddc.runtime import topics as _topics

DEFAULT_ROLES: tuple[str, ...] = tuple(r for r in _topics.ROLES if r != "launcher")
"""Roles that get a certificate by default (``router`` always gets one)."""
ROUTER = "router"

_DECLARATIONS = ("declare_subscriber", "declare_queryable", "liveliness_token", "declare_liveliness_subscriber",
                 "liveliness_query")


class SecurityError(RuntimeError):
    """Certificates that cannot be made, or a security folder that lacks what a role needs."""


def _role_name_ok(name: str) -> bool:
    return bool(name) and all(c.isalnum() or c in "-_" for c in name)


def topic_pattern(topic: _topics.Topic) -> str:
    """The key expression matching every key of ``topic`` (each ``{field}`` a ``*``)."""
    return topic.render_fields(dict.fromkeys(topic.fields, "*"), wildcards=True)


def topic_permissions() -> dict[str, tuple[tuple[str, ...], tuple[str, ...]]]:
    """``{key pattern: (writers, readers)}`` for every pub/sub topic of the registry."""
    return {topic_pattern(t): (t.writers, t.readers) for t in _topics.TOPICS.values() if t.kind == "pubsub"}


def access_control(roles: Iterable[str]) -> dict[str, Any]:
    """The router's ``access_control`` block (Zenoh 1.x ACL) for these role certificates.

    Per topic, five rules: ``publish`` (its writers' puts into the router), ``serve`` / ``answer`` (its
    writers receive queries on it and reply), ``deliver`` (its readers receive its puts and replies) and
    ``ask`` (its readers may query it). Subjects are one per role; a role not in ``roles`` is left out.
    """
    roles = sorted(set(roles))
    unknown = sorted(set(roles) - set(_topics.ROLES))
    if unknown:
        raise SecurityError(f"unknown role(s) {unknown}; the known roles are {', '.join(_topics.ROLES)}")
    subject = {r: f"role_{r}" for r in roles}
    rules: list[dict[str, Any]] = [
        {"id": "declare", "permission": "allow", "flows": ["ingress", "egress"], "messages": list(_DECLARATIONS),
         "key_exprs": ["ddc/**"]},
    ]
    policies: list[dict[str, Any]] = [{"id": "declare", "rules": ["declare"], "subjects": sorted(subject.values())}]
    alive = _topics.TOPICS["alive"]
    for t in _topics.TOPICS.values():
        if t.kind != "pubsub":
            continue
        pattern = topic_pattern(t)
        grants = {
            "publish": (t.writers, ["ingress"], ["put", "delete"]),
            "serve": (t.writers, ["egress"], ["query"]),
            "answer": (t.writers, ["ingress"], ["reply"]),
            "deliver": (t.readers, ["egress"], ["put", "delete", "reply"]),
            "ask": (t.readers, ["ingress"], ["query"]),
        }
        for verb, (who, flows, messages) in grants.items():
            subjects = sorted(subject[r] for r in who if r in subject)
            if not subjects:
                continue
            rule_id = f"{verb}_{t.name}"
            rules.append({"id": rule_id, "permission": "allow", "flows": flows, "messages": messages,
                          "key_exprs": [pattern]})
            policies.append({"id": rule_id, "rules": [rule_id], "subjects": subjects})
    alive_subjects = sorted(subject[r] for r in alive.writers if r in subject)
    if alive_subjects:  # liveliness replies travel as replies on the token keys
        rules.append({"id": "alive", "permission": "allow", "flows": ["ingress", "egress"], "messages": ["reply"],
                      "key_exprs": [topic_pattern(alive)]})
        policies.append({"id": "alive", "rules": ["alive"], "subjects": alive_subjects})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": subject[r], "cert_common_names": [r]} for r in roles],
        "policies": policies,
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


def router_config(folder: pathlib.Path, roles: Iterable[str]) -> dict[str, Any]:
    """The router's Zenoh config (TLS listener with mTLS, access control); endpoints come from the caller."""
    folder = folder.resolve()
    return {"mode": "router", "transport": {"link": {"tls": _tls(folder, ROUTER, listen=True)}},
            "access_control": access_control(roles)}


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
                       hosts: Sequence[str] = ("localhost",),
                       ips: Sequence[str] = ("127.0.0.1",)) -> dict[str, pathlib.Path]:
    """Certificates plus ``router.json5`` and ``<role>.json5`` for each role; the paths by name."""
    roles = list(dict.fromkeys(roles))
    if ROUTER in roles:
        raise SecurityError("'router' is the router's own certificate, not a role")
    unknown = [r for r in roles if _role_name_ok(r) and r not in _topics.ROLES]
    if unknown:
        raise SecurityError(f"unknown role(s) {unknown}: the access-control list knows {', '.join(_topics.ROLES)}")
    issue_certificates(folder, [ROUTER, *roles], hosts=hosts, ips=ips)
    paths = {ROUTER: folder / "router.json5"}
    paths[ROUTER].write_text(json.dumps(router_config(folder, roles), indent=2) + "\n")
    for role in roles:
        paths[role] = folder / f"{role}.json5"
        paths[role].write_text(json.dumps(role_config(folder, role), indent=2) + "\n")
    return paths
