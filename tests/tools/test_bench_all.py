"""``ddc bench all``: the table's rows, goals and verdicts; ``--quick`` end to end (real processes, a small
motion set built for the run), checking that every row is there and every figure is finite."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import pytest

from ddc.tools.bench.all import Figure, format_table

ROWS = ("raw mj_step", "clean, playback", "clean, balance", "clean, playback + balance", "noisy, balance",
        "cost per env-tick", "finished lockstep pair", "lockstep K = 16", "lockstep K = 1",
        "controller compute, ONNX", "controller compute, hold", "p50", "p99", "LowState decode", "LowState encode")


def test_a_figure_is_at_its_goal_on_the_right_side() -> None:
    assert Figure("t", 1.0, "s", 2.0, False, 0.5).met and not Figure("t", 3.0, "s", 2.0, False, 1.5).met
    assert Figure("r", 0.8, "× raw", 0.7, True, 0.8).met and not Figure("r", 0.2, "× raw", 0.7, True, 0.2).met
    text = format_table([Figure("lockstep", 0.2, "× raw", 0.7, True, 0.2, "note here"),
                         Figure("idle", 0.0, "% core", 2.0, False, math.nan)], "title")
    lines = text.splitlines()
    assert lines[0] == "title" and "≥ 0.70 × raw" in lines[3] and "NO" in lines[3] and "note here" in lines[3]
    assert "≤ 2.00 % core" in lines[4] and " yes " in lines[4] and "—" in lines[4]


@pytest.mark.e2e
def test_bench_all_quick_prints_every_row_with_finite_values() -> None:
    proc = subprocess.run([sys.executable, "-m", "ddc", "bench", "all", "--quick"], capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    table = proc.stdout[proc.stdout.index("ddc bench all —"):].splitlines()
    body = table[3:]  # title, rule, header
    assert len(body) == len(ROWS), "\n".join(table)
    for name, line in zip(ROWS, body):
        assert name in line, (name, line)
        cells = re.split(r"\s{2,}", line.strip())
        now = float(cells[1].split()[0].replace(",", ""))
        assert math.isfinite(now) and now >= 0.0, line
        assert cells[2].startswith(("≤", "≥", "—")), line
