"""Zenoh sessions: one config dataclass, one way to open a session, one way to run a router.

Discovery scheme (multicast scouting is off everywhere)
-----------------------------------------------------------------------
Every stack has **one Zenoh router on a well-known endpoint** (``tcp/127.0.0.1:7447`` by default);
``ddc launch`` starts it as its first process (``ddc launch --router-only`` runs just a router, e.g.
once per machine for roles started by hand). Every role opens a **peer** session that

- *connects* to the router endpoint (retrying in the background, so start order does not matter), and
- *listens* on ``tcp/127.0.0.1:0`` (an ephemeral loopback port).

Gossip scouting is on (single hop): the router tells each peer the locators of the other peers, and
peers then open **direct peer-to-peer links** to each other. ``LowState``/``LowCmd`` therefore travel
one hop, peer to peer, and keep flowing if the router dies; the router is only the rendezvous point
(and a broker fallback: ``peers_failover_brokering``). Why not "the first peer listens on 7447":
a peer that connects to its own listener is rejected by Zenoh and retries forever, and whoever holds
the port becomes a single point of failure. Why not ``tcp/127.0.0.1:0`` alone: nobody could find it.

Isolation: stacks that use distinct router ports never meet (no multicast, gossip only along existing
links), so tests run whole stacks in parallel, each on a free port (:func:`free_tcp_endpoint`).

Across machines: run the router where every machine can reach it, set ``DDC_ZENOH_CONNECT`` to its
address and ``DDC_ZENOH_LISTEN`` to an address the other machines can reach (e.g. ``tcp/0.0.0.0:0``).

Configuration precedence, lowest first: :class:`ZenohCfg` defaults, an optional Zenoh JSON5 file
(``--zenoh.config-file``: TLS, access control, ...), environment variables (``DDC_ZENOH_MODE``,
``DDC_ZENOH_CONNECT``, ``DDC_ZENOH_LISTEN``, ``DDC_ZENOH_CONFIG``; endpoint lists are comma or space
separated, an empty value means none), then command-line flags (``--zenoh.mode`` ...). ``ddc launch``
sets the environment variables for every role it starts, so a role needs no flags at all.

A role opens its session like this (`ddc.runtime.role.parse_role` puts the environment's values into
the defaults of the ``--zenoh.*`` flags)::

    args = parse_role(SimCfg, argv, prog="ddc sim", description="...")
    with open_session(args.zenoh) as session:
        run(args.cfg, session)
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import pathlib
import re
import socket
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import zenoh

from ddc import verbs

DEFAULT_ROUTER_PORT = 7447
DEFAULT_ROUTER_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_ROUTER_PORT}"
DEFAULT_PEER_LISTEN = "tcp/127.0.0.1:0"

ENV_MODE = "DDC_ZENOH_MODE"
ENV_CONNECT = "DDC_ZENOH_CONNECT"
ENV_LISTEN = "DDC_ZENOH_LISTEN"
ENV_CONFIG = "DDC_ZENOH_CONFIG"

Mode = Literal["peer", "client", "router"]
MODES: tuple[str, ...] = ("peer", "client", "router")

_ENDPOINT_RE = re.compile(r"^[a-z][a-z0-9+-]*/\S+$")


@dataclass(frozen=True, kw_only=True)
class ZenohCfg:
    """How one process joins the Zenoh network (see the module docstring for the scheme)."""

    mode: Mode = "peer"
    """Zenoh node kind: `peer` (roles; direct links to other peers), `client` (everything through
    the router) or `router` (the rendezvous point a stack's peers connect to)."""
    connect: tuple[str, ...] = (DEFAULT_ROUTER_ENDPOINT,)
    """Endpoints to connect to, e.g. tcp/127.0.0.1:7447 (the stack's router); retried in the
    background until they answer."""
    listen: tuple[str, ...] = (DEFAULT_PEER_LISTEN,)
    """Endpoints to listen on; port 0 picks a free port, which gossip tells the other peers."""
    multicast_scouting: bool = False
    """UDP multicast discovery; off by default so stacks are isolated and explicit."""
    gossip: bool = True
    """Gossip scouting over existing links: how peers learn each other's locators from the router."""
    shared_memory: bool = False
    """Zenoh shared-memory transport between processes on one machine."""
    connect_retry_ms: int = 250
    """First retry period for connect endpoints that do not answer yet (doubles up to 2 s)."""
    config_file: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """Zenoh JSON5 config file loaded first (TLS, access control, ...; default none); the fields above
    override it."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"zenoh mode must be one of {MODES}, got {self.mode!r}")
        for ep in (*self.connect, *self.listen):
            if not _ENDPOINT_RE.match(ep):
                raise ValueError(
                    f"bad zenoh endpoint {ep!r}: expected <proto>/<address>, e.g. tcp/127.0.0.1:7447"
                )
        if self.mode == "client" and not self.connect:
            raise ValueError("zenoh client mode needs at least one connect endpoint (the router)")
        if self.mode == "router" and not self.listen:
            raise ValueError("a zenoh router needs at least one listen endpoint")
        if self.connect_retry_ms <= 0:
            raise ValueError(f"connect_retry_ms must be > 0, got {self.connect_retry_ms}")


def router_cfg(endpoint: str = DEFAULT_ROUTER_ENDPOINT, *, connect: tuple[str, ...] = ()) -> ZenohCfg:
    """The router of a stack: listens on ``endpoint``; ``connect`` lists other routers to mesh with."""
    return ZenohCfg(mode="router", listen=(endpoint,), connect=connect)


def peer_cfg(router: str = DEFAULT_ROUTER_ENDPOINT) -> ZenohCfg:
    """A role's peer session attached to the router at ``router``."""
    return ZenohCfg(mode="peer", connect=(router,), listen=(DEFAULT_PEER_LISTEN,))


# --------------------------------------------------------------------------------------------
# Pure config rendering (testable without opening anything)
# --------------------------------------------------------------------------------------------


def zenoh_config_dict(cfg: ZenohCfg) -> dict[str, Any]:
    """The explicit Zenoh settings for ``cfg``, as ``{"json/path": value}`` (inserted over any file).

    Every discovery-related setting is spelled out so behaviour does not depend on Zenoh's defaults.
    """
    retry = {
        "period_init_ms": cfg.connect_retry_ms,
        "period_max_ms": max(2000, cfg.connect_retry_ms),
        "period_increase_factor": 2.0,
    }
    settings: dict[str, Any] = {
        "mode": cfg.mode,
        "connect/endpoints": list(cfg.connect),
        "connect/retry": retry,
        "listen/endpoints": list(cfg.listen),
        # a role that cannot bind what it was told to listen on must fail loudly, not run deaf
        "listen/exit_on_failure": True,
        "scouting/multicast/enabled": cfg.multicast_scouting,
        "scouting/multicast/listen": cfg.multicast_scouting,
        "scouting/gossip/enabled": cfg.gossip,
        "scouting/gossip/multihop": False,
        "scouting/gossip/autoconnect": {"router": [], "peer": ["router", "peer"]},
        "transport/shared_memory/enabled": cfg.shared_memory,
    }
    if cfg.mode in ("peer", "router"):
        # peers/routers: never give up on a connect endpoint, keep retrying in the background,
        # so a role may start before its router (or outlive a router restart)
        settings["connect/timeout_ms"] = -1  # -1: retry forever (0 would mean: give up at once)
        settings["connect/exit_on_failure"] = False
    if cfg.mode == "router":
        settings["routing/router/peers_failover_brokering"] = True
    return settings


def zenoh_config(cfg: ZenohCfg) -> zenoh.Config:
    """Build the ``zenoh.Config`` for ``cfg`` (the file, if any, then the explicit settings)."""
    conf = zenoh.Config.from_file(str(cfg.config_file)) if cfg.config_file else zenoh.Config()
    for path, value in zenoh_config_dict(cfg).items():
        conf.insert_json5(path, json.dumps(value))
    return conf


# --------------------------------------------------------------------------------------------
# Environment and command line
# --------------------------------------------------------------------------------------------


def split_endpoints(text: str) -> tuple[str, ...]:
    """Parse an endpoint list from an env var / flag value: comma or whitespace separated."""
    return tuple(part for part in re.split(r"[,\s]+", text.strip()) if part)


def zenoh_cfg_from_env(base: ZenohCfg | None = None, env: Mapping[str, str] | None = None) -> ZenohCfg:
    """``base`` (default: ``ZenohCfg()``) with ``DDC_ZENOH_*`` environment variables applied."""
    cfg = base if base is not None else ZenohCfg()
    env = os.environ if env is None else env
    changes: dict[str, Any] = {}
    if env.get(ENV_MODE):
        changes["mode"] = env[ENV_MODE].strip()
    if ENV_CONNECT in env:
        changes["connect"] = split_endpoints(env[ENV_CONNECT])
    if ENV_LISTEN in env:
        changes["listen"] = split_endpoints(env[ENV_LISTEN])
    if env.get(ENV_CONFIG):
        changes["config_file"] = pathlib.Path(env[ENV_CONFIG])
    return dataclasses.replace(cfg, **changes) if changes else cfg


# --------------------------------------------------------------------------------------------
# Opening sessions
# --------------------------------------------------------------------------------------------

_log_initialized = False


def _init_zenoh_log() -> None:
    """Let ``RUST_LOG`` turn on Zenoh's own logging (once per process); silent otherwise."""
    global _log_initialized
    if not _log_initialized:
        _log_initialized = True
        with contextlib.suppress(Exception):  # logging is a convenience, never a reason to fail
            zenoh.try_init_log_from_env()


_open_sessions: list[zenoh.Session] = []
_open_sessions_lock = threading.Lock()
_shutdown_hook_installed = False


def _close_open_sessions() -> None:
    with _open_sessions_lock:
        sessions = list(_open_sessions)
        _open_sessions.clear()
    for s in sessions:
        with contextlib.suppress(Exception):
            if not s.is_closed():
                s.close()


def _close_at_shutdown(session: zenoh.Session) -> None:
    """Close ``session`` when the interpreter shuts down, *before* it joins non-daemon threads.

    A callback subscriber runs on a non-daemon ``pyo3-closure`` thread that only ends when its
    session closes, so a role that forgets to close its session would hang at exit forever (and be
    SIGKILLed by the launcher). ``threading._register_atexit`` runs before that join; plain
    ``atexit`` runs after it, too late. (Sessions cannot be weak-referenced: closed ones are pruned
    whenever a new one is opened.)
    """
    global _shutdown_hook_installed
    with _open_sessions_lock:
        _open_sessions[:] = [s for s in _open_sessions if not s.is_closed()]
        _open_sessions.append(session)
        install = not _shutdown_hook_installed
        _shutdown_hook_installed = True
    register = getattr(threading, "_register_atexit", None)
    if install and register is not None:
        with contextlib.suppress(RuntimeError):  # already shutting down
            register(_close_open_sessions)


def open_session(cfg: ZenohCfg | None = None) -> zenoh.Session:
    """Open a Zenoh session for ``cfg`` (default: ``ZenohCfg()`` with the environment applied).

    Use it as a context manager (``with open_session(cfg) as session:``); the session is also closed
    at interpreter shutdown if the caller forgets.
    """
    cfg = zenoh_cfg_from_env() if cfg is None else cfg
    _init_zenoh_log()
    session = zenoh.open(zenoh_config(cfg))
    _close_at_shutdown(session)
    return session


def start_router(cfg: ZenohCfg | str = DEFAULT_ROUTER_ENDPOINT) -> zenoh.Session:
    """Start a Zenoh router in this process; it routes for as long as the returned session is open.

    Args:
        cfg: a router config, or just the endpoint to listen on (see :func:`router_cfg`).
    """
    if isinstance(cfg, str):
        cfg = router_cfg(cfg)
    if cfg.mode != "router":
        cfg = dataclasses.replace(cfg, mode="router")
    return open_session(cfg)


# --------------------------------------------------------------------------------------------
# Endpoint helpers
# --------------------------------------------------------------------------------------------


def endpoint_host_port(endpoint: str) -> tuple[str, int]:
    """``tcp/127.0.0.1:7447`` -> ``("127.0.0.1", 7447)``; raises ValueError for non-TCP/UDP forms."""
    proto, _, addr = endpoint.partition("/")
    addr = addr.split("#", 1)[0]  # zenoh endpoints may carry #config
    if proto not in ("tcp", "udp", "tls", "quic") or ":" not in addr:
        raise ValueError(f"not a host:port endpoint: {endpoint!r}")
    host, _, port = addr.rpartition(":")
    host = host.strip("[]")
    return host, int(port)


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that is free right now (the OS picks it; tiny race until it is bound)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<free port>``: a private router endpoint for one stack or one test."""
    return f"tcp/{host}:{free_tcp_port(host)}"


def probe_endpoint(endpoint: str, timeout_s: float = 0.5) -> bool:
    """One attempt: does a TCP listener accept on ``endpoint`` right now?"""
    host, port = endpoint_host_port(endpoint)
    if host in ("0.0.0.0", "::", ""):
        host = "127.0.0.1"
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def wait_for_endpoint(endpoint: str, timeout_s: float = 20.0, poll_s: float = 0.05) -> bool:
    """Poll until a TCP listener accepts on ``endpoint`` (e.g. the router came up); True if it did."""
    deadline = time.monotonic() + timeout_s
    while not probe_endpoint(endpoint):
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
    return True
