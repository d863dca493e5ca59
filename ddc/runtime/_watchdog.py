"""The launcher's watchdog: kills every role's process group once the launcher is gone.

``PR_SET_PDEATHSIG`` kills a role when the launcher dies, but not what the role spawned (its
grandchildren would be orphaned). This tiny process, started by the launcher in its own session,
reads ``+PGID`` / ``-PGID`` lines on stdin as the launcher starts and retires process groups; when
stdin reaches EOF -- the launcher exited, however it died, SIGKILL included -- it sends SIGKILL to
every group still registered and exits.

Run as a plain script (``python .../_watchdog.py``): standard library only, imports nothing of
``ddc`` (no Zenoh) so it starts fast and cannot fail on the project's imports.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys


def main() -> int:
    """Read the registration protocol on stdin until EOF, then kill the registered groups."""
    # only the launcher's death (EOF) ends us; terminal signals are the launcher's business
    for sig in (signal.SIGINT, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(sig, signal.SIG_IGN)
    groups: set[int] = set()
    stdin = sys.stdin.buffer
    while True:
        try:
            line = stdin.readline()
        except OSError:
            break
        if not line:
            break
        text = line.strip().decode("ascii", "replace")
        if len(text) < 2 or text[0] not in "+-" or not text[1:].isdigit():
            continue
        pgid = int(text[1:])
        if pgid <= 1:
            continue
        if text[0] == "+":
            groups.add(pgid)
        else:
            groups.discard(pgid)
    for pgid in sorted(groups):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pgid, signal.SIGKILL)
    return 0


if __name__ == "__main__":
    sys.exit(main())
