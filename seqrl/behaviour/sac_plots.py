"""A SAC run's training curve, from its ``metrics.jsonl``: ``eval_return.png`` in the run folder,
and the curves shipped with the behaviour policies."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.behaviour.sac_config import SACConfig
from seqrl.utils.plotting import figure, save


def plot_training_curve(rows: list[dict[str, Any]], out_path: Path, cfg: SACConfig,
                        marks: dict[str, int] | None = None) -> Path | None:
    """The evaluation return (mean ± std) against environment steps, each evaluation a point (a
    run with one evaluation shows it), with a vertical line at each of ``marks`` ({"medium":
    step}); None when nothing was evaluated yet."""
    evals = [r for r in rows if r["kind"] == "eval"]
    if not evals:
        return None
    steps = np.array([r["step"] for r in evals])
    mean = np.array([r["return_mean"] for r in evals])
    std = np.array([r["return_std"] for r in evals])
    fig, (ax,) = figure(1, panel_size=(6, 3))
    ax.plot(steps, mean, marker="o", markersize=3, label=f"SAC seed {cfg.seed}")
    ax.fill_between(steps, mean - std, mean + std, alpha=0.25)
    for (name, step), color in zip((marks or {}).items(), ("tab:orange", "tab:green", "tab:red")):
        ax.axvline(step, color=color, linestyle="--", label=f"{name} (step {step:,})")
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"evaluation return ({cfg.eval_episodes} episodes)")
    ax.set_title(cfg.env_id)
    ax.grid(alpha=0.3)
    ax.legend()
    return save(fig, out_path, dpi=120)


def read_metrics(run_dir: str | os.PathLike) -> list[dict[str, Any]]:
    path = Path(run_dir) / "metrics.jsonl"
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
