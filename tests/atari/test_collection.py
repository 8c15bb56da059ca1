"""Making Atari datasets: the log of an SB3 DQN run holds every transition it took, exactly."""

import numpy as np
import pytest
import torch

from seqrl.collection.atari import load_agent, make_dataset, parse_name, train_and_record
from seqrl.data.atari import FrameDataset
from seqrl.data.dataset import DatasetError
from seqrl.data.formats import load_dataset
from seqrl.envs.atari import make_atari_env

pytest.importorskip("stable_baselines3")


def replay_actions(dataset: FrameDataset, game: str, seed: int) -> np.ndarray:
    """Play the logged actions again in a fresh environment (ALE is deterministic without sticky
    actions); returns the stacks it shows. SB3's DummyVecEnv seeds only the first reset."""
    env = make_atari_env(game)
    obs, _ = env.reset(seed=seed)
    stacks = []
    for step in range(dataset.num_transitions):
        stacks.append(obs)
        obs, reward, terminated, truncated, _ = env.step(int(dataset.actions[step]))
        assert reward == dataset.rewards[step] and terminated == dataset.terminals[step]
        if terminated or truncated:
            assert np.array_equal(obs[-1], dataset.final_frames[np.searchsorted(dataset.episode_starts, step, "right") - 1])
            obs, _ = env.reset()
    env.close()
    return np.stack(stacks)


def test_dqn_run_is_logged_transition_by_transition():
    torch.set_num_threads(1)
    dataset, policy, summary = train_and_record("breakout", "dqn", steps=300, seed=2, progress=False)
    assert dataset.num_transitions == 300 and summary["steps"] == 300
    assert dataset.observations.shape == (300, 84, 84) and dataset.observation_shape == (4, 84, 84)
    assert set(np.unique(dataset.actions)) <= {0, 1, 2, 3}
    stacks = replay_actions(dataset, "breakout", seed=2)
    np.testing.assert_array_equal(dataset.stacked_observations(np.arange(300)), stacks)


def test_make_dqn_replay_then_epsilon_greedy_from_its_agent(minari_store):
    torch.set_num_threads(1)
    path = make_dataset("pong-dqn-replay-v5", transitions=200, seed=0, progress=False)
    assert (path / "agent" / "policy.safetensors").exists() and (path / "agent" / "agent.json").exists()
    replay = load_dataset("pong-dqn-replay-v5")
    assert isinstance(replay, FrameDataset) and replay.num_transitions == 200 and replay.env_id == "ALE/Pong-v5"
    assert replay.metadata["n_actions"] == 6

    act, info = load_agent(path / "agent")
    stacks = replay.stacked_observations(np.arange(8))
    greedy = act(stacks)
    assert greedy.shape == (8,) and info["learner"] == "dqn"

    make_dataset("pong-epsilon-greedy-v5", transitions=64, num_envs=2, epsilon=0.0, seed=1, progress=False)
    greedy_data = load_dataset("pong-epsilon-greedy-v5")
    assert greedy_data.num_transitions == 64 and greedy_data.metadata["epsilon"] == 0.0
    # epsilon 0: every action is the agent's greedy choice for the stack it saw
    seen = greedy_data.stacked_observations(np.arange(64))
    np.testing.assert_array_equal(greedy_data.actions, act(seen))

    with pytest.raises(DatasetError, match="already exists"):
        make_dataset("pong-epsilon-greedy-v5", transitions=8, progress=False)


def test_names():
    assert parse_name("breakout-dqn-replay-v5").dataset_id == "seqrl/breakout-v5/dqn-replay-v0"
    assert parse_name("qbert-random-v5").env_id == "ALE/Qbert-v5"
    assert parse_name("hopper-medium-v5") is None
    assert parse_name("breakout-mixed-v5").dataset_id == "seqrl/breakout-v5/mixed-v0"
    assert parse_name("pong-expert-v5").level == "expert"
    with pytest.raises(DatasetError, match="level in dqn-replay, ppo-replay, random, epsilon-greedy, mixed, expert"):
        parse_name("breakout-medium-v5")
    with pytest.raises(DatasetError, match="make breakout-dqn-replay-v5 first"):
        make_dataset("breakout-epsilon-greedy-v5", transitions=8, progress=False)


def test_ppo_agent_saves_and_loads_with_its_shared_features_extractor(tmp_path):
    from stable_baselines3 import PPO

    from seqrl.collection.atari import _sb3_env, save_agent

    torch.set_num_threads(1)
    envs = _sb3_env("breakout", 1, 0, {})
    model = PPO("CnnPolicy", envs, seed=0, n_steps=8, batch_size=8, verbose=0)
    save_agent(tmp_path / "agent", model.policy, "ppo", "breakout", {}, {"steps": 0})
    act, info = load_agent(tmp_path / "agent")
    stacks = np.asarray(envs.reset())
    expected, _ = model.policy.predict(stacks, deterministic=True)
    np.testing.assert_array_equal(act(stacks), expected)
    assert info["learner"] == "ppo"
    envs.close()
