"""Making Atari datasets here, since the DQN Replay dataset cannot be downloaded on these machines.

Levels (dataset names ``<game>-<level>-v5``, Minari ids ``seqrl/<game>-v5/<level>-v0``):

* ``dqn-replay``: every transition of a Stable-Baselines3 DQN training run, in order, from its
  first (random) step to its last: what the DQN Replay dataset is for a 50M-frame run, on a
  budget of a few tens of thousands of steps. The trained agent is saved next to the dataset
  (``agent/policy.safetensors`` + ``agent/agent.json``) for the epsilon-greedy level.
* ``ppo-replay``: the same for a PPO run (8 environment copies).
* ``random``: uniformly random actions.
* ``epsilon-greedy``: the trained agent of the game's ``dqn-replay`` (else ``ppo-replay``) dataset,
  acting greedily except for a random action with probability ``epsilon``.
* ``mixed``: 500k transitions from every stage of a long logged learning run (``seqrl atari
  learn``), as the DT paper's 1% of DQN Replay: drawn from the run's log, or remade from its
  committed stages where the log is gone (``seqrl.collection.atari_mixed``).
* ``expert``: that run's last stage, greedy but for a random action with probability 0.01, at
  least 100 episodes.

Every dataset stores single frames (``seqrl.data.frame_dataset.FrameDataset``), never the 4-frame stacks.
The environment is ``seqrl.envs.atari.make_atari_env`` with the DT paper's evaluation settings
(no sticky actions, no termination on life loss, up to 30 no-ops), so the stacks a model is
trained on are the stacks it sees in evaluation. Episodes still running when the budget is spent
are kept, marked as truncated.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np

from seqrl.data.frame_dataset import FrameDataset
from seqrl.data.frame_minari import write_frame_minari
from seqrl.data.dataset import DatasetError
from seqrl.collection.atari_recording import FrameRecorder, progress_bar

LEVELS = ("dqn-replay", "ppo-replay", "random", "epsilon-greedy", "mixed", "expert")
RUN_LEVELS = {"mixed": 500_000, "expert": 100_000}  # the levels of a long learning run, and their default sizes
LEARNERS = {"dqn-replay": "dqn", "ppo-replay": "ppo"}

# Stable-Baselines3 settings, after rl-baselines3-zoo's Atari hyperparameters (hyperparams/dqn.yml,
# ppo.yml), with the DQN schedule shrunk to budgets of tens of thousands of steps: learning starts
# after 10% of the budget, exploration anneals over the next 10% to 0.01, the replay buffer holds
# at most 50k transitions (1.4 GB with optimize_memory_usage)
DQN_SETTINGS = dict(learning_rate=1e-4, batch_size=32, train_freq=4, gradient_steps=1, target_update_interval=1000,
                    exploration_final_eps=0.01, optimize_memory_usage=True,
                    replay_buffer_kwargs=dict(handle_timeout_termination=False))
PPO_SETTINGS = dict(n_steps=128, n_epochs=4, batch_size=256, learning_rate=2.5e-4, clip_range=0.1, ent_coef=0.01,
                    vf_coef=0.5)
PPO_NUM_ENVS = 8


@dataclass(frozen=True)
class AtariDatasetSpec:
    game: str  # "breakout"
    level: str  # one of LEVELS
    env_id: str  # "ALE/Breakout-v5"
    dataset_id: str  # "seqrl/breakout-v5/dqn-replay-v0"


def parse_name(name: str) -> AtariDatasetSpec | None:
    """'breakout-dqn-replay-v5' -> its spec; None for names that are not Atari datasets."""
    from seqrl.data.minari_store import SHORT_NAME, seqrl_dataset_id
    from seqrl.envs.atari import GAMES, atari_env_id

    match = SHORT_NAME.match(name)
    if not match or match["env"] not in GAMES:
        return None
    if match["level"] not in LEVELS or match["version"] != "5":
        raise DatasetError(f"{name}: not an Atari dataset seqrl can make (expected <game>-<level>-v5, level in {', '.join(LEVELS)})")
    game = match["env"]
    return AtariDatasetSpec(game, match["level"], atari_env_id(game), seqrl_dataset_id(game, match["level"], 5))


def makeable() -> list[str]:
    """Every Atari dataset name ``seqrl data make`` accepts: <game>-<level>-v5."""
    from seqrl.envs.atari import GAMES

    return [f"{game}-{level}-v5" for game in GAMES for level in LEVELS]


def is_atari_dataset_name(name: str) -> bool:
    from seqrl.data.minari_store import SHORT_NAME
    from seqrl.envs.atari import GAMES

    match = SHORT_NAME.match(name)
    return bool(match) and match["env"] in GAMES


# ----------------------------------------------------------------------------------------------
# Recording transitions, one frame per step


# ----------------------------------------------------------------------------------------------
# The log of a learning agent's run (Stable-Baselines3)


def _require_sb3() -> None:
    from seqrl.utils.extras import require

    require("stable_baselines3", "atari", "Atari")


def _sb3_env(game: str, num_envs: int, seed: int, env_kwargs: dict[str, Any]):
    _require_sb3()
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from seqrl.envs.atari import make_atari_env

    envs = DummyVecEnv([lambda: Monitor(make_atari_env(game, **env_kwargs)) for _ in range(num_envs)])
    envs.seed(seed)
    return envs


def _logging_callback(recorder: FrameRecorder, bar=None):
    from stable_baselines3.common.callbacks import BaseCallback

    class TransitionLogger(BaseCallback):
        """Records every environment step SB3 takes; called after ``env.step``, before SB3 moves on,
        so ``model._last_obs`` still holds the observations the actions were chosen on."""

        def _on_step(self) -> bool:
            infos, dones = self.locals["infos"], self.locals["dones"]
            truncated = np.array([bool(info.get("TimeLimit.truncated", False)) for info in infos])
            finals = {i: infos[i]["terminal_observation"] for i in np.flatnonzero(dones)}
            recorder.add(self.model._last_obs, self.locals["actions"], self.locals["rewards"],
                         dones & ~truncated, truncated, finals)
            if bar is not None:
                bar.update(len(dones))
            return True

    return TransitionLogger()


def train_and_record(
    game: str,
    learner: str = "dqn",
    steps: int = 50_000,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
):
    """Train an SB3 DQN or PPO agent for ``steps`` environment steps, recording every one.

    Returns (dataset, policy, training summary).
    """
    _require_sb3()
    from stable_baselines3 import DQN, PPO

    from seqrl.envs.atari import atari_env_id

    env_kwargs = dict(env_kwargs or {})
    num_envs = 1 if learner == "dqn" else PPO_NUM_ENVS
    envs = _sb3_env(game, num_envs, seed, env_kwargs)
    recorder = FrameRecorder(num_envs)
    if learner == "dqn":
        learning_starts = min(max(1000, steps // 10), steps // 2)
        model = DQN("CnnPolicy", envs, seed=seed, buffer_size=min(steps, 50_000), learning_starts=learning_starts,
                    exploration_fraction=0.1, verbose=0, **DQN_SETTINGS)
    elif learner == "ppo":
        model = PPO("CnnPolicy", envs, seed=seed, verbose=0, **PPO_SETTINGS)
    else:
        raise DatasetError(f"learner must be 'dqn' or 'ppo', got '{learner}'")
    bar = progress_bar(steps, f"{learner} {game}") if progress else None
    # PPO collects whole rollouts of n_steps x copies: its last rollout may pass the budget
    model.learn(total_timesteps=steps, callback=_logging_callback(recorder, bar))
    if bar is not None:
        bar.close()
    returns = recorder.episode_returns()
    summary = {
        "learner": learner,
        "steps": recorder.steps,
        "episodes": int(returns.size),
        "return_last_20": float(returns[-20:].mean()) if returns.size else None,
        "sb3_settings": {k: v for k, v in (DQN_SETTINGS if learner == "dqn" else PPO_SETTINGS).items() if k != "replay_buffer_kwargs"},
    }
    dataset = recorder.to_dataset(f"{game}-{learner}-replay", atari_env_id(game), int(envs.action_space.n),
                                  {"source": f"{learner}-replay", **summary}, model._last_obs,
                                  env_kwargs.get("stack_padding", "reset"))
    envs.close()
    return dataset, model.policy, summary


# ----------------------------------------------------------------------------------------------
# Saving and loading the trained agent (safetensors + JSON, nothing pickled)


def save_agent(folder: Path, policy, learner: str, game: str, env_kwargs: dict[str, Any], summary: dict[str, Any]) -> Path:
    from seqrl.utils.io import atomic_write_json, save_safetensors

    folder.mkdir(parents=True, exist_ok=True)
    # clone: PPO's actor and critic share one features extractor, and safetensors refuses tensors
    # that share memory
    weights = {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()}
    save_safetensors(folder / "policy.safetensors", weights)
    atomic_write_json(folder / "agent.json", {"learner": learner, "game": game, "env_kwargs": env_kwargs, "training": summary})
    return folder


def load_agent(folder: str | Path) -> tuple[Callable[[np.ndarray], np.ndarray], dict[str, Any]]:
    """A greedy policy ``(N, S, H, W) uint8 -> (N,) actions`` from a saved agent folder, and its info."""
    import torch
    from safetensors.torch import load_file

    from seqrl.envs.atari import make_atari_env

    folder = Path(folder)
    try:
        info = json.loads((folder / "agent.json").read_text())
        weights = load_file(str(folder / "policy.safetensors"))
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{folder}: not a saved Atari agent ({exc.__class__.__name__}: {exc})") from None
    env = make_atari_env(info["game"], **info.get("env_kwargs", {}))
    _require_sb3()
    if info["learner"] == "dqn":
        from stable_baselines3.dqn.policies import CnnPolicy
    else:
        from stable_baselines3.common.policies import ActorCriticCnnPolicy as CnnPolicy
    policy = CnnPolicy(env.observation_space, env.action_space, lr_schedule=lambda _: 0.0)
    env.close()
    policy.load_state_dict(weights)
    policy.set_training_mode(False)

    def act(stacks: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            actions, _ = policy.predict(np.asarray(stacks), deterministic=True)
        return np.asarray(actions, dtype=np.int64)

    return act, info


# ----------------------------------------------------------------------------------------------
# Datasets of a fixed policy: random, epsilon-greedy


def record_policy(
    game: str,
    policy: Callable[[np.ndarray], np.ndarray] | None,
    steps: int,
    epsilon: float = 1.0,
    seed: int = 0,
    num_envs: int = 8,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
    name: str | None = None,
) -> FrameDataset:
    """``steps`` steps of ``policy`` (None: uniform random), random with probability ``epsilon``."""
    from seqrl.envs.atari import atari_env_factory, atari_env_id
    from seqrl.envs.make import make_vector_env

    env_kwargs = dict(env_kwargs or {})
    envs = make_vector_env(atari_env_factory(game, **env_kwargs), num_envs)
    n_actions = int(envs.single_action_space.n)
    rng = np.random.default_rng(seed)
    obs, _ = envs.reset(seed=[seed + i for i in range(num_envs)])
    recorder = FrameRecorder(num_envs)
    bar = progress_bar(steps, f"{game} epsilon={epsilon:g}") if progress else None
    while recorder.steps < steps:
        actions = rng.integers(n_actions, size=num_envs)
        if policy is not None and epsilon < 1.0:
            greedy = rng.random(num_envs) >= epsilon
            if greedy.any():
                actions[greedy] = policy(obs[greedy])
        next_obs, rewards, terminated, truncated, info = envs.step(actions)
        done = terminated | truncated
        finals = {i: info["final_obs"][i] for i in np.flatnonzero(done)}
        recorder.add(obs, actions, rewards, terminated, truncated, finals)
        obs = next_obs
        if bar is not None:
            bar.update(num_envs)
    if bar is not None:
        bar.close()
    envs.close()
    returns = recorder.episode_returns()
    metadata = {"source": "random" if policy is None else "epsilon-greedy", "epsilon": epsilon, "seed": seed,
                "episodes_finished": int(returns.size), "return_mean": float(returns.mean()) if returns.size else None}
    return recorder.to_dataset(name or f"{game}-epsilon{epsilon:g}", atari_env_id(game), n_actions, metadata, obs,
                               env_kwargs.get("stack_padding", "reset"))


# ----------------------------------------------------------------------------------------------
# `seqrl data make <game>-<level>-v5`


def make_dataset(
    name: str,
    *,
    seed: int = 0,
    transitions: int | None = None,
    num_envs: int = 8,
    epsilon: float | None = None,
    agent_dir: str | Path | None = None,
    terminal_on_life_loss: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    source: str | Path | None = None,
) -> Path:
    """Make the named Atari dataset and write it into the local Minari store; returns its folder.

    ``transitions``: 500k for ``mixed``, 100k for ``expert``, 50k for the rest by default;
    ``epsilon``: 0.1 for ``epsilon-greedy``, 0.01 for ``expert``. ``source`` (``mixed``, ``expert``):
    the learning run's folder (its log), or a folder of its stages; by default the stages a
    checkout keeps in ``training/atari/<game>_seed0/stages``."""
    from seqrl.data.minari_store import minari_store_root
    from seqrl.envs.atari import game_info, make_atari_env

    spec = parse_name(name)
    if spec is None:
        raise DatasetError(f"{name}: not an Atari dataset name (<game>-<level>-v5)")
    transitions = RUN_LEVELS.get(spec.level, 50_000) if transitions is None else transitions
    if transitions < 1:
        raise DatasetError(f"transitions must be >= 1, got {transitions}")
    target = minari_store_root() / spec.dataset_id
    if target.exists() and not overwrite:
        raise DatasetError(f"{spec.dataset_id}: already exists in {minari_store_root()} (delete it, or pass --overwrite)")
    env_kwargs = {"terminal_on_life_loss": terminal_on_life_loss}
    agent = None
    if spec.level in LEARNERS:
        dataset, policy, summary = train_and_record(spec.game, LEARNERS[spec.level], transitions, seed, env_kwargs, progress)
        agent = (policy, summary)
    elif spec.level == "random":
        dataset = record_policy(spec.game, None, transitions, 1.0, seed, num_envs, env_kwargs, progress, name)
    elif spec.level in RUN_LEVELS:
        dataset = _from_learning_run(spec, name, Path(source) if source else None, transitions, seed, num_envs,
                                     epsilon, env_kwargs, progress)
    else:
        epsilon = 0.1 if epsilon is None else epsilon
        folder = Path(agent_dir) if agent_dir else _find_agent(spec.game)
        policy, _ = load_agent(folder)
        dataset = record_policy(spec.game, policy, transitions, epsilon, seed, num_envs, env_kwargs, progress, name)
        dataset.metadata["agent"] = str(folder)
    info = game_info(spec.game)
    env_spec = make_atari_env(spec.game, stack=False, **env_kwargs).spec
    path = write_frame_minari(dataset, spec.dataset_id, env_spec, algorithm_name=f"seqrl-{spec.level}",
                              env_kwargs={**env_kwargs, **dataset.env_kwargs}, ref_min_score=info.random_score,
                              ref_max_score=info.gamer_score, overwrite=overwrite,
                              description=_describe(dataset, spec))
    if agent is not None:
        save_agent(path / "agent", agent[0], LEARNERS[spec.level], spec.game, env_kwargs, agent[1])
    return path


def _from_learning_run(spec: AtariDatasetSpec, name: str, source: Path | None, transitions: int, seed: int,
                       num_envs: int, epsilon: float | None, env_kwargs: dict[str, Any], progress: bool) -> FrameDataset:
    from seqrl.collection import atari_mixed

    source = source or Path("training") / "atari" / f"{spec.game}_seed0" / "stages"
    if (source / "log" / "manifest.json").exists():
        if spec.level == "mixed":
            return atari_mixed.mixed_from_log(source, transitions, seed, name)
        source = source / "stages"
    if not list(source.glob("stage_*.safetensors")):
        raise DatasetError(
            f"{name}: made from a long learning run, and {source} holds neither its log nor its stages: pass "
            f"--source RUN_DIR (a `seqrl atari learn {spec.game} --run-dir RUN_DIR` run, hours of CPU) or --source "
            f"STAGES_DIR (the stages a seqrl checkout commits in training/atari/{spec.game}_seed0/stages)")
    if spec.level == "mixed":
        return atari_mixed.mixed_from_stages(spec.game, source, transitions, seed, num_envs, env_kwargs, progress, name)
    last = sorted(source.glob("stage_*.safetensors"))[-1]
    return atari_mixed.expert_from_stage(last, transitions, seed, 0.01 if epsilon is None else epsilon,
                                         num_envs=num_envs, env_kwargs=env_kwargs, progress=progress, name=name)


def _find_agent(game: str) -> Path:
    from seqrl.data.minari_store import minari_store_root, seqrl_dataset_id

    for level in LEARNERS:
        folder = minari_store_root() / seqrl_dataset_id(game, level, 5) / "agent"
        if (folder / "agent.json").exists():
            return folder
    raise DatasetError(f"no trained {game} agent in {minari_store_root()}: make {game}-dqn-replay-v5 first, or pass an agent folder")


def _describe(dataset: FrameDataset, spec: AtariDatasetSpec) -> str:
    returns = dataset.episode_returns()
    return (f"{spec.env_id} {spec.level}: {dataset.num_episodes} episodes, {dataset.num_transitions} steps, "
            f"episode return mean {returns.mean():.1f} (max {returns.max():.1f}); single 84x84 frames, stacked "
            f"{dataset.frame_stack} at sampling time; made by seqrl")
