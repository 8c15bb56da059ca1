"""SAC's replay buffer: a ring of transitions in host memory (numpy), saved whole with a
checkpoint so that a resumed run samples the same batches."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from seqrl.utils.io import atomic_path


class ReplayBuffer:
    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        self.capacity = capacity
        self.observations = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_observations = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((capacity, act_dim), dtype=np.float32)
        self.rewards = np.zeros((capacity,), dtype=np.float32)
        self.terminated = np.zeros((capacity,), dtype=np.float32)
        self.position = 0
        self.size = 0

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        i = self.position
        self.observations[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_observations[i] = next_obs
        self.terminated[i] = terminated
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int):
        idx = rng.integers(0, self.size, size=batch_size)
        return (
            self.observations[idx],
            self.actions[idx],
            self.rewards[idx],
            self.next_observations[idx],
            self.terminated[idx],
        )

    _FIELDS = ("observations", "next_observations", "actions", "rewards", "terminated")

    def save(self, path: Path) -> None:
        n = self.size
        arrays = {name: getattr(self, name)[:n] for name in self._FIELDS}
        arrays["position"] = np.asarray(self.position)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)

    def load(self, path: Path) -> None:
        with np.load(path, allow_pickle=False) as data:
            n = data["rewards"].shape[0]
            for name in self._FIELDS:
                getattr(self, name)[:n] = data[name]
            self.size = n
            self.position = int(data["position"])
