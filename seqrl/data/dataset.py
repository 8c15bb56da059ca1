"""The in-memory offline dataset: flat per-step arrays plus episode boundaries.

Keeping every episode in one flat array (rather than a list of per-episode arrays) lets the
window sampler gather a whole batch with one fancy-indexing call per array.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from seqrl.data import transforms


# the largest magnitude whose square is a finite float32 (losses square targets and predictions)
FLOAT32_SAFE = float(np.sqrt(np.finfo(np.float32).max))


class DatasetError(ValueError):
    """A dataset that cannot be used: the message names the file and the key."""


@dataclass(frozen=True)
class TrajectoryDataset:
    observations: np.ndarray  # (N, *obs_shape) float32 (uint8 for image frames)
    actions: np.ndarray  # (N, act_dim) float32, or (N,) int64 for discrete actions
    rewards: np.ndarray  # (N,) float32
    terminals: np.ndarray  # (N,) bool: the episode ended in a terminal state
    timeouts: np.ndarray  # (N,) bool: the episode was cut by a time limit
    next_observations: np.ndarray | None = None  # (N, *obs_shape), where the source has them
    name: str = "dataset"
    env_id: str | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        n = self.rewards.shape[0]
        for key in ("observations", "actions", "terminals", "timeouts", "next_observations"):
            if getattr(self, key) is not None and getattr(self, key).shape[0] != n:
                raise DatasetError(
                    f"{self.name}: '{key}' has {getattr(self, key).shape[0]} rows but 'rewards' has {n}"
                )
        if n == 0:
            raise DatasetError(f"{self.name}: dataset has no transitions")
        # episode boundaries, derived once: episode_starts (E,), episode_lengths (E,)
        starts, lengths = transforms.episode_bounds(self.terminals, self.timeouts)
        object.__setattr__(self, "episode_starts", starts)
        object.__setattr__(self, "episode_lengths", lengths)

    @property
    def num_transitions(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def num_episodes(self) -> int:
        return int(self.episode_starts.shape[0])

    @property
    def observation_shape(self) -> tuple[int, ...]:
        return tuple(self.observations.shape[1:])

    @property
    def action_dim(self) -> int:
        return 1 if self.actions.ndim == 1 else int(self.actions.shape[1])

    @property
    def discrete_actions(self) -> bool:
        return np.issubdtype(self.actions.dtype, np.integer)

    def episode_returns(self) -> np.ndarray:
        return transforms.episode_returns(self.rewards, self.episode_starts, self.episode_lengths)

    def episode(self, i: int) -> dict[str, np.ndarray]:
        s, n = int(self.episode_starts[i]), int(self.episode_lengths[i])
        return {
            "observations": self.observations[s : s + n],
            "actions": self.actions[s : s + n],
            "rewards": self.rewards[s : s + n],
            "terminals": self.terminals[s : s + n],
            "timeouts": self.timeouts[s : s + n],
            **({} if self.next_observations is None else {"next_observations": self.next_observations[s : s + n]}),
        }

    def select_episodes(self, indices: np.ndarray, name: str | None = None) -> TrajectoryDataset:
        """A new dataset made of the given episodes, in the given order."""
        rows = np.concatenate(
            [np.arange(self.episode_starts[i], self.episode_starts[i] + self.episode_lengths[i]) for i in indices]
        )
        return TrajectoryDataset(
            observations=self.observations[rows],
            actions=self.actions[rows],
            rewards=self.rewards[rows],
            terminals=self.terminals[rows],
            timeouts=self.timeouts[rows],
            next_observations=None if self.next_observations is None else self.next_observations[rows],
            name=name or self.name,
            env_id=self.env_id,
            metadata=dict(self.metadata),
        )

    def statistics(self) -> dict[str, float]:
        """The figures docs/datasets.md tabulates per dataset (returns, sizes), plus episode lengths."""
        returns = self.episode_returns()
        lengths = self.episode_lengths
        return {
            "episodes": self.num_episodes,
            "transitions": self.num_transitions,
            "return_min": float(returns.min()),
            "return_max": float(returns.max()),
            "return_mean": float(returns.mean()),
            "return_std": float(returns.std()),
            "length_min": int(lengths.min()),
            "length_max": int(lengths.max()),
            "length_mean": float(lengths.mean()),
            "terminals": int(np.sum(self.terminals)),
            "timeouts": int(np.sum(self.timeouts)),
        }


def validate_arrays(dataset: TrajectoryDataset, source: str) -> None:
    """Reject NaN/inf values, observations without a feature axis and negative discrete actions,
    naming the file and key.

    A step flagged both terminal and timeout (Gymnasium allows ``terminated`` and ``truncated``
    together) ends its episode like either flag alone: episode boundaries are ``terminals | timeouts``.
    """
    if dataset.observations.ndim < 2:
        raise DatasetError(f"{source}: 'observations' has shape {dataset.observations.shape}, expected (N, observation size)")
    for key in ("observations", "actions", "rewards", "next_observations"):
        array = getattr(dataset, key)
        if array is None or not np.issubdtype(array.dtype, np.floating):
            continue
        rows = array.reshape(array.shape[0], -1)
        if not np.all(np.isfinite(rows)):
            bad = int(np.flatnonzero((~np.isfinite(rows)).any(axis=1))[0])
            raise DatasetError(f"{source}: '{key}' holds NaN or inf (first at row {bad})")
        too_large = np.abs(rows) > FLOAT32_SAFE
        if too_large.any():
            bad = int(np.flatnonzero(too_large.any(axis=1))[0])
            raise DatasetError(f"{source}: '{key}' holds {float(rows[bad][too_large[bad]][0]):g} at row {bad}: "
                               f"beyond {FLOAT32_SAFE:.1e}, its square overflows float32 in training")
    returns = np.abs(dataset.episode_returns())
    if returns.max() > FLOAT32_SAFE:
        episode = int(np.argmax(returns > FLOAT32_SAFE))
        start = int(dataset.episode_starts[episode])
        raise DatasetError(f"{source}: 'rewards' of episode {episode} (from row {start}) sum to {returns[episode]:g}: "
                           f"returns-to-go beyond {FLOAT32_SAFE:.1e} overflow float32 in training")
    if dataset.discrete_actions and dataset.actions.min() < 0:
        bad = int(np.flatnonzero(dataset.actions < 0)[0])
        raise DatasetError(f"{source}: 'actions' holds a negative discrete action (first at row {bad})")
