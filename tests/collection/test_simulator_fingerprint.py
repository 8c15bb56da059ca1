"""The simulator is the one the committed datasets and results were made with.

A dataset made from a shipped policy with a given seed is the same dataset only under the same
MuJoCo release: seeded rollouts differ bitwise between releases (4.0.1 and 4.1.0 do), and in 1M
chaotic steps the difference grows into other episodes (hopper-medium-v5 has 2372 episodes under
4.0.1, 2383 under 4.2.0). pyproject.toml pins MuJoCo; this test fails if an install gets another
simulation, naming the version.
"""

import hashlib

import gymnasium as gym
import mujoco
import numpy as np
import pytest

PINNED = "4.2.0"
# sha1 of the float64 observations of 500 steps of seeded uniform actions (reset with seed t after
# an episode ends at step t), under MuJoCo 4.2.0 (4.1.0 gives the same; 4.0.1 does not)
FINGERPRINTS = {
    "Hopper-v5": "204b0ffbbcc1db6a1874f7d5975e2d5db110bdaf",
    "HalfCheetah-v5": "72391b364599bbb3852ba0ba560092bb4023a5ec",
    "Walker2d-v5": "205210ef9b368613d5cc5e79336c58b60b7366e0",
    "Ant-v5": "3e6980931d26e6befb436e12a9f7215ed83c303c",
}


def rollout_fingerprint(env_id: str, steps: int = 500) -> str:
    env = gym.make(env_id)
    observation, _ = env.reset(seed=0)
    actions = np.random.default_rng(0)
    digest = hashlib.sha1(observation.tobytes())
    for t in range(steps):
        observation, _, terminated, truncated, _ = env.step(actions.uniform(-1.0, 1.0, env.action_space.shape))
        digest.update(observation.tobytes())
        if terminated or truncated:
            observation, _ = env.reset(seed=t)
            digest.update(observation.tobytes())
    env.close()
    return digest.hexdigest()


@pytest.mark.parametrize("env_id", sorted(FINGERPRINTS))
def test_seeded_rollout_is_the_pinned_simulators(env_id):
    assert rollout_fingerprint(env_id) == FINGERPRINTS[env_id], (
        f"MuJoCo {mujoco.__version__} simulates {env_id} differently from MuJoCo {PINNED}, which the shipped "
        f"datasets' statistics and the committed results were made with (pyproject.toml pins it)")
