"""The learning curve of a logged Atari run, from its log's episode records: ``curve.json`` (small,
to be committed: the run's summary and the curve at up to 400 points) and ``curve.png``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from seqrl.behaviour.atari_log import RECENT_EPISODES, episode_table
from seqrl.behaviour.atari_stages import empty_history, join_histories
from seqrl.utils.io import atomic_write_bytes, atomic_write_json, save_png

CURVE_POINTS = 400


def trailing_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of each value and the ``window - 1`` before it (fewer at the start).

    >>> trailing_mean(np.array([1.0, 3.0, 5.0, 7.0]), 2).tolist()
    [1.0, 2.0, 4.0, 6.0]
    """
    sums = np.cumsum(np.concatenate([[0.0], np.asarray(values, dtype=np.float64)]))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(ends - window, 0)
    return (sums[ends] - sums[starts]) / (ends - starts)


def run_history(log_dir: str | Path, before: dict[str, np.ndarray] | None = None,
                shards: int | None = None) -> dict[str, np.ndarray]:
    """Every episode the run finished, in the order they ended: ``before`` (the history of the stage
    a continued run started from) and then the log's (its first ``shards`` shards): the learner
    step at the episode's end, its raw return and its length."""
    table = episode_table(log_dir, shards)
    return join_histories(before or empty_history(),
                          {"step": table["ep_end_step"], "return": table["ep_return"], "length": table["ep_length"]})


def learning_curve(log_dir: str | Path, before: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """``run_history`` with the mean return of the last 100 episodes (each itself included)."""
    history = run_history(log_dir, before)
    return {**history, "return_100": trailing_mean(history["return"], RECENT_EPISODES)}


def curve_record(curve: dict[str, np.ndarray], summary: dict[str, Any]) -> dict[str, Any]:
    """``summary`` (the run's settings, steps and times) with the ``learning_curve``'s statistics and points."""
    n = len(curve["return"])
    points = np.unique(np.linspace(0, n - 1, min(n, CURVE_POINTS)).round().astype(int)) if n else np.zeros(0, int)
    stats = {"episodes": n}
    if n:
        stats.update({
            "return_last_100": float(curve["return_100"][-1]),
            "return_last_100_std": float(curve["return"][-RECENT_EPISODES:].std()),
            "best_return_100": float(curve["return_100"][min(n, RECENT_EPISODES) - 1:].max()),
            "return_max": float(curve["return"].max()),
            "length_last_100": float(curve["length"][-RECENT_EPISODES:].mean()),
        })
    return {**summary, **stats, "curve": {"step": curve["step"][points].tolist(),
                                          "return_100": np.round(curve["return_100"][points], 3).tolist()}}


def plot_curve(curve: dict[str, np.ndarray], out_path: str | Path, title: str) -> Path | None:
    """Episode returns (dots) and their mean over 100 episodes (line) of a ``learning_curve``
    against learner steps; None before the first episode ends."""
    if not len(curve["return"]):
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    ax.plot(curve["step"], curve["return"], ".", markersize=1.5, alpha=0.25, color="tab:blue", label="episode")
    ax.plot(curve["step"], curve["return_100"], color="tab:orange", label=f"mean of last {RECENT_EPISODES}")
    ax.set_xlabel("learner steps (agent steps, 4 frames each)")
    ax.set_ylabel("episode return (raw, evaluation settings)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    fig.tight_layout()
    save_png(fig, out_path)
    plt.close(fig)
    return Path(out_path)


def write_records(log_dir: str | Path, before: dict[str, np.ndarray] | None, folders: list[Path],
                  summary: dict[str, Any], title: str) -> dict[str, Any]:
    """``curve.json`` and ``curve.png`` of the run (``before`` its log: ``run_history``) into each
    of ``folders``; returns the record."""
    curve = learning_curve(log_dir, before)
    record = curve_record(curve, summary)
    png = None
    for folder in folders:
        folder = Path(folder)
        atomic_write_json(folder / "curve.json", record)
        if png is None:
            png = plot_curve(curve, folder / "curve.png", title)
        else:
            atomic_write_bytes(folder / "curve.png", png.read_bytes())
    return record
