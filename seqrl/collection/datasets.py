"""Making D4RL-style MuJoCo datasets from the behaviour policies shipped in the package.

Levels, as D4RL defines them (Fu et al. 2020, section 5 and appendix):

* ``random``: uniform random actions;
* ``medium``: a policy from the SAC run at about a third of expert return;
* ``expert``: the final (fully trained) policy;
* ``medium-replay``: what the learner saw until it reached medium level. The replay itself is too
  big to ship, so it is reproduced from the actor snapshots saved along the run: the snapshot of
  step s plays as many steps as the learner took between s and the next snapshot (the first
  ``learning_starts`` steps are uniform random, as in the run);
* ``medium-expert``: medium and expert data, half and half.

Every level except medium-replay has ``transitions`` steps (1M by default). Episodes end at a
termination or at the 1000-step time limit; terminations and truncations are recorded separately
(``terminals`` / ``timeouts``). The last episode is cut to the budget and kept as an unterminated
tail, as in D4RL. The same seed makes the same dataset: environment resets and policy noise are
seeded, and inference is batched over a vector env.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from datetime import datetime, UTC
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from seqrl.collection import atari
from seqrl.behaviour.shipped import shipped_manifest, shipped_policy_dir
from seqrl.data.dataset import DatasetError, TrajectoryDataset
from seqrl.data.formats import write_d4rl_hdf5, write_minari
from seqrl.data.minari_store import SHORT_NAME, making_lock, minari_store_root, resolve_minari_id, short_name
from seqrl.envs import scores
from seqrl.envs.mujoco_warnings import drop_harmless_warnings
from seqrl.utils.io import atomic_write_json, read_json
from seqrl.utils.names import did_you_mean
from seqrl.utils.versions import library_versions

LEVELS = ("random", "medium", "expert", "medium-replay", "medium-expert")
PROVENANCE = "provenance.json"  # beside the Minari dataset's data/ folder (Minari reads only data/)
STANDARD_TRANSITIONS = 1_000_000  # the size of every level but medium-replay (D4RL's)


@dataclass(frozen=True)
class Segment:
    policy_file: str | None  # None: uniform random actions
    transitions: int
    deterministic: bool = False


def parse_name(name: str) -> tuple[str, str, str]:
    """'hopper-medium-replay-v5' -> ('hopper', 'medium-replay', 'Hopper-v5')."""
    match = SHORT_NAME.match(name)
    if not match or match["level"] not in LEVELS or match["env"] not in scores.SUPPORTED_MUJOCO:
        raise DatasetError(
            f"{name}: not a dataset seqrl can make (expected <env>-<level>-v<4|5>, env in "
            f"{', '.join(scores.SUPPORTED_MUJOCO)}, level in {', '.join(LEVELS)}){did_you_mean(name, makeable())}"
        )
    return match["env"], match["level"], scores.gym_env_id(match["env"], int(match["version"]))


def recipe(level: str, manifest: dict[str, Any] | None, transitions: int) -> list[Segment]:
    if level == "random":
        return [Segment(None, transitions)]
    if manifest is None:
        raise DatasetError("no behaviour policy shipped for this environment (only 'random' can be made)")
    mode = manifest.get("sampling", {})
    if level in ("medium", "expert"):
        return [Segment(manifest[level]["file"], transitions, mode.get(level) == "deterministic")]
    if level == "medium-expert":
        half = transitions // 2
        return [
            Segment(manifest["medium"]["file"], half, mode.get("medium") == "deterministic"),
            Segment(manifest["expert"]["file"], transitions - half, mode.get("expert") == "deterministic"),
        ]
    # medium-replay: the run's own schedule, snapshot by snapshot
    return [Segment(part["file"], int(part["to_step"] - part["from_step"])) for part in manifest["replay"]]


def collect(
    env_id: str,
    segments: list[Segment],
    policy_dir: Path,
    seed: int = 0,
    num_envs: int = 32,
    max_episode_steps: int = 1000,
    progress: bool = True,
) -> TrajectoryDataset:
    """Play the segments one after the other and return all their steps as one dataset."""
    import torch

    # the actor is tiny: one thread is fastest, and more only contend with the simulator
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _collect_all(env_id, segments, policy_dir, seed, num_envs, max_episode_steps, progress)
    finally:
        torch.set_num_threads(threads)


def _collect_all(env_id, segments, policy_dir, seed, num_envs, max_episode_steps, progress) -> TrajectoryDataset:
    from seqrl.behaviour.policies import load_behaviour_policy

    parts = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(s.transitions for s in segments), desc=f"collect {env_id}", unit="step",
                   dynamic_ncols=True, mininterval=1.0)
    for index, segment in enumerate(segments):
        policy = None if segment.policy_file is None else load_behaviour_policy(policy_dir / segment.policy_file)
        part = _collect_segment(env_id, segment, policy, seed + 100_003 * index, num_envs, max_episode_steps, bar)
        if index < len(segments) - 1 and not (part["terminals"][-1] or part["timeouts"][-1]):
            # a segment cut mid-episode ends there: mark it, or the flat layout would join it to
            # the first episode of the next segment
            part["timeouts"][-1] = True
        parts.append(part)
    if bar is not None:
        bar.close()
    return TrajectoryDataset(
        **{key: np.concatenate([p[key] for p in parts]) for key in parts[0]},
        name=env_id,
        env_id=env_id,
    )


def _collect_segment(env_id, segment, policy, seed, num_envs, max_episode_steps, bar) -> dict[str, np.ndarray]:
    import torch

    drop_harmless_warnings()
    envs = gym.vector.SyncVectorEnv(
        [lambda: gym.make(env_id, max_episode_steps=max_episode_steps)] * num_envs,
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    obs_dim = envs.single_observation_space.shape[0]
    act_dim = envs.single_action_space.shape[0]
    low, high = envs.single_action_space.low, envs.single_action_space.high
    rng = np.random.default_rng(seed)
    generator = torch.Generator().manual_seed(seed)
    # per-copy buffers for the episode in progress
    cap = max_episode_steps
    current = {
        "observations": np.zeros((num_envs, cap, obs_dim), np.float32),
        "actions": np.zeros((num_envs, cap, act_dim), np.float32),
        "rewards": np.zeros((num_envs, cap), np.float32),
        "next_observations": np.zeros((num_envs, cap, obs_dim), np.float32),
        "terminals": np.zeros((num_envs, cap), bool),
        "timeouts": np.zeros((num_envs, cap), bool),
    }
    fill = np.zeros(num_envs, dtype=np.int64)
    done_episodes: list[dict[str, np.ndarray]] = []
    done_steps = 0
    obs, _ = envs.reset(seed=seed)
    while done_steps < segment.transitions:
        if policy is None:
            actions = rng.uniform(low, high, size=(num_envs, act_dim)).astype(np.float32)
        else:
            actions = np.clip(policy.act(obs, generator, segment.deterministic), low, high).astype(np.float32)
        next_obs, rewards, terminated, truncated, info = envs.step(actions)
        finished = terminated | truncated
        true_next = next_obs.copy()
        if finished.any():
            true_next[finished] = np.stack([info["final_obs"][i] for i in np.flatnonzero(finished)])
        rows = np.arange(num_envs)
        current["observations"][rows, fill] = obs
        current["actions"][rows, fill] = actions
        current["rewards"][rows, fill] = rewards
        current["next_observations"][rows, fill] = true_next
        current["terminals"][rows, fill] = terminated
        current["timeouts"][rows, fill] = truncated & ~terminated
        fill += 1
        for i in np.flatnonzero(finished):
            n = int(fill[i])
            done_episodes.append({k: v[i, :n].copy() for k, v in current.items()})
            done_steps += n
            if bar is not None:
                bar.update(max(0, min(n, segment.transitions - (done_steps - n))))
            fill[i] = 0
        obs = next_obs
    envs.close()
    flat = {k: np.concatenate([e[k] for e in done_episodes]) for k in done_episodes[0]}
    # cut to the budget: the last episode becomes an unterminated tail, as in D4RL
    return {k: v[: segment.transitions] for k, v in flat.items()}


def make_dataset(
    name: str,
    seed: int = 0,
    transitions: int = STANDARD_TRANSITIONS,
    num_envs: int = 32,
    hdf5_path: str | Path | None = None,
    overwrite: bool = False,
    progress: bool = True,
    policy_dir: str | Path | None = None,
    max_episode_steps: int = 1000,
    if_missing: bool = False,
) -> Path:
    """Make dataset ``name`` (e.g. ``hopper-medium-v5``) in the local Minari store and return its
    folder. ``if_missing``: a stored dataset of that name is left as it is. Processes making the
    same dataset at once make it once: the others wait for it (``making_lock``)."""
    family, level, env_id = parse_name(name)
    policy_dir = Path(policy_dir) if policy_dir is not None else shipped_policy_dir(env_id)
    manifest_path = policy_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else None
    if level != "random" and manifest is None:
        raise DatasetError(f"{name}: no behaviour policy for {env_id} in {policy_dir} (only '{family}-random-v*' can be made)")
    if if_missing and overwrite:
        raise DatasetError("--if-missing and --overwrite: pass one of them")
    dataset_id = resolve_minari_id(name)
    with making_lock(dataset_id):
        stored = minari_store_root() / dataset_id
        if stored.exists() and if_missing:
            return stored
        if stored.exists() and not overwrite:
            raise DatasetError(f"{name}: already in the Minari store as {dataset_id} (pass --overwrite to make it again)")
        if hdf5_path and Path(hdf5_path).exists() and not overwrite:
            raise DatasetError(f"--hdf5 {hdf5_path}: exists already (pass --overwrite to replace it)")
        segments = recipe(level, manifest, transitions)
        dataset = collect(env_id, segments, policy_dir, seed, num_envs, max_episode_steps, progress)
        info = scores.ENV_INFO[family]
        policy_note = "uniform random actions" if level == "random" else ", ".join(
            sorted({s.policy_file for s in segments if s.policy_file})
        )
        description = (
            f"D4RL-style {level} dataset for {env_id}, made by seqrl from {policy_note} "
            f"(seed {seed}, {dataset.num_transitions} steps, {dataset.num_episodes} episodes)."
        )
        algorithm = "uniform random" if level == "random" else f"SAC behaviour policy ({level}), seqrl"
        path = write_minari(
            dataset, dataset_id, env_id, algorithm_name=algorithm, ref_min_score=info.ref_min_score,
            ref_max_score=info.ref_max_score, description=description, overwrite=overwrite,
        )
        atomic_write_json(path / PROVENANCE, {
            "name": name, "level": level, "seed": seed, "transitions": dataset.num_transitions,
            "episodes": dataset.num_episodes, "policy_files": sorted({s.policy_file for s in segments if s.policy_file}),
            "made_at": datetime.now(UTC).isoformat(timespec="seconds"), "made_with": library_versions(),
        })
        if hdf5_path:
            write_d4rl_hdf5(dataset, hdf5_path)
        return path


def read_provenance(dataset_dir: str | Path) -> dict[str, Any] | None:
    """What ``make_dataset`` recorded beside a dataset it made (seed, policy files, library
    versions), or None for a dataset made otherwise (or before seqrl recorded it)."""
    path = Path(dataset_dir) / PROVENANCE
    return read_json(path, DatasetError) if path.is_file() else None


def standard_transitions(name: str) -> int | None:
    """The number of steps level ``name`` has when made as D4RL makes it: 1M, or medium-replay's
    schedule; None when seqrl cannot make ``name``."""
    try:
        _, level, env_id = parse_name(name)
    except DatasetError:
        return None
    if level != "medium-replay":
        return STANDARD_TRANSITIONS
    manifest = shipped_manifest(env_id)
    return None if manifest is None else sum(s.transitions for s in recipe(level, manifest, 0))


def size_note(name: str, transitions: int) -> str | None:
    """One line when dataset ``name`` (short or Minari id) holds another number of steps than its
    level's standard; None when it holds the standard number or is not a level seqrl makes."""
    short = short_name(name)
    standard = None if short is None else standard_transitions(short)
    if standard is None or transitions == standard:
        return None
    return (f"note: {short} holds {transitions:,} transitions, not the standard {standard:,} "
            f"(made with --transitions {transitions}); results on it are not comparable to the standard dataset's")


def say_size(dataset: TrajectoryDataset) -> None:
    """On stderr, one line when a dataset seqrl makes was made at another size than its level's."""
    note = size_note(dataset.name, dataset.num_transitions)
    if note:
        print(f"seqrl: {note}", file=sys.stderr)


def makeable() -> list[str]:
    names = []
    for family in scores.SUPPORTED_MUJOCO:
        for version in (5, 4):
            env_id = scores.gym_env_id(family, version)
            levels = LEVELS if shipped_manifest(env_id) else ("random",)
            names += [f"{family}-{level}-v{version}" for level in levels]
    return names


def listing() -> str:
    import minari

    local = minari.list_local_datasets()
    lines = [f"Local Minari store ({minari_store_root()}):"]
    lines += [local_entry(d, local[d]) for d in sorted(local)] or ["  (empty)"]
    made = set(local)

    def entries(names: list[str]) -> list[str]:
        return [f"  {name}{'  [made]' if resolve_minari_id(name) in made else ''}" for name in names]

    lines.append("\nseqrl can make (seqrl data make NAME):")
    lines += entries(makeable())
    lines.append("\nAtari (seqrl data make NAME --transitions N; epsilon-greedy plays the agent of the game's "
                 "dqn-replay or ppo-replay dataset, so make one of those first):")
    lines += entries(atari.makeable())
    return "\n".join(lines)


def local_entry(dataset_id: str, metadata: dict[str, Any]) -> str:
    """A line of ``seqrl data list``: the id, its size, and whether that is its level's standard size."""
    steps, episodes = metadata.get("total_steps"), metadata.get("total_episodes")
    line = f"  {dataset_id}  {steps:,} transitions, {episodes:,} episodes" if steps is not None else f"  {dataset_id}"
    short = short_name(dataset_id)
    standard = None if short is None or steps is None else standard_transitions(short)
    if standard is not None and steps != standard:
        line += f"  (not the standard {standard:,})"
    return line
