"""Batched rollouts: all episodes of an evaluation (every target return) in one vector env.

One forward pass per environment step serves every live episode; finished episodes drop out of
the batch. The same function collects ODT's exploration trajectories (``record=True``). With
``vector_env="pipelined"`` the environment stepping of one half of the episodes overlaps the
model's forward pass for the other half.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch

from seqrl.envs import VECTOR_ENV_MODES
from seqrl.envs.make import env_factory, make_vector_env
from seqrl.envs.scores import normalized_score, score_name
from seqrl.evaluation.agent import DTAgent
from seqrl.utils.io import atomic_write_json


@dataclass
class Rollouts:
    returns: np.ndarray  # (N,)
    lengths: np.ndarray  # (N,)
    terminated: np.ndarray  # (N,) bool
    target_returns: np.ndarray  # (N,)
    seeds: list[int]
    env_steps: int
    seconds: float
    trajectories: list[dict[str, np.ndarray]] | None = None


def run_episodes(
    agent: DTAgent,
    env_fn: Callable[[], gym.Env],
    target_returns: np.ndarray,
    seeds: list[int],
    max_episode_len: int = 1000,
    vector_env: str = "sync",
    record: bool = False,
    progress: bool = False,
    envs: gym.vector.VectorEnv | None = None,
) -> Rollouts:
    """Play one episode per entry of ``target_returns`` in a vector env; all start together.

    ``vector_env``: "sync" (every copy in this process), "async" (Gymnasium's AsyncVectorEnv, one
    process per copy) or "pipelined": the episodes split into two groups, each with its own copy
    of the agent and its environments in one worker process (``seqrl.envs.worker``); while one
    group's environments step, the model computes the other group's actions, with one torch
    thread fewer (the workers' core). Each episode sees exactly what it would in "sync" mode (only
    forward batches are half as large).
    """
    n = len(target_returns)
    target_returns = np.asarray(target_returns, dtype=np.float64)
    if vector_env not in VECTOR_ENV_MODES:
        raise ValueError(f"vector_env must be one of {VECTOR_ENV_MODES}, got '{vector_env}'")
    if envs is not None and envs.num_envs != n:
        raise ValueError(f"vector env has {envs.num_envs} copies, {n} episodes asked for")
    groups: list[_Group] = []
    bar = None
    threads = torch.get_num_threads()
    try:  # the finally closes what was made, also when making the second worker fails
        if vector_env == "pipelined" and envs is None and n > 1:
            from seqrl.envs.worker import VectorEnvWorker

            # the two workers take turns stepping: they need one core between them, the model the rest
            torch.set_num_threads(max(1, threads - 1))
            for g, half in enumerate([np.arange(0, (n + 1) // 2), np.arange((n + 1) // 2, n)]):
                groups.append(_Group(agent if g == 0 else agent.spawn(), VectorEnvWorker(env_fn, len(half)), half, record))
        else:
            mode = "sync" if vector_env == "pipelined" else vector_env
            groups.append(_Group(agent, envs if envs is not None else make_vector_env(env_fn, n, mode=mode), np.arange(n), record))
        if progress:
            from tqdm import tqdm

            # episodes done of all; the postfix shows the step reached and the episodes still playing
            bar = tqdm(total=n, desc="eval", unit="episode", dynamic_ncols=True, mininterval=1.0, leave=False)
        start = time.perf_counter()
        for group in groups:
            group.reset(target_returns, seeds)
        for group in groups:
            group.launch()
        while any(group.in_flight for group in groups):
            for group in groups:  # each group's model step overlaps the other group's env step
                if group.in_flight:
                    group.finish()
                    if group.t < max_episode_len:
                        group.launch()
            if bar is not None:
                live = int(sum(group.active.sum() for group in groups))
                bar.update(n - live - bar.n)
                bar.set_postfix(step=max(group.t for group in groups), live=live, refresh=False)
    finally:
        torch.set_num_threads(threads)
        if bar is not None:
            bar.close()
        for group in groups:
            if group.envs is not envs:
                group.envs.close()
    seconds = time.perf_counter() - start
    returns, lengths, terminated = np.zeros(n), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool)
    trajectories = [None] * n if record else None
    for group in groups:
        returns[group.episodes], lengths[group.episodes] = group.returns, group.lengths
        terminated[group.episodes] = group.terminated
        if record:
            for j, i in enumerate(group.episodes):
                trajectories[i] = group.trajectory(j)
    return Rollouts(returns=returns, lengths=lengths, terminated=terminated, target_returns=target_returns,
                    seeds=list(seeds), env_steps=sum(group.env_steps for group in groups), seconds=seconds,
                    trajectories=trajectories)


class _Group:
    """Some episodes of a rollout (``episodes``: their indices among all), their agent and their
    vector env: ``launch`` sends the actions of the live episodes, ``finish`` takes the step's
    results. A vector env with ``step_async`` steps in the background between the two."""

    def __init__(self, agent: DTAgent, envs, episodes: np.ndarray, record: bool):
        self.agent, self.envs, self.episodes, self.record = agent, envs, episodes, record
        n = len(episodes)
        self.returns, self.lengths = np.zeros(n), np.zeros(n, dtype=np.int64)
        self.terminated, self.active = np.zeros(n, dtype=bool), np.ones(n, dtype=bool)
        self.t = self.env_steps = 0
        self.in_flight = False
        self.steps_in_background = hasattr(envs, "step_async")  # a worker (or AsyncVectorEnv) steps between launch and finish
        space = envs.single_action_space
        self.discrete = isinstance(space, gym.spaces.Discrete)
        self.low, self.high = (None, None) if self.discrete else (space.low, space.high)
        self.idle_action = np.zeros(space.shape, dtype=space.dtype)
        if record:
            self.buffers = {k: [[] for _ in range(n)] for k in ("observations", "actions", "rewards", "next_observations")}

    def reset(self, target_returns: np.ndarray, seeds: list[int]) -> None:
        self.obs, _ = self.envs.reset(seed=[seeds[i] for i in self.episodes])
        self.agent.reset(target_returns[self.episodes])

    def launch(self) -> None:
        self.live = np.flatnonzero(self.active)
        if self.live.size == 0:
            return
        live_actions = self.agent.act(self.obs[self.live], self.live)
        if not self.discrete:
            live_actions = np.clip(live_actions, self.low, self.high)
        actions = np.broadcast_to(self.idle_action, (len(self.episodes), *self.idle_action.shape)).copy()
        actions[self.live] = live_actions
        self.live_actions = live_actions
        if self.steps_in_background:
            self.envs.step_async(actions)
        else:
            self._result = self.envs.step(actions)
        self.in_flight = True

    def finish(self) -> None:
        next_obs, reward, terminated, truncated, info = self.envs.step_wait() if self.steps_in_background else self._result
        self.in_flight = False
        live = self.live
        self.env_steps += live.size
        self.agent.observe(reward[live], live)
        self.returns[live] += reward[live]
        self.lengths[live] += 1
        done = (terminated | truncated)[live]
        if self.record:
            for j, i in enumerate(live):
                self.buffers["observations"][i].append(self.obs[i])
                self.buffers["actions"][i].append(self.live_actions[j])
                self.buffers["rewards"][i].append(reward[i])
                # with same-step autoreset, a finished copy already shows its next episode's start
                self.buffers["next_observations"][i].append(info["final_obs"][i] if done[j] else next_obs[i])
        self.terminated[live] = terminated[live]
        self.active[live[done]] = False
        self.obs = next_obs
        self.t += 1

    def trajectory(self, j: int) -> dict[str, np.ndarray]:
        length = int(self.lengths[j])
        terminals, timeouts = np.zeros(length, dtype=bool), np.zeros(length, dtype=bool)
        if length:
            terminals[-1] = self.terminated[j]
            timeouts[-1] = not self.terminated[j]
        return {
            "observations": np.asarray(self.buffers["observations"][j]),
            "actions": np.asarray(self.buffers["actions"][j]),
            "rewards": np.asarray(self.buffers["rewards"][j], dtype=np.float32),
            "next_observations": np.asarray(self.buffers["next_observations"][j]),
            "terminals": terminals,
            "timeouts": timeouts,
        }


# what an evaluation row records for each target return, each as target_<R>/<name>
TARGET_METRICS = ("episodes", "return_mean", "return_std", "length_mean", "length_std", "normalized_mean",
                  "normalized_std")


def target_key(target: float) -> str:
    """The prefix of one target return's metrics: 3600.0 -> 'target_3600', 0.5 -> 'target_0.5'.

    >>> target_key(3600.0), target_key(-12.25)
    ('target_3600', 'target_-12.25')
    """
    return "target_" + format(float(target), "f").rstrip("0").rstrip(".")


@dataclass
class EvalResult:
    env_id: str
    summaries: list[dict[str, Any]]  # one per target return
    episodes: list[dict[str, Any]]  # one per episode
    env_steps: int
    seconds: float
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"env_id": self.env_id, "summaries": self.summaries, "episodes": self.episodes,
                "env_steps": self.env_steps, "seconds": self.seconds, **self.extra}

    def save(self, path: str | Path) -> None:
        atomic_write_json(path, self.to_dict())

    def metrics(self) -> dict[str, Any]:
        """The evaluation as one flat row, each target's figures under its own prefix
        (``target_3600/return_mean``, see ``target_key``), plus ``env_steps`` and ``seconds``:
        what ``metrics.jsonl`` and TensorBoard (as ``eval/<key>``) record."""
        row: dict[str, Any] = {}
        for s in self.summaries:
            prefix = target_key(s["target_return"])
            row.update({f"{prefix}/{k}": v for k, v in s.items() if k in TARGET_METRICS and v is not None})
        row.update(env_steps=self.env_steps, seconds=self.seconds)
        return row

    def status_line(self) -> str:
        """One line: the episodes played, the wall time, and each target's mean return."""
        parts = []
        for s in self.summaries:
            score = "" if s["normalized_mean"] is None else f" (normalized {s['normalized_mean']:.1f})"
            parts.append(f"target {s['target_return']:g}: return {s['return_mean']:.1f} ± {s['return_std']:.1f}{score}")
        episodes = sum(s["episodes"] for s in self.summaries)
        return f"evaluated {episodes} episodes ({self.env_steps} env steps) in {self.seconds:.1f} s; " + "; ".join(parts)

    def table(self) -> str:
        """A markdown table: one row per target return."""
        lines = [
            f"| target return | episodes | return mean ± std | length mean ± std | {score_name(self.env_id)} score |",
            "| ---: | ---: | ---: | ---: | ---: |",
        ]
        for s in self.summaries:
            score = "n/a" if s["normalized_mean"] is None else f"{s['normalized_mean']:.1f} ± {s['normalized_std']:.1f}"
            lines.append(
                f"| {s['target_return']:g} | {s['episodes']} | {s['return_mean']:.1f} ± {s['return_std']:.1f} "
                f"| {s['length_mean']:.1f} ± {s['length_std']:.1f} | {score} |"
            )
        return "\n".join(lines)


def summarize(env_id: str, rollouts: Rollouts) -> EvalResult:
    episodes, summaries = [], []
    for i in range(len(rollouts.returns)):
        score = normalized_score(env_id, float(rollouts.returns[i]))
        episodes.append({
            "target_return": float(rollouts.target_returns[i]),
            "seed": int(rollouts.seeds[i]),
            "return": float(rollouts.returns[i]),
            "length": int(rollouts.lengths[i]),
            "terminated": bool(rollouts.terminated[i]),
            "normalized_score": score,
        })
    for target in dict.fromkeys(rollouts.target_returns.tolist()):
        sel = rollouts.target_returns == target
        r, n = rollouts.returns[sel], rollouts.lengths[sel]
        scores = normalized_score(env_id, r)
        summaries.append({
            "target_return": float(target),
            "episodes": int(sel.sum()),
            "return_mean": float(r.mean()),
            "return_std": float(r.std()),
            "length_mean": float(n.mean()),
            "length_std": float(n.std()),
            "normalized_mean": None if scores is None else float(np.mean(scores)),
            "normalized_std": None if scores is None else float(np.std(scores)),
        })
    return EvalResult(env_id, summaries, episodes, rollouts.env_steps, rollouts.seconds)


def evaluate(
    agent: DTAgent,
    env_id: str,
    target_returns: tuple[float, ...] | list[float],
    episodes: int = 10,
    max_episode_len: int = 1000,
    seed: int = 1_000_000,
    vector_env: str = "sync",
    progress: bool = False,
    env_kwargs: dict[str, Any] | None = None,
    env_fn: Callable[[], gym.Env] | None = None,
) -> EvalResult:
    """``episodes`` episodes for each target return, all in one batched rollout.

    Episode i of every target resets with seed ``seed + i``, so targets are compared on the
    same starting states.
    """
    targets = np.repeat(np.asarray(target_returns, dtype=np.float64), episodes)
    seeds = [seed + i for _ in target_returns for i in range(episodes)]
    env_fn = env_fn or env_factory(env_id, max_episode_steps=max_episode_len, **(env_kwargs or {}))
    rollouts = run_episodes(agent, env_fn, targets, seeds, max_episode_len, vector_env, progress=progress)
    return summarize(env_id, rollouts)
