"""Frame-store datasets: stacks rebuilt at sampling time equal the stacks the environment produced."""

import dataclasses

import numpy as np
import pytest

from seqrl.collection.atari import record_policy
from seqrl.collection.atari_recording import FrameRecorder
from seqrl.data.atari import FrameDataset, bytes_per_step, write_frame_minari
from seqrl.data.dataset import DatasetError
from seqrl.data.formats import load_dataset
from seqrl.data.sampling import SamplerConfig, WindowSampler
from seqrl.envs.atari import atari_env_id, make_atari_env


def record_episodes(game, padding, episodes=2, max_steps=25, seed=0):
    """Random-action episodes: (dataset made of single frames, the stacks the env gave at each step)."""
    env = make_atari_env(game, stack_padding=padding, max_episode_steps=max_steps)
    rng = np.random.default_rng(seed)
    recorder, stacks = FrameRecorder(1), []
    obs, _ = env.reset(seed=seed)
    for _ in range(episodes):
        while True:
            stacks.append(obs)
            action = int(rng.integers(env.action_space.n))
            next_obs, reward, terminated, truncated, _ = env.step(action)
            recorder.add(obs[None], [action], [reward], [terminated], [truncated], {0: next_obs})
            obs = next_obs
            if terminated or truncated:
                obs, _ = env.reset()
                break
    env.close()
    dataset = recorder.to_dataset("recorded", atari_env_id(game), int(env.action_space.n), {}, obs[None], padding)
    return dataset, np.stack(stacks)


def frames_dataset(lengths, padding="reset"):
    """Tiny hand-made frames: frame of step i is filled with i + 1."""
    n = sum(lengths)
    terminals = np.zeros(n, bool)
    terminals[np.cumsum(lengths) - 1] = True
    frames = np.repeat((np.arange(n, dtype=np.uint8) + 1)[:, None, None], 2, 1).repeat(3, 2)  # (N, 2, 3)
    return FrameDataset(observations=frames, actions=np.arange(n) % 3, rewards=np.ones(n, np.float32),
                        terminals=terminals, timeouts=np.zeros(n, bool), stack_padding=padding)


@pytest.mark.parametrize("padding", ["reset", "zero"])
def test_rebuilt_stacks_equal_the_env_stacks(padding):
    dataset, stacks = record_episodes("breakout", padding)
    assert dataset.num_episodes == 2 and dataset.num_transitions == len(stacks)
    assert dataset.observations.shape == (len(stacks), 84, 84)  # one frame per step, never the stacks
    assert dataset.observation_shape == (4, 84, 84)
    rebuilt = dataset.stacked_observations(np.arange(dataset.num_transitions))
    assert rebuilt.dtype == np.uint8
    np.testing.assert_array_equal(rebuilt, stacks)


def test_stacks_respect_episode_starts_by_hand():
    reset = frames_dataset([3, 2])
    # step 1 of episode 0: [f0, f0, f0, f1]; step 3 = first step of episode 1: [f3] * 4, not frames of episode 0
    np.testing.assert_array_equal(reset.stacked_observations(np.array([1, 3, 4]))[:, :, 0, 0],
                                  [[1, 1, 1, 2], [4, 4, 4, 4], [4, 4, 4, 5]])
    zero = frames_dataset([3, 2], padding="zero")
    np.testing.assert_array_equal(zero.stacked_observations(np.array([[1, 3], [2, 4]]))[..., 0, 0],
                                  [[[0, 0, 1, 2], [0, 0, 0, 4]], [[0, 1, 2, 3], [0, 0, 4, 5]]])


def test_window_sampler_gathers_stacks_through_the_hook():
    dataset = frames_dataset([3, 5, 2], padding="zero")
    sampler = WindowSampler(dataset, SamplerConfig(context_length=3, batch_size=16, return_scale=1.0), seed=0,
                            gather_observations=dataset.stacked_observations)
    indices, mask = sampler.sample_indices()
    batch = sampler.gather(indices, mask)
    assert batch["states"].shape == (16, 3, 4, 2, 3) and batch["states"].dtype == np.uint8
    expected = dataset.stacked_observations(indices)
    expected[~mask] = 0
    np.testing.assert_array_equal(batch["states"], expected)
    assert batch["actions"].dtype == np.int64 and batch["actions"].shape == (16, 3)
    assert sampler.states is None  # no float copy of the frames


def test_select_episodes_keeps_frames_and_stacking():
    dataset = frames_dataset([3, 5, 2], padding="zero")
    dataset = dataclasses.replace(dataset, final_frames=np.full((3, 2, 3), 7, np.uint8))
    picked = dataset.select_episodes(np.array([2, 0]))
    assert isinstance(picked, FrameDataset) and picked.stack_padding == "zero"
    assert picked.episode_lengths.tolist() == [2, 3]
    np.testing.assert_array_equal(picked.stacked_observations(np.array([1]))[0, :, 0, 0], [0, 0, 9, 10])
    assert picked.final_frames.shape == (2, 2, 3)


def test_frame_dataset_rejects_stacks_and_bad_padding():
    with pytest.raises(DatasetError, match=r"frames must be \(N, H, W\) uint8"):
        FrameDataset(observations=np.zeros((4, 4, 84, 84), np.uint8), actions=np.zeros(4, np.int64),
                     rewards=np.zeros(4, np.float32), terminals=np.zeros(4, bool), timeouts=np.zeros(4, bool))
    with pytest.raises(DatasetError, match="stack_padding must be one of"):
        dataclasses.replace(frames_dataset([2]), stack_padding="edge")


def test_recorded_stacking_follows_the_env_settings():
    kwargs = {"frame_stack": 2, "stack_padding": "zero", "max_episode_steps": 6}
    dataset = record_policy("breakout", None, 12, num_envs=2, seed=1, progress=False, env_kwargs=kwargs)
    assert dataset.env_kwargs == {"frame_stack": 2, "stack_padding": "zero"} and dataset.observation_shape == (2, 84, 84)
    first = dataset.stacked_observations(dataset.episode_starts)
    assert not first[:, 0].any() and first[:, 1].any()


def test_minari_round_trip_stores_single_lossless_frames(minari_store):
    dataset = record_policy("pong", None, 120, num_envs=3, seed=4, progress=False, env_kwargs={"max_episode_steps": 30})
    assert dataset.num_transitions == 120 and dataset.timeouts.sum() == dataset.num_episodes
    spec = make_atari_env("pong", stack=False).spec
    write_frame_minari(dataset, "seqrl/pong-v5/tiny-v0", spec, algorithm_name="random", env_kwargs=dataset.env_kwargs)
    back = load_dataset("seqrl/pong-v5/tiny-v0")
    assert isinstance(back, FrameDataset) and back.env_id == "ALE/Pong-v5" and back.env_kwargs == dataset.env_kwargs
    for key in ("observations", "actions", "rewards", "terminals", "timeouts", "final_frames"):
        np.testing.assert_array_equal(getattr(back, key), getattr(dataset, key), err_msg=key)
    import minari

    raw = next(minari.load_dataset("seqrl/pong-v5/tiny-v0").iterate_episodes())
    assert raw.observations.shape[1:] == (84, 84) and raw.observations.dtype == np.uint8


def test_memory_per_step():
    # 84 * 84 frame + int64 action + float32 reward + 2 flags + the sampler's float32 RTG and int64 timestep
    assert bytes_per_step() == 7056 + 8 + 4 + 2 + 4 + 8
    dataset, _ = record_episodes("breakout", "reset", episodes=1, max_steps=20)
    raw = dataclasses.replace(dataset, observations=np.asarray(dataset.observations))
    assert raw.nbytes() - raw.final_frames.nbytes == 20 * (7056 + 8 + 4 + 2)
    # recorded frames are kept LZ4-compressed: Breakout's screens shrink more than tenfold
    assert dataset.observations.nbytes < 20 * 7056 / 10
    # 500k steps, the DT paper's dataset size, in GiB
    assert 500_000 * bytes_per_step() / 2**30 == pytest.approx(3.30, abs=0.01)
