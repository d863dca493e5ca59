"""What every role process shares: a stop event tied to SIGINT/SIGTERM, and the thin CLI that parses a
role's config dataclass plus the ``--zenoh.*`` flags, opens the session and calls the role's ``run``."""

from __future__ import annotations

import dataclasses
import logging
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, Generic, Literal, TypeVar

from ddc import verbs
from ddc.runtime.session import ZenohCfg

CfgT = TypeVar("CfgT")

LogLevel = Literal["DEBUG", "INFO", "WARNING", "ERROR"]


def stop_event(stop: threading.Event | None = None) -> threading.Event:
    """``stop`` if given; else a new event set by SIGINT/SIGTERM (handlers only from the main thread)."""
    if stop is not None:
        return stop
    event = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: event.set())
    return event


@dataclass(frozen=True, kw_only=True)
class RoleArgs(Generic[CfgT]):
    """A role's command line: its own config (flags at the top level) and how it joins the network."""

    cfg: Annotated[CfgT, verbs.FLATTEN]
    """The role's config."""
    zenoh: ZenohCfg = dataclasses.field(default_factory=ZenohCfg)
    """How this process joins the Zenoh network. Defaults come from DDC_ZENOH_MODE / _CONNECT / _LISTEN /
    _CONFIG when set (``ddc launch`` sets them for every role), the flags override them."""
    log_level: LogLevel = "INFO"
    """Logging level of this process."""


def parse_role(cfg_cls: type[CfgT], argv: list[str] | None, *, prog: str, description: str,
               default: CfgT | None = None) -> RoleArgs[CfgT]:
    """Parse a role's command line (``cfg_cls`` flags, ``--zenoh.*``, ``--log-level``); zenoh defaults
    from the environment (`session.zenoh_cfg_from_env`). Raises `verbs.UsageError` on bad input."""
    from ddc.runtime.session import zenoh_cfg_from_env

    try:
        zenoh = zenoh_cfg_from_env()
    except ValueError as exc:
        raise verbs.UsageError(f"bad DDC_ZENOH_* environment: {exc}", prog=prog) from None
    base = RoleArgs(cfg=default if default is not None else cfg_cls(), zenoh=zenoh)
    return verbs.parse(RoleArgs[cfg_cls], argv, prog=prog, description=description,  # type: ignore[valid-type]
                       default=base)


def role_main(
    argv: list[str] | None,
    *,
    prog: str,
    description: str,
    cfg_cls: type,
    run: Callable[[Any, Any], Any],
    check: Callable[[Any], None] | None = None,
    default: Any = None,
) -> int:
    """Parse the role's command line (`parse_role`), check the config (``check`` may raise ValueError or
    FileNotFoundError: exit 2 with the message), open the session, ``run(cfg, session)`` and print the
    returned stats' ``summary()``."""
    from ddc.runtime.session import open_session

    def body() -> int:
        args = parse_role(cfg_cls, argv, prog=prog, description=description, default=default)
        try:
            if check is not None:
                check(args.cfg)
        except (ValueError, FileNotFoundError) as exc:
            raise verbs.UsageError(str(exc), prog=prog) from None
        logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
        with open_session(args.zenoh) as session:
            stats = run(args.cfg, session)
        if stats is not None and hasattr(stats, "summary"):
            print(stats.summary(), flush=True)
        return 0

    return verbs.guard(prog, body)


__all__ = ["RoleArgs", "parse_role", "role_main", "stop_event"]
