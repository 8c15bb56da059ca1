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
stacks would need four times as much). The loaders keep the frames LZ4-compressed instead
(``seqrl.data.frames``): about 290 (Pong) to 390 (Breakout) bytes a frame.

Sources:

* Minari datasets that seqrl writes (``write_frame_minari``): single frames as the episode
  observations (T + 1 per episode, lossless: no JPEG), the stacking in the metadata
  (``seqrl_frame_stack``, ``seqrl_stack_padding``); ``seqrl.data.formats.load_dataset`` reads
  them back as a ``FrameDataset``.
* The DQN Replay dataset (Agarwal et al. 2020) as the DT paper's Atari code reads it
  (``load_dqn_replay``), straight from dopamine's checkpoint files with numpy and gzip.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Iterator

import numpy as np

from seqrl.data.dataset import DatasetError, TrajectoryDataset, validate_arrays
from seqrl.data.frames import CompressedFrames

STACK_PADDINGS = ("reset", "zero")
FRAME_STACK_KEY = "seqrl_frame_stack"
STACK_PADDING_KEY = "seqrl_stack_padding"
ENV_KWARGS_KEY = "seqrl_env_kwargs"
COLLECTION_KEY = "seqrl_collection"  # how the data was made (the dataset's own metadata)


# ----------------------------------------------------------------------------------------------
# The dataset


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


# ----------------------------------------------------------------------------------------------
# Minari, one frame per step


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
    code_permalink: str | None = None,  # None: seqrl.data.formats.package_permalink()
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

    from seqrl.data.formats import minari_store_root, package_permalink, writing_minari

    root = minari_store_root()
    root.mkdir(parents=True, exist_ok=True)
    final_dir = root / dataset_id
    if final_dir.exists() and not overwrite:
        raise DatasetError(f"{dataset_id}: already exists in {root} (delete it, or pass overwrite)")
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
    with writing_minari(dataset_id, root):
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
    total_episodes = minari_dataset.total_episodes
    for number, episode in enumerate(minari_dataset.iterate_episodes()):
        n = len(episode.rewards)
        if n == 0:
            continue
        obs = np.asarray(episode.observations)
        if obs.shape != (n + 1, *frame_shape):
            raise DatasetError(f"{source}: episode {episode.id} has observations {obs.shape} for {n} steps (expected {(n + 1, *frame_shape)})")
        if pos + n > total_steps:
            raise DatasetError(f"{source}: episodes hold more steps than the metadata's total_steps ({total_steps})")
        if compress:
            frames.extend(obs[:-1])
        else:
            frames[pos : pos + n] = obs[:-1]
        final_frames.append(obs[-1].copy())  # a view would keep the whole episode alive
        actions[pos : pos + n] = np.asarray(episode.actions).reshape(n)
        rewards[pos : pos + n] = episode.rewards
        terminals[pos : pos + n] = episode.terminations
        timeouts[pos : pos + n] = episode.truncations
        if not (terminals[pos + n - 1] or timeouts[pos + n - 1]) and number < total_episodes - 1:
            timeouts[pos + n - 1] = True  # keep an unflagged episode apart from the next one
        pos += n
    if pos != total_steps:
        raise DatasetError(f"{source}: episodes hold {pos} steps, the metadata says {total_steps}")
    env_spec = metadata.get("env_spec")
    env_id = json.loads(env_spec).get("id") if isinstance(env_spec, str) else None
    dataset = FrameDataset(
        observations=frames,
        actions=actions,
        rewards=rewards,
        terminals=terminals,
        timeouts=timeouts,
        name=metadata.get("dataset_id", source),
        env_id=env_id,
        metadata=metadata,
        frame_stack=int(metadata[FRAME_STACK_KEY]),
        stack_padding=str(metadata.get(STACK_PADDING_KEY, "reset")),
        final_frames=np.stack(final_frames),
    )
    validate_arrays(dataset, source)
    return dataset


# ----------------------------------------------------------------------------------------------
# The DQN Replay dataset (dopamine checkpoints)
#
# <root>/<Game>/<run>/replay_logs/$store$_{observation,action,reward,terminal}_ckpt.<N>.gz, each a
# gzipped .npy array written by dopamine's OutOfGraphReplayBuffer.save: observation (C, 84, 84)
# uint8 single frames, action (C,) int32, reward (C,) float32 (clipped to [-1, 1] by dopamine's
# runner), terminal (C,) uint8; add_count_ckpt.<N>.gz holds how many transitions were added.
# Dopamine starts every episode with stack_size - 1 all-zero padding transitions.

REPLAY_ELEMENTS = ("observation", "action", "reward", "terminal")
_CHECKPOINT_FILE = re.compile(r"^\$store\$_observation_ckpt\.(\d+)\.gz$")


def replay_log_dir(root: str | os.PathLike, game: str, run: int = 1) -> Path:
    """``<root>/<Game>/<run>/replay_logs``, with ALE's capitalisation of the game (Breakout)."""
    from seqrl.envs.atari import game_info

    info = game_info(game)
    return Path(root) / (info.name if info else game) / str(run) / "replay_logs"


def replay_file(log_dir: Path, element: str, checkpoint: int) -> Path:
    name = f"$store$_{element}" if element in REPLAY_ELEMENTS else element
    return log_dir / f"{name}_ckpt.{checkpoint}.gz"


def replay_checkpoints(log_dir: str | os.PathLike) -> list[int]:
    """Checkpoint numbers whose four $store$ files are all present, ascending."""
    log_dir = Path(log_dir)
    if not log_dir.is_dir():
        raise DatasetError(f"{log_dir}: no such replay_logs folder")
    found = [int(m.group(1)) for p in log_dir.iterdir() if (m := _CHECKPOINT_FILE.match(p.name))]
    return sorted(c for c in found if all(replay_file(log_dir, e, c).exists() for e in REPLAY_ELEMENTS))


def read_gz_array(path: str | os.PathLike, max_rows: int | None = None) -> np.ndarray:
    """A gzipped .npy array (as ``np.save`` wrote it), reading only its first ``max_rows`` rows."""
    path = Path(path)
    try:
        with gzip.open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran_order, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                raise DatasetError(f"{path}: unsupported .npy format version {version}")
            if dtype.hasobject or fortran_order:
                raise DatasetError(f"{path}: expected a C-ordered numeric array")
            rows = shape[0] if max_rows is None else min(shape[0], max_rows)
            out = np.empty((rows, *shape[1:]), dtype=dtype)
            view = memoryview(out.reshape(-1).view(np.uint8))
            filled = 0
            while filled < len(view):
                got = f.readinto(view[filled:])
                if not got:
                    raise DatasetError(f"{path}: truncated ({filled} of {len(view)} bytes)")
                filled += got
            return out
    except (OSError, EOFError, ValueError) as exc:
        raise DatasetError(f"{path}: not a readable gzipped .npy file ({exc.__class__.__name__}: {exc})") from None


@dataclass(frozen=True)
class _Piece:
    checkpoint: int
    start: int  # first buffer index of the trajectory
    end: int  # exclusive: one past its terminal transition


def plan_replay_sample(
    terminals: dict[int, np.ndarray],
    num_steps: int,
    trajectories_per_buffer: int,
    rng: np.random.Generator,
) -> list[_Piece]:
    """Which trajectories to take, in order, as the DT code draws them.

    Repeatedly pick a checkpoint uniformly at random and take its next ``trajectories_per_buffer``
    complete trajectories (cut at terminals, read on from where that checkpoint was left), until
    ``num_steps`` steps are planned or no checkpoint has a complete trajectory left.
    """
    cursor = {c: 0 for c in terminals}
    live = sorted(terminals)
    pieces: list[_Piece] = []
    total = 0
    while total < num_steps and live:
        c = live[int(rng.integers(len(live)))]
        ends = np.flatnonzero(terminals[c][cursor[c] :])[:trajectories_per_buffer] + cursor[c] + 1
        if ends.size == 0:
            live.remove(c)
            continue
        starts = np.concatenate([[cursor[c]], ends[:-1]])
        pieces.extend(_Piece(c, int(s), int(e)) for s, e in zip(starts, ends))
        total += int(ends[-1] - cursor[c])
        cursor[c] = int(ends[-1])
    return pieces


def _leading_padding(frames: np.ndarray, actions: np.ndarray, rewards: np.ndarray, limit: int) -> int:
    """How many of the first ``limit`` transitions are dopamine's all-zero episode padding."""
    n = 0
    while n < min(limit, len(frames) - 1) and actions[n] == 0 and rewards[n] == 0 and not frames[n].any():
        n += 1
    return n


def load_dqn_replay(root: str | os.PathLike, game: str, run: int = 1, **options) -> FrameDataset:
    """``load_replay_logs`` of ``<root>/<Game>/<run>/replay_logs``."""
    return load_replay_logs(replay_log_dir(root, game, run), game, **options)


def load_replay_logs(
    log_dir: str | os.PathLike,
    game: str | None = None,
    *,
    num_steps: int = 500_000,
    num_buffers: int = 50,
    checkpoints: list[int] | None = None,
    trajectories_per_buffer: int = 10,
    max_transitions_per_buffer: int = 1_000_000,
    drop_padding: bool = True,
    frame_stack: int = 4,
    seed: int = 0,
    compress: bool = True,
) -> FrameDataset:
    """A DT-paper-style sample of a DQN Replay ``replay_logs`` folder, as a ``FrameDataset`` with
    zero stack padding. ``game`` defaults to the folder two levels up (``Breakout/1/replay_logs``).

    Follows ``create_dataset`` of kzl/decision-transformer ``atari/create_dataset.py``: buffers
    drawn at random among the last ``num_buffers`` checkpoints (or the given ``checkpoints``), a
    few trajectories at a time, until ``num_steps`` steps; trajectories are cut at terminals, and
    returns-to-go are computed per trajectory by the sampler. Departures, on purpose:

    * each visit takes exactly ``trajectories_per_buffer`` trajectories (the DT code takes one more),
      and a checkpoint with no complete trajectory left is retired instead of retried;
    * dopamine's all-zero padding transitions at episode starts are dropped (``drop_padding``):
      they are not agent steps. With zero stack padding the stacks of the real steps are exactly
      the stacks dopamine returns. ``num_steps`` counts the steps before this drop;
    * the DT code's returns-to-go reach one step into the next trajectory; seqrl's do not.

    Rewards are as stored: dopamine's runner clipped them to [-1, 1], so returns are sums of clipped
    rewards, as in the DT paper. Only the first ``max_transitions_per_buffer`` transitions of a
    checkpoint (and no more than its ``add_count``) are considered, and of those only the rows the
    sample uses are read; one checkpoint's frames are in memory at a time. ``compress``: the
    sample's frames are kept LZ4-compressed (``CompressedFrames``), else in one uint8 array.
    """
    from seqrl.envs.atari import atari_env_id, game_info

    log_dir = Path(log_dir)
    game = game or log_dir.parent.parent.name
    available = replay_checkpoints(log_dir)
    if not available:
        raise DatasetError(f"{log_dir}: no complete checkpoint ($store$_observation/action/reward/terminal_ckpt.N.gz)")
    if checkpoints is None:
        chosen = available[-num_buffers:]
    else:
        missing = sorted(set(checkpoints) - set(available))
        if missing:
            raise DatasetError(f"{log_dir}: checkpoint {missing[0]} is missing or incomplete (found {available})")
        chosen = sorted(set(checkpoints))

    limits = {c: _valid_rows(log_dir, c, max_transitions_per_buffer) for c in chosen}
    terminals = {c: read_gz_array(replay_file(log_dir, "terminal", c), limits[c]).astype(bool) for c in chosen}
    pieces = plan_replay_sample(terminals, num_steps, trajectories_per_buffer, np.random.default_rng(seed))
    if not pieces:
        raise DatasetError(f"{log_dir}: no complete trajectory (no terminal) in checkpoints {chosen}")

    sizes = np.array([p.end - p.start for p in pieces])
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    total = int(offsets[-1])
    frames = None
    chunks: list[CompressedFrames | None] = [None] * len(pieces)  # compress: each piece's frames
    actions = np.empty(total, dtype=np.int64)
    rewards = np.empty(total, dtype=np.float32)
    padding = np.zeros(len(pieces), dtype=np.int64)
    for c in sorted({p.checkpoint for p in pieces}):
        mine = [i for i, p in enumerate(pieces) if p.checkpoint == c]
        rows = max(pieces[i].end for i in mine)
        obs = read_gz_array(replay_file(log_dir, "observation", c), rows)
        act = read_gz_array(replay_file(log_dir, "action", c), rows)
        rew = read_gz_array(replay_file(log_dir, "reward", c), rows)
        if obs.dtype != np.uint8 or obs.ndim != 3:
            raise DatasetError(f"{replay_file(log_dir, 'observation', c)}: expected (C, H, W) uint8 frames, got {obs.shape} {obs.dtype}")
        if frames is None and not compress:
            frames = np.empty((total, *obs.shape[1:]), dtype=np.uint8)
        for i in mine:
            p, o, n = pieces[i], offsets[i], sizes[i]
            actions[o : o + n] = act[p.start : p.end]
            rewards[o : o + n] = rew[p.start : p.end]
            if drop_padding:
                padding[i] = _leading_padding(obs[p.start : p.end], act[p.start : p.end], rew[p.start : p.end], frame_stack - 1)
            if compress:  # the padding rows are never compressed
                chunks[i] = CompressedFrames.from_array(obs[p.start + padding[i] : p.end])
            else:
                frames[o : o + n] = obs[p.start : p.end]
        frame_shape = obs.shape[1:]
        del obs
    if compress:
        frames = CompressedFrames.concatenate(chunks, frame_shape)
        actions, rewards = _drop_rows([actions, rewards], offsets, sizes, padding)
    else:
        frames, actions, rewards = _drop_rows([frames, actions, rewards], offsets, sizes, padding)
    sizes = sizes - padding
    terminals_out = np.zeros(int(sizes.sum()), dtype=bool)
    terminals_out[np.cumsum(sizes) - 1] = True
    info = game_info(game)
    dataset = FrameDataset(
        observations=frames,
        actions=actions,
        rewards=rewards,
        terminals=terminals_out,
        timeouts=np.zeros_like(terminals_out),
        name=f"dqn-replay-{(info.name if info else game).lower()}",
        env_id=atari_env_id(game),
        metadata={
            "source": "dqn-replay",
            "replay_logs": str(log_dir),
            "checkpoints": sorted({p.checkpoint for p in pieces}),
            "trajectories_per_buffer": trajectories_per_buffer,
            "seed": seed,
            "padding_dropped": int(padding.sum()),
        },
        frame_stack=frame_stack,
        stack_padding="zero",
    )
    validate_arrays(dataset, str(log_dir))
    return dataset


def is_replay_logs(path: str | os.PathLike) -> bool:
    path = Path(path)
    return path.is_dir() and any(_CHECKPOINT_FILE.match(p.name) for p in path.iterdir())


def _valid_rows(log_dir: Path, checkpoint: int, max_rows: int) -> int:
    """Rows to read: at most ``max_rows``, and no more than were ever added to the buffer."""
    add_count_file = replay_file(log_dir, "add_count", checkpoint)
    if add_count_file.exists():
        add_count = int(read_gz_array_scalar(add_count_file))
        return min(max_rows, add_count)
    return max_rows


def read_gz_array_scalar(path: Path) -> np.ndarray:
    """A gzipped .npy holding a 0-d array (dopamine's add_count)."""
    with gzip.open(path, "rb") as f:
        try:
            return np.load(f, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise DatasetError(f"{path}: not a readable gzipped .npy file ({exc})") from None


def _drop_rows(arrays: list[np.ndarray], offsets, sizes, padding) -> list[np.ndarray]:
    """Remove each trajectory's leading padding rows, moving rows down in place (no full copy)."""
    if not padding.any():
        return arrays
    write = 0
    for i in range(len(sizes)):
        start, keep = int(offsets[i] + padding[i]), int(sizes[i] - padding[i])
        for array in arrays:
            array[write : write + keep] = array[start : start + keep]
        write += keep
    return [array[:write] for array in arrays]


def bytes_per_step(frame_shape: tuple[int, int] = (84, 84)) -> int:
    """Memory of one step of a FrameDataset with raw (uncompressed) frames, plus the sampler's
    per-step arrays.

    frame (uint8) + action (int64) + reward (float32) + terminal, timeout (bool) + the sampler's
    return-to-go (float32) and timestep (int64).

    >>> bytes_per_step()
    7082
    """
    return math.prod(frame_shape) + 8 + 4 + 1 + 1 + 4 + 8
