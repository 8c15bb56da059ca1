"""Property-based: random episode boundaries, lengths and context lengths never break windowing.

Episodes of 1 to 8 steps end with a terminal, a timeout or both; a dataset may end in an
unflagged tail. The expectations come from a plain loop over the flags, not from the functions
under test.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from seqrl.data.dataset import TrajectoryDataset
from seqrl.data.sampling import WINDOWS, SamplerConfig, WindowSampler


@st.composite
def datasets(draw):
    episodes = draw(st.lists(st.tuples(st.integers(1, 8), st.sampled_from(["terminal", "timeout", "both"])),
                             min_size=0, max_size=6))
    tail = draw(st.integers(0 if episodes else 1, 5))
    terminals, timeouts = [], []
    for length, end in episodes:
        terminals += [False] * (length - 1) + [end in ("terminal", "both")]
        timeouts += [False] * (length - 1) + [end in ("timeout", "both")]
    terminals += [False] * tail
    timeouts += [False] * tail
    n = len(terminals)
    rewards = np.array(draw(st.lists(st.integers(-3, 3), min_size=n, max_size=n)), dtype=np.float32)
    return TrajectoryDataset(
        observations=np.arange(2 * n, dtype=np.float32).reshape(n, 2),
        actions=np.arange(n, dtype=np.float32).reshape(n, 1) + 0.5,
        rewards=rewards,
        terminals=np.array(terminals),
        timeouts=np.array(timeouts),
    )


def episodes_by_loop(dataset: TrajectoryDataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every step: its episode number, the episode's first step and its end (exclusive)."""
    n = dataset.num_transitions
    episode, first, number, current_first = np.zeros(n, int), np.zeros(n, int), 0, 0
    ends = {}
    for t in range(n):
        episode[t], first[t] = number, current_first
        if dataset.terminals[t] or dataset.timeouts[t] or t == n - 1:
            ends[number] = t + 1
            number, current_first = number + 1, t + 1
    return episode, first, np.array([ends[e] for e in episode])


def check_batch(dataset, batch, indices, mask, K, max_episode_len, discount, return_scale, sampling="start"):
    episode, first, end = episodes_by_loop(dataset)
    for b in range(indices.shape[0]):
        n_valid = int(mask[b].sum())
        pad = K - n_valid
        # right-aligned: a prefix of padding, then the real steps
        assert n_valid >= 1 and mask[b].tolist() == [False] * pad + [True] * n_valid
        steps = indices[b, pad:]
        start = steps[0]
        # contiguous, inside one episode, and as long as K and the episode allow
        assert steps.tolist() == list(range(start, start + n_valid))
        assert len(set(episode[steps].tolist())) == 1
        if sampling == "start":  # the drawn step starts the window: cut at the episode's end or K
            assert n_valid == min(K, end[start] - start)
        else:  # it ends the window: cut at the episode's start or K
            assert n_valid == min(K, steps[-1] - first[steps[-1]] + 1)
        for k, t in zip(range(pad, K), steps):
            suffix = sum(discount ** (u - t) * float(dataset.rewards[u]) for u in range(t, end[t]))
            assert np.isclose(batch["returns_to_go"][b, k, 0], suffix / return_scale, rtol=1e-5, atol=1e-5)
            assert batch["timesteps"][b, k] == min(t - first[t], max_episode_len - 1)
            assert np.array_equal(batch["actions"][b, k], dataset.actions[t])
            assert batch["rewards"][b, k] == dataset.rewards[t]
        for key in ("states", "actions", "rewards", "returns_to_go", "timesteps"):
            assert not np.any(batch[key][b, :pad]), key


@settings(max_examples=150, deadline=None)
@given(dataset=datasets(), K=st.integers(1, 10), max_episode_len=st.integers(1, 12),
       discount=st.sampled_from([1.0, 0.9]), seed=st.integers(0, 2**16), sampling=st.sampled_from(list(WINDOWS)))
def test_windows_stay_in_one_episode_and_match_brute_force(dataset, K, max_episode_len, discount, seed, sampling):
    cfg = SamplerConfig(context_length=K, batch_size=16, return_scale=2.0, timestep_limit=max_episode_len,
                        discount=discount, window_sampling=sampling)
    sampler = WindowSampler(dataset, cfg, np.zeros(2, np.float32), np.ones(2, np.float32), seed=seed)
    # the window of every step that can be drawn ...
    every_step = np.arange(dataset.num_transitions)
    indices, mask = WINDOWS[sampling](dataset.episode_starts, dataset.episode_lengths, every_step, K)
    check_batch(dataset, sampler.gather(indices, mask), indices, mask, K, max_episode_len, discount, 2.0, sampling)
    # ... and a sampled batch
    indices, mask = sampler.sample_indices()
    batch = sampler.gather(indices, mask)
    check_batch(dataset, batch, indices, mask, K, max_episode_len, discount, 2.0, sampling)
    assert batch["states"].shape == (16, K, 2) and batch["returns_to_go"].shape == (16, K, 1)
    assert np.array_equal(batch["states"][mask], dataset.observations[indices[mask]])


@settings(max_examples=100, deadline=None)
@given(dataset=datasets())
def test_episode_boundaries_match_the_flags(dataset):
    episode, first, end = episodes_by_loop(dataset)
    starts = np.unique(first)
    assert dataset.episode_starts.tolist() == starts.tolist()
    assert dataset.episode_lengths.tolist() == [end[s] - s for s in starts]
    assert dataset.episode_lengths.min() >= 1 and dataset.episode_lengths.sum() == dataset.num_transitions
