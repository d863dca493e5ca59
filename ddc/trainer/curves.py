"""Training curves: rows appended to ``curves.csv``, redrawn into ``curves.png``, optionally streamed to Rerun.

Also `EpisodeWindow`, which turns the step stream (episode ends, reward terms) into the per-row means.
"""

from __future__ import annotations

import csv
import math
import pathlib
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

# the columns every row has, in order; reward terms follow as term/<name>
BASE_COLUMNS = (
    "update", "env_steps", "wall_s", "updates_per_s", "env_steps_per_s", "episodes", "episode_return",
    "episode_length", "critic_loss", "actor_loss", "alpha", "entropy", "q_mean", "policy_version",
    "chunks_dropped", "val_perfect",
)  # fmt: skip


class EpisodeWindow:
    """Accumulates ended episodes' returns / lengths and per-step reward terms between two logged rows."""

    def __init__(self) -> None:
        self.returns: list[float] = []
        self.lengths: list[float] = []
        self.term_sums: dict[str, float] = {}
        self.term_count = 0

    def add_steps(self, terms: Mapping[str, npt.NDArray[Any]]) -> None:
        """Fold per-step reward terms of any shape (every element one env step)."""
        n = 0
        for name, arr in terms.items():
            a = np.asarray(arr, np.float64)
            self.term_sums[name] = self.term_sums.get(name, 0.0) + float(a.sum())
            n = a.size
        self.term_count += n

    def add_episodes(self, returns: npt.NDArray[Any], lengths: npt.NDArray[Any]) -> None:
        """Fold ended episodes."""
        self.returns += [float(x) for x in np.ravel(returns)]
        self.lengths += [float(x) for x in np.ravel(lengths)]

    def row(self) -> dict[str, float]:
        """Means since the last call (NaN where there was nothing), then reset."""
        out = {
            "episodes": float(len(self.returns)),
            "episode_return": float(np.mean(self.returns)) if self.returns else math.nan,
            "episode_length": float(np.mean(self.lengths)) if self.lengths else math.nan,
        }
        for name, total in sorted(self.term_sums.items()):
            out[f"term/{name}"] = total / self.term_count if self.term_count else math.nan
        self.__init__()  # type: ignore[misc]
        return out


class Curves:
    """The run's ``curves.csv`` (appended; its header fixed by the first row ever written) and ``curves.png``."""

    def __init__(self, run_dir: pathlib.Path, *, rerun: bool = False, plot_every: int = 10) -> None:
        self.csv_path = run_dir / "curves.csv"
        self.png_path = run_dir / "curves.png"
        self.plot_every = plot_every
        self.columns: list[str] | None = None
        if self.csv_path.is_file():
            with self.csv_path.open() as f:
                header = next(csv.reader(f), None)
            self.columns = header or None
        self.rows_written = 0
        self._rr: Any = None
        if rerun:
            import rerun as rr

            rr.init("ddc_train", spawn=True)
            self._rr = rr

    def append(self, row: Mapping[str, float]) -> None:
        """Write one row (columns not in the header are ignored, missing ones left empty)."""
        new = self.columns is None
        if self.columns is None:
            self.columns = list(BASE_COLUMNS) + sorted(k for k in row if k not in BASE_COLUMNS)
        with self.csv_path.open("a", newline="") as f:
            w = csv.writer(f)
            if new:
                w.writerow(self.columns)
            w.writerow(["" if row.get(c) is None else f"{row[c]:.6g}" for c in self.columns])
        self.rows_written += 1
        if self._rr is not None:
            self._rr.set_time("update", sequence=int(row["update"]))
            for k, v in row.items():
                if k != "update" and math.isfinite(v):
                    self._rr.log(f"train/{k}", self._rr.Scalars(v))
        if self.rows_written % self.plot_every == 1 or self.plot_every == 1:
            self.plot()

    def read(self) -> dict[str, npt.NDArray[np.float64]]:
        """The CSV as columns of floats (NaN for empty cells)."""
        if not self.csv_path.is_file():
            return {}
        with self.csv_path.open() as f:
            reader = csv.reader(f)
            header = next(reader, [])
            rows = [[float(x) if x else math.nan for x in r] for r in reader if r]
        arr = np.asarray(rows, np.float64).reshape(len(rows), len(header))
        return {h: arr[:, i] for i, h in enumerate(header)}

    def plot(self) -> None:
        """Redraw ``curves.png``: one panel per column that has a value against env steps (a distillation
        run leaves SAC's columns empty, a SAC run its probe's until it runs)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        data = self.read()
        if not data or data["update"].size == 0:
            return
        keys = [k for k in data if k not in ("update", "env_steps", "wall_s") and np.isfinite(data[k]).any()]
        cols = 4
        nrows = max(math.ceil(len(keys) / cols), 1)
        fig, axes = plt.subplots(nrows, cols, figsize=(4 * cols, 2.6 * nrows), squeeze=False)
        x = data["env_steps"]
        for ax, k in zip(axes.flat, keys):
            y = data[k]
            ok = np.isfinite(y)
            ax.plot(x[ok], y[ok], lw=1.2)
            ax.set_title(k, fontsize=9)
            ax.tick_params(labelsize=7)
        for ax in list(axes.flat)[len(keys):]:
            ax.axis("off")
        fig.supxlabel("env steps")
        fig.tight_layout()
        fig.savefig(self.png_path, dpi=80)
        plt.close(fig)
