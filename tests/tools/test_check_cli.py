"""``ddc check com``: the on-board dynamic CoM equals the simulator value, and the report is printed."""

from __future__ import annotations

import re

import pytest

from ddc import cli
from ddc.tools import check


def test_check_com_passes_and_reports_a_tiny_max_error(capsys: pytest.CaptureFixture[str]) -> None:
    code = check.main(["com", "--samples", "30", "--single-leg-poses", "7", "--crouches", "3",
                       "--velocity-draws", "4"])
    out = capsys.readouterr().out
    assert code == 0, out
    match = re.search(r"max abs error:\s*([0-9.eE+-]+)", out)
    assert match, out
    assert float(match.group(1)) <= 1e-6
    # the report counts what was asked for: 30 states; 1 + 3 + 7 poses × 4 velocity draws
    assert re.search(r"\b30 random states\b", out), out
    assert re.search(r"1 stand \+ 3 crouch \+ 7 single-leg poses = 11 poses, × 4 velocity draws = 44 frames", out), out
    picked = re.search(r"picks the intended stance in (\d+)/44 frames", out)
    assert picked and int(picked.group(1)) >= 40, out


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
