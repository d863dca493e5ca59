"""The one console command: ``ddc <verb> ...``.

Each verb lives in its role's ``cli.py``; this module only dispatches, importing the verb's module
lazily so that ``ddc --help`` stays fast and importing one role never drags in another.
"""

from __future__ import annotations

import importlib
import sys

# verb -> (module with a ``main(argv)``, one-line summary)
VERBS: dict[str, tuple[str, str]] = {
    "launch": ("ddc.runtime.cli", "start every role of a stack file as its own process"),
    "secure": ("ddc.runtime.secure_cli", "certificates, TLS and access control for a stack's Zenoh network"),
    "sim": ("ddc.sim_worker.cli", "MuJoCo sim worker (realtime or lockstep) over Zenoh"),
    "control": ("ddc.controller.cli", "the G1 LowCmd loop: observation, policy, safety"),
    "view": ("ddc.scorer.view_cli", "live Rerun view of a robot stream"),
    "motions": ("ddc.motions.cli", "build, inspect and load the stratified single-leg motion set"),
    "train": ("ddc.trainer.cli", "FastSAC learner (`ddc train`) and rollout workers (`ddc train worker`)"),
    "export": ("ddc.deploy.cli", "export a training checkpoint to an ONNX actor with the controller's contract"),
    "score": ("ddc.scorer.cli", "score policies on the benchmark; checkpoint sweeps; distributed scoring"),
    "check": ("ddc.check", "numerical self-checks (e.g. `ddc check com`)"),
    "bench": ("ddc.bench.cli", "speed figures as ratios against a baseline measured in the same run"),
    "demo": ("ddc.demo", "sim + controller + Rerun logger, headless, writes an .rrd and a summary"),
}


def _usage() -> str:
    width = max(len(v) for v in VERBS)
    lines = ["usage: ddc <verb> [args...]", "", "verbs:"]
    lines += [f"  {verb:<{width}}  {summary}" for verb, (_, summary) in VERBS.items()]
    lines += ["", "`ddc <verb> --help` explains each verb."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``ddc <verb> args...`` to the verb's ``main``; returns the process exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    verb, rest = args[0], args[1:]
    if verb not in VERBS:
        print(f"ddc: unknown verb {verb!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(VERBS[verb][0])
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
