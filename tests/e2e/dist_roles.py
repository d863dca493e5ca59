"""Entry point the distributed-scoring e2e tests start processes with (until ``ddc score`` dispatches
to these functions): ``python -m tests.e2e.dist_roles coordinator|worker [args...]``."""

from __future__ import annotations

import sys

from ddc.scorer.distributed import coordinator_main, worker_main


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("coordinator", "worker"):
        print("usage: dist_roles coordinator|worker [args...]", file=sys.stderr)
        return 2
    role, rest = argv[0], argv[1:]
    return coordinator_main(rest) if role == "coordinator" else worker_main(rest)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
