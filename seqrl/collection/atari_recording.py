"""Recording Atari play as a dataset: ``FrameRecorder`` collects N environment copies' steps,
episode by episode, with their frames LZ4-compressed, and hands them over as a ``FrameDataset``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from seqrl.data.dataset import DatasetError
from seqrl.data.frame_dataset import FrameDataset
from seqrl.data.frames import CompressedFrames


@dataclass
class _Episode:
    frames: list | CompressedFrames = field(default_factory=list)  # compressed once the episode ends
    actions: list = field(default_factory=list)
    rewards: list = field(default_factory=list)

    def compressed_frames(self) -> CompressedFrames:
        if not isinstance(self.frames, CompressedFrames):
            self.frames = CompressedFrames.from_array(np.stack(self.frames))
        return self.frames


class FrameRecorder:
    """Collects the steps of N environment copies; finished episodes are kept in finishing order,
    their frames LZ4-compressed (a 1M-step run holds a few hundred MB of frames, not 7 GB).

    ``add`` takes the stacked observations the actions were chosen on (N, S, H, W); only their
    newest frame is kept.
    """

    def __init__(self, num_envs: int):
        self.running = [_Episode() for _ in range(num_envs)]
        self.finished: list[tuple[_Episode, bool, bool, np.ndarray]] = []  # episode, terminated, truncated, final frame
        self.steps = 0
        self.frame_stack = 0

    def add(self, stacks, actions, rewards, terminated, truncated, final_stacks: dict[int, np.ndarray]) -> None:
        self.frame_stack = len(stacks[0])
        for i, episode in enumerate(self.running):
            episode.frames.append(np.array(stacks[i][-1], dtype=np.uint8))
            episode.actions.append(int(actions[i]))
            episode.rewards.append(float(rewards[i]))
            if terminated[i] or truncated[i]:
                final = np.array(final_stacks[i][-1])  # a copy: a view would keep the whole stack
                episode.compressed_frames()  # long runs stay small
                self.finished.append((episode, bool(terminated[i]), bool(truncated[i] and not terminated[i]), final))
                self.running[i] = _Episode()
        self.steps += len(self.running)

    def drop_running(self) -> None:
        """Forget the episodes still running (their environments are about to be reset)."""
        self.running = [_Episode() for _ in self.running]

    def episode_returns(self) -> np.ndarray:
        return np.array([sum(e.rewards) for e, *_ in self.finished])

    def to_dataset(self, name: str, env_id: str, n_actions: int, metadata: dict[str, Any], final_stacks,
                   stack_padding: str = "reset") -> FrameDataset:
        """All steps as a FrameDataset; running episodes end as truncated at their last frame."""
        episodes = list(self.finished)
        for i, episode in enumerate(self.running):
            if episode.frames:
                episodes.append((episode, False, True, np.array(final_stacks[i][-1])))
        if not episodes:
            raise DatasetError(f"{name}: no steps were recorded")
        lengths = [len(e.frames) for e, *_ in episodes]
        ends = np.cumsum(lengths) - 1
        terminals = np.zeros(ends[-1] + 1, dtype=bool)
        timeouts = np.zeros_like(terminals)
        terminals[ends] = [t for _, t, _, _ in episodes]
        timeouts[ends] = [not t for _, t, _, _ in episodes]
        chunks = [e.compressed_frames() for e, *_ in episodes]
        return FrameDataset(
            observations=CompressedFrames.concatenate(chunks, chunks[0].frame_shape),
            actions=np.array([a for e, *_ in episodes for a in e.actions], dtype=np.int64),
            rewards=np.array([r for e, *_ in episodes for r in e.rewards], dtype=np.float32),
            terminals=terminals,
            timeouts=timeouts,
            name=name,
            env_id=env_id,
            metadata={**metadata, "n_actions": n_actions},
            frame_stack=self.frame_stack,
            stack_padding=stack_padding,
            final_frames=np.stack([final for *_, final in episodes]),
        )


def progress_bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="step", dynamic_ncols=True, mininterval=1.0)
