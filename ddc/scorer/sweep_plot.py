"""Checkpoint selection on the benchmark: pick the best checkpoint of a sweep and plot the sweep.

Training reward saturates once the tracking objective fits and barely ranks checkpoints for balance
(paper, "Reward Does Not Rank Checkpoints"), so every checkpoint is scored on the validation split and
the measured-best one is deployed. Pure: no Zenoh, no MuJoCo; matplotlib on an Agg canvas.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["SweepPoint", "plot_sweep", "select_best", "selection_key"]


@dataclass(frozen=True, kw_only=True)
class SweepPoint:
    """One scored checkpoint of a training run."""

    step: int
    """Training step (iteration) of the checkpoint."""
    path: str
    """Checkpoint file."""
    perfect: float
    """Perfect-tier rate on the sweep's split, % (`aggregate`'s ``perfect``)."""
    mos_ml: float
    """Mean capture-point margin, mediolateral, m (less negative is better)."""
    mos_ap: float
    """Mean capture-point margin, fore–aft, m."""
    reward: float | None = None
    """Mean training reward logged at this step, if known."""

    def __post_init__(self) -> None:
        if isinstance(self.step, bool) or not isinstance(self.step, int) or self.step < 0:
            raise ValueError(f"SweepPoint.step: expected a non-negative integer, got {self.step!r}")
        if not (math.isfinite(self.perfect) and 0.0 <= self.perfect <= 100.0):
            raise ValueError(f"SweepPoint.perfect: expected a rate in [0, 100] %, got {self.perfect!r}")

    @property
    def mos_worst(self) -> float:
        """The smaller of the two margins, m (NaN counts as −inf: an unknown margin never wins)."""
        return min(-math.inf if math.isnan(v) else v for v in (self.mos_ml, self.mos_ap))


def selection_key(point: SweepPoint) -> tuple[float, float, int]:
    """Sort key of `select_best`; the largest key wins."""
    return (point.perfect, point.mos_worst, -point.step)


def select_best(points: Sequence[SweepPoint]) -> SweepPoint:
    """The checkpoint to deploy: highest Perfect rate, then highest MoS, then the lowest step.

    The MoS tie-break uses ``min(mos_ml, mos_ap)``, the margin of the axis closest to tipping. In
    single-leg stance that is the mediolateral one almost always (the foot is ≈5.5 cm wide and
    ≈17 cm long), so this equals ranking by MoS_ml there, but it still penalises a checkpoint whose
    fore–aft margin is the worse one. A NaN margin ranks last. A remaining tie goes to the earlier
    checkpoint: the same measured balance with less training, and a choice that does not move when
    later checkpoints are appended to the sweep.

    Raises:
        ValueError: no points, or two points with the same step.
    """
    if not points:
        raise ValueError("select_best: no checkpoints")
    steps = [p.step for p in points]
    if len(set(steps)) != len(steps):
        dup = sorted({s for s in steps if steps.count(s) > 1})
        raise ValueError(f"select_best: several checkpoints at steps {dup}")
    return max(points, key=selection_key)


def _step_label(step: float) -> str:
    if abs(step) >= 1e6:
        return f"{step / 1e6:g}M"
    if abs(step) >= 1e3:
        return f"{step / 1e3:g}k"
    return f"{step:g}"


def plot_sweep(
    points: Sequence[SweepPoint],
    out_png: str | Path,
    *,
    best: SweepPoint | None = None,
    title: str = "Checkpoint sweep",
) -> Path:
    """Plot Perfect % against the checkpoint step, with the training reward on a twin axis.

    The selected checkpoint (``best``, default `select_best`) is marked in green; when rewards are
    known the highest-reward checkpoint is marked in amber (the paper's Figure "checkpoint selection").

    Args:
        points: the scored checkpoints, any order.
        out_png: file to write (its folder is created).
        best: the checkpoint to mark; must be one of ``points``.
        title: figure title.

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter

    if best is None:
        best = select_best(points)
    elif best not in points:
        raise ValueError(f"plot_sweep: best (step {best.step}) is not one of the points")
    pts = sorted(points, key=lambda p: p.step)
    steps = [p.step for p in pts]

    fig = Figure(figsize=(8.0, 3.8), dpi=150, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    green, amber, blue = "#2e7d32", "#f39c12", "#1f4e79"
    handles = ax.plot(steps, [p.perfect for p in pts], "o-", color=blue, ms=3.5, lw=1.3, label="Perfect %")
    ax.set_ylabel("Perfect (%)", color=blue, fontsize=9)
    ax.tick_params(axis="y", colors=blue, labelsize=8)
    ax.set_ylim(-3, 103)
    ax.set_xlabel("checkpoint step", fontsize=9)
    ax.tick_params(axis="x", labelsize=8)
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _pos: _step_label(x)))
    ax.grid(color="#e6e6e6", lw=0.6)
    ax.set_axisbelow(True)

    rewarded = [(p.step, p.reward) for p in pts if p.reward is not None and math.isfinite(p.reward)]
    if rewarded:
        twin = ax.twinx()
        handles += twin.plot(
            [s for s, _ in rewarded],
            [r for _, r in rewarded],
            "--",
            color="#7f7f7f",
            lw=1.1,
            label="training reward",
        )
        # highest reward; a tie goes to the later step (what "take the top-reward checkpoint" would pick)
        top_step, top_reward = max(rewarded, key=lambda sr: (sr[1], sr[0]))
        handles += twin.plot(
            [top_step],
            [top_reward],
            "D",
            color=amber,
            ms=7,
            mec="black",
            mew=0.6,
            label=f"highest reward (step {_step_label(top_step)})",
        )
        twin.set_ylabel("training reward", color="#7f7f7f", fontsize=9)
        twin.tick_params(axis="y", colors="#7f7f7f", labelsize=8)

    ax.axvline(best.step, color=green, lw=1.0, alpha=0.6, zorder=0)
    handles += ax.plot(
        [best.step],
        [best.perfect],
        "*",
        color=green,
        ms=15,
        mec="black",
        mew=0.6,
        zorder=5,
        label=f"selected: step {_step_label(best.step)}, {best.perfect:.1f} % Perfect",
    )
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=7.5, frameon=False)
    ax.set_title(title, fontsize=10)
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out
