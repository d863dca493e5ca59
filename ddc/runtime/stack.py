"""Stack files: which roles a ``ddc launch`` starts, how, and how they are wired.

A stack is a TOML file::

    name = "stand_realtime"          # optional (default: the file name)
    grace_s = 5.0                    # seconds a role gets to exit after SIGINT, then SIGKILL

    [zenoh]                          # optional
    router = true                    # start a Zenoh router for the stack (default true)
    endpoint = "tcp/127.0.0.1:7447"  # where the router listens and every role connects; port 0 = any free
    mode = "peer"                    # the roles' session mode: peer | client
    listen = ["tcp/127.0.0.1:0"]     # the roles' listen endpoints (tcp/0.0.0.0:0 across machines)
    connect = []                     # extra endpoints the roles connect to (e.g. a remote router)

    [[role]]
    name = "sim"
    argv = ["ddc", "sim", "--mode", "realtime"]  # "ddc" -> python -m ddc; "python" -> this Python
    env = { MUJOCO_GL = "egl" }      # added to the launcher's environment
    cwd = "."                        # relative to the stack file (default: the launcher's cwd)
    restart = "on-failure"           # never | on-failure | always
    max_restarts = 3                 # restarts before the role counts as failed
    backoff_s = 1.0                  # first restart delay, doubling up to backoff_max_s
    backoff_max_s = 30.0
    required = true                  # when it ends for good, the stack stops (exit 1 if it failed)
    stop_signal = "SIGINT"           # SIGINT (Python: KeyboardInterrupt -> clean close) or SIGTERM
    interactive = false              # give this role the launcher's stdin (at most one role)
    publishes = ["lowstate:LowState", "truth"]   # topic names from the registry, optional :Type
    subscribes = ["lowcmd:LowCmd"]

Wiring (:func:`check_wiring`) is checked before anything starts: unknown topics and explicit types
that disagree with the registry or with each other are errors (``ddc launch`` exits 2); a subscribed
topic that no role of the stack publishes is a warning (its publisher may run elsewhere).
"""

from __future__ import annotations

import pathlib
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from ddc.runtime.session import DEFAULT_PEER_LISTEN, DEFAULT_ROUTER_ENDPOINT, ZenohCfg
from ddc.runtime.topics import TOPICS, TopicError, is_message_name, same_message, topic

Restart = Literal["never", "on-failure", "always"]
RESTARTS: tuple[str, ...] = ("never", "on-failure", "always")
STOP_SIGNALS: tuple[str, ...] = ("SIGINT", "SIGTERM")
RESERVED_ROLE_NAMES = frozenset({"router", "launch"})

_ROLE_NAME_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")


class StackError(ValueError):
    """A stack file that cannot be run as written (``ddc launch`` exits 2)."""


@dataclass(frozen=True, kw_only=True)
class TopicUse:
    """One ``publishes``/``subscribes`` entry: a registry topic, optionally with its message type."""

    topic: str
    """Registry topic name, e.g. `lowstate`."""
    message: str | None = None
    """Explicit message type NAME (`lowstate:LowState`), checked against the registry."""

    @classmethod
    def parse(cls, text: str) -> TopicUse:
        """``"lowstate"`` or ``"lowstate:LowState"``."""
        if not isinstance(text, str) or not text.strip():
            raise StackError(f"topic entry must be a non-empty string, got {text!r}")
        name, sep, message = text.strip().partition(":")
        name, message = name.strip(), message.strip()
        if sep and not message:
            raise StackError(f"topic entry {text!r}: empty message type after ':'")
        return cls(topic=name, message=message or None)

    def __str__(self) -> str:
        return f"{self.topic}:{self.message}" if self.message else self.topic


@dataclass(frozen=True, kw_only=True)
class RoleSpec:
    """One ``[[role]]`` of a stack: a process to run and supervise."""

    name: str
    """Role name, used as the output prefix and in summaries."""
    argv: tuple[str, ...]
    """Command line; argv[0] `ddc` means `python -m ddc`, `python` means the launcher's Python."""
    env: Mapping[str, str] = field(default_factory=dict)
    """Environment variables added to (and overriding) the launcher's."""
    cwd: pathlib.Path | None = None
    """Working directory (relative paths resolve against the stack file's folder)."""
    restart: Restart = "never"
    """When to restart: never, on-failure (non-zero exit), always."""
    max_restarts: int = 3
    """Restarts allowed before the role counts as failed for good."""
    backoff_s: float = 1.0
    """Delay before the first restart; doubles each time up to backoff_max_s."""
    backoff_max_s: float = 30.0
    """Longest delay between restarts."""
    required: bool = True
    """When this role ends for good the whole stack stops; exit code 1 if it failed."""
    stop_signal: str = "SIGINT"
    """Signal sent to the role's process group to stop it before SIGKILL after the grace period."""
    interactive: bool = False
    """Give this role the launcher's stdin (others read /dev/null)."""
    publishes: tuple[TopicUse, ...] = ()
    """Topics the role writes."""
    subscribes: tuple[TopicUse, ...] = ()
    """Topics the role reads."""


@dataclass(frozen=True, kw_only=True)
class StackZenohCfg:
    """The ``[zenoh]`` table: the stack's router and how its roles join it."""

    router: bool = True
    """Start a Zenoh router process for the stack before any role."""
    endpoint: str = DEFAULT_ROUTER_ENDPOINT
    """Where the router listens and every role connects; port 0 picks a free port at launch."""
    mode: Literal["peer", "client"] = "peer"
    """Session mode of the roles."""
    listen: tuple[str, ...] = (DEFAULT_PEER_LISTEN,)
    """Listen endpoints of the roles (peers learn them by gossip and link directly)."""
    connect: tuple[str, ...] = ()
    """Extra endpoints the roles connect to, after the router endpoint."""
    security: pathlib.Path | None = None
    """Folder made by ``ddc secure init`` (relative to the stack file): the router takes its
    ``router.json5`` (TLS with client certificates, access control), each role its ``<role>.json5`` and
    runs as a Zenoh client; the endpoint must be ``tls/``."""

    def __post_init__(self) -> None:
        # reuse ZenohCfg's endpoint/mode validation
        ZenohCfg(mode=self.mode, connect=(self.endpoint, *self.connect), listen=self.listen)
        if self.security is not None and not self.endpoint.startswith("tls/"):
            raise ValueError(f"a secured stack needs a tls/ endpoint (e.g. tls/localhost:7447), got {self.endpoint!r}")

    def role_config(self, role: str) -> pathlib.Path | None:
        """The Zenoh config file of ``role`` in a secured stack (None if the stack is not secured)."""
        return None if self.security is None else self.security / f"{role}.json5"


@dataclass(frozen=True, kw_only=True)
class Stack:
    """A parsed stack file."""

    name: str
    """Stack name (printed in logs, exported to roles as DDC_STACK)."""
    roles: tuple[RoleSpec, ...]
    """Roles, started in file order."""
    zenoh: StackZenohCfg = field(default_factory=StackZenohCfg)
    """Router and session settings."""
    grace_s: float = 5.0
    """Seconds each role gets to exit after its stop signal before SIGKILL."""
    path: pathlib.Path | None = None
    """The file it was read from, if any."""

    def role(self, name: str) -> RoleSpec:
        """The role called ``name``."""
        for r in self.roles:
            if r.name == name:
                return r
        raise KeyError(name)


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------

_TOP_KEYS = {"name", "description", "grace_s", "zenoh", "role"}
_ZENOH_KEYS = {"router", "endpoint", "mode", "listen", "connect", "security"}
_ROLE_KEYS = {
    "name", "argv", "env", "cwd", "restart", "max_restarts", "backoff_s", "backoff_max_s", "required",
    "stop_signal", "interactive", "publishes", "subscribes", "description",
}  # fmt: skip


def _check_keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise StackError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")


def _typed(value: Any, types: Any, where: str) -> Any:
    # bool is an int in Python; never accept it where a number is meant
    if isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        raise StackError(f"{where}: expected a number, got {value!r}")
    if not isinstance(value, types):
        raise StackError(f"{where}: expected {getattr(types, '__name__', types)}, got {value!r}")
    return value


def _str_list(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise StackError(f"{where}: expected a list of strings, got {value!r}")
    return tuple(value)


def _parse_zenoh(table: Any, base_dir: pathlib.Path | None = None) -> StackZenohCfg:
    if not isinstance(table, dict):
        raise StackError(f"[zenoh] must be a table, got {table!r}")
    _check_keys(table, _ZENOH_KEYS, "[zenoh]")
    kwargs: dict[str, Any] = {}
    if "router" in table:
        kwargs["router"] = _typed(table["router"], bool, "[zenoh] router")
    if "endpoint" in table:
        kwargs["endpoint"] = _typed(table["endpoint"], str, "[zenoh] endpoint")
    if "mode" in table:
        mode = _typed(table["mode"], str, "[zenoh] mode")
        if mode not in ("peer", "client"):
            raise StackError(f"[zenoh] mode must be 'peer' or 'client', got {mode!r}")
        kwargs["mode"] = mode
    for k in ("listen", "connect"):
        if k in table:
            kwargs[k] = _str_list(table[k], f"[zenoh] {k}")
    if "security" in table:
        folder = pathlib.Path(_typed(table["security"], str, "[zenoh] security")).expanduser()
        if not folder.is_absolute() and base_dir is not None:
            folder = base_dir / folder
        kwargs["security"] = folder
    try:
        return StackZenohCfg(**kwargs)
    except ValueError as exc:
        raise StackError(f"[zenoh]: {exc}") from None


def _parse_role(table: Any, index: int, base_dir: pathlib.Path | None) -> RoleSpec:
    where = f"[[role]] #{index + 1}"
    if not isinstance(table, dict):
        raise StackError(f"{where} must be a table")
    if "name" in table and isinstance(table["name"], str):
        where = f"role {table['name']!r}"
    _check_keys(table, _ROLE_KEYS, where)
    for req in ("name", "argv"):
        if req not in table:
            raise StackError(f"{where}: missing required key {req!r}")
    name = _typed(table["name"], str, f"{where} name")
    if not _ROLE_NAME_RE.match(name):
        raise StackError(f"{where}: name must be letters, digits, '_', '-', '.'")
    if name in RESERVED_ROLE_NAMES:
        raise StackError(f"{where}: the name {name!r} is reserved for the launcher")
    argv = _str_list(table["argv"], f"{where} argv")
    if not argv or not argv[0]:
        raise StackError(f"{where}: argv must name a program")
    env_table = table.get("env", {})
    if not isinstance(env_table, dict):
        raise StackError(f"{where} env: expected a table of NAME = value")
    env: dict[str, str] = {}
    for k, v in env_table.items():
        if isinstance(v, dict | list):
            raise StackError(f"{where} env.{k}: expected a string, number or boolean, got {v!r}")
        env[k] = ("1" if v else "0") if isinstance(v, bool) else str(v)
    cwd = None
    if "cwd" in table:
        cwd = pathlib.Path(_typed(table["cwd"], str, f"{where} cwd")).expanduser()
        if not cwd.is_absolute() and base_dir is not None:
            cwd = base_dir / cwd
    restart = table.get("restart", "never")
    if restart not in RESTARTS:
        raise StackError(f"{where}: restart must be one of {RESTARTS}, got {restart!r}")
    max_restarts = _typed(table.get("max_restarts", 3), int, f"{where} max_restarts")
    backoff_s = float(_typed(table.get("backoff_s", 1.0), int | float, f"{where} backoff_s"))
    backoff_max_s = float(_typed(table.get("backoff_max_s", 30.0), int | float, f"{where} backoff_max_s"))
    if max_restarts < 0 or backoff_s < 0 or backoff_max_s < 0:
        raise StackError(f"{where}: max_restarts, backoff_s and backoff_max_s must be >= 0")
    stop_signal = table.get("stop_signal", "SIGINT")
    if stop_signal not in STOP_SIGNALS:
        raise StackError(f"{where}: stop_signal must be one of {STOP_SIGNALS}, got {stop_signal!r}")
    uses: dict[str, tuple[TopicUse, ...]] = {}
    for k in ("publishes", "subscribes"):
        uses[k] = tuple(TopicUse.parse(s) for s in _str_list(table.get(k, []), f"{where} {k}"))
    return RoleSpec(
        name=name,
        argv=argv,
        env=env,
        cwd=cwd,
        restart=restart,
        max_restarts=max_restarts,
        backoff_s=backoff_s,
        backoff_max_s=backoff_max_s,
        required=_typed(table.get("required", True), bool, f"{where} required"),
        stop_signal=stop_signal,
        interactive=_typed(table.get("interactive", False), bool, f"{where} interactive"),
        publishes=uses["publishes"],
        subscribes=uses["subscribes"],
    )


def parse_stack(data: Mapping[str, Any], *, path: pathlib.Path | None = None) -> Stack:
    """Build a :class:`Stack` from a parsed TOML document; raises :class:`StackError`."""
    where = str(path) if path else "stack"
    _check_keys(data, _TOP_KEYS, where)
    name = data.get("name", path.stem if path else "stack")
    _typed(name, str, f"{where}: name")
    grace_s = float(_typed(data.get("grace_s", 5.0), int | float, f"{where}: grace_s"))
    if grace_s < 0:
        raise StackError(f"{where}: grace_s must be >= 0")
    base_dir = path.parent if path else None
    zenoh_cfg = _parse_zenoh(data["zenoh"], base_dir) if "zenoh" in data else StackZenohCfg()
    role_tables = data.get("role", [])
    if not isinstance(role_tables, list):
        raise StackError(f"{where}: roles are written [[role]] (an array of tables)")
    roles = tuple(_parse_role(t, i, base_dir) for i, t in enumerate(role_tables))
    seen: set[str] = set()
    for r in roles:
        if r.name in seen:
            raise StackError(f"{where}: two roles are called {r.name!r}")
        seen.add(r.name)
    if sum(r.interactive for r in roles) > 1:
        raise StackError(f"{where}: at most one role may be interactive")
    if zenoh_cfg.security is not None:
        needed = [zenoh_cfg.security / "router.json5", *(zenoh_cfg.role_config(r.name) for r in roles)]
        missing = [str(f.name) for f in needed if f is not None and not f.is_file()]
        if missing:
            raise StackError(f"{where}: [zenoh] security folder {zenoh_cfg.security} lacks {missing}; make them "
                             f"with `ddc secure init {zenoh_cfg.security} --role <name> ...` (one per role)")
    return Stack(name=name, roles=roles, zenoh=zenoh_cfg, grace_s=grace_s, path=path)


SHIPPED_STACKS = pathlib.Path(__file__).resolve().parents[2] / "stacks"
"""The stack files that ship with the project (``stacks/`` at the repository root)."""


def resolve_stack_path(path: str | pathlib.Path) -> pathlib.Path:
    """The stack file ``path`` names, from any working directory: the path as given if it exists, else a
    relative path or a bare name looked up among the shipped stacks (``stacks/stand_realtime.toml``,
    ``stand_realtime.toml`` and ``stand_realtime`` all name the shipped one). Nothing found: the path as
    given (`load_stack` then says it is missing and which stacks ship)."""
    p = pathlib.Path(path)
    if p.exists() or p.is_absolute():
        return p
    name = p.name if p.suffix else f"{p.name}.toml"
    for candidate in (SHIPPED_STACKS.parent / p, SHIPPED_STACKS / name):
        if candidate.is_file():
            return candidate
    return p


def load_stack(path: str | pathlib.Path) -> Stack:
    """Read and parse a stack file (a path, or the name of a shipped stack: `resolve_stack_path`);
    raises :class:`StackError` with the file name on any problem."""
    p = resolve_stack_path(path)
    try:
        with p.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        shipped = ", ".join(sorted(f.stem for f in SHIPPED_STACKS.glob("*.toml"))) or "none"
        raise StackError(f"stack file not found: {p} (shipped stacks, by name from any folder: {shipped})") from None
    except tomllib.TOMLDecodeError as exc:
        raise StackError(f"{p}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise StackError(f"{p}: cannot read: {exc}") from None
    return parse_stack(data, path=p)


# --------------------------------------------------------------------------------------------
# Wiring
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class WiringReport:
    """What :func:`check_wiring` found."""

    errors: tuple[str, ...] = ()
    """Problems that make the stack unrunnable."""
    warnings: tuple[str, ...] = ()
    """Things worth knowing that do not stop the launch."""

    @property
    def ok(self) -> bool:
        """No errors."""
        return not self.errors


def check_wiring(stack: Stack) -> WiringReport:
    """Check every ``publishes``/``subscribes`` entry against the registry and against each other."""
    errors: list[str] = []
    warnings: list[str] = []
    # topic -> [(role, "publishes"/"subscribes", explicit type or None)]
    uses: dict[str, list[tuple[str, str, str | None]]] = {}
    for role in stack.roles:
        for verb, role_uses in (("publishes", role.publishes), ("subscribes", role.subscribes)):
            for use in role_uses:
                try:
                    t = topic(use.topic)
                except TopicError as exc:
                    errors.append(f"role {role.name!r} {verb} {str(use)!r}: {exc}")
                    continue
                if use.message is not None and not is_message_name(use.message):
                    errors.append(
                        f"role {role.name!r} {verb} {str(use)!r}: {use.message!r} is not a message NAME"
                    )
                    continue
                uses.setdefault(t.name, []).append((role.name, verb, use.message))

    for name, entries in uses.items():
        t = TOPICS[name]
        explicit_pubs = [(r, m) for r, v, m in entries if v == "publishes" and m is not None]
        explicit_subs = [(r, m) for r, v, m in entries if v == "subscribes" and m is not None]
        # against each other first: that is the message a user needs to fix a stack
        for pub_role, pub_msg in explicit_pubs:
            for sub_role, sub_msg in explicit_subs:
                if not same_message(pub_msg, sub_msg) and pub_role != sub_role:
                    errors.append(
                        f"topic {name!r}: role {sub_role!r} subscribes {sub_msg} but role {pub_role!r} "
                        f"publishes {pub_msg}"
                    )
        for i, (r1, m1) in enumerate(explicit_pubs):
            for r2, m2 in explicit_pubs[i + 1 :]:
                if not same_message(m1, m2):
                    errors.append(
                        f"topic {name!r}: roles {r1!r} and {r2!r} publish different types {m1} and {m2}"
                    )
        # then against the registry
        for role_name, verb, msg in entries:
            if msg is None:
                continue
            if t.message is None:
                errors.append(
                    f"topic {name!r} is a liveliness topic and carries no messages, "
                    f"but role {role_name!r} {verb} it as {msg}"
                )
            elif not same_message(msg, t.message):
                errors.append(
                    f"topic {name!r} ({t.key}) carries {t.message} (registry), but role {role_name!r} "
                    f"{verb} it as {msg}"
                )
        if t.kind == "pubsub" and not any(v == "publishes" for _, v, _ in entries):
            readers = sorted({r for r, v, _ in entries if v == "subscribes"})
            warnings.append(
                f"topic {name!r} ({t.key}) is subscribed by {', '.join(map(repr, readers))} "
                "but published by no role of this stack (expected from outside?)"
            )
    return WiringReport(errors=tuple(errors), warnings=tuple(warnings))
