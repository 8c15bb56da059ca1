"""The log of an Atari learning run: every transition it took, in order, as the DQN Replay dataset
keeps the runs it comes from.

A log folder (``RUN_DIR/log/``) holds append-only shards and their manifest::

    manifest.json        the run's settings and the shards in order (rows, learner steps, sha256)
    shard_000000.npz     np.savez_compressed arrays, one shard per checkpoint of the run

Rows go as the run stepped: vector step after vector step, and within one the environment copies
0 .. N-1, so global row ``r`` is copy ``r % N`` at learner step ``F + r - r % N`` (``F``, the manifest's
``first_learner_step``, is 0 unless the run continued a stage: ``seqrl.behaviour.atari_stages``). Per row (R of them):

    frame         (R, 84, 84) uint8  newest frame of the stack the action was chosen on
    action        (R,) uint8
    reward        (R,) float32       the environment's reward, not clipped
    terminated    (R,) bool          the environment's episode ended here (game over)
    truncated     (R,) bool          ... was cut here (ALE's limit of 108k frames), not terminated
    life_lost     (R,) bool          a life was lost here and the episode goes on
    env           (R,) uint8         the environment copy
    learner_step  (R,) int64         environment steps the learner had taken before this vector step
    episode       (R,) int64         the episode's id: episodes are numbered in the order they start
    episode_step  (R,) int32         the step's index in its episode

and per episode that ends in the shard (E of them), ``ep_id``, ``ep_env``, ``ep_first_row``,
``ep_last_row`` (global rows; an episode's rows are ``range(first, last + 1, N)``), ``ep_length``,
``ep_return`` (float64, raw rewards), ``ep_terminated`` and ``ep_final_frame`` (E, 84, 84): the
newest frame of the observation after its last step. A frame costs 50-100 bytes compressed
(Breakout, Pong, Qbert under random play), so 10M steps take about 1 GB.

A shard is written under a temporary name and renamed, then the manifest is rewritten the same
way; the run's checkpoint records how many shards it covers, and a resumed run first drops any
shard past that (``truncate_log``), so the log never holds a transition twice or loses one.
"""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.data.dataset import DatasetError
from seqrl.utils.io import atomic_path, atomic_write_json, file_sha256

FORMAT = "seqrl-atari-log-v1"
ROW_FIELDS = ("frame", "action", "reward", "terminated", "truncated", "life_lost", "env", "learner_step", "episode",
              "episode_step")
EPISODE_FIELDS = ("ep_id", "ep_env", "ep_first_row", "ep_last_row", "ep_length", "ep_return", "ep_terminated")
RECENT_EPISODES = 100  # the status line's and the acceptance's "mean of the last 100 episodes"


class LogError(DatasetError):
    """A log folder that is not what its manifest says."""


def shard_name(index: int) -> str:
    return f"shard_{index:06d}.npz"


# ----------------------------------------------------------------------------------------------
# Writing


class LogWriter:
    """Collects the transitions of N environment copies, vector step by vector step, and writes
    them as the next shard on ``flush``; its ``state()`` goes into the run's checkpoint."""

    def __init__(self, folder: str | Path, num_envs: int, header: dict[str, Any], state: dict[str, Any] | None = None):
        self.folder = Path(folder)
        self.num_envs = num_envs
        self.header = header
        self.first_step = int(header.get("first_learner_step", 0))  # a run continued from a stage starts there
        self._pending: list[dict[str, np.ndarray]] = []
        self._ended: list[dict[str, Any]] = []
        if state is None:
            state = {"rows": 0, "shards": 0, "next_episode": num_envs, "episode": list(range(num_envs)),
                     "episode_step": [0] * num_envs, "episode_return": [0.0] * num_envs,
                     "episode_first_row": list(range(num_envs)), "recent_returns": []}
        self.rows = int(state["rows"])
        self.shards = int(state["shards"])
        self.next_episode = int(state["next_episode"])
        self.episode = np.array(state["episode"], dtype=np.int64)
        self.episode_step = np.array(state["episode_step"], dtype=np.int64)
        self.episode_return = np.array(state["episode_return"], dtype=np.float64)
        self.episode_first_row = np.array(state["episode_first_row"], dtype=np.int64)
        self.recent_returns = deque(state["recent_returns"], maxlen=RECENT_EPISODES)

    def state(self) -> dict[str, Any]:
        """Everything ``__init__`` needs to go on; only valid right after a ``flush``."""
        assert not self._pending, "state() of a writer with rows not yet flushed"
        return {"rows": self.rows, "shards": self.shards, "next_episode": self.next_episode,
                "episode": self.episode.tolist(), "episode_step": self.episode_step.tolist(),
                "episode_return": self.episode_return.tolist(), "episode_first_row": self.episode_first_row.tolist(),
                "recent_returns": list(self.recent_returns)}

    @property
    def pending_rows(self) -> int:
        return len(self._pending) * self.num_envs

    def add(self, frames, actions, rewards, terminated, truncated, life_lost, final_frames: dict[int, np.ndarray]) -> None:
        """One vector step: (N, H, W) frames the actions were chosen on, and what the step gave;
        ``final_frames[i]``: the newest frame after copy i's last step, for each copy whose episode ended."""
        n = self.num_envs
        rewards = np.asarray(rewards, dtype=np.float64)
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool) & ~terminated
        self._pending.append({
            "frame": np.array(frames, dtype=np.uint8), "action": np.asarray(actions).astype(np.uint8),
            "reward": rewards.astype(np.float32), "terminated": terminated, "truncated": truncated,
            "life_lost": np.asarray(life_lost, dtype=bool), "env": np.arange(n, dtype=np.uint8),
            "learner_step": np.full(n, self.first_step + self.rows - self.rows % n, dtype=np.int64),
            "episode": self.episode.copy(), "episode_step": self.episode_step.astype(np.int32),
        })
        self.episode_return += rewards
        self.episode_step += 1
        for i in np.flatnonzero(terminated | truncated):
            self._ended.append({"ep_id": self.episode[i], "ep_env": i, "ep_first_row": self.episode_first_row[i],
                                "ep_last_row": self.rows + i, "ep_length": self.episode_step[i],
                                "ep_return": self.episode_return[i], "ep_terminated": terminated[i],
                                "ep_final_frame": np.array(final_frames[i], dtype=np.uint8)})
            self.recent_returns.append(float(self.episode_return[i]))
            self.episode[i] = self.next_episode
            self.next_episode += 1
            self.episode_step[i] = 0
            self.episode_return[i] = 0.0
            self.episode_first_row[i] = self.rows + n + i
        self.rows += n

    def flush(self) -> dict[str, Any] | None:
        """Write the pending rows as the next shard and add it to the manifest; its entry (None if nothing was pending)."""
        if not self._pending:
            return None
        arrays = {f: np.concatenate([step[f] for step in self._pending]) for f in ROW_FIELDS}
        frame_shape = arrays["frame"].shape[1:]
        for f, dtype in (("ep_id", np.int64), ("ep_env", np.uint8), ("ep_first_row", np.int64),
                         ("ep_last_row", np.int64), ("ep_length", np.int64), ("ep_return", np.float64),
                         ("ep_terminated", bool)):
            arrays[f] = np.array([e[f] for e in self._ended], dtype=dtype)
        arrays["ep_final_frame"] = np.array([e["ep_final_frame"] for e in self._ended], dtype=np.uint8).reshape(
            -1, *frame_shape)
        index, rows = self.shards, len(arrays["action"])
        path = self.folder / shard_name(index)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)
        entry = {"index": index, "file": path.name, "first_row": self.rows - rows, "rows": rows,
                 "first_learner_step": int(arrays["learner_step"][0]), "last_learner_step": int(arrays["learner_step"][-1]),
                 "episodes_ended": len(self._ended), "return_sum": float(arrays["ep_return"].sum()),
                 "bytes": path.stat().st_size, "sha256": file_sha256(path)}
        manifest = read_manifest(self.folder) if index else {"format": FORMAT, **self.header, "shards": []}
        manifest["shards"] = manifest["shards"][:index] + [entry]
        manifest["rows"] = self.rows
        atomic_write_json(self.folder / "manifest.json", manifest)
        self._pending, self._ended = [], []
        self.shards += 1
        return entry


def truncate_log(folder: str | Path, shards: int) -> None:
    """Keep the first ``shards`` shards (those a checkpoint covers); delete the rest and any leftovers."""
    folder = Path(folder)
    if not folder.exists():
        return
    if shards:
        manifest = read_manifest(folder)
        if len(manifest["shards"]) < shards:
            raise LogError(f"{folder}: the checkpoint covers {shards} shards, the manifest lists "
                           f"{len(manifest['shards'])}")
        if len(manifest["shards"]) > shards:
            manifest["shards"] = manifest["shards"][:shards]
            last = manifest["shards"][-1]
            manifest["rows"] = last["first_row"] + last["rows"]
            atomic_write_json(folder / "manifest.json", manifest)
    elif (folder / "manifest.json").exists():
        (folder / "manifest.json").unlink()
    for path in folder.glob("shard_*.npz"):
        if int(path.stem.split("_")[1]) >= shards:
            path.unlink()
    for path in folder.glob(".*.tmp"):
        path.unlink()


# ----------------------------------------------------------------------------------------------
# Reading


def read_manifest(folder: str | Path) -> dict[str, Any]:
    path = Path(folder) / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise LogError(f"{path}: not a readable log manifest ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise LogError(f"{path}: not a {FORMAT} manifest")
    return manifest


def read_shard(folder: str | Path, index: int, fields: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """The named arrays of shard ``index`` (all of them by default); an npz decompresses only the
    arrays asked for, so the episode records of a shard cost little next to its frames."""
    with np.load(Path(folder) / shard_name(index), allow_pickle=False) as shard:
        return {f: shard[f] for f in (shard.files if fields is None else fields)}


def episode_table(folder: str | Path, shards: int | None = None) -> dict[str, np.ndarray]:
    """Every finished episode of the log (of its first ``shards`` shards), in the order they ended:
    the ``ep_*`` arrays (without the frames), plus ``ep_end_step``: the learner step of the
    episode's last transition."""
    manifest = read_manifest(folder)
    parts = [read_shard(folder, entry["index"], EPISODE_FIELDS) for entry in manifest["shards"][:shards]]
    table = {f: np.concatenate([p[f] for p in parts]) if parts else np.zeros(0, np.int64) for f in EPISODE_FIELDS}
    n = manifest["num_envs"]
    table["ep_end_step"] = manifest.get("first_learner_step", 0) + table["ep_last_row"] - table["ep_last_row"] % n
    return table


def check_log(folder: str | Path, verify_sha256: bool = True) -> dict[str, int]:
    """Check the log shard by shard against its own invariants; a LogError names the first broken one.

    Rows are contiguous from 0 (row r: copy r % N, learner step F + r - r % N, where F is the
    manifest's ``first_learner_step``, 0 unless the run continued a stage); in each copy, every step
    follows the previous one of its episode, and an episode starts (at step 0, with the next id in
    start order) exactly after an episode end; each ended episode's record (length, return, rows,
    end) agrees with its steps. Returns the counts: rows, shards, episodes ended, episodes running
    at the end.
    """
    folder = Path(folder)
    manifest = read_manifest(folder)
    n, first_step = int(manifest["num_envs"]), int(manifest.get("first_learner_step", 0))
    last_id, last_step, ended_last, returns = [-1] * n, [-1] * n, [True] * n, [0.0] * n
    row = ended = next_id = 0
    for position, entry in enumerate(manifest["shards"]):
        where = f"{folder / entry['file']}"
        if entry["index"] != position or entry["first_row"] != row:
            raise LogError(f"{where}: shard {entry['index']} at row {entry['first_row']}, expected shard {position} at row {row}")
        if verify_sha256 and file_sha256(folder / entry["file"]) != entry["sha256"]:
            raise LogError(f"{where}: checksum differs from the manifest's")
        shard = read_shard(folder, entry["index"], tuple(f for f in ROW_FIELDS if f != "frame") + EPISODE_FIELDS)
        rows = np.arange(row, row + entry["rows"])
        if len(shard["action"]) != entry["rows"] or entry["rows"] % n:
            raise LogError(f"{where}: {len(shard['action'])} rows, the manifest says {entry['rows']} (a multiple of {n})")
        if not (np.array_equal(shard["env"], rows % n) and np.array_equal(shard["learner_step"], first_step + rows - rows % n)):
            raise LogError(f"{where}: rows are not in step order (copy r % {n}, learner step {first_step} + r - r % {n})")
        if np.any(shard["terminated"] & shard["truncated"]):
            raise LogError(f"{where}: a step both terminated and truncated")
        done = (shard["terminated"] | shard["truncated"]).tolist()
        if len(shard["ep_id"]) != sum(done):
            raise LogError(f"{where}: {len(shard['ep_id'])} episode records for {sum(done)} episode ends")
        records = {last: k for k, last in enumerate(shard["ep_last_row"].tolist())}
        episodes, steps, rewards = shard["episode"].tolist(), shard["episode_step"].tolist(), shard["reward"].tolist()
        for r in range(entry["rows"]):
            i, episode, step = r % n, episodes[r], steps[r]
            if ended_last[i]:
                if step != 0 or episode != next_id:
                    raise LogError(f"{where}: row {row + r} (copy {i}) starts episode {episode} at step {step}; "
                                   f"expected episode {next_id} at step 0")
                next_id += 1
                returns[i] = 0.0
            elif episode != last_id[i] or step != last_step[i] + 1:
                raise LogError(f"{where}: row {row + r} (copy {i}) is step {step} of episode {episode} after "
                               f"step {last_step[i]} of episode {last_id[i]}: a transition is missing or repeated")
            last_id[i], last_step[i], ended_last[i] = episode, step, done[r]
            returns[i] += rewards[r]
            if done[r]:
                k = records.get(row + r)
                if (k is None or shard["ep_id"][k] != episode or shard["ep_length"][k] != step + 1
                        or shard["ep_first_row"][k] != row + r - step * n or shard["ep_env"][k] != i
                        or shard["ep_terminated"][k] != shard["terminated"][r]
                        or not np.isclose(shard["ep_return"][k], returns[i])):
                    raise LogError(f"{where}: the record of episode {episode} (ending at row {row + r}) does not match its steps")
        ended += sum(done)
        row += entry["rows"]
    if manifest.get("rows", row) != row:
        raise LogError(f"{folder / 'manifest.json'}: says {manifest['rows']} rows, its shards hold {row}")
    return {"rows": row, "shards": len(manifest["shards"]), "episodes_ended": ended,
            "episodes_running": sum(not e for e in ended_last) if row else 0}
