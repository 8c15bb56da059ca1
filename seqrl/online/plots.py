"""The plots of an online finetuning run, from its ``metrics.jsonl``: ``return_vs_samples.png``
(evaluation return against online environment steps) and ``online_rounds.png`` (per round:
returns, temperature, entropy)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from seqrl.utils.logger import read_jsonl
from seqrl.utils.plotting import figure, save

def plot_return_vs_samples(metrics_path: str | Path, out_path: str | Path, title: str = "") -> Path | None:
    """Evaluation return (mean ± std per target; dashed: the other action choice) and exploration
    return against online environment steps, from a run's ``metrics.jsonl``; None when nothing
    was evaluated yet."""
    rows = read_jsonl(metrics_path)
    evals = [r for r in rows if r["kind"] == "eval" and "online_env_steps" in r]
    if not evals:
        return None
    fig, (ax,) = figure(1, panel_size=(7, 3.5))
    for label, style, points, mean, std in eval_curves(rows, "online_env_steps"):
        x = np.array([r["online_env_steps"] for r in points])
        ax.plot(x, mean, style, marker="o", label=label)
        ax.fill_between(x, mean - std, mean + std, alpha=0.15)
    online = [r for r in rows if r["kind"] == "online"]
    if online:
        ax.plot([r["online_env_steps"] for r in online], [r["return_mean"] for r in online], ".", alpha=0.4, color="gray",
                label="exploration rollouts")
    ax.set_xlabel("online environment steps")
    ax.set_ylabel("return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, out_path, dpi=110)


def plot_rounds(metrics_path: str | Path, out_path: str | Path, title: str = "") -> Path | None:
    """Per online round: returns (exploration, evaluation with both action choices, the buffer's
    quartiles), the temperature, and the policy's entropy against its target; None before round 1."""
    rows = read_jsonl(metrics_path)
    online = [r for r in rows if r["kind"] == "online" and "temperature" in r]
    if not online:
        return None
    fig, axes = figure(3, ncols=1, panel_size=(7, 2.7))
    x = [r["round"] for r in online]
    ax = axes[0]
    ax.plot(x, [r["return_mean"] for r in online], ".", color="gray", alpha=0.5, label="exploration")
    ax.fill_between(x, [r["buffer_return_p25"] for r in online], [r["buffer_return_p75"] for r in online], alpha=0.2,
                    color="tab:green", label="buffer returns, quartiles")
    ax.plot(x, [r["buffer_return_median"] for r in online], color="tab:green", lw=1)
    for label, _, points, mean, std in eval_curves(rows, "round"):
        ax.errorbar([r["round"] for r in points], mean, std, marker="o", capsize=3, label=label)
    ax.set_ylabel("return")
    ax.set_title(title)
    ax.legend(fontsize=7)
    axes[1].semilogy(x, [r["temperature"] for r in online])
    axes[1].set_ylabel("temperature")
    axes[2].plot(x, [r["policy_entropy"] for r in online], label="policy entropy (buffer batch)")
    axes[2].axhline(online[-1]["target_entropy"], color="k", ls=":", label="target entropy")
    axes[2].set_ylabel("entropy")
    axes[2].set_xlabel("online round")
    axes[2].legend(fontsize=7)
    for a in axes:
        a.grid(alpha=0.3)
    return save(fig, out_path, dpi=110)


EVAL_KINDS = {"eval": "-", "eval_sampled": "--", "eval_mean": "--"}  # evaluation row kinds, their line styles


def eval_curves(rows: list[dict[str, Any]], x_key: str):
    """(label, line style, rows, return means, return stds) per evaluation kind and target, from
    the evaluation rows that have ``x_key`` and their ``target_<R>/return_mean`` and ``/return_std``."""
    for kind, style in EVAL_KINDS.items():
        evals = [r for r in rows if r["kind"] == kind and x_key in r]
        for prefix in dict.fromkeys(k.rsplit("/", 1)[0] for r in evals for k in r if k.endswith("/return_mean")):
            points = [r for r in evals if f"{prefix}/return_mean" in r]
            label = f"evaluation ({points[0].get('actions', 'mean')}), target {prefix.removeprefix('target_')}"
            yield (label, style, points, np.array([r[f"{prefix}/return_mean"] for r in points]),
                   np.array([r[f"{prefix}/return_std"] for r in points]))
