"""Reading and writing offline datasets: D4RL-layout HDF5 files and Minari datasets.

``load_dataset(spec)`` accepts
  * a path to a D4RL-layout HDF5 file (``observations``, ``actions``, ``rewards``, ``terminals``,
    ``timeouts``; optional ``next_observations`` and ``infos/*``),
  * a path to a Minari dataset folder (the one holding ``data/``),
  * a DQN Replay ``<Game>/<run>/replay_logs`` folder (the DT paper's 500k-step sample, see
    ``seqrl.data.dqn_replay.load_replay_logs``), or
  * a Minari dataset id in the local Minari store (``$MINARI_DATASETS_PATH``, default
    ``~/.minari/datasets``), including the short names of datasets seqrl makes
    (``hopper-medium-v5`` is the Minari id ``seqrl/hopper-v5/medium-v0``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from seqrl.data.dataset import DatasetError, TrajectoryDataset, validate_arrays
from seqrl.data.frame_dataset import FRAME_STACK_KEY, STACK_PADDING_KEY, FrameDataset
from seqrl.data.minari_store import (minari_env_id, minari_episodes, minari_store_root, new_dataset_root, open_minari,
                                     package_permalink, resolve_minari_id, seqrl_dataset_id, short_name,
                                     unreadable_minari, writing_minari)
from seqrl.utils.io import atomic_path, json_ready

D4RL_REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals")
FINAL_FRAMES_KEY = "seqrl_final_frames"  # Atari frame datasets in D4RL files (write_d4rl_hdf5)
# the store's names and helpers, importable from here as before
__all__ = ["dataset_exists", "load_d4rl_hdf5", "load_dataset", "load_minari", "minari_store_root", "package_permalink",
           "resolve_minari_id", "seqrl_dataset_id", "short_name", "unterminated_tail", "write_d4rl_hdf5",
           "write_minari", "writing_minari"]


# ----------------------------------------------------------------------------------------------
# Names


def dataset_exists(spec: str | os.PathLike) -> bool:
    """Whether ``load_dataset(spec)`` finds something: a file or folder, or an id in the Minari store."""
    return Path(spec).exists() or (minari_store_root() / resolve_minari_id(str(spec)) / "data").is_dir()


# ----------------------------------------------------------------------------------------------
# D4RL HDF5


def load_d4rl_hdf5(path: str | os.PathLike) -> TrajectoryDataset:
    import h5py

    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"{path}: not a readable HDF5 file ({exc.__class__.__name__}: {exc})") from None
    with f:
        missing = [key for key in D4RL_REQUIRED_KEYS if key not in f]
        if missing:
            raise DatasetError(f"{path}: missing key '{missing[0]}' (a D4RL file needs {', '.join(D4RL_REQUIRED_KEYS)})")
        for key in (*D4RL_REQUIRED_KEYS, "timeouts", "next_observations", FINAL_FRAMES_KEY):
            if key in f and not isinstance(f[key], h5py.Dataset):
                kind = type(f[key]).__name__.lower()
                raise DatasetError(f"{path}: '{key}' is an HDF5 {kind}, expected a dataset (an array)")
        try:
            arrays = {key: f[key][()] for key in D4RL_REQUIRED_KEYS}
            timeouts = f["timeouts"][()] if "timeouts" in f else np.zeros_like(arrays["terminals"])
            next_obs = f["next_observations"][()] if "next_observations" in f else None
            attrs = {k: json_ready(v) for k, v in f.attrs.items()}
            final_frames = f[FINAL_FRAMES_KEY][()] if FINAL_FRAMES_KEY in f else None
        except OSError as exc:
            raise DatasetError(f"{path}: truncated or corrupt HDF5 data ({exc})") from None
    arrays["timeouts"] = timeouts
    check_d4rl_layout({**arrays, **({} if next_obs is None else {"next_observations": next_obs})}, path)
    n = arrays["rewards"].shape[0]
    if next_obs is not None and next_obs.shape != arrays["observations"].shape:
        raise DatasetError(f"{path}: 'next_observations' has shape {next_obs.shape}, 'observations' {arrays['observations'].shape}")
    if arrays["rewards"].ndim != 1:
        arrays["rewards"] = arrays["rewards"].reshape(n)
    check_float32_range({**arrays, "next_observations": next_obs}, path)
    kind, frame_options = TrajectoryDataset, {}
    if FRAME_STACK_KEY in attrs:  # single Atari frames, written by write_d4rl_hdf5 with their stacking
        kind, frame_options = FrameDataset, {"frame_stack": int(attrs[FRAME_STACK_KEY]), "final_frames": final_frames,
                                             "stack_padding": str(attrs.get(STACK_PADDING_KEY, "reset"))}
    dataset = kind(
        observations=_as_observations(arrays["observations"]),
        actions=_as_actions(arrays["actions"]),
        rewards=arrays["rewards"].astype(np.float32),
        terminals=arrays["terminals"].astype(bool).reshape(n),
        timeouts=timeouts.astype(bool).reshape(n),
        next_observations=None if next_obs is None else _as_observations(next_obs),
        name=path.stem,
        env_id=attrs.get("env_id"),
        metadata=attrs,
        **frame_options,
    )
    validate_arrays(dataset, str(path))
    return dataset


def check_d4rl_layout(arrays: dict[str, np.ndarray], path: Path) -> None:
    """Shapes and dtypes of the raw arrays of a D4RL file: one row per step, numbers only, 0/1 flags."""
    for key, array in arrays.items():
        if array.ndim == 0:
            raise DatasetError(f"{path}: '{key}' is a scalar, expected one row per step")
        if array.dtype.kind not in "biuf":
            raise DatasetError(f"{path}: '{key}' has dtype {array.dtype}, expected numbers")
    n = arrays["rewards"].shape[0]
    for key in ("observations", "actions", "terminals", "timeouts"):
        if arrays[key].shape[0] != n:
            raise DatasetError(f"{path}: '{key}' has {arrays[key].shape[0]} rows but 'rewards' has {n}")
    if n == 0:
        raise DatasetError(f"{path}: dataset has no transitions")
    if arrays["observations"].ndim < 2:
        raise DatasetError(f"{path}: 'observations' has shape {arrays['observations'].shape}, expected (N, observation size)")
    if arrays["actions"].ndim > 2:
        raise DatasetError(f"{path}: 'actions' has shape {arrays['actions'].shape}, expected (N, action size) or (N,)")
    for key in ("rewards", "terminals", "timeouts"):
        if arrays[key].size != n:
            raise DatasetError(f"{path}: '{key}' has shape {arrays[key].shape}, expected one value per step ({n},)")
    for key in ("terminals", "timeouts"):
        flags = arrays[key].reshape(n)
        bad = np.flatnonzero((flags != 0) & (flags != 1))
        if bad.size:
            raise DatasetError(f"{path}: '{key}' must hold 0/1 flags, row {bad[0]} holds {flags[bad[0]].item()!r}")


def unterminated_tail(dataset: TrajectoryDataset) -> int:
    """The length of the dataset's last episode when its last step has neither flag set (the cut at
    a dataset's size, as D4RL leaves it), else 0. seqrl counts it as an episode; D4RL-style readers,
    which split at terminals or timeouts, drop it."""
    if dataset.terminals[-1] or dataset.timeouts[-1]:
        return 0
    return int(dataset.episode_lengths[-1])


def write_d4rl_hdf5(dataset: TrajectoryDataset, path: str | os.PathLike, tail_timeout: bool = False) -> Path:
    """Write ``dataset`` in D4RL's flat layout (atomically: the target appears only when complete).

    ``tail_timeout`` marks the last step of an unterminated tail (``unterminated_tail``) as a
    timeout, so that readers which split at the flags keep it as an episode.

    An Atari ``FrameDataset`` keeps its single frames as ``observations`` (N, H, W), as d4rl-atari
    does without stacking, plus its stacking in the attributes ``seqrl_frame_stack`` and
    ``seqrl_stack_padding`` and the frame after each episode in ``seqrl_final_frames`` (E, H, W):
    ``load_d4rl_hdf5`` reads it back as the same FrameDataset.
    """
    import h5py

    path = Path(path)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("observations", data=dataset.observations, compression="gzip", compression_opts=1)
            f.create_dataset("actions", data=dataset.actions)
            f.create_dataset("rewards", data=dataset.rewards)
            f.create_dataset("terminals", data=dataset.terminals)
            timeouts = dataset.timeouts
            if tail_timeout and unterminated_tail(dataset):
                timeouts = timeouts.copy()
                timeouts[-1] = True
            f.create_dataset("timeouts", data=timeouts)
            if dataset.next_observations is not None:
                f.create_dataset("next_observations", data=dataset.next_observations, compression="gzip", compression_opts=1)
            if dataset.env_id:
                f.attrs["env_id"] = dataset.env_id
            for key, value in dataset.metadata.items():
                if isinstance(value, (str, int, float, bool)):
                    f.attrs[key] = value
            if hasattr(dataset, "frame_stack"):  # after the metadata, which may hold stale copies
                f.attrs[FRAME_STACK_KEY] = dataset.frame_stack
                f.attrs[STACK_PADDING_KEY] = dataset.stack_padding
                if dataset.final_frames is not None:
                    f.create_dataset(FINAL_FRAMES_KEY, data=dataset.final_frames, compression="gzip", compression_opts=1)
    return path


# ----------------------------------------------------------------------------------------------
# Minari


def load_minari(id_or_path: str | os.PathLike) -> TrajectoryDataset:
    """Read a Minari dataset (by id from the local store, or by the path of its folder)."""
    from seqrl.data.frame_minari import is_frame_minari, load_frame_minari

    source = str(id_or_path)
    dataset = open_minari(id_or_path)
    try:  # a truncated or damaged data file fails only when the episodes are read
        if is_frame_minari(dataset):  # Atari frames stored once; stacks are rebuilt at sampling time
            return load_frame_minari(dataset, source)
        episodes = list(minari_episodes(dataset, source))
    except (OSError, KeyError) as exc:
        raise unreadable_minari(source, exc) from None
    if not episodes:
        raise DatasetError(f"{source}: Minari dataset has no steps")
    observations, actions, rewards, terminals, timeouts = zip(*episodes)
    metadata = dict(dataset.storage.metadata)
    result = TrajectoryDataset(
        observations=_as_observations(np.concatenate([obs[:-1] for obs in observations])),
        actions=_as_actions(np.concatenate(actions)),
        rewards=np.concatenate(rewards),
        terminals=np.concatenate(terminals),
        timeouts=np.concatenate(timeouts),
        next_observations=_as_observations(np.concatenate([obs[1:] for obs in observations])),
        name=metadata.get("dataset_id", source),
        env_id=minari_env_id(metadata),
        metadata={k: json_ready(v) for k, v in metadata.items()},
    )
    validate_arrays(result, source)
    return result


def write_minari(
    dataset: TrajectoryDataset,
    dataset_id: str,
    env_id: str,
    *,
    algorithm_name: str,
    author: str = "seqrl",
    author_email: str = "seqrl@users.noreply.github.com",
    code_permalink: str | None = None,  # None: code_permalink(), the installed seqrl's homepage and version
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
    description: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write ``dataset`` into the local Minari store under ``dataset_id``.

    The dataset is built in a hidden scratch folder inside the store (Minari skips hidden folders)
    and moved into place at the end, so an interrupted write never leaves a partial dataset under
    the final id.
    """
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    root = new_dataset_root(dataset_id, overwrite)
    buffers = []
    next_obs = dataset.next_observations
    for i in range(dataset.num_episodes):
        episode = dataset.episode(i)
        s, n = int(dataset.episode_starts[i]), int(dataset.episode_lengths[i])
        last = next_obs[s + n - 1] if next_obs is not None else episode["observations"][-1]
        buffers.append(
            EpisodeBuffer(
                observations=np.concatenate([episode["observations"], last[None]]).astype(np.float64),
                actions=episode["actions"],
                rewards=episode["rewards"].astype(np.float64),
                terminations=episode["terminals"],
                truncations=episode["timeouts"],
            )
        )
    with writing_minari(dataset_id, root) as final_dir:
        minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=buffers,
            env=env_id,
            algorithm_name=algorithm_name,
            author=author,
            author_email=author_email,
            code_permalink=code_permalink or package_permalink(),
            ref_min_score=ref_min_score,
            ref_max_score=ref_max_score,
            description=description or f"{dataset.name}: {dataset.num_episodes} episodes, {dataset.num_transitions} steps, written by seqrl",
            eval_env=env_id,
        )
    return final_dir


# ----------------------------------------------------------------------------------------------
# Dispatch


def load_dataset(spec: str | os.PathLike) -> TrajectoryDataset:
    """Load a dataset from a D4RL HDF5 file, a Minari folder, or a Minari id (see module doc)."""
    path = Path(spec)
    if path.is_file():
        if path.suffix.lower() in (".hdf5", ".h5", ".hdf"):
            import h5py

            try:
                with h5py.File(path, "r") as f:
                    is_minari_file = "episode_0" in f and "observations" not in f
            except OSError as exc:
                raise DatasetError(f"{path}: not a readable HDF5 file ({exc})") from None
            if is_minari_file:
                return load_minari(path.parent.parent if path.parent.name == "data" else path.parent)
            return load_d4rl_hdf5(path)
        raise DatasetError(f"{path}: unknown dataset file type '{path.suffix}' (expected .hdf5)")
    if path.is_dir():
        from seqrl.data.dqn_replay import is_replay_logs, load_replay_logs

        if is_replay_logs(path):  # a DQN Replay <Game>/<run>/replay_logs folder: the DT paper's sample
            return load_replay_logs(path)
        return load_minari(path)
    if str(spec).endswith((".hdf5", ".h5")):
        raise DatasetError(f"{spec}: no such file")
    return load_minari(str(spec))


# ----------------------------------------------------------------------------------------------
# Helpers


def check_float32_range(arrays: dict[str, np.ndarray | None], source: str | Path) -> None:
    """seqrl holds a dataset in float32: a float64 value beyond float32's range would become inf in
    the cast (after numpy's overflow warning). Name the first such value instead."""
    limit = np.finfo(np.float32).max
    for key, x in arrays.items():
        if x is None or x.dtype != np.float64 or x.size == 0:
            continue
        rows = x.reshape(x.shape[0], -1)
        beyond = np.abs(rows) > limit  # NaN compares false; validate_arrays names it after the cast
        if beyond.any():
            row = int(np.flatnonzero(beyond.any(axis=1))[0])
            raise DatasetError(f"{source}: '{key}' holds {float(rows[row][beyond[row]][0]):g} at row {row}: "
                               f"beyond float32's range (seqrl holds datasets in float32)")


def _as_observations(x: np.ndarray) -> np.ndarray:
    return x if x.dtype == np.uint8 else x.astype(np.float32, copy=False)


def _as_actions(x: np.ndarray) -> np.ndarray:
    if np.issubdtype(x.dtype, np.integer):
        return x.astype(np.int64, copy=False).reshape(-1)
    return x.astype(np.float32, copy=False).reshape(x.shape[0], -1)
