"""What every role process shares: a stop event tied to SIGINT/SIGTERM, and the thin CLI that parses a
role's config dataclass plus the Zenoh flags, opens the session and calls the role's ``run``."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any


def stop_event(stop: threading.Event | None = None) -> threading.Event:
    """``stop`` if given; else a new event set by SIGINT/SIGTERM (handlers only from the main thread)."""
    if stop is not None:
        return stop
    event = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: event.set())
    return event


def role_main(
    argv: list[str] | None,
    *,
    prog: str,
    description: str,
    cfg_cls: type,
    run: Callable[[Any, Any], Any],
    check: Callable[[Any], None] | None = None,
) -> int:
    """Parse ``cfg_cls`` and the ``--zenoh-*`` flags, check the config (``check`` may raise ValueError or
    FileNotFoundError: exit 2 with the message), open the session, ``run(cfg, session)`` and print the
    returned stats' ``summary()``."""
    from ddc.cfgcli import add_config_args, config_from_args
    from ddc.runtime.session import add_zenoh_args, open_session, zenoh_cfg_from_args

    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_config_args(parser, cfg_cls)
    add_zenoh_args(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        cfg: Any = config_from_args(cfg_cls, args)
        if check is not None:
            check(cfg)
    except (ValueError, FileNotFoundError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    with open_session(zenoh_cfg_from_args(args)) as session:
        stats = run(cfg, session)
    print(stats.summary(), flush=True)
    return 0
