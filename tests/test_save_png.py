"""``save_png``: the plots seqrl writes (and the docs commit) are palette PNGs that look like
matplotlib's RGBA ones, are much smaller, and come out byte for byte the same for the same figure."""

from __future__ import annotations

import io

import numpy as np
from matplotlib.figure import Figure
from PIL import Image

from seqrl.utils.io import save_png


def curves_figure(transparent_face: bool = False) -> Figure:
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    steps = np.arange(5000, 20001, 5000)
    rng = np.random.default_rng(0)
    for level in range(5):
        mean = rng.uniform(0, 100, len(steps))
        ax.plot(steps, mean, marker="o", label=f"level {level}")
        ax.fill_between(steps, mean - 5, mean + 5, alpha=0.2)
    ax.legend()
    if transparent_face:
        fig.patch.set_alpha(0.0)
    return fig


def rgba_render(fig: Figure, **kwargs) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", **kwargs)
    return buffer.getvalue()


def test_a_plot_is_written_as_a_palette_png_that_looks_the_same_at_under_half_the_size(tmp_path):
    fig = curves_figure()
    path = save_png(fig, tmp_path / "plots" / "curves.png", dpi=150)

    saved = Image.open(path)
    assert saved.mode == "P"
    reference = Image.open(io.BytesIO(rgba_render(fig, dpi=150))).convert("RGB")
    assert saved.size == reference.size
    difference = np.abs(np.asarray(saved.convert("RGB"), dtype=int) - np.asarray(reference, dtype=int))
    assert difference.mean() < 1.0  # of 255 levels
    assert path.stat().st_size < 0.5 * len(rgba_render(fig, dpi=150))
    assert [p.name for p in path.parent.iterdir()] == ["curves.png"]  # no temporary file left


def test_the_same_figure_gives_the_same_bytes(tmp_path):
    first = save_png(curves_figure(), tmp_path / "a.png").read_bytes()
    second = save_png(curves_figure(), tmp_path / "b.png").read_bytes()
    assert first == second  # git stores a redrawn, unchanged plot once


def test_a_transparent_background_becomes_white_not_black(tmp_path):
    path = save_png(curves_figure(transparent_face=True), tmp_path / "t.png")
    corner = Image.open(path).convert("RGB").getpixel((0, 0))
    assert corner == (255, 255, 255)
