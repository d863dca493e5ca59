"""The one console command: ``ddc <verb> ...``.

Each verb lives in its role's ``cli.py`` (tools in ``ddc/tools/``); this module only dispatches, importing
the verb's module lazily so that ``ddc --help`` stays fast and importing one role never drags in another.
Every verb's ``main(argv)`` parses a config dataclass with `ddc.verbs.parse` and runs under
`ddc.verbs.guard` (same exit codes everywhere: 2 usage, 130 Ctrl-C, 141 closed pipe).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

# verb -> (module with a ``main(argv)``, one-line summary)
VERBS: dict[str, tuple[str, str]] = {
    "launch": ("ddc.runtime.cli", "start every role of a stack file as its own process"),
    "secure": ("ddc.runtime.secure_cli", "certificates, TLS and access control for a stack's Zenoh network"),
    "sim": ("ddc.sim_worker.cli", "MuJoCo sim worker (realtime or lockstep) over Zenoh"),
    "control": ("ddc.controller.cli", "the G1 LowCmd loop: observation, policy, safety"),
    "bridge": ("ddc.deploy.cli", "the real robot: its DDS rt/lowstate|rt/lowcmd to Zenoh and back"),
    "op": ("ddc.deploy.op_cli", "operator commands: start, stop, damp, estop, band-on/off (or keyboard)"),
    "view": ("ddc.scorer.viewer.cli", "live Rerun view of a robot stream"),
    "train": ("ddc.trainer.cli", "FastSAC learner (`ddc train`) and rollout workers (`ddc train worker`)"),
    "export": ("ddc.trainer.export_cli", "a training checkpoint to an ONNX actor with the controller's contract"),
    "motions": ("ddc.motions.cli", "build, inspect and load the stratified single-leg motion set"),
    "score": ("ddc.scorer.cli", "score policies on the benchmark; checkpoint sweeps; distributed scoring"),
    "check": ("ddc.tools.check", "numerical self-checks (e.g. `ddc check com`)"),
    "bench": ("ddc.tools.bench.cli", "speed figures as ratios against a baseline measured in the same run"),
    "demo": ("ddc.tools.demo", "sim + controller + Rerun logger, headless, writes an .rrd and a summary"),
}


def _usage() -> str:
    width = max(len(v) for v in VERBS)
    lines = ["usage: ddc <verb> [args...]", "", "verbs:"]
    lines += [f"  {verb:<{width}}  {summary}" for verb, (_, summary) in VERBS.items()]
    lines += ["", "`ddc <verb> --help` explains each verb."]
    return "\n".join(lines)


def check_argv(argv: Sequence[str]) -> str | None:
    """Parse ``ddc <verb> args...`` (``argv`` without the leading ``ddc``) with the verb's own parser, running
    nothing; returns what is wrong in one line, or None when it parses."""
    import contextlib
    import io

    from ddc.verbs import UsageError

    if not argv:
        return "no verb"
    verb, rest = argv[0], list(argv[1:])
    if verb not in VERBS:
        return f"unknown verb {verb!r} (verbs: {', '.join(VERBS)})"
    module = importlib.import_module(VERBS[verb][0])
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            module.parse(rest)
    except UsageError as exc:
        return str(exc)
    except SystemExit as exc:  # --help in a role's argv: it prints help and does nothing
        return None if exc.code in (0, None) else f"exit {exc.code}"
    return None


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``ddc <verb> args...`` to the verb's ``main``; returns the process exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:
        print(_usage(), file=sys.stderr)
        return 2
    if args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    from ddc.runtime.spawn import watch_parent

    watch_parent()  # a role spawned by another ddc process dies with it
    _heed_sigint()
    verb, rest = args[0], args[1:]
    if verb not in VERBS:
        print(f"ddc: unknown verb {verb!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    from ddc.verbs import guard

    return guard(f"ddc {verb}", lambda: importlib.import_module(VERBS[verb][0]).main(rest))


def _heed_sigint() -> None:
    """Make SIGINT interrupt this process even when it was started with SIGINT ignored.

    A shell starts a background job (``ddc launch ... &`` in a script, ``nohup``) with SIGINT ignored, every
    process it starts inherits that, and Python then installs no KeyboardInterrupt handler: Ctrl-C and the
    launcher's graceful stop (SIGINT to each role) would do nothing, and a role would run until killed.
    """
    import signal

    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


if __name__ == "__main__":
    sys.exit(main())
