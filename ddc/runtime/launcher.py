"""``ddc launch``: start every role of a stack as its own process, supervise it, stop it cleanly.

Process model
-------------
- Each role runs in **its own session and process group** (``setsid``); everything it spawns stays in
  that group unless it calls ``setsid`` itself. Stopping a role signals the whole group.
- Each child gets ``PR_SET_PDEATHSIG = SIGKILL`` (Linux, via ``prctl`` in a ``preexec_fn``): if the
  launcher dies, even by SIGKILL, the kernel kills the role. Children are spawned from the thread that
  calls :meth:`Launcher.run` (the main thread from the CLI) because the kernel ties the death signal
  to the *thread* that forked.
- A **watchdog** process (``_watchdog.py``, its own session) holds a pipe from the launcher and
  SIGKILLs every registered process group when that pipe closes, so grandchildren die with the
  launcher too.
- When a role exits on its own, what is left of its process group is SIGKILLed (cgroup-like
  semantics: a restarted role never finds its previous helpers still running).
- stdout/stderr lines of each role are streamed to the launcher's stdout/stderr prefixed
  ``[<role>] ``; the launcher's own lines are prefixed ``[launch] `` and go to stderr.
- With ``[zenoh] router = true`` a Zenoh router (``ddc launch --router-only``) is started first as the
  pseudo-role ``router``; roles start once it accepts connections, with ``DDC_ZENOH_MODE``,
  ``DDC_ZENOH_CONNECT``, ``DDC_ZENOH_LISTEN``, ``DDC_STACK`` and ``DDC_ROLE`` in their environment
  (see :mod:`ddc.runtime.session`) and the ``ddc`` package on ``PYTHONPATH``.

Stopping
--------
SIGINT (Ctrl-C), SIGTERM or SIGHUP to the launcher, ``--duration`` elapsing, a required role ending
for good, or every role having ended: each role's group gets its ``stop_signal`` (SIGINT by default),
then after ``grace_s`` SIGKILL; the router is stopped last. A second Ctrl-C skips the grace period.

Restarts: ``on-failure`` restarts after a non-zero exit, ``always`` after any exit, up to
``max_restarts`` times, waiting ``backoff_s`` doubling up to ``backoff_max_s``.

Exit codes
----------
=====  =====================================================================================
0      clean: roles completed, or were stopped (Ctrl-C/SIGTERM/--duration) and exited in time.
       An interrupted launch whose shutdown was clean exits 0, not 130.
1      a required role (or the router) failed for good: non-zero exit with no restarts left.
2      bad stack file, bad wiring (e.g. a type mismatch on a topic) or bad command line.
3      no role failed, but some process ignored its stop signal and had to be SIGKILLed.
=====  =====================================================================================
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import FrameType
from typing import IO, Annotated, TextIO

from ddc import verbs
from ddc.runtime.session import (
    DEFAULT_ROUTER_ENDPOINT,
    ENV_CONFIG,
    ENV_CONNECT,
    ENV_LISTEN,
    ENV_MODE,
    endpoint_host_port,
    free_tcp_port,
    probe_endpoint,
    router_cfg,
    start_router,
)
from ddc.runtime.stack import RoleSpec, Stack, StackError, check_wiring

EXIT_OK = 0
EXIT_ROLE_FAILED = 1
EXIT_BAD_STACK = 2
EXIT_UNCLEAN_STOP = 3

ENV_STACK = "DDC_STACK"
ENV_ROLE = "DDC_ROLE"

ROUTER_ROLE = "router"
ROUTER_READY_TIMEOUT_S = 30.0
_POLL_S = 0.05
_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True, kw_only=True)
class LaunchCfg:
    """Options of ``ddc launch`` (the stack file itself is the positional argument)."""

    duration: Annotated[float | None, verbs.OPT_FLOAT] = None
    """Run this many seconds, then stop every role (default: until Ctrl-C or a required role ends)."""
    grace: Annotated[float | None, verbs.OPT_FLOAT] = None
    """Seconds a role gets to exit after its stop signal before SIGKILL (default: the stack's grace_s)."""
    router_endpoint: Annotated[str | None, verbs.OPT_ENDPOINT] = None
    """Override the stack's [zenoh] endpoint (where the router listens, roles connect); port 0 = free port."""
    no_router: Annotated[bool, verbs.FLAG] = False
    """Do not start the stack's router: the roles use one already running."""
    roles: Annotated[tuple[str, ...], verbs.DOC_DEFAULT] = ()
    """Start only these roles (default: all), e.g. this machine's share of a multi-machine stack."""
    check: bool = False
    """Validate the stack file, its wiring and every ``ddc`` role's verb and flags; print the plan, start
    nothing."""
    router_only: bool = False
    """Run just a Zenoh router on --router-endpoint (default tcp/127.0.0.1:7447) until interrupted."""
    router_config: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """With --router-only: a Zenoh JSON5 config file for the router (e.g. ``router.json5`` of
    ``ddc secure init``: TLS with client certificates and access control)."""
    watchdog: bool = True
    """Run the watchdog process that kills every role's process group if the launcher dies."""

    def __post_init__(self) -> None:
        if self.duration is not None and self.duration < 0:
            raise ValueError(f"duration must be >= 0, got {self.duration}")
        if self.grace is not None and self.grace < 0:
            raise ValueError(f"grace must be >= 0, got {self.grace}")


# --------------------------------------------------------------------------------------------
# Pure helpers
# --------------------------------------------------------------------------------------------


def resolve_argv(argv: tuple[str, ...] | list[str]) -> list[str]:
    """``ddc ...`` -> ``[sys.executable, -m, ddc, ...]``; ``python ...`` -> ``[sys.executable, ...]``."""
    argv = list(argv)
    if argv and argv[0] == "ddc":
        return [sys.executable, "-m", "ddc", *argv[1:]]
    if argv and argv[0] in ("python", "python3"):
        return [sys.executable, *argv[1:]]
    return argv


def ddc_root() -> str:
    """The folder that holds the ``ddc`` package the launcher itself runs."""
    import ddc

    return str(pathlib.Path(ddc.__file__).resolve().parent.parent)


def role_env(
    stack: Stack, role: RoleSpec, *, endpoint: str, base: Mapping[str, str] | None = None
) -> dict[str, str]:
    """The environment a role runs with: the launcher's, the stack's Zenoh wiring, then ``role.env``."""
    env = dict(os.environ if base is None else base)
    env[ENV_MODE] = stack.zenoh.mode
    env[ENV_CONNECT] = ",".join((endpoint, *stack.zenoh.connect))
    env[ENV_LISTEN] = ",".join(stack.zenoh.listen)
    secured = stack.zenoh.role_config(role.name)
    if secured is not None:  # a client of the router, with its own certificate (see runtime.security)
        env[ENV_MODE] = "client"
        env[ENV_LISTEN] = ""
        env[ENV_CONFIG] = str(secured.resolve())
    env[ENV_STACK] = stack.name
    env[ENV_ROLE] = role.name
    env["PYTHONUNBUFFERED"] = "1"  # stream lines as they are printed, not when a buffer fills
    root = ddc_root()
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if root not in paths:
        env["PYTHONPATH"] = os.pathsep.join([root, *paths])
    env.update(role.env)
    return env


def _free_port_endpoint(endpoint: str, host: str) -> str:
    """``endpoint`` (port 0) with a free port: ``tls/localhost:0`` -> ``tls/localhost:40123``."""
    host = host or "127.0.0.1"
    return f"{endpoint.split('/', 1)[0]}/{host}:{free_tcp_port(host)}"


def exit_text(rc: int | None) -> str:
    """``-2`` -> ``SIGINT``, ``3`` -> ``3``, None -> ``-``."""
    if rc is None:
        return "-"
    if rc < 0:
        try:
            return signal.Signals(-rc).name
        except ValueError:
            return f"signal {-rc}"
    return str(rc)


def _load_prctl() -> Callable[..., int] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl  # type: ignore[no-any-return]
    except (OSError, AttributeError):
        return None


# --------------------------------------------------------------------------------------------
# Supervision
# --------------------------------------------------------------------------------------------


@dataclass(kw_only=True)
class ChildState:
    """What the launcher knows about one role (or the router) at run time; also the summary row."""

    spec: RoleSpec
    argv: list[str]
    env: dict[str, str]
    state: str = "waiting"  # waiting | running | backoff | done
    popen: subprocess.Popen[bytes] | None = None
    pid: int | None = None
    starts: int = 0
    restarts: int = 0
    exit_codes: list[int] = dataclasses.field(default_factory=list)
    next_start: float = 0.0
    stopping: bool = False
    killed: bool = False
    outcome: str = "not started"
    readers: list[threading.Thread] = dataclasses.field(default_factory=list)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def last_exit(self) -> int | None:
        return self.exit_codes[-1] if self.exit_codes else None


class Launcher:
    """Runs one stack: see the module docstring. ``Launcher(stack, cfg).run()`` returns the exit code."""

    def __init__(self, stack: Stack, cfg: LaunchCfg, *, out: TextIO | None = None, err: TextIO | None = None):
        self.stack = stack
        self.cfg = cfg
        self.out = out or sys.stdout
        self.err = err or sys.stderr
        self.grace_s = cfg.grace if cfg.grace is not None else stack.grace_s
        self._out_lock = threading.Lock()
        self._prctl = _load_prctl()
        self._stop_reason: str | None = None
        self._force = False
        self._watchdog: subprocess.Popen[bytes] | None = None
        self._watchdog_w: int | None = None
        self.router: ChildState | None = None
        self.children: list[ChildState] = []
        self.failure: str | None = None
        self.endpoint = cfg.router_endpoint or stack.zenoh.endpoint

    # -- output --------------------------------------------------------------------------------

    def _write(self, stream: TextIO, text: str) -> None:
        with self._out_lock:
            try:
                stream.write(text)
                stream.flush()
            except (OSError, ValueError):  # closed or broken pipe: output is best effort
                pass

    def say(self, msg: str) -> None:
        """Print one launcher line (``[launch] ...``) to stderr."""
        self._write(self.err, f"[launch] {msg}\n")

    def _pump(self, name: str, pipe: IO[bytes], stream: TextIO) -> None:
        try:
            for raw in iter(pipe.readline, b""):
                line = raw.decode("utf-8", "replace").rstrip("\r\n")
                self._write(stream, f"[{name}] {line}\n")
        except (OSError, ValueError):
            pass
        finally:
            with contextlib.suppress(OSError):
                pipe.close()

    # -- signals -------------------------------------------------------------------------------

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if self._stop_reason is None:
            self._stop_reason = f"{name} received"
        elif not self._force:
            self._force = True

    def request_stop(self, reason: str = "stop requested") -> None:
        """Ask the run loop to stop the stack (thread-safe; what the signal handlers do)."""
        if self._stop_reason is None:
            self._stop_reason = reason

    # -- watchdog ------------------------------------------------------------------------------

    def _start_watchdog(self) -> None:
        if not self.cfg.watchdog:
            return
        r, w = os.pipe()
        script = pathlib.Path(__file__).with_name("_watchdog.py")
        try:
            self._watchdog = subprocess.Popen(
                [sys.executable, "-S", str(script)],
                stdin=r,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
                close_fds=True,
            )
        except OSError as exc:
            os.close(w)
            self.say(f"warning: watchdog not started ({exc}); grandchildren may outlive a killed launcher")
            return
        finally:
            os.close(r)
        self._watchdog_w = w
        self.say(f"watchdog pid {self._watchdog.pid}")

    def _tell_watchdog(self, line: str) -> None:
        if self._watchdog_w is None:
            return
        with contextlib.suppress(OSError):
            os.write(self._watchdog_w, f"{line}\n".encode())

    def _stop_watchdog(self) -> None:
        if self._watchdog_w is not None:
            os.close(self._watchdog_w)
            self._watchdog_w = None
        if self._watchdog is not None:
            try:
                self._watchdog.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._watchdog.kill()
                self._watchdog.wait()

    # -- processes -----------------------------------------------------------------------------

    def _preexec(self) -> Callable[[], None] | None:
        prctl = self._prctl
        if prctl is None:
            return None
        parent = os.getpid()

        def child_setup() -> None:  # runs in the child between fork and exec: keep it tiny
            prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
            if os.getppid() != parent:  # the launcher died before prctl took effect
                os._exit(1)

        return child_setup

    def _spawn(self, child: ChildState) -> None:
        cwd = str(child.spec.cwd) if child.spec.cwd is not None else None
        try:
            popen = subprocess.Popen(
                child.argv,
                env=child.env,
                cwd=cwd,
                stdin=None if child.spec.interactive else subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                start_new_session=True,
                preexec_fn=self._preexec(),
                close_fds=True,
            )
        except OSError as exc:
            # cannot even start (no such program, bad cwd): an exit like any other, code 127
            self.say(f"role {child.name!r} could not start: {exc}")
            child.starts += 1
            self._handle_exit(child, 127)
            return
        self._tell_watchdog(f"+{popen.pid}")
        child.popen, child.pid, child.state = popen, popen.pid, "running"
        child.starts += 1
        child.outcome = "running"
        assert popen.stdout is not None and popen.stderr is not None
        child.readers = [
            threading.Thread(target=self._pump, args=(child.name, popen.stdout, self.out), daemon=True),
            threading.Thread(target=self._pump, args=(child.name, popen.stderr, self.err), daemon=True),
        ]
        for t in child.readers:
            t.start()
        again = f" (restart {child.restarts}/{child.spec.max_restarts})" if child.starts > 1 else ""
        self.say(f"started {child.name!r} pid {popen.pid}{again}: {' '.join(child.argv)}")

    def _sweep_group(self, child: ChildState) -> None:
        """SIGKILL whatever is left in the role's process group, then forget the group."""
        if child.pid is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(child.pid, signal.SIGKILL)
        self._tell_watchdog(f"-{child.pid}")

    def _handle_exit(self, child: ChildState, rc: int) -> None:
        child.exit_codes.append(rc)
        if child.popen is not None:  # it ran: clear out its process group
            child.popen = None
            self._sweep_group(child)
        if child.stopping:
            child.state = "done"
            child.outcome = "killed" if child.killed else "stopped"
            return
        policy = child.spec.restart
        wants_restart = policy == "always" or (policy == "on-failure" and rc != 0)
        if wants_restart and child.restarts < child.spec.max_restarts and self._stop_reason is None:
            delay = min(child.spec.backoff_max_s, child.spec.backoff_s * (2**child.restarts))
            child.restarts += 1
            child.state = "backoff"
            child.next_start = time.monotonic() + delay
            self.say(
                f"role {child.name!r} exited with {exit_text(rc)}; "
                f"restart {child.restarts}/{child.spec.max_restarts} in {delay:.2g} s"
            )
            return
        child.state = "done"
        child.outcome = "completed" if rc == 0 else "failed"
        tail = "; no restarts left" if wants_restart else ""
        self.say(f"role {child.name!r} exited with {exit_text(rc)}{tail}")
        if child.spec.required and self._stop_reason is None:
            if rc != 0:
                self.failure = f"required role {child.name!r} failed ({exit_text(rc)})"
                self._stop_reason = self.failure
            else:
                self._stop_reason = f"required role {child.name!r} completed"

    def _poll(self, child: ChildState, now: float) -> None:
        if child.state == "running" and child.popen is not None:
            rc = child.popen.poll()
            if rc is not None:
                self._handle_exit(child, rc)
        elif child.state == "backoff" and now >= child.next_start:
            self._spawn(child)

    def _stop_children(self, children: list[ChildState]) -> None:
        """Signal, wait up to the grace period, SIGKILL the rest; reap everything."""
        for c in children:  # whoever already exited on its own is not "stopped" by us
            if c.state == "running" and c.popen is not None and (rc := c.popen.poll()) is not None:
                self._handle_exit(c, rc)
        running = [c for c in children if c.state == "running" and c.popen is not None]
        for c in children:
            if c.state in ("backoff", "waiting"):
                c.state = "done"
                c.outcome = "not started" if c.starts == 0 else "stopped while waiting to restart"
        for c in running:
            c.stopping = True
            sig = signal.Signals[c.spec.stop_signal]
            assert c.pid is not None
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(c.pid, sig)
        deadline = time.monotonic() + self.grace_s
        while any(c.popen is not None and c.popen.poll() is None for c in running):
            if self._force or time.monotonic() >= deadline:
                break
            time.sleep(_POLL_S)
        for c in running:
            popen = c.popen
            if popen is None:
                continue
            if popen.poll() is None:
                c.killed = True
                self.say(f"role {c.name!r} still running after {self.grace_s:g} s: SIGKILL")
                assert c.pid is not None
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(c.pid, signal.SIGKILL)
                try:
                    popen.wait(timeout=10.0)
                except subprocess.TimeoutExpired:  # e.g. stuck in uninterruptible sleep
                    self.say(f"role {c.name!r} (pid {c.pid}) did not die after SIGKILL")
                    continue
            rc = popen.returncode
            assert rc is not None
            self._handle_exit(c, rc)

    # -- the run loop ------------------------------------------------------------------------

    def _install_signals(self) -> dict[int, object]:
        old: dict[int, object] = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                old[sig] = signal.signal(sig, self._on_signal)
        return old

    def _make_children(self, endpoint: str, router: bool) -> None:
        names = self.cfg.roles or tuple(r.name for r in self.stack.roles)
        for spec in self.stack.roles:
            if spec.name in names:
                self.children.append(
                    ChildState(
                        spec=spec,
                        argv=resolve_argv(spec.argv),
                        env=role_env(self.stack, spec, endpoint=endpoint),
                    )
                )
        if router:
            spec = RoleSpec(
                name=ROUTER_ROLE,
                argv=("ddc", "launch", "--router-only", "--router-endpoint", endpoint)
                + (("--router-config", str((self.stack.zenoh.security / "router.json5").resolve()))
                   if self.stack.zenoh.security is not None else ()),
                restart="on-failure",
                max_restarts=5,
                backoff_s=0.5,
                backoff_max_s=5.0,
                required=True,
            )
            env = dict(os.environ)
            env["PYTHONUNBUFFERED"] = "1"
            paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
            env["PYTHONPATH"] = os.pathsep.join([ddc_root(), *paths])
            self.router = ChildState(spec=spec, argv=resolve_argv(spec.argv), env=env)

    def run(self) -> int:
        """Start the stack, supervise it until it stops, print the summary; returns the exit code."""
        t0 = time.monotonic()
        use_router = self.stack.zenoh.router and not self.cfg.no_router
        endpoint = self.endpoint
        try:
            host, port = endpoint_host_port(endpoint)
        except ValueError:
            host, port = "", -1
        if port == 0:
            endpoint = _free_port_endpoint(endpoint, host)
        self.endpoint = endpoint
        self._make_children(endpoint, use_router)
        old_handlers = self._install_signals()
        self.say(
            f"stack {self.stack.name!r}: {len(self.children)} role(s), zenoh endpoint {endpoint}"
            + (" (router started here)" if use_router else " (router expected there)")
        )
        self._start_watchdog()
        try:
            self._loop(t0, use_router)
        finally:
            try:
                self._stop_children(self.children)
                if self.router is not None:
                    self._stop_children([self.router])
            finally:
                self._stop_watchdog()
                for c in [*self.children, *([self.router] if self.router else [])]:
                    for t in c.readers:
                        t.join(timeout=1.0)
                for sig, handler in old_handlers.items():
                    signal.signal(sig, handler)  # type: ignore[arg-type]
        code = self._exit_code()
        self._summary(time.monotonic() - t0, code)
        return code

    def _loop(self, t0: float, use_router: bool) -> None:
        deadline = t0 + self.cfg.duration if self.cfg.duration is not None else None
        router_ready = not use_router
        router_deadline = t0 + ROUTER_READY_TIMEOUT_S
        if self.router is not None:
            self._spawn(self.router)
        while self._stop_reason is None:
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                self._stop_reason = f"--duration {self.cfg.duration:g} s elapsed"
                break
            if self.router is not None:
                self._poll(self.router, now)
                if self.router.state == "done":
                    self.failure = self.failure or f"zenoh router failed ({exit_text(self.router.last_exit)})"
                    self._stop_reason = self._stop_reason or self.failure
                    break
            if not router_ready:
                if (
                    self.router is not None
                    and self.router.state == "running"
                    and probe_endpoint(self.endpoint)
                ):
                    router_ready = True
                    self.say(f"router ready on {self.endpoint}")
                elif now >= router_deadline:
                    self.failure = (
                        f"zenoh router not reachable on {self.endpoint} after {ROUTER_READY_TIMEOUT_S:g} s"
                    )
                    self._stop_reason = self.failure
                    break
                else:
                    time.sleep(_POLL_S)
                    continue
            for c in self.children:
                if c.state == "waiting":
                    self._spawn(c)
                else:
                    self._poll(c, now)
                if self._stop_reason is not None:
                    break
            if self.children and all(c.state == "done" for c in self.children):
                self._stop_reason = self._stop_reason or "every role ended"
                break
            time.sleep(_POLL_S)
        self.say(f"stopping: {self._stop_reason}")

    def _exit_code(self) -> int:
        if self.failure is not None:
            return EXIT_ROLE_FAILED
        everyone = [*self.children, *([self.router] if self.router else [])]
        if any(c.killed for c in everyone):
            return EXIT_UNCLEAN_STOP
        return EXIT_OK

    def _summary(self, elapsed: float, code: int) -> None:
        rows = [*([self.router] if self.router else []), *self.children]
        width = max([4, *(len(c.name) for c in rows)])
        lines = [
            f"summary of stack {self.stack.name!r} after {elapsed:.1f} s ({self._stop_reason}): exit {code}"
        ]
        lines.append(f"  {'role':<{width}}  {'pid':>7}  starts  restarts  last-exit  outcome")
        for c in rows:
            pid = str(c.pid) if c.pid is not None else "-"
            lines.append(
                f"  {c.name:<{width}}  {pid:>7}  {c.starts:>6}  {c.restarts:>8}  "
                f"{exit_text(c.last_exit):>9}  {c.outcome}"
            )
        for line in lines:
            self.say(line)


# --------------------------------------------------------------------------------------------
# Entry points used by the CLI
# --------------------------------------------------------------------------------------------


def select_roles(stack: Stack, names: tuple[str, ...]) -> None:
    """Raise :class:`StackError` if ``names`` mentions a role the stack does not have."""
    known = {r.name for r in stack.roles}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise StackError(f"--roles: stack {stack.name!r} has no role(s) {unknown}; it has {sorted(known)}")


def plan(stack: Stack, cfg: LaunchCfg) -> list[str]:
    """Human-readable lines describing what ``run`` would start."""
    endpoint = cfg.router_endpoint or stack.zenoh.endpoint
    use_router = stack.zenoh.router and not cfg.no_router
    lines = [
        f"stack {stack.name!r}" + (f" from {stack.path}" if stack.path else ""),
        f"  zenoh: {'router on' if use_router else 'existing router at'} {endpoint}; roles "
        f"{stack.zenoh.mode}, listen {', '.join(stack.zenoh.listen)}",
    ]
    names = cfg.roles or tuple(r.name for r in stack.roles)
    for r in stack.roles:
        if r.name not in names:
            continue
        lines.append(
            f"  role {r.name!r}: {' '.join(r.argv)}  [restart {r.restart}"
            + (f" x{r.max_restarts}" if r.restart != "never" else "")
            + (", required" if r.required else "")
            + "]"
        )
        if r.publishes:
            lines.append(f"      publishes  {', '.join(map(str, r.publishes))}")
        if r.subscribes:
            lines.append(f"      subscribes {', '.join(map(str, r.subscribes))}")
    return lines


def check_role_argvs(stack: Stack) -> list[str]:
    """Parse the command line of every ``ddc <verb> ...`` role with that verb's own parser (nothing
    runs); one message per role whose verb is unknown or whose flags do not parse."""
    from ddc.cli import check_argv

    errors = []
    for role in stack.roles:
        if role.argv and role.argv[0] == "ddc":
            problem = check_argv(role.argv[1:])
            if problem is not None:
                errors.append(f"role {role.name!r} argv {' '.join(role.argv)!r}: {problem}")
    return errors


def run(cfg: LaunchCfg, stack: Stack, *, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Validate ``stack`` (wiring errors -> exit 2) and run it under ``cfg``; returns the exit code."""
    err = err or sys.stderr
    report = check_wiring(stack)
    for w in report.warnings:
        print(f"[launch] warning: {w}", file=err, flush=True)
    if not report.ok:
        for e in report.errors:
            print(f"[launch] error: {e}", file=err, flush=True)
        print(
            f"[launch] refusing to launch stack {stack.name!r}: {len(report.errors)} wiring error(s)",
            file=err,
        )
        return EXIT_BAD_STACK
    try:
        select_roles(stack, cfg.roles)
    except StackError as exc:
        print(f"[launch] error: {exc}", file=err, flush=True)
        return EXIT_BAD_STACK
    if cfg.check:
        bad = check_role_argvs(stack)
        for e in bad:
            print(f"[launch] error: {e}", file=err, flush=True)
        if bad:
            print(f"[launch] stack {stack.name!r}: {len(bad)} role command line(s) do not parse", file=err)
            return EXIT_BAD_STACK
        for line in plan(stack, cfg):
            print(line, file=out or sys.stdout)
        return EXIT_OK
    return Launcher(stack, cfg, out=out, err=err).run()


def run_router(endpoint: str | None = None, *, out: TextIO | None = None,
               config_file: pathlib.Path | None = None) -> int:
    """Run a Zenoh router on ``endpoint`` (with ``config_file`` loaded first, if given) in this process until
    SIGINT/SIGTERM/SIGHUP; returns 0."""
    out = out or sys.stdout
    endpoint = endpoint or DEFAULT_ROUTER_ENDPOINT
    host, port = endpoint_host_port(endpoint)
    if port == 0:
        endpoint = _free_port_endpoint(endpoint, host)
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            old[sig] = signal.signal(sig, _on_signal)
    try:
        session = start_router(dataclasses.replace(router_cfg(endpoint), config_file=config_file))
        try:
            print(f"zenoh router {session.info.zid()} listening on {endpoint}", file=out, flush=True)
            while not stop.wait(0.2):
                pass
        finally:
            session.close()
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return EXIT_OK
