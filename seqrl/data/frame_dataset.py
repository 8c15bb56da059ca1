"""Atari datasets that store every frame once, with the 4-frame stacks rebuilt when a batch is drawn.

A ``FrameDataset`` holds one 84x84 uint8 frame per step: the newest frame of the stack the agent
saw at that step. The stack of step t is frames t-3 .. t of the same episode. Frames before an
episode's start are

* ``stack_padding="reset"``: copies of the episode's first frame, what Gymnasium's
  ``FrameStackObservation`` (default padding) shows after a reset, or
* ``stack_padding="zero"``: black frames, what dopamine's replay buffer (the DQN Replay dataset)
  and the DT code's evaluation environment use.

So a dataset recorded from ``seqrl.envs.atari.make_atari_env`` gives back exactly the stacks the
environment produced (a test checks this round trip). One frame costs 7056 bytes raw; all
per-step arrays together about 7.1 kB a step, 3.3 GiB for the DT paper's 500k steps (storing the
stacks would need four times as much). The loaders (``seqrl.data.frame_minari``,
``seqrl.data.dqn_replay``) keep the frames LZ4-compressed instead (``seqrl.data.frames``): about
290 (Pong) to 390 (Breakout) bytes a frame.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from seqrl.data.dataset import DatasetError, TrajectoryDataset
from seqrl.data.frames import CompressedFrames

STACK_PADDINGS = ("reset", "zero")
# the stacking, as stored with the frames (Minari metadata, D4RL file attributes)
FRAME_STACK_KEY = "seqrl_frame_stack"
STACK_PADDING_KEY = "seqrl_stack_padding"


@dataclass(frozen=True)
class FrameDataset(TrajectoryDataset):
    """A TrajectoryDataset whose ``observations`` are single frames (N, H, W) uint8: an array, or
    ``seqrl.data.frames.CompressedFrames`` (what the loaders return: frames stay LZ4-compressed in
    memory and a batch decompresses only the frames it uses).

    ``observation_shape`` is the stacked shape (frame_stack, H, W) that the model and the
    environment see; ``stacked_observations`` rebuilds stacks for any array of step indices.
    """

    frame_stack: int = 4
    stack_padding: str = "reset"
    final_frames: np.ndarray | None = None  # (E, H, W): the frame after each episode's last step

    def __post_init__(self):
        super().__post_init__()
        frames = self.observations
        if frames.ndim != 3 or frames.dtype != np.uint8:
            raise DatasetError(f"{self.name}: frames must be (N, H, W) uint8, got {frames.shape} {frames.dtype}")
        if self.stack_padding not in STACK_PADDINGS:
            raise DatasetError(f"{self.name}: stack_padding must be one of {STACK_PADDINGS}, got '{self.stack_padding}'")
        if self.frame_stack < 1:
            raise DatasetError(f"{self.name}: frame_stack must be >= 1, got {self.frame_stack}")
        if self.final_frames is not None and self.final_frames.shape != (self.num_episodes, *frames.shape[1:]):
            raise DatasetError(
                f"{self.name}: final_frames has shape {self.final_frames.shape}, expected {(self.num_episodes, *frames.shape[1:])}"
            )

    @property
    def observation_shape(self) -> tuple[int, ...]:
        return (self.frame_stack, *self.observations.shape[1:])

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The ``make_atari_env`` settings that reproduce this dataset's observations."""
        return {"frame_stack": self.frame_stack, "stack_padding": self.stack_padding}

    def stacked_observations(self, indices: np.ndarray) -> np.ndarray:
        """Stacks (..., frame_stack, H, W) for flat step indices of any shape (...)."""
        return stack_frames(self.observations, self.episode_starts, indices, self.frame_stack, self.stack_padding)

    def select_episodes(self, indices: np.ndarray, name: str | None = None) -> FrameDataset:
        rows = np.concatenate(
            [np.arange(self.episode_starts[i], self.episode_starts[i] + self.episode_lengths[i]) for i in indices]
        )
        frames = self.observations
        return dataclasses.replace(
            self,
            observations=frames.take(rows) if isinstance(frames, CompressedFrames) else frames[rows],
            actions=self.actions[rows],
            rewards=self.rewards[rows],
            terminals=self.terminals[rows],
            timeouts=self.timeouts[rows],
            next_observations=None,
            final_frames=None if self.final_frames is None else self.final_frames[np.asarray(indices)],
            name=name or self.name,
            metadata=dict(self.metadata),
        )

    def nbytes(self) -> int:
        """Bytes held by the per-step arrays (frames, actions, rewards, flags)."""
        arrays = (self.observations, self.actions, self.rewards, self.terminals, self.timeouts)
        return int(sum(a.nbytes for a in arrays)) + (0 if self.final_frames is None else int(self.final_frames.nbytes))


def stack_frames(frames: np.ndarray, episode_starts: np.ndarray, indices: np.ndarray, frame_stack: int,
                 stack_padding: str) -> np.ndarray:
    """Stacks (..., frame_stack, H, W) of flat step indices (...) into single ``frames`` (N, H, W)
    laid out episode after episode, the episodes starting at the sorted ``episode_starts``."""
    indices = np.asarray(indices, dtype=np.int64)
    episode = np.searchsorted(episode_starts, indices, side="right") - 1
    first = episode_starts[episode][..., None]  # (..., 1)
    rows = indices[..., None] + np.arange(1 - frame_stack, 1)  # (..., S): oldest .. newest
    before_start = rows < first
    stacks = frames[np.where(before_start, first, rows)]  # (..., S, H, W)
    if stack_padding == "zero":
        stacks[before_start] = 0
    return stacks


def frames_from_stacks(stacks: np.ndarray) -> np.ndarray:
    """The newest frame of each stack: (N, S, H, W) -> (N, H, W)."""
    return np.ascontiguousarray(stacks[:, -1])



def bytes_per_step(frame_shape: tuple[int, int] = (84, 84)) -> int:
    """Memory of one step of a FrameDataset with raw (uncompressed) frames, plus the sampler's
    per-step arrays.

    frame (uint8) + action (int64) + reward (float32) + terminal, timeout (bool) + the sampler's
    return-to-go (float32) and timestep (int64).

    >>> bytes_per_step()
    7082
    """
    return math.prod(frame_shape) + 8 + 4 + 1 + 1 + 4 + 8
