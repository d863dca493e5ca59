"""``ddc check com``: the on-board dynamic CoM equals the simulator value, and the report is printed."""

from __future__ import annotations

import re

import pytest

from ddc import cli
from ddc.tools import check


def test_check_com_passes_and_reports_a_tiny_max_error(capsys: pytest.CaptureFixture[str]) -> None:
    code = check.main(["com", "--samples", "200"])
    out = capsys.readouterr().out
    assert code == 0, out
    match = re.search(r"max abs error:\s*([0-9.eE+-]+)", out)
    assert match, out
    assert float(match.group(1)) <= 1e-6
    assert "200 random states" in out
    assert "3D CoM position error" in out and "Mediolateral (ML) signed bias" in out
    assert "1 stand + 12 crouch + 400 single-leg poses" in out


def test_check_com_fails_above_the_tolerance(capsys: pytest.CaptureFixture[str]) -> None:
    code = check.main(["com", "--samples", "3", "--tolerance", "1e-30", "--single-leg-poses", "0",
                       "--crouches", "0", "--velocity-draws", "1"])
    assert code == 1
    assert "FAIL" in capsys.readouterr().out


def test_check_help_through_the_ddc_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["check"]) == 2
    assert "a subcommand is required: {com}" in capsys.readouterr().err
    assert cli.main(["check", "--help"]) == 0
    assert re.search(r"usage: ddc check \{com\}", capsys.readouterr().out)
    assert cli.main(["check", "com", "--help"]) == 0
    assert "--samples" in capsys.readouterr().out
