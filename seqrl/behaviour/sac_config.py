"""The settings of a SAC behaviour-policy run (``seqrl sac train``), as its ``config.json`` holds them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from seqrl.envs import MAX_SEED


@dataclass(frozen=True)
class SACConfig:
    env_id: str = "Hopper-v5"
    seed: int = 0
    total_steps: int = 1_000_000
    learning_starts: int = 10_000  # uniform random actions before the first update (rl-zoo3 MuJoCo setting)
    batch_size: int = 256
    buffer_size: int = 1_000_000
    gamma: float = 0.99
    tau: float = 0.005
    learning_rate: float = 3e-4
    hidden_sizes: tuple[int, ...] = (256, 256)
    init_temperature: float = 1.0
    eval_every: int = 10_000
    eval_episodes: int = 10
    snapshot_every: int = 10_000
    checkpoint_every: int = 50_000
    log_every: int = 1_000
    max_episode_steps: int = 1000

    def __post_init__(self):
        if not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must be in [0, {MAX_SEED}], got {self.seed}")
        if self.total_steps <= self.learning_starts:
            raise ValueError(f"total_steps (--steps {self.total_steps}) must be more than learning_starts "
                             f"({self.learning_starts}): those first steps act at random, so nothing would be trained")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SACConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown SAC config key(s): {', '.join(unknown)}")
        d = dict(d)
        if "hidden_sizes" in d:
            d["hidden_sizes"] = tuple(int(h) for h in d["hidden_sizes"])
        return cls(**d)
