"""The settings of a logged Atari learning run (``seqrl atari learn``), as its ``config.json`` holds them.

The learner is Stable-Baselines3's PPO with rl-baselines3-zoo's Atari hyperparameters
(hyperparams/ppo.yml, section ``atari``: n_envs 8, n_steps 128, n_epochs 4, batch_size 256,
learning_rate lin_2.5e-4, clip_range lin_0.1, vf_coef 0.5, ent_coef 0.01, n_timesteps 1e7; SB3's
defaults for the rest: gamma 0.99, gae_lambda 0.95, max_grad_norm 0.5, the Nature CNN). PPO rather
than DQN: on one core it takes 196 environment steps per CPU-second against DQN's 60 (zoo's DQN
settings, Breakout), and zoo's PPO ends higher at the same 10M steps (Breakout 398 against 358,
Pong 21.0 against 20.6, Qbert 15627 against 9497: zoo's benchmark.md).

Departures from zoo, each for the log's sake: the environments are ``make_atari_env``'s, with the
DT paper's evaluation settings (no sticky actions, no termination on life loss, up to 30 no-ops,
frame skip 4), and not SB3's ``AtariWrapper``. The learner still sees what zoo's does, where
that does not touch the log: rewards clipped to their sign, and a lost life as the end of its
episode for the value bootstrap (zoo's ``EpisodicLifeEnv``), while the game goes on. There is no
``FireResetEnv``: the agent learns to press FIRE itself, as the DT model must.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from seqrl.envs import MAX_SEED


@dataclass(frozen=True)
class AtariLearnConfig:
    game: str = "breakout"  # a key of seqrl.envs.atari.GAMES
    seed: int = 0
    total_steps: int = 10_000_000  # environment steps (agent steps, 4 frames each); zoo's n_timesteps
    num_envs: int = 8
    n_steps: int = 128
    n_epochs: int = 4
    batch_size: int = 256
    learning_rate: float = 2.5e-4  # decayed linearly to 0 over total_steps
    clip_range: float = 0.1  # decayed linearly to 0 over total_steps
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    clip_rewards: bool = True
    life_loss_ends_episode: bool = True  # for the learner's value bootstrap only: the log keeps the true episodes
    shard_rollouts: int = 16  # a log shard and a checkpoint every 16 rollouts (16384 steps with zoo's settings)
    snapshot_every: int = 500_000  # policy weights kept every this many steps, for datasets from stages of learning
    record_every_shards: int = 10  # curve.json and curve.png rewritten every this many shards, and at the end
    # the Nature CNN's precision: "bf16" autocasts it (the policy and value heads stay fp32, so PPO's
    # probability ratios are not rounded), "auto" where the CPU computes bf16 natively
    # (seqrl.models.precision), else fp32; 1.8x the learner's steps/s on a Zen 5 core (BENCHMARKS.md)
    precision: str = "auto"

    def __post_init__(self):
        from seqrl.config import ConfigError
        from seqrl.envs.atari import GAMES

        if self.game not in GAMES:
            raise ConfigError(f"GAME '{self.game}': not one of {', '.join(GAMES)}")
        if not 0 <= self.seed <= MAX_SEED:
            raise ConfigError(f"--seed {self.seed}: must be in [0, {MAX_SEED}]")
        if self.total_steps < self.rollout_steps:
            raise ConfigError(f"--steps {self.total_steps}: must be at least one rollout ({self.rollout_steps} steps: "
                              f"{self.num_envs} copies x {self.n_steps} steps)")
        if self.shard_rollouts < 1:
            raise ConfigError(f"--shard-rollouts {self.shard_rollouts}: must be >= 1")
        for name in ("num_envs", "n_steps", "n_epochs", "batch_size", "snapshot_every", "record_every_shards"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.precision not in ("fp32", "bf16", "auto"):
            raise ConfigError(f"--precision {self.precision}: not one of fp32, bf16, auto")
        if self.num_envs > 255:
            raise ConfigError(f"num_envs must be at most 255 (the log stores the copy as uint8), got {self.num_envs}")

    @property
    def rollout_steps(self) -> int:
        return self.num_envs * self.n_steps

    @property
    def shard_steps(self) -> int:
        return self.rollout_steps * self.shard_rollouts

    def ppo_kwargs(self) -> dict[str, Any]:
        """Stable-Baselines3 PPO's keyword arguments."""
        from stable_baselines3.common.utils import LinearSchedule

        return dict(n_steps=self.n_steps, n_epochs=self.n_epochs, batch_size=self.batch_size,
                    learning_rate=LinearSchedule(self.learning_rate, 0.0, 1.0),
                    clip_range=LinearSchedule(self.clip_range, 0.0, 1.0), ent_coef=self.ent_coef,
                    vf_coef=self.vf_coef, seed=self.seed, verbose=0)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> AtariLearnConfig:
        from seqrl.config import ConfigError

        unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ConfigError(f"unknown Atari learning config key(s): {', '.join(unknown)}")
        return cls(**d)
