"""The DQN Replay dataset (Agarwal et al. 2020) as the DT paper's Atari code reads it
(``load_dqn_replay``): straight from dopamine's checkpoint files with numpy and gzip, into a
``FrameDataset`` with zero stack padding.
"""

from __future__ import annotations

import gzip
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seqrl.data.dataset import DatasetError, validate_arrays
from seqrl.data.frame_dataset import FrameDataset
from seqrl.data.frames import CompressedFrames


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
    chosen = _chosen_checkpoints(log_dir, checkpoints, num_buffers)
    limits = {c: _valid_rows(log_dir, c, max_transitions_per_buffer) for c in chosen}
    terminals = {c: read_gz_array(replay_file(log_dir, "terminal", c), limits[c]).astype(bool) for c in chosen}
    pieces = plan_replay_sample(terminals, num_steps, trajectories_per_buffer, np.random.default_rng(seed))
    if not pieces:
        raise DatasetError(f"{log_dir}: no complete trajectory (no terminal) in checkpoints {chosen}")

    frames, actions, rewards, sizes, padding = _read_pieces(log_dir, pieces, drop_padding, frame_stack, compress)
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


def _chosen_checkpoints(log_dir: Path, checkpoints: list[int] | None, num_buffers: int) -> list[int]:
    """The given ``checkpoints`` (each complete), else the last ``num_buffers`` complete ones."""
    available = replay_checkpoints(log_dir)
    if not available:
        raise DatasetError(f"{log_dir}: no complete checkpoint ($store$_observation/action/reward/terminal_ckpt.N.gz)")
    if checkpoints is None:
        return available[-num_buffers:]
    missing = sorted(set(checkpoints) - set(available))
    if missing:
        raise DatasetError(f"{log_dir}: checkpoint {missing[0]} is missing or incomplete (found {available})")
    return sorted(set(checkpoints))


def _read_pieces(log_dir: Path, pieces, drop_padding: bool, frame_stack: int, compress: bool):
    """The pieces' frames, actions and rewards one after the other, one checkpoint in memory at a
    time, less each piece's leading padding rows (``drop_padding``); also each piece's size after
    the drop and the rows dropped from it."""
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
    return frames, actions, rewards, sizes - padding, padding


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

