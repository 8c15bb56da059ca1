"""A logged, resumable Atari learning run: the behaviour learner whose whole run, from its first
random step to its last, becomes the log that Atari datasets are drawn from, as the DQN Replay
dataset is the log of a DQN run.

    AtariLearningRun(AtariLearnConfig("breakout"), "/work/atari/breakout_seed0").train()

The learner and its settings are ``atari_learn_config``'s; the environments and what the learner
sees of them ``atari_learner_env``'s; the log ``atari_log``'s; the curve ``atari_curve``'s. A run
folder holds::

    config.json        the AtariLearnConfig
    log/               every transition, in shards (seqrl.behaviour.atari_log)
    checkpoint/        latest.json -> step_XXXXXXXXXX/: learner.safetensors (policy, Adam moments,
                       torch RNG), envs.safetensors (each copy's emulator state, screens and frame
                       stack; the last observations), state.json (counters, the log writer's state,
                       numpy and Python RNGs, the environments' RNGs, times, sha256 of both files)
    snapshots/         policy_XXXXXXXXXX.safetensors: the policy every ``snapshot_every`` steps
    curve.json, curve.png
    stage.json         in a run continued from a stage (``seqrl.behaviour.atari_stages``): the
    stage.safetensors  stage it started from, and a copy of it (its policy and episode history)

A shard and a checkpoint are written together, every ``shard_rollouts`` rollouts, between PPO's
update and the next rollout: the shard first, then the checkpoint naming how many shards it
covers. A resumed run drops any shard past that, restores the learner, the RNGs and every
environment copy exactly, and goes on: episodes in progress at the checkpoint are continued, not
cut, and the resumed run takes the same steps the uninterrupted one would have (a test kills one
with SIGKILL and compares).
"""

from __future__ import annotations

import os
import random
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.behaviour.atari_curve import run_history, write_records
from seqrl.behaviour.atari_env_state import capture_atari_env, restore_atari_env
from seqrl.behaviour.atari_learn_config import AtariLearnConfig
from seqrl.behaviour.atari_learner_env import learner_view, make_true_envs
from seqrl.behaviour.atari_log import LogWriter, truncate_log
from seqrl.behaviour.atari_stages import (STAGE_COPY, STAGE_NOTE, empty_history, note_start, read_stage, run_start,
                                           write_stage)
from seqrl.models.precision import resolve_train_precision
from seqrl.utils.io import atomic_write_json, file_sha256, json_ready, read_json, save_safetensors
from seqrl.utils.runs import LOCK_NAME, RunFolderError, check_run_dir, run_lock

RUN_NAMES = frozenset({LOCK_NAME, "config.json", "log", "checkpoint", "snapshots", "curve.json", "curve.png",
                       STAGE_NOTE, STAGE_COPY})
CHECKPOINT_FILES = ("learner.safetensors", "envs.safetensors")


class AtariLearningRun:
    """A resumable, logged PPO run in ``run_dir``; ``record_dir`` (optional) also gets its curve
    files. ``continue_from``: a stage file the run starts from instead of from scratch (ignored
    once the folder has started from it; a folder started otherwise refuses it)."""

    def __init__(self, cfg: AtariLearnConfig, run_dir: str | os.PathLike, record_dir: str | os.PathLike | None = None,
                 continue_from: str | os.PathLike | None = None):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.record_dir = None if record_dir is None else Path(record_dir)
        self.continue_from = None if continue_from is None else Path(continue_from)
        self.log_dir = self.run_dir / "log"

    # -- the run ------------------------------------------------------------------------------
    def train(self, progress: bool = True, log: Callable[[str], None] = print, threads: int = 1,
              stop_after_shards: int | None = None) -> dict[str, Any]:
        """Train to ``cfg.total_steps`` (or until ``stop_after_shards`` more shards are checkpointed),
        resuming from the last checkpoint if there is one; the run's record."""
        from seqrl.utils.extras import require

        require("stable_baselines3", "atari", "Atari learning")
        check_run_dir(self.run_dir, RUN_NAMES, True, ("config.json",))
        with run_lock(self.run_dir):
            check_run_dir(self.run_dir, RUN_NAMES, True, ("config.json",))  # again, now that it is ours
            self._check_config()
            self._start_from_stage()
            return self._train(progress, log, threads, stop_after_shards)

    def _train(self, progress: bool, log: Callable[[str], None], threads: int,
               stop_after_shards: int | None) -> dict[str, Any]:
        import torch
        from stable_baselines3 import PPO

        torch.set_num_threads(threads)
        cfg = self.cfg
        ckpt = self.latest_checkpoint()
        state = None if ckpt is None else self._read_state(ckpt)
        start = run_start(self.run_dir)
        self._before = empty_history() if start is None else start.history
        first_step = self._first_step = 0 if start is None else start.step
        truncate_log(self.log_dir, 0 if state is None else state["log"]["shards"])
        self.log_dir.mkdir(parents=True, exist_ok=True)
        header = {"game": cfg.game, "seed": cfg.seed, "num_envs": cfg.num_envs, "frame_shape": [84, 84],
                  "learner": "stable-baselines3 PPO", "config": cfg.to_dict(), "first_learner_step": first_step,
                  "continued_from": None if start is None else start.start_note()}
        writer = LogWriter(self.log_dir, cfg.num_envs, header, None if state is None else state["log"])
        segment_seed = cfg.seed + first_step  # a continued run's games are not the first segment's again
        envs = make_true_envs(cfg, segment_seed)
        view = learner_view(envs, writer, cfg)
        model = PPO("CnnPolicy", view, **{**cfg.ppo_kwargs(), "seed": segment_seed})
        self.precision = resolve_train_precision(cfg.precision, torch.device("cpu"))
        if self.precision == "bf16":
            autocast_features(model.policy)
        self._times = (state["cpu_seconds"], state["wall_seconds"]) if state is not None else (
            (0.0, 0.0) if start is None else (start.cpu_seconds, start.wall_seconds))
        self._started = (time.process_time(), time.time())
        self._snapshot_mark = state["snapshot_mark"] if state is not None else first_step // cfg.snapshot_every
        if state is not None:
            self._restore(ckpt, state, model, envs, view)
            log(f"resumed {self.run_dir} at step {model.num_timesteps:,} ({writer.shards} shards, {writer.rows:,} rows)")
        elif start is not None:
            load_policy_weights(model.policy, start.policy)
            model.num_timesteps, model._n_updates = start.step, start.n_updates
            log(f"continued {self.run_dir} from stage {start.step:,} ({len(self._before['step']):,} episodes before it; "
                f"Adam's moments start again)")
        else:
            log(f"started {self.run_dir}: {cfg.game}, seed {cfg.seed}, {cfg.total_steps:,} steps, the CNN in {self.precision}")
        if model.num_timesteps < cfg.total_steps:
            callback = _boundary_callback(self, writer, envs, view, progress, log, stop_after_shards)
            model.learn(cfg.total_steps - model.num_timesteps, callback=callback,
                        reset_num_timesteps=state is None and start is None)
        envs.close()
        step = first_step + writer.rows - writer.pending_rows  # a stopped run has taken one step past its checkpoint
        record = self._write_records(writer, step)
        verb = "finished" if step >= cfg.total_steps else "stopped (resumable)"
        log(f"{verb} {self.run_dir}: {step:,} steps, {record['episodes']:,} episodes, "
            f"return (last 100) {record.get('return_last_100', float('nan')):.1f}")
        return record

    def boundary(self, model, writer: LogWriter, envs, view) -> dict[str, Any]:
        """Between an update and the next rollout: the pending rows as a shard, a snapshot when one
        is due, the checkpoint, and now and then the curve."""
        entry = writer.flush()
        step = model.num_timesteps
        if step // self.cfg.snapshot_every > self._snapshot_mark or step >= self.cfg.total_steps:
            self._save_snapshot(model, step)
            self._snapshot_mark = step // self.cfg.snapshot_every
        self._save_checkpoint(model, writer, envs, view)
        if writer.shards % self.cfg.record_every_shards == 0:
            self._write_records(writer, step)
        return entry or {}

    # -- checkpoints --------------------------------------------------------------------------
    def latest_checkpoint(self) -> Path | None:
        pointer = self.run_dir / "checkpoint" / "latest.json"
        if not pointer.exists():
            return None
        name = read_json(pointer, RunFolderError).get("dir")
        if not isinstance(name, str) or not name.startswith("step_") or Path(name).name != name:
            raise RunFolderError(f"{pointer}: corrupt checkpoint pointer ('dir' must name a step_* folder, got {name!r})")
        return self.run_dir / "checkpoint" / name

    def _elapsed(self) -> tuple[float, float]:
        """(CPU seconds, wall seconds) of the run so far, over all its sessions."""
        return (self._times[0] + time.process_time() - self._started[0],
                self._times[1] + time.time() - self._started[1])

    def _save_checkpoint(self, model, writer: LogWriter, envs, view) -> None:
        import torch

        from seqrl.training.checkpoint import optimizer_to_tensors

        step = model.num_timesteps
        root = self.run_dir / "checkpoint"
        target, tmp = root / f"step_{step:010d}", root / f".step_{step:010d}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        tensors = {f"policy.{k}": v for k, v in policy_weights(model.policy).items()}
        optimizer_tensors, optimizer_plain = optimizer_to_tensors(model.policy.optimizer)
        save_safetensors(tmp / "learner.safetensors", {**tensors, **optimizer_tensors, "rng.torch": torch.get_rng_state()})
        env_values, arrays = [], {"last_obs": model._last_obs, "last_episode_starts": model._last_episode_starts}
        for i, env in enumerate(envs.envs):
            values, env_arrays = capture_atari_env(env)
            env_values.append(values)
            arrays.update({f"env{i}.{k}": v for k, v in env_arrays.items()})
        save_safetensors(tmp / "envs.safetensors", {k: np.ascontiguousarray(v) for k, v in arrays.items()})
        cpu, wall = self._elapsed()
        atomic_write_json(tmp / "state.json", json_ready({
            "num_timesteps": step, "n_updates": model._n_updates, "log": writer.state(),
            "lives": view.lives, "envs": env_values, "optimizer": optimizer_plain,
            "rng": {"numpy": list(np.random.get_state()), "python": random.getstate()},
            "snapshot_mark": self._snapshot_mark, "cpu_seconds": cpu, "wall_seconds": wall,
            "sha256": {name: file_sha256(tmp / name) for name in CHECKPOINT_FILES},
        }))
        os.replace(tmp, target)
        # the pointer is written last: a checkpoint exists only once it is complete
        atomic_write_json(root / "latest.json", {"step": step, "dir": target.name, "shards": writer.shards})
        for old in [*root.glob("step_*"), *root.glob(".step_*.tmp")]:  # older ones, and leftovers of a kill
            if old.name != target.name:
                shutil.rmtree(old, ignore_errors=True)

    def _read_state(self, ckpt: Path) -> dict[str, Any]:
        state = read_json(ckpt / "state.json", RunFolderError)
        for name in CHECKPOINT_FILES:
            if file_sha256(ckpt / name) != state["sha256"][name]:
                raise RunFolderError(f"{ckpt / name}: checksum mismatch with state.json (the file is corrupt)")
        return state

    def _restore(self, ckpt: Path, state: dict[str, Any], model, envs, view) -> None:
        import torch
        from safetensors.numpy import load_file as load_numpy
        from safetensors.torch import load_file

        from seqrl.training.checkpoint import optimizer_from_tensors

        tensors = load_file(str(ckpt / "learner.safetensors"))
        load_policy_weights(model.policy, {k[len("policy."):]: v for k, v in tensors.items() if k.startswith("policy.")})
        optimizer_from_tensors(model.policy.optimizer, tensors, state["optimizer"])
        arrays = load_numpy(str(ckpt / "envs.safetensors"))
        envs.reset()  # each copy reset once, then put back where it was
        for i, env in enumerate(envs.envs):
            restore_atari_env(env, state["envs"][i], {k: arrays[f"env{i}.{k}"] for k in ("ale", "screens", "frames")})
        model._last_obs = arrays["last_obs"]
        model._last_episode_starts = arrays["last_episode_starts"]
        model.num_timesteps = int(state["num_timesteps"])
        model._n_updates = int(state["n_updates"])
        view.frames = arrays["last_obs"][:, -1].copy()
        view.lives = np.array(state["lives"])
        torch.set_rng_state(tensors["rng.torch"])
        kind, keys, *rest = state["rng"]["numpy"]
        np.random.set_state((kind, np.array(keys, dtype=np.uint32), *rest))
        version, internal, gauss = state["rng"]["python"]
        random.setstate((version, tuple(internal), gauss))

    def write_stage(self, out_dir: str | os.PathLike) -> Path:
        """The run's latest checkpoint as a stage file in ``out_dir`` (a running run's folder is
        refused: it is locked)."""
        from safetensors.torch import load_file

        with run_lock(self.run_dir):
            ckpt = self.latest_checkpoint()
            if ckpt is None:
                raise RunFolderError(f"{self.run_dir}: no checkpoint yet to make a stage of")
            state = self._read_state(ckpt)
            tensors = load_file(str(ckpt / "learner.safetensors"))
            start = run_start(self.run_dir)
            history = run_history(self.log_dir, None if start is None else start.history, state["log"]["shards"])
            return write_stage(out_dir, {k[len("policy."):]: v for k, v in tensors.items() if k.startswith("policy.")},
                               history, game=self.cfg.game, seed=self.cfg.seed, step=int(state["num_timesteps"]),
                               n_updates=int(state["n_updates"]), cpu_seconds=state["cpu_seconds"],
                               wall_seconds=state["wall_seconds"], config=self.cfg.to_dict())

    # -- records ------------------------------------------------------------------------------
    def _start_from_stage(self) -> None:
        """With ``continue_from``: a new folder records the stage; one that has started must have
        started from that very stage."""
        from seqrl.config import ConfigError

        if self.continue_from is None:
            return
        stage = read_stage(self.continue_from)
        if AtariLearnConfig.from_dict(stage.config) != self.cfg:
            raise ConfigError(f"--continue-from {self.continue_from}: a stage of a run with other settings "
                              f"(GAME {stage.game}, --seed {stage.seed}, --steps {stage.config.get('total_steps')})")
        started = run_start(self.run_dir)
        if started is not None and started.sha256 != stage.sha256:
            raise ConfigError(f"--continue-from {self.continue_from}: {self.run_dir} continues another stage "
                              f"(step {started.step:,}); use a new --run-dir")
        if started is None and self.latest_checkpoint() is not None:
            raise ConfigError(f"--continue-from {self.continue_from}: {self.run_dir} holds a run of its own; "
                              f"use a new --run-dir")
        if started is None:
            note_start(self.run_dir, stage)

    def _check_config(self) -> None:
        from seqrl.config import ConfigError

        path = self.run_dir / "config.json"
        if not path.exists():
            atomic_write_json(path, self.cfg.to_dict())
            return
        saved = AtariLearnConfig.from_dict(read_json(path, ConfigError))
        if saved != self.cfg:
            raise ConfigError(f"{path}: the run was started with other settings (GAME {saved.game}, --seed {saved.seed}, "
                              f"--steps {saved.total_steps}, --shard-rollouts {saved.shard_rollouts}, --precision {saved.precision}); resume it with "
                              f"those, or use another --run-dir")

    def _save_snapshot(self, model, step: int) -> None:
        save_safetensors(self.run_dir / "snapshots" / f"policy_{step:010d}.safetensors", policy_weights(model.policy),
                         {"game": self.cfg.game, "learner": "stable-baselines3 PPO CnnPolicy", "step": str(step)})

    def _write_records(self, writer: LogWriter, step: int) -> dict[str, Any]:
        cpu, wall = self._elapsed()
        summary = {"game": self.cfg.game, "seed": self.cfg.seed, "learner": "stable-baselines3 PPO (rl-zoo3 Atari settings)",
                   "config": self.cfg.to_dict(), "steps": step, "log_rows": step - self._first_step,
                   "log_shards": writer.shards, "continued_from": writer.header["continued_from"],
                   "precision": self.precision,
                   "cpu_hours": round(cpu / 3600, 3), "wall_hours": round(wall / 3600, 3),
                   "steps_per_cpu_second": round(step / cpu, 1) if cpu else None}
        folders = [self.run_dir] + ([self.record_dir] if self.record_dir is not None else [])
        return write_records(self.log_dir, self._before, folders, summary, f"{self.cfg.game} PPO seed {self.cfg.seed}")


# PPO's actor and critic share one features extractor, which its state dict lists three times
SHARED_COPIES = ("pi_features_extractor.", "vf_features_extractor.")


def policy_weights(policy) -> dict[str, Any]:
    """The policy's tensors, each once (the shared features extractor under ``features_extractor.``)."""
    return {k: v.detach().clone() for k, v in policy.state_dict().items() if not k.startswith(SHARED_COPIES)}


def autocast_features(policy) -> None:
    """Run the policy's features extractor (the Nature CNN, shared by actor and critic) in bf16
    autocast and hand its features on in fp32, so that the action and value heads, and with them
    PPO's probability ratios, are computed in fp32 as in rollouts."""
    import torch

    extractor = policy.features_extractor
    forward = extractor.forward

    def forward_bf16(observations):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return forward(observations).float()

    extractor.forward = forward_bf16


def load_policy_weights(policy, weights: dict[str, Any]) -> None:
    """Load ``policy_weights`` (a checkpoint's or a snapshot's) into an SB3 ActorCriticCnnPolicy."""
    shared = {f"{copy}{k[len('features_extractor.'):]}": v for k, v in weights.items()
              if k.startswith("features_extractor.") for copy in SHARED_COPIES}
    policy.load_state_dict({**weights, **shared})


def _boundary_callback(run: AtariLearningRun, writer: LogWriter, envs, view, progress: bool,
                       log: Callable[[str], None], stop_after_shards: int | None):
    from stable_baselines3.common.callbacks import BaseCallback

    class Boundaries(BaseCallback):
        """A shard and checkpoint when a rollout starts with ``shard_rollouts`` rollouts pending (PPO
        has just updated on the last one), and at the end; the progress bar and the status line.
        After ``stop_after_shards`` shards it stops SB3 at the next step, whose rows are not kept."""

        def _on_training_start(self) -> None:
            self.stop_at = None if stop_after_shards is None else writer.shards + stop_after_shards
            self.bar = None
            if progress:
                from tqdm import tqdm

                self.bar = tqdm(total=run.cfg.total_steps, initial=self.model.num_timesteps, unit="step",
                                desc=f"PPO {run.cfg.game}", dynamic_ncols=True, mininterval=5.0)
            self.since = (time.time(), self.model.num_timesteps)

        def _on_step(self) -> bool:
            if self.bar is not None:
                self.bar.update(run.cfg.num_envs)
            return self.stop_at is None or writer.shards < self.stop_at

        def _on_rollout_start(self) -> None:
            if writer.pending_rows >= run.cfg.shard_steps:
                self._boundary()

        def _on_training_end(self) -> None:
            if writer.pending_rows and (self.stop_at is None or writer.shards < self.stop_at):
                self._boundary()
            if self.bar is not None:
                self.bar.close()

        def _boundary(self) -> None:
            run.boundary(self.model, writer, envs, view)
            now, step = time.time(), self.model.num_timesteps
            rate = (step - self.since[1]) / max(now - self.since[0], 1e-9)
            recent = np.mean(writer.recent_returns) if writer.recent_returns else float("nan")
            line = (f"{run.cfg.game} step {step:,}/{run.cfg.total_steps:,} | {rate:.0f} steps/s | episodes "
                    f"{writer.next_episode - run.cfg.num_envs + len(run._before['step']):,} | return (last {len(writer.recent_returns)}) "
                    f"{recent:.1f} | shard {writer.shards}")
            log(line)
            self.since = (now, step)

    return Boundaries()
