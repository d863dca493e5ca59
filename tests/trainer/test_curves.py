"""The training curves' CSV and PNG."""

from __future__ import annotations

import math
import pathlib

import numpy as np

from ddc.trainer.curves import Curves


def test_plot_draws_only_the_columns_with_values(tmp_path: pathlib.Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    curves = Curves(tmp_path)
    for i in range(3):
        curves.append({"update": float(i), "env_steps": 100.0 * i, "wall_s": float(i), "bc_loss": 1.0 / (i + 1),
                       "episode_return": math.nan})
    data = curves.read()
    np.testing.assert_allclose(data["bc_loss"], [1.0, 0.5, 1.0 / 3.0], rtol=1e-5)
    assert np.isnan(data["episode_return"]).all() and np.isnan(data["critic_loss"]).all()
    import matplotlib.figure

    titles: list[str] = []
    real_savefig = matplotlib.figure.Figure.savefig

    def savefig(fig, *args, **kwargs):  # type: ignore[no-untyped-def]
        titles.extend(ax.get_title() for ax in fig.axes if ax.get_title())
        return real_savefig(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    curves.plot()
    assert titles == ["bc_loss"]
    assert curves.png_path.is_file()
