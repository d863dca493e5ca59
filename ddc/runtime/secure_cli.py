"""``ddc secure init DIR``: certificates and Zenoh configs for a secured stack (see `runtime.security`)."""

from __future__ import annotations

import json
import pathlib
import sys
from dataclasses import dataclass
from typing import Annotated, Any

from ddc import verbs
from ddc.runtime.security import DEFAULT_ROLES, SecurityError, access_control, topic_permissions, write_security_dir
from ddc.runtime.topics import ROLES

PROG = "ddc secure"
DESCRIPTION = """\
Certificates, TLS and access control for a stack's Zenoh network.

Then, by hand (the router listens only on TLS and asks every client for its certificate): \
`ddc launch --router-only --router-endpoint tls/localhost:7447 --router-config DIR/router.json5`, and each role \
with DDC_ZENOH_MODE=client DDC_ZENOH_CONNECT=tls/localhost:7447 DDC_ZENOH_CONFIG=DIR/<role>.json5; or in a \
stack file: [zenoh] endpoint = "tls/localhost:7447", security = "DIR" (role names = certificate names).

Least privilege per key, from the topic registry: each topic names the roles that may publish it and those \
that may read it (`ddc secure acl` prints the table); e.g. only control/bridge may publish lowcmd, only \
sim/bridge lowstate, only the operator the operator commands. A certificate from this CA with an unknown name \
may do nothing. Keep DIR/ca.key.pem off the robot: it signs new certificates."""


@dataclass(frozen=True, kw_only=True)
class InitCfg:
    """Issue a CA and role certificates; write router.json5 and <role>.json5."""

    dir: Annotated[pathlib.Path, verbs.POSITIONAL]
    """Folder for the certificates and configs (created)."""
    role: tuple[str, ...] = DEFAULT_ROLES
    """Roles to issue a certificate for."""
    host: tuple[str, ...] = ("localhost",)
    """DNS names the certificates are valid for."""
    ip: tuple[str, ...] = ("127.0.0.1",)
    """IP addresses the certificates are valid for."""


@dataclass(frozen=True, kw_only=True)
class AclCfg:
    """Print who may publish / read each key, derived from the topic registry."""

    json: bool = False
    """Print the router's access-control block (JSON) instead of the table."""


SUBCOMMANDS: dict[str, tuple[type, str]] = {
    "init": (InitCfg, "issue a CA and role certificates; write router.json5 and <role>.json5"),
    "acl": (AclCfg, "print who may publish / read each key, derived from the topic registry"),
}


def parse(argv: list[str]) -> tuple[str, Any]:
    """(subcommand, its config); raises `verbs.UsageError`."""
    return verbs.parse_subcommand(SUBCOMMANDS, argv, prog=PROG, description=DESCRIPTION)


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    what, cfg = parse(argv)
    if what == "acl":
        if cfg.json:
            print(json.dumps(access_control(DEFAULT_ROLES), indent=2))
            return 0
        perms = topic_permissions()
        width = max(map(len, perms))
        print(f"{'key':<{width}}  {'may publish':<28}  may read")
        for pattern, (writers, readers) in sorted(perms.items()):
            shown = "every role" if set(readers) == set(ROLES) else ", ".join(readers)
            print(f"{pattern:<{width}}  {', '.join(writers):<28}  {shown}")
        return 0
    try:
        paths = write_security_dir(cfg.dir, cfg.role, hosts=cfg.host, ips=cfg.ip)
    except SecurityError as exc:
        raise verbs.UsageError(str(exc), prog=PROG) from None
    print(f"CA and certificates in {cfg.dir} (roles: {', '.join(cfg.role)}; may command: "
          f"{', '.join(r for r in topic_permissions()['ddc/*/lowcmd'][0] if r in cfg.role) or 'none'})")
    for name, path in paths.items():
        print(f"  {name:<10} {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
