"""Environment slots: each plays one episode at a time, started with its own seed.

An evaluator that keeps its batch full starts a new episode in a slot as soon as the slot's last
one ends, and steps only the slots whose episodes are live. ``EnvSlots`` holds plain environments
and steps just the slots asked for (Gymnasium's vector envs step every copy, finished or not);
``VectorEnvSlots`` gives the same interface over a Gymnasium vector env (Gymnasium's
``AsyncVectorEnv``, or one a caller made), whose idle copies step with a zero action. ``step``
returns each episode's true next observation, the final one where the episode ends.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np


class EnvSlots:
    def __init__(self, factory: Callable[[], gym.Env], num_envs: int):
        self.num_envs = num_envs
        self.envs = [factory() for _ in range(num_envs)]
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space

    def start(self, slots, seeds) -> np.ndarray:
        """Reset each of ``slots`` with its seed: their first observations, stacked."""
        return np.stack([self.envs[i].reset(seed=int(seed))[0] for i, seed in zip(slots, seeds)])

    def step(self, slots, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step each of ``slots`` with its action: next observations, rewards, terminated, truncated."""
        results = [self.envs[i].step(action) for i, action in zip(slots, actions)]
        obs, rewards, terminated, truncated, _ = zip(*results)
        return np.stack(obs), np.asarray(rewards, dtype=np.float64), np.asarray(terminated), np.asarray(truncated)

    def close(self) -> None:
        for env in self.envs:
            env.close()


class VectorEnvSlots:
    """``EnvSlots``' interface over a same-step-autoreset Gymnasium vector env (``make_vector_env``)."""

    def __init__(self, envs: gym.vector.VectorEnv):
        self.envs, self.num_envs = envs, envs.num_envs
        self.single_observation_space, self.single_action_space = envs.single_observation_space, envs.single_action_space
        space = envs.single_action_space
        self._actions = np.zeros((self.num_envs, *space.shape), dtype=space.dtype)

    def start(self, slots, seeds) -> np.ndarray:
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[slots] = True
        all_seeds = [None] * self.num_envs
        for i, seed in zip(slots, seeds):
            all_seeds[i] = int(seed)
        obs, _ = self.envs.reset(seed=all_seeds, options={"reset_mask": mask})
        return obs[np.asarray(slots)]

    def step(self, slots, actions):
        self.step_async(slots, actions)
        return self.step_wait()

    def step_async(self, slots, actions) -> None:
        self._slots = np.asarray(slots)
        actions_all = self._actions.copy()
        actions_all[self._slots] = actions
        if hasattr(self.envs, "step_async"):
            self.envs.step_async(actions_all)
            self._result = None
        else:
            self._result = self.envs.step(actions_all)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self._result or self.envs.step_wait()
        s = self._slots
        done = terminated[s] | truncated[s]
        next_obs = obs[s].copy()
        for j in np.flatnonzero(done):  # the copy already shows its next episode's start
            next_obs[j] = info["final_obs"][s[j]]
        return next_obs, np.asarray(rewards[s], dtype=np.float64), terminated[s], truncated[s]

    def close(self) -> None:
        self.envs.close()
