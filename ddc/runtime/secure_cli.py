"""``ddc secure init DIR``: certificates and Zenoh configs for a secured stack (see `runtime.security`)."""

from __future__ import annotations

import argparse
import pathlib
import sys

from ddc.runtime.security import DEFAULT_ROLES, SecurityError, access_control, topic_permissions, write_security_dir
from ddc.runtime.topics import ROLES

_EPILOG = """\
then, by hand (the router listens only on TLS and asks every client for its certificate):
  ddc launch --router-only --router-endpoint tls/localhost:7447 --router-config DIR/router.json5
  DDC_ZENOH_MODE=client DDC_ZENOH_CONNECT=tls/localhost:7447 DDC_ZENOH_CONFIG=DIR/sim.json5 ddc sim
  DDC_ZENOH_MODE=client DDC_ZENOH_CONNECT=tls/localhost:7447 DDC_ZENOH_CONFIG=DIR/control.json5 ddc control
or in a stack file:  [zenoh] endpoint = "tls/localhost:7447"  security = "DIR"  (role names = certificate names)

Least privilege per key, from the topic registry: each topic has the roles that may publish it and the
roles that may read it (`ddc secure acl` prints the table); e.g. only control/bridge may publish lowcmd,
only sim/bridge lowstate, only the operator the operator commands. A certificate from this CA with an
unknown name may do nothing. Keep DIR/ca.key.pem off the robot: it signs new certificates.
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ddc secure", description=__doc__, epilog=_EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    init = sub.add_parser("init", help="issue a CA and role certificates; write router.json5 and <role>.json5",
                          epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    init.add_argument("dir", type=pathlib.Path, help="folder for the certificates and configs (created)")
    init.add_argument("--role", action="append", default=None,
                      help=f"a role to issue a certificate for (repeat; default: {' '.join(DEFAULT_ROLES)})")
    init.add_argument("--host", action="append", default=None,
                      help="DNS name the certificates are valid for (repeat; default: localhost)")
    init.add_argument("--ip", action="append", default=None,
                      help="IP address the certificates are valid for (repeat; default: 127.0.0.1)")
    acl = sub.add_parser("acl", help="print who may publish / read each key, derived from the topic registry")
    acl.add_argument("--json", action="store_true", help="print the router's access-control block (JSON) instead")
    args = parser.parse_args(argv)
    if args.what == "acl":
        import json

        if args.json:
            print(json.dumps(access_control(DEFAULT_ROLES), indent=2))
            return 0
        perms = topic_permissions()
        width = max(map(len, perms))
        print(f"{'key':<{width}}  {'may publish':<28}  may read")
        for pattern, (writers, readers) in sorted(perms.items()):
            shown = "every role" if set(readers) == set(ROLES) else ", ".join(readers)
            print(f"{pattern:<{width}}  {', '.join(writers):<28}  {shown}")
        return 0
    roles = tuple(args.role or DEFAULT_ROLES)
    try:
        paths = write_security_dir(args.dir, roles, hosts=tuple(args.host or ("localhost",)),
                                   ips=tuple(args.ip or ("127.0.0.1",)))
    except SecurityError as exc:
        print(f"ddc secure: {exc}", file=sys.stderr)
        return 2
    commanders = [r for r in topic_permissions()["ddc/*/lowcmd"][0] if r in roles]
    print(f"CA and certificates in {args.dir} (roles: {', '.join(roles)}; may command: "
          f"{', '.join(commanders) or 'none'})")
    for name, path in paths.items():
        print(f"  {name:<10} {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
