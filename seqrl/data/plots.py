"""Pictures of datasets: what ``seqrl data stats --plot`` draws."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from seqrl.data.dataset import TrajectoryDataset
from seqrl.utils.plotting import figure, save


def plot_episode_distributions(datasets: list[tuple[str, TrajectoryDataset]], path: str | Path) -> Path:
    """Histograms of each dataset's episode returns and episode lengths, a row per dataset: where
    the data's episodes end (a medium policy's falls) shows here and not in a mean."""
    fig, axes = figure(2 * len(datasets), ncols=2, panel_size=(5, 2.6))
    for left, right, (name, dataset) in zip(axes[0::2], axes[1::2], datasets):
        returns, lengths = dataset.episode_returns(), dataset.episode_lengths
        left.hist(returns, bins=50, color="tab:blue")
        left.axvline(float(np.mean(returns)), color="black", linestyle="--", label=f"mean {np.mean(returns):.1f}")
        left.set(title=f"{name}: {dataset.num_episodes} episodes", xlabel="episode return", ylabel="episodes")
        left.legend(frameon=False)
        right.hist(lengths, bins=50, color="tab:orange")
        right.axvline(float(np.median(lengths)), color="black", linestyle="--", label=f"median {np.median(lengths):g}")
        right.set(title=f"{name}: {dataset.num_transitions} steps", xlabel="episode length (steps)", ylabel="episodes")
        right.legend(frameon=False)
    return save(fig, path, dpi=110)
