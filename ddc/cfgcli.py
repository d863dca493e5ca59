"""Build an ``argparse`` parser from a frozen config dataclass, with ``--help`` taken from the
docstring written under each field (the house convention), and turn parsed args back into the config.

Only the field types used by configs are supported: ``bool``, ``int``, ``float``, ``str``,
``pathlib.Path``, their ``X | None`` forms, ``Literal[...]`` and ``tuple[X, ...]``.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import pathlib
import textwrap
import types
import typing
from typing import Any, TypeVar

T = TypeVar("T")


def field_docs(cls: type) -> dict[str, str]:
    """Map each field of dataclass ``cls`` to the docstring written directly under it."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0]
        assert isinstance(body, ast.ClassDef)
        stmts = body.body
        for stmt, nxt in zip(stmts, [*stmts[1:], None]):
            if (
                isinstance(stmt, ast.AnnAssign)
                and isinstance(stmt.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[stmt.target.id] = " ".join(nxt.value.value.split())
    return docs


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _converter(tp: Any) -> tuple[Any, dict[str, Any]]:
    """Return (type callable, extra add_argument kwargs) for a field type."""
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        return type(choices[0]), {"choices": choices}
    if origin is tuple:
        args = typing.get_args(tp)
        inner = args[0]
        # `--x a b` and `--x a --x b` both give (a, b); the dataclass default applies when absent
        return _converter(inner)[0], {"nargs": "+", "action": "extend"}
    if tp is pathlib.Path:
        return pathlib.Path, {}
    if tp in (int, float, str):
        return tp, {}
    raise TypeError(f"unsupported config field type {tp!r}")


def add_config_args(parser: argparse.ArgumentParser, cls: type, *, skip: tuple[str, ...] = ()) -> None:
    """Add one ``--field-name`` option per field of the config dataclass ``cls``."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.init:
            continue
        tp, optional = _unwrap_optional(hints[f.name])
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        flag = "--" + f.name.replace("_", "-")
        help_text = docs.get(f.name, "")
        if tp is bool:
            parser.add_argument(
                flag,
                dest=f.name,
                action=argparse.BooleanOptionalAction,
                default=default,
                help=f"{help_text} (default: {default})",
            )
            continue
        conv, extra = _converter(tp)
        shown = default if not isinstance(default, tuple) else " ".join(map(str, default))
        parser.add_argument(
            flag,
            dest=f.name,
            type=conv,
            default=None if "action" in extra else default,
            help=f"{help_text} (default: {shown})" + (" [optional]" if optional else ""),
            **extra,
        )


def config_from_args(cls: type[T], args: argparse.Namespace, **overrides: Any) -> T:
    """Instantiate config ``cls`` from parsed ``args`` (fields not on ``args`` keep their default)."""
    kwargs: dict[str, Any] = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if not f.init or not hasattr(args, f.name):
            continue
        value = getattr(args, f.name)
        tp, _ = _unwrap_optional(hints[f.name])
        if typing.get_origin(tp) is tuple:
            if value is None:  # not given: the dataclass default
                continue
            value = tuple(value)
        kwargs[f.name] = value
    kwargs.update(overrides)
    return cls(**kwargs)
