"""Soft Actor-Critic for training the behaviour policies that datasets are made from.

This module is the run: the loop, its evaluations, snapshots and checkpoints. The algorithm is
``sac_learner`` (one compiled step per environment step), its replay buffer ``sac_replay``, the
environment's saved state ``sac_env_state``, the training curve ``sac_plots``, and the packing of
a run for a commit ``sac_pack``; the settings are ``sac_config.SACConfig``.

A run directory holds::

    config.json              the SACConfig
    metrics.jsonl            one JSON row per log/eval event
    eval_return.png          evaluation return vs environment steps
    snapshots/actor_XXXXXXXX.safetensors   actor weights every ``snapshot_every`` steps
    checkpoint/              full training state (params, optimiser, replay buffer, RNGs, env)

and resumes exactly from ``checkpoint/`` after an interruption. ``pack_run`` copies the rest (the
run's record) to be committed.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.behaviour.sac_config import SACConfig
from seqrl.behaviour.sac_env_state import capture_env, find_time_limit, restore_env
from seqrl.behaviour.sac_learner import (LOG_STD_MAX, LOG_STD_MIN, flatten_params, make_functions, save_actor,
                                          unflatten_params)
from seqrl.behaviour.sac_pack import PACK_MARKER
from seqrl.behaviour.sac_plots import plot_training_curve, read_metrics
from seqrl.behaviour.sac_replay import ReplayBuffer
from seqrl.utils.io import atomic_write_json, atomic_write_text, file_sha256, save_safetensors
from seqrl.utils.runs import SAC_RUN_NAMES, RunFolderError, check_run_dir, run_lock

__all__ = ["SACConfig", "SACRun", "CHECKPOINT_FILES", "verify_checkpoint_files"]


def check_sac_env(env_id: str) -> None:
    """An EnvError unless ``env_id`` is an environment SAC can learn: flat observations, continuous actions."""
    import gymnasium as gym

    from seqrl.envs.registry import EnvError, check_env_id

    check_env_id(env_id)
    env = gym.make(env_id)
    try:
        obs_space, action_space = env.observation_space, env.action_space
    finally:
        env.close()
    if not isinstance(action_space, gym.spaces.Box) or len(action_space.shape) != 1:
        raise EnvError(f"{env_id}: SAC needs continuous actions (a 1-d Box), {env_id} has {action_space}")
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise EnvError(f"{env_id}: SAC here takes flat observations (a 1-d Box), {env_id} has {obs_space}")


class SACRun:
    """A resumable SAC training run in ``run_dir``."""

    def __init__(self, cfg: SACConfig, run_dir: str | os.PathLike):
        check_sac_env(cfg.env_id)
        self.cfg = cfg
        self.run_dir = Path(run_dir)

    # -- evaluation ---------------------------------------------------------------------------
    def _evaluate(self, actor, deterministic_action, eval_index: int) -> tuple[float, float, float]:
        import gymnasium as gym

        cfg = self.cfg
        envs = gym.vector.SyncVectorEnv(
            [lambda: gym.make(cfg.env_id, max_episode_steps=cfg.max_episode_steps) for _ in range(cfg.eval_episodes)],
            autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
        )
        obs, _ = envs.reset(seed=[10_000_000 + 1000 * eval_index + i for i in range(cfg.eval_episodes)])
        returns = np.zeros(cfg.eval_episodes)
        lengths = np.zeros(cfg.eval_episodes, dtype=np.int64)
        active = np.ones(cfg.eval_episodes, dtype=bool)
        while active.any():
            action = np.asarray(deterministic_action(actor, obs.astype(np.float32)))
            obs, reward, terminated, truncated, _ = envs.step(action)
            returns += reward * active
            lengths += active
            active &= ~(terminated | truncated)
        envs.close()
        return float(returns.mean()), float(returns.std()), float(lengths.mean())

    # -- checkpointing ------------------------------------------------------------------------
    def _save_checkpoint(self, step, state, buffer, rng, env, obs, episode, next_action) -> None:
        ckpt_root = self.run_dir / "checkpoint"
        target = ckpt_root / f"step_{step:08d}"
        target.mkdir(parents=True, exist_ok=True)
        save_safetensors(target / "learner.safetensors", flatten_params(state))
        buffer.save(target / "replay.npz")
        digests = {name: file_sha256(target / name) for name in CHECKPOINT_FILES}
        atomic_write_json(
            target / "state.json",
            {
                "step": step,
                "numpy_rng": rng.bit_generator.state,
                "env": capture_env(env),
                "obs": np.asarray(obs).tolist(),
                "episode": episode,
                "buffer_size": buffer.size,
                # the action already drawn for the next step (float32 values round-trip through JSON)
                "next_action": None if next_action is None else np.asarray(next_action).tolist(),
                "sha256": digests,
            },
        )
        # the pointer is written last: a checkpoint exists only once it is complete
        atomic_write_json(ckpt_root / "latest.json", {"step": step, "dir": target.name})
        for old in ckpt_root.glob("step_*"):
            if old.name != target.name:
                shutil.rmtree(old, ignore_errors=True)

    def _load_checkpoint(self):
        pointer = self.run_dir / "checkpoint" / "latest.json"
        if not pointer.exists():
            return None
        try:
            name = json.loads(pointer.read_text())["dir"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise RunFolderError(f"{pointer}: corrupt checkpoint pointer ({exc.__class__.__name__}: {exc})") from None
        if not isinstance(name, str) or not name.startswith("step_") or Path(name).name != name:
            raise RunFolderError(f"{pointer}: corrupt checkpoint pointer ('dir' must name a step_* folder, "
                                 f"got {name!r})")
        return self.run_dir / "checkpoint" / name

    def _log(self, row: dict[str, Any]) -> None:
        with open(self.run_dir / "metrics.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")

    def _truncate_log(self, step: int) -> None:
        """Drop log rows written after the checkpoint we resume from (they will be written again)."""
        path = self.run_dir / "metrics.jsonl"
        if not path.exists():
            return
        kept = []
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # a row cut short by a kill: it came after the checkpoint anyway
            if row["step"] <= step:
                kept.append(line)
        atomic_write_text(path, "".join(line + "\n" for line in kept))

    def _plot(self) -> None:
        plot_training_curve(read_metrics(self.run_dir), self.run_dir / "eval_return.png", self.cfg)

    def _check_run_config(self) -> None:
        """Refuse a pack or a run folder started with another config; a new run folder gets ours."""
        from seqrl.config import ConfigError

        if (self.run_dir / PACK_MARKER).exists() and self._load_checkpoint() is None:
            raise ConfigError(f"{self.run_dir}: a pack (seqrl sac pack) holds no learner checkpoint: ship it with "
                              f"seqrl sac ship, or continue the run in its own folder")
        path = self.run_dir / "config.json"
        if not path.exists():
            atomic_write_json(path, self.cfg.to_dict())
            return
        try:
            saved = SACConfig.from_dict(json.loads(path.read_text()))
        except (ValueError, TypeError) as exc:  # a JSONDecodeError is a ValueError
            raise ConfigError(f"{path}: not a SAC config ({exc})") from None
        if saved != self.cfg:
            raise ConfigError(f"{path}: the run was started with a different config (resume with the same "
                              f"settings, for seqrl sac train the env, --seed and --steps, or use another run folder)")

    def _resume(self, ckpt: Path, state, buffer, rng, env, time_limit):
        """Load ``ckpt`` into the learner, buffer, RNG and environment; the loop's position at it."""
        from safetensors.numpy import load_file

        saved = json.loads((ckpt / "state.json").read_text())
        verify_checkpoint_files(ckpt, saved.get("sha256", {}))
        state = unflatten_params(state, load_file(str(ckpt / "learner.safetensors")))
        refill_until = 0
        if (ckpt / "replay.npz").exists():
            buffer.load(ckpt / "replay.npz")
        else:
            # a checkpoint copied without its replay buffer (too big to move): refill the buffer
            # with the current policy before updating again; not bitwise-exact
            refill_until = saved["step"] + min(self.cfg.learning_starts, self.cfg.buffer_size)
            print(f"{ckpt}: no replay buffer; refilling {refill_until - saved['step']} steps before updates resume")
        rng.bit_generator.state = saved["numpy_rng"]
        env.reset(seed=self.cfg.seed)
        restore_env(time_limit, saved["env"])
        next_action = None if saved["next_action"] is None else np.asarray(saved["next_action"], dtype=np.float32)
        self._truncate_log(saved["step"])
        return (state, saved["step"], np.asarray(saved["obs"], dtype=np.float64), saved["episode"], next_action,
                refill_until)

    # -- main loop ----------------------------------------------------------------------------
    def train(self, progress: bool = True, stop_after: int | None = None) -> None:
        """Train until ``cfg.total_steps`` (or ``stop_after`` more steps), resuming if possible."""
        check_run_dir(self.run_dir, SAC_RUN_NAMES, True, ("config.json",))
        with run_lock(self.run_dir):
            check_run_dir(self.run_dir, SAC_RUN_NAMES, True, ("config.json",))  # again, now that it is ours
            self._train(progress, stop_after)

    def _train(self, progress: bool, stop_after: int | None) -> None:
        import gymnasium as gym

        from seqrl.utils.extras import require

        require("jax", "sac", "SAC training")
        require("optax", "sac", "SAC training")
        import jax
        import jax.numpy as jnp

        cfg = self.cfg
        self._check_run_config()
        env = gym.make(cfg.env_id, max_episode_steps=cfg.max_episode_steps)
        time_limit = find_time_limit(env)
        obs_dim = env.observation_space.shape[0]
        act_dim = env.action_space.shape[0]
        low, high = env.action_space.low.astype(np.float32), env.action_space.high.astype(np.float32)
        action_scale, action_bias = (high - low) / 2.0, (high + low) / 2.0

        init, update_and_act, act, deterministic_action = make_functions(cfg, obs_dim, act_dim)
        state = init(jax.random.PRNGKey(cfg.seed))
        buffer = ReplayBuffer(min(cfg.buffer_size, cfg.total_steps), obs_dim, act_dim)
        rng = np.random.default_rng(cfg.seed)
        ckpt = self._load_checkpoint()
        if ckpt is not None:
            state, step, obs, episode, next_action, refill_until = self._resume(ckpt, state, buffer, rng, env,
                                                                                time_limit)
        else:
            step, refill_until, next_action = 0, 0, None
            obs, _ = env.reset(seed=cfg.seed)
            episode = {"return": 0.0, "length": 0, "count": 0}
            self._truncate_log(-1)

        end_step = cfg.total_steps if stop_after is None else min(cfg.total_steps, step + stop_after)
        meta = {"env_id": cfg.env_id, "obs_dim": obs_dim, "act_dim": act_dim,
                "hidden_sizes": list(cfg.hidden_sizes), "log_std_min": LOG_STD_MIN,
                "log_std_max": LOG_STD_MAX, "action_scale": action_scale.tolist(),
                "action_bias": action_bias.tolist(), "seed": cfg.seed}

        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=cfg.total_steps, initial=step, desc=f"SAC {cfg.env_id}", unit="step",
                       mininterval=5.0, dynamic_ncols=True)
        metrics = None
        t_last, step_last = time.perf_counter(), step
        while step < end_step:
            # ---- act
            if step < cfg.learning_starts:
                action = rng.uniform(-1.0, 1.0, size=act_dim).astype(np.float32)
            elif next_action is not None:
                action = np.asarray(next_action)
            else:
                state["key"], a = act(state, jnp.asarray(obs, dtype=jnp.float32))
                action = np.asarray(a)
            env_action = action * action_scale + action_bias
            next_obs, reward, terminated, truncated, _ = env.step(env_action)
            buffer.add(obs, action, reward, next_obs, float(terminated))
            episode["return"] += float(reward)
            episode["length"] += 1
            step += 1
            if terminated or truncated:
                self._log({"kind": "episode", "step": step, "return": episode["return"],
                           "length": episode["length"], "terminated": bool(terminated)})
                episode = {"return": 0.0, "length": 0, "count": episode["count"] + 1}
                next_obs, _ = env.reset()
            obs = next_obs

            # ---- learn (and pick the next action in the same compiled call)
            if step >= max(cfg.learning_starts, refill_until):
                batch = buffer.sample(rng, cfg.batch_size)
                state, next_action, metrics = update_and_act(state, batch, jnp.asarray(obs, dtype=jnp.float32))
            else:
                next_action = None

            # ---- bookkeeping
            if bar is not None:
                bar.update(1)
            if step % cfg.log_every == 0 and metrics is not None:
                now = time.perf_counter()
                row = {"kind": "train", "step": step, "steps_per_s": (step - step_last) / (now - t_last)}
                row.update({k: float(v) for k, v in metrics.items()})
                self._log(row)
                t_last, step_last = now, step
            if step % cfg.snapshot_every == 0:
                save_actor(self.run_dir / "snapshots" / f"actor_{step:08d}.safetensors", state["actor"],
                           {**meta, "step": step})
            if step % cfg.eval_every == 0:
                mean, std, length = self._evaluate(state["actor"], deterministic_action, step // cfg.eval_every)
                self._log({"kind": "eval", "step": step, "return_mean": mean, "return_std": std,
                           "length_mean": length})
                if bar is not None:
                    bar.set_postfix(eval_return=f"{mean:.0f}")
                self._plot()
            if step % cfg.checkpoint_every == 0 or step == end_step:
                self._save_checkpoint(step, state, buffer, rng, time_limit, obs, episode, next_action)
        if bar is not None:
            bar.close()
        if step >= cfg.total_steps:
            save_actor(self.run_dir / "actor_final.safetensors", state["actor"], {**meta, "step": step})
        env.close()


CHECKPOINT_FILES = ("learner.safetensors", "replay.npz")  # their digests are in state.json


def verify_checkpoint_files(folder: Path, digests: dict[str, str]) -> None:
    """Compare the files of a checkpoint with the digests written with it (a pack has no replay.npz)."""
    for name, expected in digests.items():
        if (folder / name).exists() and file_sha256(folder / name) != expected:
            raise RunFolderError(f"{folder / name}: checksum mismatch with state.json (the file is corrupt)")
