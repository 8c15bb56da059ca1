"""One environment version observed as another, so that a model trained on one plays the other.

Gymnasium's v4 and v5 MuJoCo environments observe the same quantities in the same order, except
Ant: Ant-v5 observes the contact forces of its 13 bodies (105 numbers), Ant-v4 observes none by
default (27) and, with ``use_contact_forces=True``, those of all 14 bodies, the world body's
six first (111). The world body's are always zero, and v5 left them out (Gymnasium's Ant v5
changelog: "Excluded the cfrc_ext of worldbody from the observation space"). So Ant-v4 with its
contact forces on, less those six entries, observes exactly what Ant-v5 does, and with the contact
forces on it also charges v5's contact cost in its reward (tests/envs/test_versions.py plays both
side by side).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class DropObservationEntries(gym.ObservationWrapper):
    """The observation without the entries ``start:stop`` (a flat Box space)."""

    def __init__(self, env: gym.Env, start: int, stop: int):
        super().__init__(env)
        space = env.observation_space
        self._keep = np.r_[0:start, stop:space.shape[0]]
        self.observation_space = gym.spaces.Box(space.low[self._keep], space.high[self._keep], dtype=space.dtype)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return observation[self._keep]


# (env id, the version it is observed as) -> the env's make kwargs, and the entries to leave out
_OBSERVED_AS = {
    ("Ant-v4", "Ant-v5"): ({"use_contact_forces": True}, (27, 33)),  # 13 qpos + 14 qvel, then the world body's 6
}


def observed_as_versions() -> list[tuple[str, str]]:
    return sorted(_OBSERVED_AS)


def check_observed_as(env_id: str, observe_as: str) -> None:
    from seqrl.envs.registry import EnvError

    if (env_id, observe_as) not in _OBSERVED_AS:
        known = ", ".join(f"{a} as {b}" for a, b in observed_as_versions())
        raise EnvError(f"observe_as={observe_as}: seqrl cannot observe {env_id} as {observe_as} (it can: {known})")


def make_observed_as(env_id: str, observe_as: str, **kwargs) -> gym.Env:
    """``gym.make(env_id, **kwargs)`` observing what ``observe_as`` observes."""
    check_observed_as(env_id, observe_as)
    make_kwargs, (start, stop) = _OBSERVED_AS[env_id, observe_as]
    return DropObservationEntries(gym.make(env_id, **make_kwargs, **kwargs), start, stop)
