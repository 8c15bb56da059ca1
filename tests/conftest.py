from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np
import pytest


def pytest_configure(config):
    """One torch thread per test process unless OMP_NUM_THREADS says otherwise (as CI runs them:
    the test workers, -n auto, already fill the cores, and a test that needs more threads asks for
    them with train.num_threads), and one JAX compilation cache for the whole run, shared with the
    subprocesses tests start: the SAC tests start a dozen processes that each compiled the same
    steps (3 of their 8 seconds)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    config._jax_cache = tempfile.mkdtemp(prefix="seqrl-tests-jax-")
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", config._jax_cache)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")


def pytest_unconfigure(config):
    shutil.rmtree(getattr(config, "_jax_cache", ""), ignore_errors=True)


def random_hopper_arrays(n_steps: int = 3000, seed: int = 0, max_episode_steps: int = 1000) -> dict[str, np.ndarray]:
    """Real Hopper-v5 transitions under uniform random actions, in D4RL's flat layout."""
    return random_env_arrays("Hopper-v5", n_steps, seed, max_episode_steps)


def random_env_arrays(env_id: str, n_steps: int, seed: int = 0, max_episode_steps: int = 1000) -> dict[str, np.ndarray]:
    """Real transitions of a MuJoCo environment under uniform random actions, in D4RL's flat layout."""
    import gymnasium as gym

    env = gym.make(env_id, max_episode_steps=max_episode_steps)
    rng = np.random.default_rng(seed)
    keys = ("observations", "actions", "rewards", "terminals", "timeouts", "next_observations")
    out = {k: [] for k in keys}
    obs, _ = env.reset(seed=seed)
    for _ in range(n_steps):
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        for k, v in zip(keys, (obs, action, reward, terminated, truncated and not terminated, next_obs)):
            out[k].append(v)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    return {k: np.asarray(v) for k, v in out.items()}


def write_d4rl_file(path, arrays: dict[str, np.ndarray], dtype=np.float32) -> None:
    import h5py

    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            f[key] = value.astype(dtype) if value.dtype.kind == "f" else value


@pytest.fixture(scope="session")
def hopper_arrays():
    return random_hopper_arrays()


@pytest.fixture
def hopper_hdf5(tmp_path, hopper_arrays):
    path = tmp_path / "hopper-random-tiny.hdf5"
    write_d4rl_file(path, hopper_arrays)
    return path


@pytest.fixture
def walker_hdf5(tmp_path):
    """A second tiny dataset, of another task's sizes (17 observations, 6 actions to Hopper's 11 and 3)."""
    path = tmp_path / "walker2d-random-tiny.hdf5"
    write_d4rl_file(path, random_env_arrays("Walker2d-v5", 1000))
    return path


@pytest.fixture(autouse=True)
def minari_store(tmp_path, monkeypatch):
    """Every test gets its own empty Minari store."""
    root = tmp_path / "minari"
    root.mkdir()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


TINY_MODEL = [
    "model.embed_dim=16",
    "model.n_layer=1",
    "model.n_head=2",
    "model.context_length=5",
    "train.batch_size=8",
    "train.warmup_steps=5",
    "train.log_every=5",
    "eval.episodes=2",
    "eval.max_episode_steps=50",
]
