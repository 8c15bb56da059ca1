"""The environments of a logged Atari learning run: N copies of ``make_atari_env`` in one
Stable-Baselines3 ``DummyVecEnv``, seen by the learner through ``LearnerView``, which writes every
true step into the run's log before it shapes what the learner gets."""

from __future__ import annotations

import numpy as np

from seqrl.behaviour.atari_learn_config import AtariLearnConfig
from seqrl.behaviour.atari_log import LogWriter


def make_true_envs(cfg: AtariLearnConfig, seed: int | None = None):
    """The N environment copies, with the DT paper's evaluation settings; copy i seeded with
    ``seed + i`` (``cfg.seed`` by default) at its first reset."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from seqrl.envs.atari import make_atari_env

    envs = DummyVecEnv([lambda: make_atari_env(cfg.game) for _ in range(cfg.num_envs)])
    envs.seed(cfg.seed if seed is None else seed)
    return envs


def learner_view(envs, writer: LogWriter, cfg: AtariLearnConfig):
    """``envs`` as the learner sees them (a VecEnvWrapper); see ``LearnerView``."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class LearnerView(VecEnvWrapper):
        """Logs each true step (raw reward, the true episode ends, the frame the action was chosen
        on), then gives the learner the reward's sign and, at a lost life, the end of its episode:
        no value is bootstrapped across it, and the game goes on (the next observation is the
        game's own, not a reset)."""

        def __init__(self, venv):
            super().__init__(venv)
            self.frames: np.ndarray | None = None  # (N, H, W): newest frames of the current observations
            self.lives: np.ndarray | None = None  # (N,)

        def reset(self):
            obs = self.venv.reset()
            self.frames = obs[:, -1].copy()
            self.lives = np.array([info.get("lives", 0) for info in self.venv.reset_infos])
            return obs

        def step_async(self, actions):
            self._actions = np.asarray(actions)
            self.venv.step_async(actions)

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            truncated = np.array([info.get("TimeLimit.truncated", False) for info in infos], dtype=bool)
            lives = np.array([info.get("lives", 0) for info in infos])
            life_lost = (lives < self.lives) & ~dones
            finals = {i: infos[i]["terminal_observation"][-1] for i in np.flatnonzero(dones)}
            writer.add(self.frames, self._actions, rewards, dones & ~truncated, truncated, life_lost, finals)
            for i in np.flatnonzero(dones):  # the copy was reset: its new episode's lives
                lives[i] = self.venv.reset_infos[i].get("lives", 0)
            self.lives, self.frames = lives, obs[:, -1].copy()
            learner_dones = dones | life_lost if cfg.life_loss_ends_episode else dones
            learner_rewards = np.sign(rewards) if cfg.clip_rewards else rewards
            return obs, learner_rewards.astype(np.float32), learner_dones, infos

    return LearnerView(envs)
