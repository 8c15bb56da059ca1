"""Batched rollouts: all episodes of an evaluation (every target return) in one batch.

One forward pass per environment step serves every live episode; as an episode ends, a waiting
one takes its slot (``run_episodes``). The same function collects ODT's exploration trajectories
(``record=True``). With ``vector_env="pipelined"`` the environment stepping of one half of the
episodes overlaps the model's forward pass for the other half.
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

from seqrl.evaluation import EPISODES, MAX_EPISODE_STEPS, SEED, VECTOR_ENV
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
    max_episode_steps: int = MAX_EPISODE_STEPS,
    vector_env: str = VECTOR_ENV,
    record: bool = False,
    progress: bool = False,
    envs: gym.vector.VectorEnv | None = None,
    slots: int | None = None,
) -> Rollouts:
    """Play one episode per entry of ``target_returns``, episode i reset with ``seeds[i]``.

    ``slots`` episodes (default: all) play at once, one forward pass per step serving them all; as
    one ends, the next waiting episode starts in its slot, so the batch stays full. Only live
    episodes step. New episodes start in cohorts (when every live episode's window is full), so that
    a step has at most two window lengths, two forward passes.

    Each episode keeps its own seed, timestep and window, so it plays bit for bit as it would alone,
    whatever the slots, the mode and the other episodes: the agent runs every forward pass on at
    least ``seqrl.evaluation.agent.MIN_ROWS`` rows, from which on a CPU matrix product gives each
    row the same bits however many rows share it (``tests/evaluation/test_refill.py``; before,
    one trained hopper-medium episode in eight ended at another step than alone). That is for mean
    actions: sampled ones (``deterministic=False``) draw from one generator for the whole batch, so
    an episode's noise depends on the others.

    ``vector_env``: "sync" (every slot in this process), "async" (Gymnasium's AsyncVectorEnv, one
    process per slot) or "pipelined": the slots split into two groups, each with its own copy
    of the agent and its environments in one worker process (``seqrl.envs.worker``); while one
    group's environments step, the model computes the other group's actions, with one torch
    thread fewer (the workers' core). "auto": see ``resolve_vector_env``. ``envs``: a vector env
    made by the caller (``make_vector_env``), one slot per copy.
    """
    episodes = _Episodes(np.asarray(target_returns, dtype=np.float64), list(seeds), max_episode_steps, record)
    vector_env = resolve_vector_env(vector_env)
    if vector_env not in VECTOR_ENV_MODES:
        raise ValueError(f"vector_env must be one of {VECTOR_ENV_MODES}, got '{vector_env}'")
    n = episodes.n
    width = min(n, slots or n) if envs is None else envs.num_envs
    groups: list[_Group] = []
    bar = None
    threads = torch.get_num_threads()
    try:  # the finally closes what was made, also when making the second worker fails
        if vector_env == "pipelined" and envs is None and width > 1:
            from seqrl.envs.worker import EnvSlotsWorker

            # the two workers take turns stepping: they need one core between them, the model the rest
            torch.set_num_threads(max(1, threads - 1))
            for g, size in enumerate([(width + 1) // 2, width // 2]):
                groups.append(_Group(agent if g == 0 else agent.spawn(), EnvSlotsWorker(env_fn, size), episodes))
        else:
            groups.append(_Group(agent, _slots(env_fn, width, vector_env, envs), episodes))
        if progress:
            from tqdm import tqdm

            # episodes done of all; the postfix shows the longest episode's steps and the episodes playing
            bar = tqdm(total=n, desc="eval", unit="episode", dynamic_ncols=True, mininterval=1.0, leave=False)
        start = time.perf_counter()
        for group in groups:
            group.refill()
            group.launch()
        while any(group.in_flight for group in groups):
            for group in groups:  # each group's model step overlaps the other group's env step
                if group.in_flight:
                    group.finish()
                    group.refill()
                    group.launch()
            if bar is not None:
                bar.update(episodes.finished - bar.n)
                bar.set_postfix(step=int(episodes.lengths.max()), live=int(sum(group.live.size for group in groups)),
                                refresh=False)
    finally:
        torch.set_num_threads(threads)
        if bar is not None:
            bar.close()
        for group in groups:
            if envs is None:
                group.envs.close()
    seconds = time.perf_counter() - start
    return Rollouts(returns=episodes.returns, lengths=episodes.lengths, terminated=episodes.terminated,
                    target_returns=episodes.targets, seeds=episodes.seeds, env_steps=int(episodes.lengths.sum()),
                    seconds=seconds, trajectories=episodes.trajectories() if record else None)


def resolve_vector_env(vector_env: str) -> str:
    """"auto": "sync". Any other mode as it is.

    The pipelined workers were slower than sync on the workload users run (BENCHMARKS.md,
    eval-real: a trained hopper-medium-v5 model, 200 episodes that end early, two cores: 0.72x sync
    in bf16, 0.82x in fp32), because sync gives the model both threads and the workers leave it one;
    they stay a choice. "auto" names the default that measurements pick, a fixed rule, never a
    timing or the machine's load (both modes give the same episodes, ``run_episodes``)."""
    if vector_env != "auto":
        return vector_env
    return "sync"


def _slots(env_fn, width: int, vector_env: str, envs):
    from seqrl.envs.slots import EnvSlots, VectorEnvSlots

    if envs is not None:
        return VectorEnvSlots(envs)
    if vector_env == "async":
        return VectorEnvSlots(make_vector_env(env_fn, width, mode="async"))
    return EnvSlots(env_fn, width)


class _Episodes:
    """Every episode of a rollout: its target and seed, what it gave, and which starts next."""

    def __init__(self, targets: np.ndarray, seeds: list[int], max_episode_steps: int, record: bool):
        self.targets, self.seeds, self.max_episode_steps, self.record = targets, seeds, max_episode_steps, record
        self.n = n = len(targets)
        if len(seeds) != n:
            raise ValueError(f"{len(seeds)} seeds for {n} episodes")
        self.returns, self.lengths = np.zeros(n), np.zeros(n, dtype=np.int64)
        self.terminated = np.zeros(n, dtype=bool)
        self.next = self.finished = 0
        if record:
            self.buffers = {k: [[] for _ in range(n)] for k in ("observations", "actions", "rewards", "next_observations")}

    def take(self, k: int) -> np.ndarray:
        """The next ``k`` (or fewer, at the end) episodes to start."""
        taken = np.arange(self.next, min(self.n, self.next + k))
        self.next += taken.size
        return taken

    def trajectories(self) -> list[dict[str, np.ndarray]]:
        return [self.trajectory(i) for i in range(self.n)]

    def trajectory(self, i: int) -> dict[str, np.ndarray]:
        length = int(self.lengths[i])
        terminals, timeouts = np.zeros(length, dtype=bool), np.zeros(length, dtype=bool)
        if length:
            terminals[-1] = self.terminated[i]
            timeouts[-1] = not self.terminated[i]
        return {
            "observations": np.asarray(self.buffers["observations"][i]),
            "actions": np.asarray(self.buffers["actions"][i]),
            "rewards": np.asarray(self.buffers["rewards"][i], dtype=np.float32),
            "next_observations": np.asarray(self.buffers["next_observations"][i]),
            "terminals": terminals,
            "timeouts": timeouts,
        }


class _Group:
    """Some slots of a rollout, their agent (one row per slot) and their environments: ``refill``
    starts waiting episodes in free slots, ``launch`` sends the actions of the live episodes,
    ``finish`` takes the step's results. Environments with ``step_async`` step in the background
    between the two."""

    def __init__(self, agent: DTAgent, envs, episodes: _Episodes):
        self.agent, self.envs, self.episodes = agent, envs, episodes
        self.episode = np.full(envs.num_envs, -1, dtype=np.int64)  # the episode each slot plays; -1: free
        agent.slots(envs.num_envs)
        self.live = np.zeros(0, dtype=np.int64)
        self.obs = None
        self.in_flight = False
        self.steps_in_background = hasattr(envs, "step_async")
        space = envs.single_action_space
        self.discrete = isinstance(space, gym.spaces.Discrete)
        self.low, self.high = (None, None) if self.discrete else (space.low, space.high)

    def refill(self) -> None:
        free = np.flatnonzero(self.episode < 0)
        if free.size == 0 or self.episodes.next >= self.episodes.n:
            return
        if self.agent.youngest(np.flatnonzero(self.episode >= 0)) < self.agent.window - 1:
            return  # the last cohort's windows are still filling: wait for them
        new = self.episodes.take(free.size)
        rows = free[: new.size]
        obs = self.envs.start(rows, [self.episodes.seeds[i] for i in new])
        if self.obs is None:
            self.obs = np.zeros((self.episode.size, *obs.shape[1:]), dtype=obs.dtype)
        self.obs[rows] = obs
        self.agent.start(rows, self.episodes.targets[new])
        self.episode[rows] = new

    def launch(self) -> None:
        self.live = np.flatnonzero(self.episode >= 0)
        if self.live.size == 0:
            return
        actions = self.agent.act(self.obs[self.live], self.live)
        if not self.discrete:
            actions = np.clip(actions, self.low, self.high)
        self.actions = actions
        if self.steps_in_background:
            self.envs.step_async(self.live, actions)
        else:
            self._result = self.envs.step(self.live, actions)
        self.in_flight = True

    def finish(self) -> None:
        next_obs, reward, terminated, truncated = self.envs.step_wait() if self.steps_in_background else self._result
        self.in_flight = False
        live, e = self.live, self.episodes
        playing = self.episode[live]
        self.agent.observe(reward, live)
        e.returns[playing] += reward
        e.lengths[playing] += 1
        e.terminated[playing] = terminated
        if e.record:
            observed = self.obs[live]  # a copy: the slots' rows are overwritten below
            for j, i in enumerate(playing):
                e.buffers["observations"][i].append(observed[j])
                e.buffers["actions"][i].append(self.actions[j])
                e.buffers["rewards"][i].append(reward[j])
                e.buffers["next_observations"][i].append(next_obs[j])
        done = terminated | truncated | (e.lengths[playing] >= e.max_episode_steps)
        self.obs[live] = next_obs
        self.episode[live[done]] = -1
        e.finished += int(done.sum())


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


def load_eval_result(path: str | Path) -> EvalResult:
    """An ``EvalResult`` as ``EvalResult.save`` wrote it."""
    import json

    data = json.loads(Path(path).read_text())
    extra = {k: v for k, v in data.items() if k not in ("env_id", "summaries", "episodes", "env_steps", "seconds")}
    return EvalResult(data["env_id"], data["summaries"], data["episodes"], data["env_steps"], data["seconds"], extra)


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
    episodes: int = EPISODES,
    max_episode_steps: int = MAX_EPISODE_STEPS,
    seed: int = SEED,
    vector_env: str = VECTOR_ENV,
    progress: bool = False,
    env_kwargs: dict[str, Any] | None = None,
    env_fn: Callable[[], gym.Env] | None = None,
    slots: int | None = None,
) -> EvalResult:
    """``episodes`` episodes for each target return, all in one batched rollout.

    Episode i of every target resets with seed ``seed + i``, so targets are compared on the
    same starting states.
    """
    targets = np.repeat(np.asarray(target_returns, dtype=np.float64), episodes)
    seeds = [seed + i for _ in target_returns for i in range(episodes)]
    env_fn = env_fn or env_factory(env_id, max_episode_steps=max_episode_steps, **(env_kwargs or {}))
    rollouts = run_episodes(agent, env_fn, targets, seeds, max_episode_steps, vector_env, progress=progress, slots=slots)
    return summarize(env_id, rollouts)
