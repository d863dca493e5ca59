"""Config dataclasses become CLIs: --help from the field docstrings, values back into the frozen config."""

from __future__ import annotations

import argparse
import pathlib
from dataclasses import dataclass
from typing import Literal

import pytest

from ddc.cfgcli import add_config_args, config_from_args, field_docs


@dataclass(frozen=True, kw_only=True)
class DemoCfg:
    """A config."""

    rate: float = 50.0
    """Control rate (Hz)."""
    mode: Literal["a", "b"] = "a"
    """Which mode."""
    on: bool = False
    """Switch."""
    out: pathlib.Path | None = None
    """Where."""
    names: tuple[str, ...] = ("x",)
    """Several."""

    def __post_init__(self) -> None:
        if self.rate <= 0:
            raise ValueError("rate must be positive")


def parse(*argv: str) -> DemoCfg:
    parser = argparse.ArgumentParser()
    add_config_args(parser, DemoCfg)
    return config_from_args(DemoCfg, parser.parse_args(list(argv)))


def test_docstrings_become_help() -> None:
    assert field_docs(DemoCfg)["rate"] == "Control rate (Hz)."
    parser = argparse.ArgumentParser()
    add_config_args(parser, DemoCfg)
    text = parser.format_help()
    assert "Control rate (Hz)." in text and "--no-on" in text


def test_values_round_trip_and_defaults_hold() -> None:
    assert parse() == DemoCfg()
    cfg = parse("--rate", "20", "--mode", "b", "--on", "--out", "x/y", "--names", "p", "--names", "q")
    assert cfg == DemoCfg(rate=20.0, mode="b", on=True, out=pathlib.Path("x/y"), names=("p", "q"))
    assert parse("--names", "p", "q").names == ("p", "q")


def test_bad_values_are_refused() -> None:
    with pytest.raises(SystemExit):
        parse("--mode", "c")
    with pytest.raises(ValueError, match="positive"):
        parse("--rate", "-1")
