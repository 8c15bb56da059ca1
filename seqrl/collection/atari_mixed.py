"""An Atari learning run's datasets, as the DT paper's are drawn from DQN Replay: ``<game>-mixed-v5``
(trajectories from every stage of learning) and ``<game>-expert-v5`` (the final agent).

The mixed dataset comes from the run's log when the machine still has it (``mixed_from_log``:
whole trajectories drawn stage by stage, ``seqrl.collection.atari_log_sampling``). A machine
without the log remakes it from the run's stages (``seqrl.behaviour.atari_stages``), committed
at the end of each working day: ``mixed_from_stages`` plays each stage's policy as the learner
played it (actions sampled from its softmax) for a share of the transitions equal to the share
of the run it stands for, the untrained start played by uniformly random actions. Point k of
the run (step 0, then each stage's step) stands for half the span to the point before it and
half the span to the one after (``stage_shares``). Only finished episodes are kept, so every
return-to-go is the episode's true one; a share is filled when its finished episodes hold at
least its transitions.

The expert dataset is the run's last stage acting greedily, a random action with probability
``epsilon`` (0.01), for at least 100 finished episodes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from seqrl.collection.atari_recording import FrameRecorder, progress_bar
from seqrl.behaviour.atari_stages import Stage, read_stage
from seqrl.data.dataset import DatasetError
from seqrl.data.frame_dataset import FrameDataset


def stage_shares(steps: list[int], total: int) -> np.ndarray:
    """Transitions for each point of the run: ``steps`` are the points (0 first, then each stage's
    step, in order), ``total`` the transitions in all; point k stands for
    (steps[k+1] - steps[k-1]) / 2 of the run (half a span at either end). Rounded so that they sum
    to ``total``.

    >>> stage_shares([0, 100, 300], 1000).tolist()
    [167, 500, 333]
    """
    points = np.asarray(steps, dtype=np.float64)
    if len(points) < 2 or np.any(np.diff(points) <= 0) or points[0] != 0:
        raise DatasetError(f"stage steps must start at 0 and rise, got {list(steps)}")
    padded = np.concatenate([[points[0]], points, [points[-1]]])
    weights = (padded[2:] - padded[:-2]) / 2
    shares = np.floor(weights / weights.sum() * total).astype(np.int64)
    shares[np.argsort(-(weights / weights.sum() * total - shares))[: total - shares.sum()]] += 1
    return shares


def stage_files(folder: str | Path) -> list[Path]:
    stages = sorted(Path(folder).glob("stage_*.safetensors"))
    if not stages:
        raise DatasetError(f"{folder}: no stage files (stage_<step>.safetensors, written by `seqrl atari stage`)")
    return stages


def stage_actor(stage: Stage, deterministic: bool):
    """A function from stacked observations (N, 4, 84, 84) uint8 to actions (N,), the stage's PPO
    policy: its actions sampled from the softmax (the learner's own behaviour) or its argmax."""
    import torch
    from stable_baselines3.common.policies import ActorCriticCnnPolicy

    from seqrl.behaviour.atari_learning import load_policy_weights
    from seqrl.envs.atari import make_atari_env

    env = make_atari_env(stage.game)
    policy = ActorCriticCnnPolicy(env.observation_space, env.action_space, lambda _: 0.0)
    env.close()
    load_policy_weights(policy, stage.policy)
    policy.set_training_mode(False)

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            actions, _ = policy.predict(obs, deterministic=deterministic)
        return np.asarray(actions)

    return act


def play_whole_episodes(recorder: FrameRecorder, envs, act, transitions: int, rng: np.random.Generator,
                        epsilon: float, seed: int, min_episodes: int = 0, bar=None) -> dict[str, Any]:
    """Play ``act`` (None: uniform random) in ``envs``, random with probability ``epsilon``, until the
    episodes finished here hold ``transitions`` steps and number ``min_episodes``; the episodes
    still running then are dropped. Their count and returns."""
    n_actions = int(envs.single_action_space.n)
    obs, _ = envs.reset(seed=[seed + i for i in range(envs.num_envs)])
    first = len(recorder.finished)
    steps = 0
    while steps < transitions or len(recorder.finished) - first < min_episodes:
        actions = rng.integers(n_actions, size=envs.num_envs)
        if act is not None:
            greedy = rng.random(envs.num_envs) >= epsilon
            if greedy.any():
                actions[greedy] = act(obs[greedy])
        next_obs, rewards, terminated, truncated, info = envs.step(actions)
        done = terminated | truncated
        finals = {i: info["final_obs"][i] for i in np.flatnonzero(done)}
        before = len(recorder.finished)
        recorder.add(obs, actions, rewards, terminated, truncated, finals)
        steps += sum(len(episode.actions) for episode, *_ in recorder.finished[before:])
        if bar is not None:
            bar.update(envs.num_envs)
        obs = next_obs
    recorder.drop_running()
    returns = [sum(episode.rewards) for episode, *_ in recorder.finished[first:]]
    return {"episodes": len(returns), "transitions": int(steps), "return_mean": float(np.mean(returns))}


def mixed_from_stages(game: str, stages_dir: str | Path, transitions: int, seed: int = 0, num_envs: int = 8,
                      env_kwargs: dict[str, Any] | None = None, progress: bool = True,
                      name: str | None = None) -> FrameDataset:
    """The mixed dataset remade from the run's stages (the module's docstring says how)."""
    from seqrl.envs.atari import atari_env_factory, atari_env_id
    from seqrl.envs.make import make_vector_env

    stages = [read_stage(path) for path in stage_files(stages_dir)]
    if any(stage.game != game for stage in stages):
        raise DatasetError(f"{stages_dir}: holds stages of {sorted({s.game for s in stages})}, not {game}")
    shares = stage_shares([0] + [stage.step for stage in stages], transitions)
    envs = make_vector_env(atari_env_factory(game, **(env_kwargs or {})), num_envs)
    recorder = FrameRecorder(num_envs)
    rng = np.random.default_rng(seed)
    bar = progress_bar(transitions, f"{game} mixed, from {len(stages)} stages") if progress else None
    played = []
    for k, share in enumerate(shares):
        stage = stages[k - 1] if k else None
        act = None if stage is None else stage_actor(stage, deterministic=False)
        if stage is not None:
            import torch

            torch.manual_seed(seed + k)  # the policy's sampled actions
        summary = play_whole_episodes(recorder, envs, act, int(share), rng, 0.0 if act else 1.0,
                                      seed + 1000 * k, bar=bar)
        played.append({"stage": "random" if stage is None else stage.path.name,
                       "step": 0 if stage is None else stage.step,
                       "sha256": None if stage is None else stage.sha256, "share": int(share), **summary})
    if bar is not None:
        bar.close()
    envs.close()
    metadata = {"source": "atari-learning-stages", "game": game, "seed": seed, "stages": played,
                "learner_steps": stages[-1].step}
    return recorder.to_dataset(name or f"{game}-mixed", atari_env_id(game), int(envs.single_action_space.n),
                               metadata, None)


def mixed_from_log(run_dir: str | Path, transitions: int, seed: int = 0, name: str | None = None) -> FrameDataset:
    """The mixed dataset drawn from the run's log: whole trajectories, stage by stage."""
    from seqrl.behaviour.atari_log import episode_table, read_manifest
    from seqrl.collection.atari_log_sampling import draw_trajectories, read_episodes
    from seqrl.envs.atari import atari_env_id

    log_dir = Path(run_dir) / "log"
    manifest = read_manifest(log_dir)
    table = episode_table(log_dir)
    drawn = draw_trajectories(table["ep_first_row"], table["ep_length"], int(manifest["rows"]), transitions,
                              np.random.default_rng(seed))
    dataset = read_episodes(log_dir, drawn, name or f"{manifest['game']}-mixed", atari_env_id(manifest["game"]))
    dataset.metadata.update({"seed": seed, "learner_steps": int(manifest.get("first_learner_step", 0)) + int(manifest["rows"])})
    return dataset


def expert_from_stage(stage_path: str | Path, transitions: int, seed: int = 0, epsilon: float = 0.01,
                      min_episodes: int = 100, num_envs: int = 8, env_kwargs: dict[str, Any] | None = None,
                      progress: bool = True, name: str | None = None) -> FrameDataset:
    """The expert dataset: the stage's policy, greedy but for ``epsilon``, for at least
    ``transitions`` steps and ``min_episodes`` finished episodes."""
    from seqrl.envs.atari import atari_env_factory, atari_env_id
    from seqrl.envs.make import make_vector_env

    stage = read_stage(stage_path)
    envs = make_vector_env(atari_env_factory(stage.game, **(env_kwargs or {})), num_envs)
    recorder = FrameRecorder(num_envs)
    bar = progress_bar(transitions, f"{stage.game} expert") if progress else None
    summary = play_whole_episodes(recorder, envs, stage_actor(stage, deterministic=True), transitions,
                                  np.random.default_rng(seed), epsilon, seed, min_episodes, bar)
    if bar is not None:
        bar.close()
    envs.close()
    metadata = {"source": "atari-learning-stage", "game": stage.game, "seed": seed, "epsilon": epsilon,
                "stage": stage.path.name, "sha256": stage.sha256, "learner_steps": stage.step, **summary}
    return recorder.to_dataset(name or f"{stage.game}-expert", atari_env_id(stage.game),
                               int(envs.single_action_space.n), metadata, None)
