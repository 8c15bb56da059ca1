"""Datasets drawn from a learning run's log as the DT paper draws its 1% of DQN Replay: whole
trajectories, from every stage of learning.

The DT code (kzl/decision-transformer, ``atari/create_dataset.py``) splits nothing itself: DQN
Replay comes as 50 buffers, one per 1M-step stage of the run. Until it holds ``num_steps``
transitions it picks one of the buffers at random and takes the next ``trajectories_per_buffer``
(10) whole trajectories from where it last stopped in that buffer. ``draw_trajectories`` does the
same with the log's finished episodes, the run cut into ``stages`` equal spans of rows (an episode
belongs to the stage it starts in); ``read_episodes`` gathers the drawn episodes' transitions
into a ``FrameDataset``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from seqrl.behaviour.atari_log import episode_table, read_manifest, read_shard
from seqrl.data.frame_dataset import FrameDataset
from seqrl.data.frames import CompressedFrames


def draw_trajectories(first_rows: np.ndarray, lengths: np.ndarray, total_rows: int, transitions: int,
                      rng: np.random.Generator, stages: int = 50, per_draw: int = 10) -> np.ndarray:
    """Indices of the episodes drawn (in drawn order): a random stage at a time, its next
    ``per_draw`` episodes in start order, until ``transitions`` are drawn (the last episode is
    kept whole, so up to one episode more) or every episode is.

    ``first_rows`` (E,): each episode's first row in the log; ``lengths`` (E,): its steps;
    ``total_rows``: the log's rows, which the stages divide equally.

    Four 5-step episodes in two stages (rows 0-9, 10-19); the second stage comes up twice:

    >>> draw_trajectories(np.array([0, 5, 10, 15]), np.array([5, 5, 5, 5]), 20, 10,
    ...                   np.random.default_rng(0), stages=2, per_draw=1).tolist()
    [2, 3]
    """
    first_rows, lengths = np.asarray(first_rows), np.asarray(lengths)
    stage_of = np.minimum(first_rows * stages // max(total_rows, 1), stages - 1)
    queues = [list(np.flatnonzero(stage_of == s)[np.argsort(first_rows[stage_of == s], kind="stable")])
              for s in range(stages)]
    drawn: list[int] = []
    total = 0
    while total < transitions:
        open_stages = [s for s in range(stages) if queues[s]]
        if not open_stages:
            break
        queue = queues[open_stages[int(rng.integers(len(open_stages)))]]
        for _ in range(min(per_draw, len(queue))):
            episode = queue.pop(0)
            drawn.append(int(episode))
            total += int(lengths[episode])
            if total >= transitions:
                break
    return np.array(drawn, dtype=np.int64)


def read_episodes(log_dir: str | Path, episodes: np.ndarray, name: str, env_id: str) -> FrameDataset:
    """The finished episodes at ``episodes`` (indices into ``episode_table(log_dir)``), in that
    order, as a FrameDataset (frames LZ4-compressed in memory; stacks padded as make_atari_env's)."""
    manifest = read_manifest(log_dir)
    n = int(manifest["num_envs"])
    table = episode_table(log_dir)
    episodes = np.asarray(episodes, dtype=np.int64)
    first, last = table["ep_first_row"][episodes], table["ep_last_row"][episodes]
    shard_starts = np.array([entry["first_row"] for entry in manifest["shards"]])
    pieces: dict[int, list[dict[str, np.ndarray]]] = {int(k): [] for k in range(len(episodes))}
    needed = np.unique(np.concatenate([np.arange(a, b + 1) for a, b in zip(
        np.searchsorted(shard_starts, first, "right") - 1, np.searchsorted(shard_starts, last, "right") - 1)]))
    for index in needed:
        entry = manifest["shards"][index]
        shard = read_shard(log_dir, int(index), ("frame", "action", "reward"))
        lo, hi = entry["first_row"], entry["first_row"] + entry["rows"]
        for k in np.flatnonzero((first < hi) & (last >= lo)):
            rows = np.arange(first[k], last[k] + 1, n)
            rows = rows[(rows >= lo) & (rows < hi)] - lo
            pieces[int(k)].append({f: shard[f][rows] for f in ("frame", "action", "reward")})
    frames = CompressedFrames(tuple(manifest["frame_shape"]))
    actions, rewards = [], []
    for k in range(len(episodes)):
        for piece in pieces[k]:
            frames.extend(piece["frame"])
            actions.append(piece["action"])
            rewards.append(piece["reward"])
    lengths = table["ep_length"][episodes]
    ends = np.cumsum(lengths) - 1
    terminals = np.zeros(int(lengths.sum()), dtype=bool)
    timeouts = np.zeros_like(terminals)
    terminals[ends] = table["ep_terminated"][episodes]
    timeouts[ends] = ~table["ep_terminated"][episodes]
    finals = _final_frames(log_dir, manifest, shard_starts, last)
    return FrameDataset(observations=frames, actions=np.concatenate(actions).astype(np.int64),
                        rewards=np.concatenate(rewards).astype(np.float32), terminals=terminals, timeouts=timeouts,
                        name=name, env_id=env_id, frame_stack=4, stack_padding="reset", final_frames=finals,
                        metadata={"source": "atari-learning-log", "game": manifest["game"], "seed": manifest["seed"],
                                  "log_rows": manifest["rows"], "episodes": int(len(episodes))})


def _final_frames(log_dir, manifest, shard_starts: np.ndarray, last_rows: np.ndarray) -> np.ndarray:
    """The frame after each episode's last step, read from the shard where the episode ends."""
    finals = np.zeros((len(last_rows), *manifest["frame_shape"]), dtype=np.uint8)
    where = np.searchsorted(shard_starts, last_rows, "right") - 1
    for index in np.unique(where):
        shard = read_shard(log_dir, int(index), ("ep_last_row", "ep_final_frame"))
        position = {row: k for k, row in enumerate(shard["ep_last_row"].tolist())}
        for k in np.flatnonzero(where == index):
            finals[k] = shard["ep_final_frame"][position[int(last_rows[k])]]
    return finals
