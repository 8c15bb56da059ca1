"""Atari frame datasets in the Minari store: single frames as the episode observations (T + 1 per
episode, lossless: no JPEG), the stacking in the metadata (``seqrl_frame_stack``,
``seqrl_stack_padding``); ``seqrl.data.formats.load_dataset`` reads them back as a ``FrameDataset``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.data.dataset import DatasetError, validate_arrays
from seqrl.data.frame_dataset import FRAME_STACK_KEY, STACK_PADDING_KEY, FrameDataset
from seqrl.data.frames import CompressedFrames
from seqrl.data.minari_store import minari_env_id, minari_episodes, new_dataset_root, package_permalink, writing_minari

ENV_KWARGS_KEY = "seqrl_env_kwargs"
COLLECTION_KEY = "seqrl_collection"  # how the data was made (the dataset's own metadata)


def write_frame_minari(
    dataset: FrameDataset,
    dataset_id: str,
    env_spec,
    *,
    algorithm_name: str,
    env_kwargs: dict[str, Any] | None = None,
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
    description: str | None = None,
    author: str = "seqrl",
    author_email: str = "seqrl@users.noreply.github.com",
    code_permalink: str | None = None,  # None: seqrl.data.minari_store.package_permalink()
    overwrite: bool = False,
) -> Path:
    """Write ``dataset`` into the local Minari store, one lossless frame per observation.

    ``env_spec`` describes the single-frame environment (``make_atari_env(..., stack=False).spec``:
    the ALE id with AtariPreprocessing); the stacking goes into the metadata. Episodes are streamed
    to the file one at a time, and the dataset appears under its id only once complete.
    """
    import gymnasium as gym
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    root = new_dataset_root(dataset_id, overwrite)
    frame_shape = dataset.observations.shape[1:]

    def episodes() -> Iterator[EpisodeBuffer]:
        for i in range(dataset.num_episodes):
            s, n = int(dataset.episode_starts[i]), int(dataset.episode_lengths[i])
            frames = dataset.observations[s : s + n]
            last = frames[-1] if dataset.final_frames is None else dataset.final_frames[i]
            yield EpisodeBuffer(
                observations=np.concatenate([frames, last[None]]),
                actions=dataset.actions[s : s + n],
                rewards=dataset.rewards[s : s + n].astype(np.float64),
                terminations=dataset.terminals[s : s + n],
                truncations=dataset.timeouts[s : s + n],
            )

    n_actions = int(dataset.metadata.get("n_actions", int(dataset.actions.max()) + 1))
    with writing_minari(dataset_id, root) as final_dir:
        written = minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=episodes(),
            env=env_spec,
            eval_env=env_spec,
            algorithm_name=algorithm_name,
            author=author,
            author_email=author_email,
            code_permalink=code_permalink or package_permalink(),
            observation_space=gym.spaces.Box(0, 255, frame_shape, np.uint8),
            action_space=gym.spaces.Discrete(n_actions),
            ref_min_score=ref_min_score,
            ref_max_score=ref_max_score,
            description=description
            or f"{dataset.name}: {dataset.num_episodes} episodes, {dataset.num_transitions} steps, single frames, written by seqrl",
            jpeg_encoding=False,
        )
        written.storage.update_metadata({
            FRAME_STACK_KEY: dataset.frame_stack,
            STACK_PADDING_KEY: dataset.stack_padding,
            ENV_KWARGS_KEY: dict(env_kwargs or {}),
            COLLECTION_KEY: json.loads(json.dumps(dataset.metadata, default=str)),
        })
    return final_dir


def is_frame_minari(minari_dataset) -> bool:
    return FRAME_STACK_KEY in minari_dataset.storage.metadata


def load_frame_minari(minari_dataset, source: str, compress: bool = True) -> FrameDataset:
    """Read a dataset written by ``write_frame_minari`` episode by episode (no stacks, no copies);
    ``compress``: frames LZ4-compressed in memory (``CompressedFrames``), else one uint8 array."""
    metadata = {**minari_dataset.storage.metadata.get(COLLECTION_KEY, {}), **minari_dataset.storage.metadata}
    if hasattr(minari_dataset.action_space, "n"):
        metadata["n_actions"] = int(minari_dataset.action_space.n)
    total_steps = int(minari_dataset.total_steps)
    frame_shape = tuple(minari_dataset.observation_space.shape)
    if len(frame_shape) != 2:
        raise DatasetError(f"{source}: frame datasets hold (H, W) frames, observation space is {frame_shape}")
    frames = CompressedFrames(frame_shape) if compress else np.empty((total_steps, *frame_shape), dtype=np.uint8)
    actions = np.empty(total_steps, dtype=np.int64)
    rewards = np.empty(total_steps, dtype=np.float32)
    terminals = np.zeros(total_steps, dtype=bool)
    timeouts = np.zeros(total_steps, dtype=bool)
    final_frames = []
    pos = 0
    for obs, episode_actions, episode_rewards, terminations, truncations in minari_episodes(minari_dataset, source,
                                                                                            frame_shape):
        n = len(episode_rewards)
        if pos + n > total_steps:
            raise DatasetError(f"{source}: episodes hold more steps than the metadata's total_steps ({total_steps})")
        if compress:
            frames.extend(obs[:-1])
        else:
            frames[pos : pos + n] = obs[:-1]
        final_frames.append(obs[-1].copy())  # a view would keep the whole episode alive
        actions[pos : pos + n] = episode_actions.reshape(n)
        rewards[pos : pos + n] = episode_rewards
        terminals[pos : pos + n] = terminations
        timeouts[pos : pos + n] = truncations
        pos += n
    if pos != total_steps:
        raise DatasetError(f"{source}: episodes hold {pos} steps, the metadata says {total_steps}")
    dataset = FrameDataset(
        observations=frames,
        actions=actions,
        rewards=rewards,
        terminals=terminals,
        timeouts=timeouts,
        name=metadata.get("dataset_id", source),
        env_id=minari_env_id(metadata),
        metadata=metadata,
        frame_stack=int(metadata[FRAME_STACK_KEY]),
        stack_padding=str(metadata.get(STACK_PADDING_KEY, "reset")),
        final_frames=np.stack(final_frames),
    )
    validate_arrays(dataset, source)
    return dataset
