"""The report's figures (matplotlib, Agg canvas: no pyplot, no global backend switch)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ddc.motions.classes import FOOT_EDGES, PELVIS_EDGES

if TYPE_CHECKING:
    from matplotlib.figure import Figure
from ddc.scorer.report.records import BIN_LABELS
from ddc.scorer.report.tables import _PolicySummary, class_grid

# --------------------------------------------------------------------------------------------------
# Figures (matplotlib, Agg canvas: no pyplot, no global backend switch)
# --------------------------------------------------------------------------------------------------


def _new_figure(width: float, height: float) -> Figure:
    """A figure drawn on its own Agg canvas (thread-safe; leaves pyplot's backend alone)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=150, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _plot_failure_heatmap(summaries: Sequence[_PolicySummary], out_png: Path) -> None:
    n = len(summaries)
    ncols = n if n <= 3 else math.ceil(math.sqrt(n))
    nrows = math.ceil(len(summaries) / ncols)
    fig = _new_figure(3.3 * ncols + 0.9, 3.3 * nrows + 0.3)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    x_edges, y_edges = np.asarray(FOOT_EDGES), np.asarray(PELVIS_EDGES)
    x_mid, y_mid = (x_edges[:-1] + x_edges[1:]) / 2, (y_edges[:-1] + y_edges[1:]) / 2
    mesh = None
    for k, ax in enumerate(axes.flat):
        if k >= len(summaries):
            ax.set_visible(False)
            continue
        s = summaries[k]
        # class_grid is in table orientation (pelvis high first); flip to bin order so y grows upward
        failure = class_grid(s.per_class, "failure")[::-1]
        clips = class_grid(s.per_class, "n_clips")[::-1]
        ax.set_facecolor("#eeeeee")
        mesh = ax.pcolormesh(
            x_edges,
            y_edges,
            np.ma.masked_invalid(failure),
            cmap="Reds",
            vmin=0.0,
            vmax=100.0,
            edgecolors="white",
            linewidth=1.5,
        )
        for p in range(3):
            for f in range(3):
                v = failure[p, f]
                if math.isnan(v):
                    ax.text(x_mid[f], y_mid[p], "no trials", ha="center", va="center", fontsize=7, color="#777777")
                    continue
                color = "white" if v > 55 else "black"
                ax.text(
                    x_mid[f],
                    y_mid[p] + 0.012,
                    f"{v:.0f}%",
                    ha="center",
                    va="center",
                    fontsize=11,
                    fontweight="bold",
                    color=color,
                )
                ax.text(
                    x_mid[f],
                    y_mid[p] - 0.03,
                    f"{int(clips[p, f])} clips",
                    ha="center",
                    va="center",
                    fontsize=6.5,
                    color=color,
                )
        ax.set_xticks(x_edges, [f"{e:.2f}" for e in x_edges], fontsize=8)
        ax.set_yticks(y_edges, [f"{e:.2f}" for e in y_edges], fontsize=8)
        top = ax.secondary_xaxis("top")
        top.set_xticks(x_mid, list(BIN_LABELS), fontsize=7.5)
        top.tick_params(length=0)
        right = ax.secondary_yaxis("right")
        right.set_yticks(y_mid, list(BIN_LABELS), fontsize=7.5, rotation=90, va="center")
        right.tick_params(length=0)
        ax.set_xlabel("swing-foot height (m)", fontsize=9)
        if k % ncols == 0:
            ax.set_ylabel("pelvis height (m)", fontsize=9)
        ax.set_title(s.name, fontsize=10, fontweight="bold")
        ax.set_aspect("auto")
    assert mesh is not None
    cbar = fig.colorbar(mesh, ax=axes, shrink=0.85, pad=0.02)
    cbar.set_label("Failure (fall) rate, % of trials", fontsize=9)
    cbar.ax.tick_params(labelsize=8)
    fig.suptitle("Per-class failure rate over the 3 × 3 pose grid", fontsize=11)
    fig.savefig(out_png)


_TIER_SEGMENTS = (
    ("Perfect", "#2e7d32"),
    ("Marginal: hop", "#fbc02d"),
    ("Marginal: touchdown", "#fb8c00"),
    ("Marginal: hop + touchdown", "#e65100"),
    ("Marginal: drift (gate)", "#d7ccc8"),
    ("Failure", "#c62828"),
)


def _tier_partition(agg: Mapping[str, float | int]) -> list[float]:
    """Perfect, hop only, touchdown only, both, drift only, Failure — a partition adding to 100 %."""
    both = float(agg["hop_and_touchdown_rate"])
    return [
        float(agg["perfect"]),
        max(float(agg["hop_rate"]) - both, 0.0),
        max(float(agg["touchdown_rate"]) - both, 0.0),
        both,
        float(agg["drift_rate"]),
        float(agg["failure"]),
    ]


def _plot_outcome_tiers(summaries: Sequence[_PolicySummary], out_png: Path) -> None:
    fig = _new_figure(7.5, 1.6 + 0.45 * len(summaries))
    ax = fig.subplots()
    parts = np.array([_tier_partition(s.aggregate) for s in summaries])  # (n_policies, 6)
    y = np.arange(len(summaries))
    left = np.zeros(len(summaries))
    used = parts.max(axis=0) > 0
    for j, (label, color) in enumerate(_TIER_SEGMENTS):
        width = parts[:, j]
        if not used[j] and label not in ("Perfect", "Failure"):
            left += width
            continue
        ax.barh(y, width, left=left, color=color, edgecolor="white", linewidth=0.8, height=0.62, label=label)
        for yi, (l0, w) in enumerate(zip(left, width)):
            if w >= 6.0:
                dark = color in ("#fbc02d", "#d7ccc8")
                ax.text(
                    l0 + w / 2,
                    yi,
                    f"{w:.0f}",
                    ha="center",
                    va="center",
                    fontsize=8,
                    color="black" if dark else "white",
                    fontweight="bold",
                )
        left += width
    ax.set_yticks(y, [s.name for s in summaries], fontsize=9)
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("% of trials", fontsize=9)
    ax.tick_params(axis="x", labelsize=8)
    ax.spines[["top", "right"]].set_visible(False)
    ax.grid(axis="x", color="#dddddd", linewidth=0.6)
    ax.set_axisbelow(True)
    n_labels = len(ax.get_legend_handles_labels()[1])
    fig.legend(loc="outside lower center", ncol=n_labels if n_labels <= 4 else 3, fontsize=8, frameon=False)
    ax.set_title("Outcome tiers per policy", fontsize=10)
    fig.savefig(out_png)
