"""Choosing the medium and expert policies of a SAC run and shipping them in the package.

``ship_policies(run_dir)`` reads the run's actor snapshots and evaluation log, measures the
candidates with the stochastic policy (the way datasets are collected), and writes
``seqrl/policies/<env>/``: float16 actor files, ``manifest.json`` (which file is which level, the
medium-replay schedule, the seed, the training curve) and the training-curve plot.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from seqrl.behaviour.policies import compress_actor_file, load_behaviour_policy
from seqrl.behaviour import shipped
from seqrl.behaviour.sac_config import SACConfig
from seqrl.behaviour.sac_plots import plot_training_curve, read_metrics
from seqrl.config import ConfigError
from seqrl.envs import scores
from seqrl.utils.io import atomic_write_json, replace_dir

# D4RL v2 dataset means (docs/datasets.md tabulates them): what the made datasets aim at
D4RL_MEDIUM_MEAN = {"hopper": 1422.1, "halfcheetah": 4770.3, "walker2d": 2852.1}
D4RL_EXPERT_MEAN = {"hopper": 3511.4, "halfcheetah": 10656.4, "walker2d": 4920.5}


def measure_policy(env_id: str, policy_file: Path, episodes: int = 20, seed: int = 0,
                   deterministic: bool = False, max_episode_steps: int = 1000) -> dict[str, float]:
    """Mean/std return of ``episodes`` full episodes, all played at once in a vector env.

    Uses the deployed (float16-rounded) weights when given a shipped file, the training
    snapshot's float32 weights otherwise.
    """
    policy = load_behaviour_policy(policy_file)
    envs = gym.vector.SyncVectorEnv([lambda: gym.make(env_id, max_episode_steps=max_episode_steps)] * episodes,
                                    autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    generator = torch.Generator().manual_seed(seed)
    obs, _ = envs.reset(seed=seed)
    returns = np.zeros(episodes)
    lengths = np.zeros(episodes, dtype=np.int64)
    active = np.ones(episodes, dtype=bool)
    low, high = envs.single_action_space.low, envs.single_action_space.high
    while active.any():
        actions = np.clip(policy.act(obs, generator, deterministic), low, high)
        obs, reward, terminated, truncated, _ = envs.step(actions)
        returns += reward * active
        lengths += active
        active &= ~(terminated | truncated)
    envs.close()
    return {"return_mean": float(returns.mean()), "return_std": float(returns.std()),
            "length_mean": float(lengths.mean())}


# how far a pick may be from its level: medium within 25% of its target, expert at least 80% of
# its own (the shipped hopper, halfcheetah and walker2d picks are within 16%)
MEDIUM_TOLERANCE = 0.25
EXPERT_FLOOR = 0.8


class ShipError(ConfigError):
    """A run whose picks miss their levels, or an unclear target (the CLI's one-line error)."""


def package_policy_dir(run_dir: str | Path) -> Path:
    """Where ``seqrl sac ship --into-package`` writes a run's policies: ``seqrl/policies/<env>/``."""
    return shipped.own_policy_dir(SACConfig.from_dict(json.loads((Path(run_dir) / "config.json").read_text())).env_id)


def check_levels(manifest: dict[str, Any]) -> None:
    medium, expert = manifest["medium"], manifest["expert"]
    if abs(medium["return_mean"] - medium["target_return"]) > MEDIUM_TOLERANCE * medium["target_return"]:
        raise ShipError(f"medium pick (step {medium['step']}) returns {medium['return_mean']:.0f}, its target is "
                        f"{medium['target_return']:.0f} ± {MEDIUM_TOLERANCE:.0%}: train longer, or pass --force")
    if expert["return_mean"] < EXPERT_FLOOR * expert["target_return"]:
        raise ShipError(f"expert pick (step {expert['step']}) returns {expert['return_mean']:.0f}, below "
                        f"{EXPERT_FLOOR:.0%} of its target {expert['target_return']:.0f}: "
                        f"train longer, or pass --force")


def ship_policies(run_dir: str | Path, out_dir: str | Path, episodes: int = 20,
                  medium_target: float | None = None, expert_candidates: int = 8,
                  progress: bool = True, force: bool = False) -> dict[str, Any]:
    """Pick, measure and write the policies into ``out_dir`` (``package_policy_dir(run_dir)`` for
    the package); picks that miss their levels (``check_levels``) are refused unless ``force``."""
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    cfg = SACConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
    family = scores.env_family(cfg.env_id)
    snapshots = sorted((run_dir / "snapshots").glob("actor_*.safetensors"))
    if not snapshots:
        raise FileNotFoundError(f"{run_dir}: no actor snapshots")
    step_of = {p: int(p.stem.split("_")[1]) for p in snapshots}
    evals = {r["step"]: r["return_mean"] for r in read_metrics(run_dir) if r["kind"] == "eval"}
    target = medium_target or D4RL_MEDIUM_MEAN.get(family)
    if target is None:
        # no D4RL reference (ant): a third of the best evaluation return, D4RL's own definition
        target = max(evals.values()) / 3.0

    def measured(path: Path) -> dict[str, float]:
        result = measure_policy(cfg.env_id, path, episodes, seed=12345)
        if progress:
            print(f"  step {step_of[path]:>8}: stochastic return {result['return_mean']:8.1f} ± {result['return_std']:.1f}")
        return result

    # medium: among snapshots whose deterministic evaluation is near the target, the one whose
    # stochastic return is closest to it (earliest on ties)
    candidates = [p for p in snapshots if step_of[p] in evals and 0.6 * target <= evals[step_of[p]] <= 1.6 * target]
    candidates = candidates[:12] or snapshots[:12]
    if progress:
        print(f"{cfg.env_id}: medium candidates (target {target:.0f})")
    medium_scores = {p: measured(p) for p in candidates}
    # the first snapshot within 15% of the target is where the learner "reached medium level"
    # (it bounds the medium-replay data); without one, the closest snapshot
    in_band = [p for p in candidates if abs(medium_scores[p]["return_mean"] - target) <= 0.15 * target]
    if in_band:
        medium = min(in_band, key=lambda p: step_of[p])
    else:
        medium = min(candidates, key=lambda p: (abs(medium_scores[p]["return_mean"] - target), step_of[p]))

    # expert: the best of the last snapshots, by stochastic return
    late = snapshots[-expert_candidates:]
    if progress:
        print(f"{cfg.env_id}: expert candidates")
    expert_scores = {p: measured(p) for p in late}
    expert = max(late, key=lambda p: expert_scores[p]["return_mean"])
    expert_target = D4RL_EXPERT_MEAN.get(family) or max(evals.values(), default=0.0)

    # medium-replay schedule: uniform random for the warm-up, then each snapshot until the next
    replay_snapshots = [p for p in snapshots if step_of[p] < step_of[medium]]
    schedule = [{"file": None, "from_step": 0, "to_step": cfg.learning_starts}]
    boundaries = [cfg.learning_starts] + [step_of[p] for p in replay_snapshots[1:]] + [step_of[medium]]
    for p, start, end in zip(replay_snapshots, boundaries[:-1], boundaries[1:]):
        if end > start:
            schedule.append({"file": f"replay/{p.name}", "from_step": start, "to_step": end})

    manifest = {
        "env_id": cfg.env_id,
        "algorithm": "SAC (seqrl.behaviour.sac)",
        "sac_config": cfg.to_dict(),
        "seed": cfg.seed,
        "trained_steps": max(step_of.values()),
        "medium": {"file": "medium.safetensors", "step": step_of[medium], "target_return": target,
                   **medium_scores[medium]},
        "expert": {"file": "expert.safetensors", "step": step_of[expert], "target_return": expert_target,
                   **expert_scores[expert]},
        "replay": schedule,
        "sampling": {"medium": "stochastic", "expert": "stochastic"},
        "training_curve": [[s, round(r, 2)] for s, r in sorted(evals.items())],
        "measured_episodes": episodes,
    }
    if not force:
        check_levels(manifest)
    tmp = out_dir.with_name(f".{out_dir.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "replay").mkdir(parents=True)
    compress_actor_file(medium, tmp / "medium.safetensors", {"level": "medium"})
    compress_actor_file(expert, tmp / "expert.safetensors", {"level": "expert"})
    for part in schedule:
        if part["file"]:
            compress_actor_file(run_dir / "snapshots" / Path(part["file"]).name, tmp / part["file"])
    plot_training_curve(read_metrics(run_dir), tmp / "training_curve.png", cfg,
                        {"medium": step_of[medium], "expert": step_of[expert]})
    atomic_write_json(tmp / "manifest.json", manifest)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    replace_dir(tmp, out_dir)
    return manifest
