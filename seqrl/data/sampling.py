"""K-step window batches for Decision Transformer training, sampled with index arithmetic only.

The original DT draws an episode with probability proportional to its length and then a start
step uniformly inside it. That is the same distribution as drawing the start step uniformly over
all steps of the dataset (P(episode, start) = len/N * 1/len = 1/N), which needs no per-episode
loop: one integer draw, one ``searchsorted``, one gather per array.

Windows run from the start step for up to K steps, are cut at the episode end and left-padded
to K. Padding holds zeros in every array and ``mask == False``; the original code pads actions
with -10 and states with -mean/std, values that the attention mask hides from every real token,
so the choice does not change any real output (a test checks exactly that).

``window_sampling="end"`` draws the window's last step uniformly instead, and the window holds
the up to K steps that end there. A step t < K - 1 of an episode is then predicted with all the
context the evaluation gives it (its t earlier steps) in K - t of the K windows that hold it,
where start-drawn windows give it that context once, in the window that starts the episode: the
episode's first action, which no earlier step helps to choose, is trained K times as often.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any
from collections.abc import Callable

import numpy as np

from seqrl.data import transforms
from seqrl.data.dataset import TrajectoryDataset


@dataclass(frozen=True)
class SamplerConfig:
    context_length: int  # K: the model's (``for_model``), one source for both
    batch_size: int = 64
    return_scale: float = 1000.0  # returns-to-go are divided by this (MuJoCo convention of the DT code)
    timestep_limit: int = 1000  # timesteps are clipped to timestep_limit - 1 (data.timestep_limit)
    discount: float = 1.0
    window_sampling: str = "start"  # the uniformly drawn step starts the window (the DT code's) or ends it

    def __post_init__(self):
        if self.window_sampling not in WINDOWS:
            raise ValueError(f"window_sampling must be one of {tuple(WINDOWS)}, got {self.window_sampling!r}")

    @classmethod
    def for_model(cls, model_config, **settings) -> SamplerConfig:
        """Windows of the K of ``model_config`` (a ``DTConfig``), with the other ``settings``."""
        return cls(context_length=model_config.context_length, **settings)


def window_indices(
    starts: np.ndarray,
    lengths: np.ndarray,
    window_starts: np.ndarray,
    context_length: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Flat source indices (B, K) and validity mask (B, K) of left-padded windows.

    ``window_starts`` are flat step indices; each window covers ``[start, min(start + K, episode_end))``
    and sits right-aligned in its K slots. Padded slots point at the window start (any valid row
    works: they are zeroed) and have mask False.

    >>> idx, mask = window_indices(np.array([0, 3]), np.array([3, 2]), np.array([1, 3]), 3)
    >>> idx.tolist(), mask.tolist()
    ([[1, 1, 2], [3, 3, 4]], [[False, True, True], [False, True, True]])
    """
    episode = np.searchsorted(starts, window_starts, side="right") - 1
    episode_end = starts[episode] + lengths[episode]
    n_valid = np.minimum(context_length, episode_end - window_starts)  # (B,)
    return _right_aligned(window_starts, n_valid, context_length)


def windows_ending_at(
    starts: np.ndarray,
    lengths: np.ndarray,
    window_ends: np.ndarray,
    context_length: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Flat source indices (B, K) and validity mask (B, K) of windows whose last step is ``window_ends``:
    each covers ``[max(episode_start, end - K + 1), end]``, right-aligned and left-padded as in
    ``window_indices``.

    >>> idx, mask = windows_ending_at(np.array([0, 3]), np.array([3, 2]), np.array([0, 4]), 3)
    >>> idx.tolist(), mask.tolist()
    ([[0, 0, 0], [3, 3, 4]], [[False, False, True], [False, True, True]])
    """
    episode = np.searchsorted(starts, window_ends, side="right") - 1
    window_starts = np.maximum(starts[episode], window_ends - context_length + 1)
    return _right_aligned(window_starts, window_ends - window_starts + 1, context_length)


def _right_aligned(window_starts: np.ndarray, n_valid: np.ndarray, context_length: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices and mask of windows of ``n_valid`` steps from ``window_starts``, in the last slots of K."""
    offset = np.arange(context_length)[None, :] - (context_length - n_valid)[:, None]  # (B, K)
    mask = offset >= 0
    indices = window_starts[:, None] + np.where(mask, offset, 0)
    return indices, mask


WINDOWS = {"start": window_indices, "end": windows_ending_at}  # window_sampling: the drawn steps' role


class WindowSampler:
    """Draws training batches of K-step windows from a TrajectoryDataset.

    ``gather_observations`` lets a dataset whose observations are not stored per step (Atari
    frame stacks rebuilt from single frames) provide them for a (B, K) array of flat indices.
    """

    def __init__(
        self,
        dataset: TrajectoryDataset,
        config: SamplerConfig,
        state_mean: np.ndarray | None = None,
        state_std: np.ndarray | None = None,
        seed: int = 0,
        gather_observations: Callable[[np.ndarray], np.ndarray] | None = None,
    ):
        if config.context_length < 1:
            raise ValueError(f"context_length must be >= 1, got {config.context_length}")
        self.dataset = dataset
        self.config = config
        self.rng = np.random.default_rng(seed)
        self.starts = dataset.episode_starts
        self.lengths = dataset.episode_lengths
        self.gather_observations = gather_observations

        rtg = transforms.returns_to_go(dataset.rewards, self.starts, self.lengths, config.discount)
        self.returns_to_go = (rtg / config.return_scale).astype(np.float32)
        timesteps = transforms.timesteps_in_episode(self.starts, self.lengths)
        self.timesteps = np.minimum(timesteps, config.timestep_limit - 1)
        if gather_observations is None:
            if state_mean is None or state_std is None:
                state_mean, state_std = transforms.state_statistics(dataset.observations)
            self.state_mean, self.state_std = state_mean, state_std
            self.states = ((dataset.observations - state_mean) / state_std).astype(np.float32)
        else:
            self.state_mean = self.state_std = None
            self.states = None

    # -- RNG state, for exact resume ---------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        return self.rng.bit_generator.state

    def set_state(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state

    # -- sampling ----------------------------------------------------------------------------
    def sample_indices(self, batch_size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        batch_size = batch_size or self.config.batch_size
        drawn = self.rng.integers(0, self.dataset.num_transitions, size=batch_size)
        return WINDOWS[self.config.window_sampling](self.starts, self.lengths, drawn, self.config.context_length)

    def gather(self, indices: np.ndarray, mask: np.ndarray) -> dict[str, np.ndarray]:
        """Arrays of a batch for the given (B, K) flat indices; padded slots are zero."""

        def take(array: np.ndarray) -> np.ndarray:
            out = array[indices]
            out[~mask] = 0
            return out

        states = self.gather_observations(indices) if self.gather_observations else self.states[indices]
        states[~mask] = 0
        return {
            "states": states,  # (B, K, *obs_shape)
            "actions": take(self.dataset.actions),  # (B, K, A) or (B, K) for discrete actions
            "rewards": take(self.dataset.rewards),  # (B, K)
            "returns_to_go": take(self.returns_to_go)[..., None],  # (B, K, 1)
            "timesteps": take(self.timesteps),  # (B, K)
            "mask": mask,  # (B, K) bool
        }

    def sample(self, batch_size: int | None = None) -> dict[str, np.ndarray]:
        indices, mask = self.sample_indices(batch_size)
        return self.gather(indices, mask)


def batch_shares(batch_size: int, weights: list[float]) -> list[int]:
    """How many of a batch's windows each of several datasets gives: in proportion to ``weights``,
    rounded by largest remainder (ties to the earlier dataset). A dataset left without a window
    is a ValueError.

    >>> batch_shares(64, [1, 1, 1]), batch_shares(10, [3, 1]), batch_shares(5, [2, 1, 1])
    ([22, 21, 21], [8, 2], [3, 1, 1])
    """
    total = float(sum(weights))
    exact = [batch_size * w / total for w in weights]
    shares = [int(e) for e in exact]
    by_remainder = sorted(range(len(weights)), key=lambda i: (-(exact[i] - shares[i]), i))
    for i in by_remainder[: batch_size - sum(shares)]:
        shares[i] += 1
    if min(shares) < 1:
        raise ValueError(f"a batch of {batch_size} windows in shares {list(weights)} leaves dataset "
                         f"{shares.index(0) + 1} without a window")
    return shares


class MixedSampler:
    """Batches holding windows of several datasets (one ``WindowSampler`` each, by name) in fixed
    shares (``batch_shares``), the datasets in order: ``returns_to_go``, ``timesteps``, ``mask`` and
    ``rewards`` hold every window; ``states/NAME`` and ``actions/NAME`` dataset NAME's, whose sizes
    differ from one environment to another."""

    def __init__(self, samplers: dict[str, WindowSampler], weights: list[float]):
        if len(weights) != len(samplers):
            raise ValueError(f"{len(weights)} weights for {len(samplers)} datasets")
        self.samplers = samplers
        self.weights = list(weights)
        self.config = next(iter(samplers.values())).config

    def get_state(self) -> dict[str, Any]:
        return {name: sampler.get_state() for name, sampler in self.samplers.items()}

    def set_state(self, state: dict[str, Any]) -> None:
        for name, sampler in self.samplers.items():
            sampler.set_state(state[name])

    def sample(self, batch_size: int | None = None) -> dict[str, np.ndarray]:
        shares = batch_shares(batch_size or self.config.batch_size, self.weights)
        parts = {name: sampler.sample(n) for (name, sampler), n in zip(self.samplers.items(), shares)}
        batch = {key: np.concatenate([part[key] for part in parts.values()])
                 for key in ("returns_to_go", "timesteps", "mask", "rewards")}
        for name, part in parts.items():
            batch[f"states/{name}"], batch[f"actions/{name}"] = part["states"], part["actions"]
        return batch
