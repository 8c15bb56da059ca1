import numpy as np
import pytest

from seqrl.data.dataset import TrajectoryDataset
from seqrl.data.sampling import SamplerConfig, WindowSampler, window_indices, windows_ending_at


def tiny_dataset(lengths=(3, 5, 2), obs_dim=2, act_dim=1):
    n = sum(lengths)
    terminals = np.zeros(n, bool)
    terminals[np.cumsum(lengths) - 1] = True
    return TrajectoryDataset(
        observations=np.arange(n * obs_dim, dtype=np.float32).reshape(n, obs_dim),
        actions=np.arange(n * act_dim, dtype=np.float32).reshape(n, act_dim) + 100,
        rewards=np.arange(n, dtype=np.float32) + 1,
        terminals=terminals,
        timeouts=np.zeros(n, bool),
    )


def test_window_indices_left_pad_and_cut_at_episode_end():
    starts, lengths = np.array([0, 3]), np.array([3, 5])
    idx, mask = window_indices(starts, lengths, np.array([0, 2, 4]), 4)
    # start 0: steps 0,1,2 then the episode ends -> one pad slot on the left
    assert mask[0].tolist() == [False, True, True, True] and idx[0, 1:].tolist() == [0, 1, 2]
    # start 2: only step 2 is left in episode 0
    assert mask[1].tolist() == [False, False, False, True] and idx[1, 3] == 2
    # start 4 (episode 1, steps 3..7): steps 4,5,6,7 fill the window
    assert mask[2].all() and idx[2].tolist() == [4, 5, 6, 7]


def test_batch_contents_match_a_per_sample_loop():
    """The vectorised sampler against the original code's per-sample construction."""
    dataset = tiny_dataset()
    cfg = SamplerConfig(context_length=4, batch_size=64, return_scale=10.0, timestep_limit=3)
    mean = np.zeros(2, np.float32)
    std = np.ones(2, np.float32)
    sampler = WindowSampler(dataset, cfg, mean, std, seed=1)
    indices, mask = sampler.sample_indices()
    batch = sampler.gather(indices, mask)
    starts, lengths = dataset.episode_starts, dataset.episode_lengths
    for b in range(indices.shape[0]):
        first = indices[b][mask[b]][0]
        ep = np.searchsorted(starts, first, side="right") - 1
        s, n = starts[ep], lengths[ep]
        window = np.arange(first, min(first + 4, s + n))
        pad = 4 - len(window)
        rtg = np.array([dataset.rewards[t : s + n].sum() for t in window]) / 10.0
        assert np.array_equal(batch["states"][b, pad:], dataset.observations[window])
        assert np.all(batch["states"][b, :pad] == 0) and np.all(batch["actions"][b, :pad] == 0)
        assert np.array_equal(batch["actions"][b, pad:], dataset.actions[window])
        assert np.allclose(batch["returns_to_go"][b, pad:, 0], rtg)
        # timesteps are positions in the episode, clipped to timestep_limit - 1 = 2
        assert batch["timesteps"][b, pad:].tolist() == np.minimum(window - s, 2).tolist()
        assert batch["mask"][b].tolist() == [False] * pad + [True] * len(window)


def test_start_steps_are_uniform_so_episodes_are_drawn_in_proportion_to_length():
    dataset = tiny_dataset(lengths=(1, 9))
    sampler = WindowSampler(dataset, SamplerConfig(context_length=2, batch_size=20000), seed=0)
    indices, mask = sampler.sample_indices()
    first = np.where(mask[:, 0], indices[:, 0], indices[:, 1])
    share_short = np.mean(first == 0)
    assert share_short == pytest.approx(0.1, abs=0.01)


def test_state_normalisation_uses_given_statistics():
    dataset = tiny_dataset()
    mean, std = np.array([1.0, 2.0], np.float32), np.array([2.0, 4.0], np.float32)
    sampler = WindowSampler(dataset, SamplerConfig(context_length=1, batch_size=4), mean, std)
    assert np.allclose(sampler.states, (dataset.observations - mean) / std)


def test_sampler_state_round_trip_repeats_batches():
    sampler = WindowSampler(tiny_dataset(), SamplerConfig(context_length=3, batch_size=5), seed=3)
    state = sampler.get_state()
    first = sampler.sample()
    sampler.set_state(state)
    again = sampler.sample()
    for key in first:
        assert np.array_equal(first[key], again[key])


def test_context_length_must_be_positive():
    with pytest.raises(ValueError, match="context_length"):
        WindowSampler(tiny_dataset(), SamplerConfig(context_length=0))


def test_windows_ending_at_hold_the_k_steps_up_to_the_drawn_one():
    starts, lengths = np.array([0, 3]), np.array([3, 5])
    idx, mask = windows_ending_at(starts, lengths, np.array([0, 2, 4, 7]), 4)
    # end 0: the episode's first step alone, in the last slot
    assert mask[0].tolist() == [False, False, False, True] and idx[0, 3] == 0
    # end 2: steps 0, 1, 2 of episode 0 (nothing of another episode before them)
    assert mask[1].tolist() == [False, True, True, True] and idx[1, 1:].tolist() == [0, 1, 2]
    # end 4: episode 1 starts at 3, so steps 3 and 4
    assert mask[2].tolist() == [False, False, True, True] and idx[2, 2:].tolist() == [3, 4]
    # end 7: a full window, steps 4..7
    assert mask[3].all() and idx[3].tolist() == [4, 5, 6, 7]


def test_end_drawn_windows_train_an_episodes_first_step_k_times_as_often():
    """Over every drawable step, the first step of an episode is a prediction target (a valid
    slot) in K windows when the drawn step ends the window, and in one when it starts it."""
    dataset = tiny_dataset(lengths=(6, 9))
    every_step = np.arange(dataset.num_transitions)
    starts, lengths, K = dataset.episode_starts, dataset.episode_lengths, 4
    ends_idx, ends_mask = windows_ending_at(starts, lengths, every_step, K)
    starts_idx, starts_mask = window_indices(starts, lengths, every_step, K)
    for first in starts:  # the first step of each episode: 0 and 6
        assert np.sum((ends_idx == first) & ends_mask) == K
        assert np.sum((starts_idx == first) & starts_mask) == 1
    # with all the context the evaluation would give it (no valid slot before it) in K - t windows
    for t in range(K - 1):
        alone_before = (ends_idx == t) & ends_mask & (np.cumsum(ends_mask, axis=1) == t + 1)
        assert alone_before.sum() == K - t
    # each drawn step is its window's last slot, and no window crosses an episode's start
    assert np.array_equal(ends_idx[:, -1], every_step)
    episode_of = np.searchsorted(starts, ends_idx, side="right") - 1
    assert np.all(episode_of[ends_mask] == np.repeat(episode_of[:, -1], K).reshape(-1, K)[ends_mask])


def test_sampler_draws_window_ends_when_configured():
    dataset = tiny_dataset(lengths=(1, 9))
    holds_long_first = {}
    for sampling in ("start", "end"):
        config = SamplerConfig(context_length=3, batch_size=20000, window_sampling=sampling)
        indices, mask = WindowSampler(dataset, config, seed=0).sample_indices()
        holds_long_first[sampling] = np.mean(((indices == 1) & mask).any(axis=1))
    # step 1 starts the nine-step episode: held by the windows drawn at steps 1, 2, 3 when drawn
    # steps end windows (3 of 10 steps), by the one drawn at step 1 when they start them
    assert holds_long_first["end"] == pytest.approx(0.3, abs=0.01)
    assert holds_long_first["start"] == pytest.approx(0.1, abs=0.01)
    with pytest.raises(ValueError, match="window_sampling"):
        SamplerConfig(context_length=3, window_sampling="middle")


def test_episode_fraction_keeps_the_same_random_episodes_in_every_run(hopper_hdf5):
    from seqrl import setup as run_setup
    from seqrl.config import load_config
    from tests.conftest import TINY_MODEL

    whole = run_setup.build(load_config(None, [f"data.dataset={hopper_hdf5}", *TINY_MODEL])).dataset
    cut = [run_setup.build(load_config(None, [f"data.dataset={hopper_hdf5}", *TINY_MODEL, "data.episode_fraction=0.25",
                                              f"train.seed={seed}"])).dataset for seed in (0, 1)]
    assert cut[0].num_episodes == cut[1].num_episodes == max(1, round(0.25 * whole.num_episodes))
    np.testing.assert_array_equal(cut[0].observations, cut[1].observations)  # not the run's seed: the same episodes
    # whole episodes of the dataset, in its order
    starts = {tuple(whole.observations[s]): i for i, s in enumerate(whole.episode_starts)}
    kept = [starts[tuple(cut[0].observations[s])] for s in cut[0].episode_starts]
    assert kept == sorted(kept) and len(set(kept)) == len(kept)
    assert [int(cut[0].episode_lengths[j]) for j in range(len(kept))] == [int(whole.episode_lengths[i]) for i in kept]
