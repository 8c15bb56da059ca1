"""The look of every plot seqrl draws (run and sweep reports, ODT finetuning, SAC training, datasets),
and the two steps each one takes: a grid of panels, then a PNG through ``seqrl.utils.io.save_png``.

    with matplotlib.rc_context(STYLE):
        fig, axes = figure(3)
        ...
        save(fig, path, handles, labels)
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.utils.io import save_png

STYLE = {
    "font.size": 11, "axes.titlesize": 12, "axes.labelsize": 12, "legend.fontsize": 10,
    "xtick.labelsize": 10, "ytick.labelsize": 10, "axes.grid": True, "grid.alpha": 0.3,
    "axes.spines.top": False, "axes.spines.right": False,
}


def colors(names: list[str]) -> dict[str, Any]:
    """A distinct colour per name, in order (tab10, or tab20 beyond ten names)."""
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(names) <= 10 else "tab20"]
    return {name: cmap(i % cmap.N) for i, name in enumerate(names)}


def figure(n_panels: int, ncols: int | None = None, panel_size: tuple[float, float] = (5.2, 3.8)):
    """A figure of ``n_panels`` axes, ``ncols`` to a row (default: up to three); returns (figure, axes)."""
    from matplotlib.figure import Figure

    ncols = ncols or min(n_panels, 3)
    nrows = math.ceil(n_panels / ncols)
    fig = Figure(figsize=(panel_size[0] * ncols + 0.4, panel_size[1] * nrows + 1.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    return fig, axes[:n_panels]


def save(fig, path: str | Path, handles=None, labels=None, dpi: int = 150) -> Path:
    """Write ``fig`` to ``path`` (a palette PNG), with one legend of ``handles`` below the panels."""
    if handles:
        columns = min(len(labels), 4, max(1, int(fig.get_figwidth() // 2.4)))
        fig.legend(handles, labels, loc="outside lower center", ncols=columns, frameon=False)
    return save_png(fig, path, dpi=dpi, bbox_inches="tight")
