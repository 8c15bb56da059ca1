"""The trajectory replay buffer: hindsight relabeling, top-N initialisation, FIFO replacement,
length-proportional sampling of uniform windows, and exact state round trips."""

import numpy as np
import pytest

from seqrl.data.dataset import TrajectoryDataset
from seqrl.data.sampling import SamplerConfig
from seqrl.online.replay import TrajectoryReplay, relabel


def trajectory(rewards, obs_dim=2, act_dim=1, tag=0.0):
    """A hand-made trajectory whose observations carry ``tag`` (to recognise it in batches)."""
    n = len(rewards)
    return {
        "observations": np.full((n, obs_dim), tag, dtype=np.float32) + np.arange(n, dtype=np.float32)[:, None],
        "actions": np.full((n, act_dim), 0.1 * tag, dtype=np.float32),
        "rewards": np.asarray(rewards, dtype=np.float32),
    }


def buffer(capacity=3, K=3, scale=1.0, seed=0):
    config = SamplerConfig(context_length=K, batch_size=4, return_scale=scale, timestep_limit=1000)
    return TrajectoryReplay(capacity, config, np.zeros(2, np.float32), np.ones(2, np.float32), seed=seed)


def tags(buf):
    return [float(t["observations"][0, 0]) for t in buf.trajectories]


def test_hindsight_relabeling_on_a_hand_made_trajectory():
    # conditioned on some exploration target, the trajectory obtained rewards 1, 2, 3
    out = relabel(trajectory([1.0, 2.0, 3.0]))
    assert out["returns_to_go"].tolist() == [6.0, 5.0, 3.0]  # the last step's return-to-go is its reward
    # discounted: 3; 2 + 0.5 * 3 = 3.5; 1 + 0.5 * 3.5 = 2.75
    assert relabel(trajectory([1.0, 2.0, 3.0]), discount=0.5)["returns_to_go"].tolist() == [2.75, 3.5, 3.0]
    assert "returns_to_go" not in trajectory([1.0])  # a copy: the input is left alone


def test_sampled_returns_to_go_are_the_relabeled_ones_scaled():
    buf = buffer(capacity=1, K=4, scale=2.0)
    buf.add([relabel(trajectory([1.0, 2.0, 3.0]))])
    batch = buf.sample(64)
    full = batch["mask"].sum(1) == 3  # windows that start at step 0: one pad slot, then the 3 steps
    assert full.any()
    assert batch["returns_to_go"][full][:, :, 0].tolist()[0] == [0.0, 3.0, 2.5, 1.5]
    assert batch["timesteps"][full].tolist()[0] == [0, 0, 1, 2]
    assert batch["rewards"][full].tolist()[0] == [0.0, 1.0, 2.0, 3.0]


def test_top_n_initialisation_from_a_dataset():
    returns = [5.0, 1.0, 9.0, 3.0]
    lengths = [2, 3, 1, 2]
    rewards = np.concatenate([np.full(n, r / n) for r, n in zip(returns, lengths)]).astype(np.float32)
    terminals = np.zeros(len(rewards), bool)
    terminals[np.cumsum(lengths) - 1] = True
    dataset = TrajectoryDataset(observations=np.zeros((len(rewards), 2), np.float32), actions=np.zeros((len(rewards), 1), np.float32),
                                rewards=rewards, terminals=terminals, timeouts=np.zeros(len(rewards), bool))
    config = SamplerConfig(context_length=2, batch_size=4, return_scale=1.0)
    buf = TrajectoryReplay.from_dataset(dataset, 2, config, np.zeros(2, np.float32), np.ones(2, np.float32))
    # the two best episodes, the weaker first (so it is the first to be replaced)
    assert buf.returns().tolist() == pytest.approx([5.0, 9.0])
    assert [t["rewards"].shape[0] for t in buf.trajectories] == [2, 1]
    assert buf.trajectories[0]["returns_to_go"].tolist() == pytest.approx([5.0, 2.5])
    everything = TrajectoryReplay.from_dataset(dataset, 10, config, np.zeros(2, np.float32), np.ones(2, np.float32))
    assert everything.returns().tolist() == pytest.approx([1.0, 3.0, 5.0, 9.0]) and everything.num_transitions == 8


def test_fifo_drops_the_oldest():
    buf = buffer(capacity=3)
    buf.add([relabel(trajectory([1.0], tag=t)) for t in (1, 2)])
    assert tags(buf) == [1, 2]
    buf.add([relabel(trajectory([1.0], tag=3))])
    buf.add([relabel(trajectory([1.0], tag=4))])  # full: 1 goes
    assert tags(buf) == [2, 3, 4]
    buf.add([relabel(trajectory([1.0], tag=t)) for t in (5, 6, 7, 8)])  # more than capacity at once
    assert tags(buf) == [6, 7, 8] and len(buf) == 3


def test_add_needs_relabeled_trajectories():
    with pytest.raises(ValueError, match="relabel"):
        buffer().add([trajectory([1.0, 2.0])])


def test_trajectories_are_sampled_in_proportion_to_their_length_and_windows_start_uniformly():
    buf = buffer(capacity=3, K=2, seed=3)
    lengths = {10.0: 1, 20.0: 3, 30.0: 6}
    buf.add([relabel(trajectory(np.ones(n), tag=tag)) for tag, n in lengths.items()])
    batch = buf.sample(60_000)
    last_obs = batch["states"][:, -1, 0]  # the last slot is always real
    position = batch["timesteps"][:, -1]
    trajectory_tag = last_obs - position  # observations are tag + step
    for tag, n in lengths.items():
        assert np.mean(trajectory_tag == tag) == pytest.approx(n / 10, abs=0.01)
    # inside the 6-step trajectory the window's first step is uniform over 0..5
    first_step = batch["timesteps"][:, -1] - batch["mask"][:, :-1].sum(1)
    starts = first_step[trajectory_tag == 30.0]
    assert np.bincount(starts, minlength=6) / len(starts) == pytest.approx(np.full(6, 1 / 6), abs=0.015)


def test_padding_is_zero_and_states_are_normalised():
    config = SamplerConfig(context_length=4, batch_size=8, return_scale=1.0)
    buf = TrajectoryReplay(2, config, np.array([1.0, 1.0], np.float32), np.array([2.0, 2.0], np.float32), seed=0)
    buf.add([relabel(trajectory([1.0, 1.0], tag=5.0))])
    batch = buf.sample(32)
    pad = ~batch["mask"]
    assert pad.any() and (batch["states"][pad] == 0).all() and (batch["actions"][pad] == 0).all()
    assert (batch["returns_to_go"][pad] == 0).all()
    real = batch["states"][batch["mask"]][:, 0]
    assert set(real.tolist()) <= {(5.0 - 1.0) / 2.0, (6.0 - 1.0) / 2.0}


def test_state_round_trip_gives_the_same_contents_and_batches():
    a = buffer(capacity=4, seed=5)
    a.add([relabel(trajectory(np.arange(1, n + 1, dtype=np.float32), tag=n)) for n in (2, 5, 3)])
    a.sample(7)
    state = a.get_state()
    b = buffer(capacity=4, seed=99)
    b.set_state(state)
    assert tags(b) == tags(a)
    for key in ("returns_to_go", "actions", "rewards"):
        assert all(np.array_equal(x[key], y[key]) for x, y in zip(a.trajectories, b.trajectories))
    for x, y in zip(a.sample(16).values(), b.sample(16).values()):
        assert np.array_equal(x, y)


def test_end_drawn_windows_in_the_replay():
    """data.window_sampling=end reaches the buffer through its SamplerConfig: the first step of a
    four-step trajectory is held by the windows drawn at its steps 0, 1, 2 (3 of 5 steps held)
    rather than by the one drawn at step 0."""
    shares = {}
    for sampling in ("start", "end"):
        config = SamplerConfig(context_length=3, batch_size=4, return_scale=1.0, window_sampling=sampling)
        buf = TrajectoryReplay(2, config, np.zeros(2, np.float32), np.ones(2, np.float32), seed=0)
        buf.add([relabel(trajectory([1.0], tag=5.0)), relabel(trajectory([1.0, 1.0, 1.0, 1.0], tag=1.0))])
        batch = buf.sample(4000)
        holds_first = (batch["states"][..., 0] == 1.0) & batch["mask"]  # the 4-step one's step 0 (tag 1 + 0)
        shares[sampling] = np.mean(holds_first.any(axis=1))
    assert shares["end"] == pytest.approx(0.6, abs=0.03)
    assert shares["start"] == pytest.approx(0.2, abs=0.03)
