"""The one way a ``ddc`` verb is declared: a frozen config dataclass parsed by tyro, run under one guard.

Every verb module has ``main(argv) -> int`` decorated with `entry`, and parses its config with `parse`
(or `parse_subcommand` for verbs with subcommands), so every command behaves the same:

- ``--help`` is generated from the config's field docstrings (nested configs become ``--outer.inner``
  flags, e.g. ``ddc control --balance.kp-stance ...``);
- a usage error (unknown flag, bad value, a config ``__post_init__`` refusing the value) prints **one**
  line ``ddc <verb>: error: ...`` to stderr and exits 2;
- Ctrl-C that reaches the verb ends it with exit 130 and no traceback;
- a closed pipe (``ddc secure acl | head``) ends it quietly with exit 141 (128 + SIGPIPE).

Importing this module is cheap (tyro is imported on first parse). Config modules use `DOC_DEFAULT` in
``Annotated[...]`` on fields whose default means "see the docstring" (``None``, ``""``, ``()``), so help
shows the docstring's explanation instead of ``(default: None)``; the name resolves lazily, when tyro
reads the type hints.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, TypeVar

T = TypeVar("T")

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141


class UsageError(Exception):
    """Bad command-line input: `entry` prints ``<prog>: error: <message>`` and exits 2."""

    def __init__(self, message: str, *, prog: str = "ddc") -> None:
        super().__init__(message)
        self.prog = prog


def __getattr__(name: str) -> Any:
    """tyro markers, imported lazily: ``DOC_DEFAULT`` hides the ``(default: ...)`` hint (the docstring
    says what the default means); ``FLATTEN`` puts a nested config's flags at the top level (no prefix);
    ``FLAG`` makes a bool a single switch; ``POSITIONAL`` makes a field a positional argument;
    ``OPT_<METAVAR>`` (``OPT_FLOAT``, ``OPT_PATH``, ...) is ``DOC_DEFAULT`` for an ``X | None`` field with
    that metavar instead of ``{None}|X``."""
    if name == "DOC_DEFAULT":
        import tyro

        return tyro.conf.arg(help_behavior_hint="")
    if name == "FLATTEN":
        import tyro

        return tyro.conf.arg(name="")
    if name == "FLAG":  # a bool that is only ever switched on: --no-router, not --no-router/--no-no-router
        import tyro

        return tyro.conf.FlagCreatePairsOff
    if name == "POSITIONAL":
        import tyro

        return tyro.conf.Positional
    if name.startswith("OPT_"):  # an optional value: OPT_FLOAT shows "--x FLOAT", the docstring says the default
        import tyro

        return tyro.conf.arg(help_behavior_hint="", metavar=name[4:])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------

_BOX = re.compile(r"─{2,}|[╭╮╰╯│]")


def condense_error(text: str) -> str:
    """tyro's boxed error message as one line: the first section of the box (its title when the body
    is empty), plus a "did you mean" suggestion when tyro made one."""
    lines = [_BOX.sub("", line).strip() for line in text.splitlines()]
    sections: list[list[str]] = [[]]
    raw = text.splitlines()
    for line, clean in zip(raw, lines):
        if "───" in line and clean == "" and sections[-1]:
            sections.append([])
        elif clean:
            sections[-1].append(clean)
        elif sections[-1] and sections[-1][-1] != "":
            sections[-1].append("")  # a blank line inside a section ends its first paragraph
    title = ""
    if raw and "╭─" in raw[0]:
        title = _BOX.sub("", raw[0]).strip()
        if sections[0] and sections[0][0] == title:
            sections[0] = sections[0][1:]
    body = sections[0]
    first = " ".join(body[: body.index("")] if "" in body else body).strip()
    first = re.sub(r"^Error parsing [A-Z]\w*: ", "", first)
    first = re.sub(r"^Error parsing (--\S+): ", r"\1: ", first)
    message = first or title or "bad command line"
    for sec in sections[1:]:
        if sec and sec[0].startswith("Perhaps you meant"):
            flag = next((s.split()[0] for s in sec[1:] if s.startswith("-")), "")
            if flag:
                message += f" (did you mean {flag}?)"
            break
    return message


_patched = False


def _join_docstring_lines() -> None:
    """Make tyro join a field docstring's wrapped lines into one paragraph.

    tyro 1.0 un-wraps docstrings before dedenting them and keeps a line break before every line that
    does not start with a letter, so the indented continuation lines of a field docstring written under
    the field (the house style) each start a new line in ``--help``. Here a docstring's lines are joined
    into paragraphs (blank lines still separate them), as they were written to be read.
    """
    global _patched
    import tyro._strings as strings

    if _patched:
        return

    def remove_single_line_breaks(helptext: str) -> str:
        paragraphs = re.split(r"\n\s*\n", helptext)
        return "\n\n".join(" ".join(line.strip() for line in p.splitlines() if line.strip()) for p in paragraphs)

    strings.remove_single_line_breaks = remove_single_line_breaks
    _patched = True


def _tyro_cli(spec: Any, argv: Sequence[str], prog: str, description: str | None, default: Any) -> Any:
    import tyro

    _join_docstring_lines()
    kwargs: dict[str, Any] = {"args": list(argv), "prog": prog, "description": description}
    if default is not None:
        kwargs["default"] = default
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return tyro.cli(spec, **kwargs)
    except SystemExit as exc:
        if exc.code in (0, None):
            raise
        raise UsageError(condense_error(err.getvalue()), prog=prog) from None
    except ValueError as exc:  # a config refusing its values outside tyro's own wrapping
        raise UsageError(str(exc), prog=prog) from None


def _tuple_flags(cls: Any, prefix: str = "") -> set[str]:
    """The ``--flag`` spellings of every tuple-valued field of config class ``cls`` (nested ones too)."""
    import dataclasses
    import typing

    cls = typing.get_origin(cls) or cls
    if not dataclasses.is_dataclass(cls):
        return set()
    hints = typing.get_type_hints(cls, include_extras=True)
    flags: set[str] = set()
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        flatten = False
        if typing.get_origin(hint) is typing.Annotated:
            hint, *meta = typing.get_args(hint)
            flatten = any(getattr(m, "name", None) == "" for m in meta)
        name = "" if flatten else f"{prefix}{f.name.replace('_', '-')}"
        if typing.get_origin(hint) is tuple:
            flags.add(f"--{name}")
        elif dataclasses.is_dataclass(hint):
            flags |= _tuple_flags(hint, f"{name}." if name else "")
    return flags


def merge_repeated(argv: Sequence[str], flags: set[str]) -> list[str]:
    """``--policy a --policy b`` -> ``--policy a b`` for the tuple-valued ``flags`` (tyro would keep only the
    last occurrence; the house spelling repeats the flag)."""
    out: list[str] = []
    seen: dict[str, int] = {}
    i = 0
    while i < len(argv):
        arg = argv[i]
        name, eq, inline = arg.partition("=")
        if name in flags:
            values = [inline] if eq else []
            i += 1
            while not eq and i < len(argv) and not argv[i].startswith("--"):
                values.append(argv[i])
                i += 1
            if name in seen:  # append after the values already given, shift the later flags' ends
                end = seen[name]
                out[end:end] = values
                for key, pos in seen.items():
                    if pos > end or key == name:
                        seen[key] = pos + len(values)
            else:
                out += [name, *values]
                seen[name] = len(out)
            continue
        out.append(arg)
        i += 1
    return out


def parse(cfg_type: type[T], argv: Sequence[str] | None, *, prog: str, description: str | None = None,
          default: T | None = None) -> T:
    """Parse ``argv`` into ``cfg_type`` (a frozen config dataclass) with tyro.

    Args:
        cfg_type: the config class; nested config fields become ``--field.sub-field`` flags.
        argv: the arguments after the verb (``None``: ``sys.argv[1:]``).
        prog: the command shown in usage and error lines, e.g. ``"ddc launch"``.
        description: the text under the usage line (default: the class docstring).
        default: an instance whose values are the defaults (e.g. read from the environment).

    Returns:
        The config. ``--help`` prints the help and raises ``SystemExit(0)``.

    Raises:
        UsageError: an unknown flag, a bad value, or a value the config's ``__post_init__`` refuses.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    flags = _tuple_flags(type(default) if default is not None else cfg_type)
    if default is not None and hasattr(default, "cfg"):  # a role's command line: its config is flattened
        flags |= _tuple_flags(type(default.cfg))
    return _tyro_cli(cfg_type, merge_repeated(args, flags), prog, description, default)  # type: ignore[no-any-return]


def parse_subcommand(subcommands: Mapping[str, tuple[type, str]], argv: Sequence[str] | None, *, prog: str,
                     description: str, default: str | None = None) -> tuple[str, Any]:
    """Parse ``<prog> <subcommand> [flags]`` where each subcommand has its own config class.

    Args:
        subcommands: name -> (config class, one-line summary).
        argv: the arguments after the verb.
        prog: e.g. ``"ddc score"``.
        description: shown in the verb's own help, above the subcommand list.
        default: the subcommand used when the first argument is a flag (``ddc score --policy x``);
            ``None``: a subcommand is required.

    Returns:
        (subcommand name, its parsed config).

    Raises:
        UsageError: a missing or unknown subcommand, or a bad command line of the subcommand.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    names = "|".join(subcommands)
    head = args[0] if args else ""
    if head in subcommands:
        cls, summary = subcommands[head]
        return head, parse(cls, args[1:], prog=f"{prog} {head}", description=summary)
    if head in ("-h", "--help") and (default is None or len(args) == 1):
        print(subcommand_help(subcommands, prog=prog, description=description, default=default))
        raise SystemExit(0)
    if default is not None and (not args or head.startswith("-")):
        cls, summary = subcommands[default]
        return default, parse(cls, args, prog=prog, description=f"{summary}\n\n{_usage_line(prog, names, default)}")
    if not args:
        raise UsageError(f"a subcommand is required: {{{names}}} (see {prog} --help)", prog=prog)
    raise UsageError(f"unknown subcommand {head!r}: expected one of {{{names}}}", prog=prog)


def _usage_line(prog: str, names: str, default: str | None) -> str:
    if default is None:
        return f"usage: {prog} {{{names}}} [OPTIONS]"
    return f"usage: {prog} [{{{names}}}] [OPTIONS]   ({default} when no subcommand is given)"


def subcommand_help(subcommands: Mapping[str, tuple[type, str]], *, prog: str, description: str,
                    default: str | None = None) -> str:
    """The help of a verb with subcommands: usage line naming every subcommand, then one line each."""
    width = max(len(n) for n in subcommands)
    lines = [_usage_line(prog, "|".join(subcommands), default), "", description, "", "subcommands:"]
    lines += [f"  {name:<{width}}  {summary}" for name, (_, summary) in subcommands.items()]
    lines += ["", f"`{prog} <subcommand> --help` explains each."]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush stays quiet."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def guard(prog: str, fn: Callable[[], int | None]) -> int:
    """Run ``fn`` with the house behaviour on usage errors (2), Ctrl-C (130) and closed pipes (141)."""
    try:
        code = int(fn() or 0)
        sys.stdout.flush()
        return code
    except SystemExit as exc:  # --help, or a verb that exits on purpose
        sys.stdout.flush()
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)
    except UsageError as exc:
        print(f"{exc.prog or prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE


class VerbMain(Protocol):
    """A verb's ``main``: ``argv`` (default ``sys.argv[1:]``) -> exit code."""

    def __call__(self, argv: list[str] | None = None) -> int: ...


def entry(prog: str) -> Callable[[Callable[[list[str]], int | None]], VerbMain]:
    """Decorator for a verb's ``main(argv)``: ``argv`` defaults to ``sys.argv[1:]`` and the body runs
    under `guard`."""

    def wrap(body: Callable[[list[str]], int | None]) -> VerbMain:
        @functools.wraps(body)
        def main(argv: list[str] | None = None) -> int:
            args = list(sys.argv[1:] if argv is None else argv)
            return guard(prog, lambda: body(args))

        return main

    return wrap
