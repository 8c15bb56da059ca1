"""Datasets drawn from a learning run's log: whole trajectories from every stage (the DT paper's
1% of DQN Replay), gathered across shards exactly as the log holds them."""

import numpy as np

from seqrl.behaviour.atari_log import LogWriter, episode_table, read_manifest, read_shard
from seqrl.collection.atari_log_sampling import draw_trajectories, read_episodes


def test_draws_are_whole_episodes_from_every_stage_each_stage_in_start_order():
    rng = np.random.default_rng(0)
    lengths = rng.integers(5, 60, size=2000)
    first_rows = np.sort(rng.choice(200_000, size=2000, replace=False))
    drawn = draw_trajectories(first_rows, lengths, 200_000, 10_000, np.random.default_rng(1), stages=10, per_draw=3)
    assert len(set(drawn.tolist())) == len(drawn)  # no episode twice
    total = lengths[drawn].sum()
    assert total >= 10_000 and total - lengths[drawn[-1]] < 10_000  # stopped at the first episode that reached it
    stage = first_rows * 10 // 200_000
    for s in range(10):
        mine = drawn[stage[drawn] == s]
        assert len(mine) >= 3  # every stage of learning is in the sample
        in_stage = np.flatnonzero(stage == s)
        assert mine.tolist() == in_stage[: len(mine)].tolist()  # the stage's first episodes, in start order
    # drawn three at a time from one stage (the last draw may stop early)
    blocks = stage[drawn][: len(drawn) // 3 * 3].reshape(-1, 3)
    assert (blocks == blocks[:, :1]).all()


def test_asking_for_more_than_the_log_holds_draws_every_episode_once():
    drawn = draw_trajectories(np.array([0, 4, 9]), np.array([4, 5, 2]), 11, 100, np.random.default_rng(0), stages=3)
    assert sorted(drawn.tolist()) == [0, 1, 2]


def write_synthetic_log(folder, num_envs=3, vector_steps=300, shard_every=40, seed=0):
    """A log of random episode ends whose frames, actions and rewards name their row: frame (row % 251),
    action row % 4, reward row / 10."""
    rng = np.random.default_rng(seed)
    writer = LogWriter(folder, num_envs, {"game": "breakout", "seed": seed, "num_envs": num_envs, "frame_shape": [84, 84]})
    for t in range(vector_steps):
        rows = t * num_envs + np.arange(num_envs)
        done = rng.random(num_envs) < 0.08
        terminated = done & (rng.random(num_envs) < 0.7)
        frames = np.stack([np.full((84, 84), r % 251, np.uint8) for r in rows])
        finals = {i: np.full((84, 84), 251 + i, np.uint8) for i in np.flatnonzero(done)}
        writer.add(frames, rows % 4, rows / 10, terminated, done & ~terminated, np.zeros(num_envs, bool), finals)
        if (t + 1) % shard_every == 0:
            writer.flush()
    writer.flush()


def test_read_episodes_gathers_each_drawn_episode_whole_across_shards(tmp_path):
    log = tmp_path / "log"
    write_synthetic_log(log)
    table = episode_table(log)
    manifest = read_manifest(log)
    drawn = draw_trajectories(table["ep_first_row"], table["ep_length"], manifest["rows"], 150,
                              np.random.default_rng(2), stages=4, per_draw=2)
    dataset = read_episodes(log, drawn, "breakout-test", "ALE/Breakout-v5")
    assert dataset.num_episodes == len(drawn) and dataset.num_transitions == table["ep_length"][drawn].sum()
    assert np.any(table["ep_first_row"][drawn] // 120 != table["ep_last_row"][drawn] // 120)  # some span shards

    # brute force: every row of the log, the episode's rows picked by id
    shards = [read_shard(log, e["index"]) for e in manifest["shards"]]
    rows = {f: np.concatenate([s[f] for s in shards]) for f in ("episode", "frame", "action", "reward", "terminated")}
    start = 0
    for k, e in enumerate(drawn):
        mine = np.flatnonzero(rows["episode"] == table["ep_id"][e])
        n = len(mine)
        assert np.array_equal(dataset.observations[start:start + n], rows["frame"][mine])
        assert np.array_equal(dataset.actions[start:start + n], rows["action"][mine])
        assert np.array_equal(dataset.rewards[start:start + n], rows["reward"][mine])
        assert dataset.terminals[start + n - 1] == rows["terminated"][mine[-1]] != dataset.timeouts[start + n - 1]
        assert not dataset.terminals[start:start + n - 1].any() and not dataset.timeouts[start:start + n - 1].any()
        assert dataset.final_frames[k, 0, 0] == 251 + table["ep_env"][e]
        start += n
    # the first stacks of an episode repeat its first frame, as make_atari_env's do after a reset
    first = dataset.stacked_observations(np.array([dataset.episode_starts[1]]))[0]
    assert (first == first[-1]).all()
