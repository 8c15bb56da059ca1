"""CORL's Decision Transformer, run unchanged from its own checkout, recorded as seqrl records a run.

The reference arm of the return-conditioning comparison (issue 52; research/conditioning/README.md):
CORL's ``algorithms/offline/dt.py`` (corl-team/CORL) trains on the very dataset seqrl trains on, with
the main table's settings, and is evaluated on the episode seeds seqrl evaluates on; this program
writes what it logs in the layout of a seqrl run folder::

    python research/conditioning/corl_dt.py --dataset hopper-medium-v5 --seed 0 --out DIR \\
        [--steps 20000 --eval-every 2500 --episodes 20 --checkpoint-every 1000]

    DIR/eval/step_XXXXXXXX.json   one per evaluation, the shape of seqrl's (EvalResult.save)
    DIR/metrics.jsonl             training loss and learning rate every --log-every steps, evaluations
    DIR/run.json                  program, CORL commit, settings, dataset, machine, seconds, resumptions
    DIR/done.json                 written last: a run with it is skipped
    DIR/checkpoint/               the newest training checkpoint, while the run is unfinished

No CORL code is copied here (a project rule): ``dt.py`` is imported from the checkout (``--corl-dir``,
``$CORL_DIR``, default /work/ref/CORL) after small stand-ins for the modules it imports but that
this machine does not have, or should not use, are installed in ``sys.modules``:

* ``gym`` (CORL calls gym 0.23's API: ``gym.make(name)``, ``env.seed``, ``reset() -> obs``,
  ``step() -> (obs, reward, done, info)``, ``gym.wrappers.TransformObservation/TransformReward``):
  ``OldApiEnv`` over the Gymnasium v5 environment seqrl evaluates in, made by seqrl's own
  ``env_factory`` with episodes capped at ``--max-episode-steps`` (1000). Its ``get_dataset()``
  (D4RL's) reads the HDF5 file that ``seqrl data export NAME --tail-timeout`` writes, and its
  ``get_normalized_score`` is seqrl's ``normalized_score`` / 100, so CORL's logged scores are seqrl's.
  ``env.seed(s)`` makes the following resets use seeds s, s + 1, ... (each ``reset(seed=...)``):
  CORL calls ``eval_env.seed(eval_seed)`` before the episodes of each target, so with
  ``eval_seed = 1000000`` episode i of every target starts as seqrl's episode i does (seqrl's
  ``evaluate``: ``reset(seed=eval.seed + i)``). Old gym would instead have seeded once and
  continued one random stream; the deviation is the point. The shim records every episode
  (seed, raw return, length, terminated) as Gymnasium reports it.
* ``d4rl``: an empty module (CORL imports it for its side effect of registering environments).
* ``wandb``: ``FakeWandb`` hands what CORL logs (``train_loss``, ``learning_rate`` every step, the
  ``eval/...`` means at each evaluation) and the config CORL passes to ``wandb.init`` to a
  ``RunRecorder``, which writes the files above.

Two module globals of the imported ``dt.py`` are replaced (monkeypatched), because no argument
of CORL's reaches what they do:

* ``dt.trange``: for the loop with ``desc="Training"`` it returns ``TrainingSteps``, the numbers
  1 .. steps instead of CORL's ``trange(steps)`` (0 .. steps - 1), so that ``step`` counts the
  updates done, as seqrl's does (it is also the checkpoints' hook, below). CORL's loop uses
  ``step`` only for ``wandb.log(..., step=step)`` and for its evaluation condition
  ``step % eval_every == 0 or step == update_steps - 1``; numbered from 1 it evaluates
  after eval_every, 2 eval_every, ..., steps updates, the evaluation points of seqrl's runs (CORL's
  own numbering evaluates after 1, eval_every + 1, ... updates). Its learning-rate schedule counts
  its own scheduler steps and is unchanged. Other ``trange`` calls (reading the dataset, the
  evaluation episodes) get CORL's tqdm, silenced when stderr is not a terminal.
* ``dt.eval_rollout``: wrapped, CORL's own function still plays every evaluation episode. The
  wrapper tells the recorder the target of each episode and what CORL's function returned, and
  skips (returns 0, 0 without playing) the evaluations off the schedule: with the numbering above,
  CORL's ``step == update_steps - 1`` evaluation (after steps - 1 updates), which seqrl does not
  make. The recorder drops what CORL logs for a skipped evaluation.

Training runs as CORL's ``train`` does, called undecorated (``dt.train.__wrapped__(config)``,
pyrallis's ``wrap`` keeps it) with a ``dt.TrainConfig`` built here: the main table's settings
(``MAIN_TABLE``; research/campaign/specs/01_main_table.yaml over seqrl/configs/dt/base.yaml), CPU,
fp32, one torch thread, the DataLoader in this process (``num_workers=0``).

Checkpoints and resuming. CORL saves nothing before its end, and its ``train()`` keeps the whole
training state in local variables; ``TrainingSteps`` reaches them. When CORL's loop asks it for
step k + 1, update k (and its evaluation, if any) is complete, and the caller's frame
(``sys._getframe(1)``, CORL's ``train``) holds ``model``, ``optim`` (AdamW), ``scheduler``
(LambdaLR) and ``trainloader_iter`` (the DataLoader's iterator). Every ``--checkpoint-every`` steps
(default 1000; 0: none) it writes ``DIR/checkpoint/``: ``tensors.safetensors`` (the model's
state_dict, AdamW's moments and step counts, torch's CPU RNG state) and ``state.json`` (the step,
AdamW's param groups, the scheduler's state_dict, numpy's and Python's global RNG states, the
DataLoader iterator's count of batches, the recorder's state: the losses since its last row, the
learning rate of the next update, its times, the evaluations so far, metrics.jsonl's length in
bytes; the run's settings and wall seconds; the sha256 of the tensors file). It is written as
``DIR/.checkpoint.tmp`` and swapped into place (``seqrl.utils.io.replace_dir``), so a kill at any
moment leaves the previous checkpoint or the new one, whole. Nothing is pickled.

A run started again with a checkpoint and no done.json resumes: the settings, CORL's file, the
dataset's sha256 and the library versions must be those the checkpoint records (else it stops and
says what differs; ``--fresh`` starts again instead); metrics.jsonl is cut to the length it had at
the checkpoint and evaluation files after its step are deleted; CORL's ``train()`` then builds its
model, optimizer, scheduler and DataLoader as always (drawing from the generators ``set_seed``
seeded), and at its first request ``TrainingSteps`` loads the checkpoint into those same objects
(``load_state_dict``, in place; no new object is put into CORL's frame), sets the three global RNG
states and the iterator's count, and goes on from step k + 1. That is all the state there is
(``num_workers=0``): CORL's ``SequenceDataset`` is an ``IterableDataset`` whose ``__iter__`` draws
every window afresh with ``np.random.choice`` and ``random.randint`` (no state of its own
between draws), the DataLoader's sampler for an iterable dataset yields nothing but batch sizes,
dropout draws from torch's CPU generator, gradients are zeroed before every backward pass, and each
evaluation target resets its environment with fixed seeds (``eval_env.seed``; Gymnasium's MuJoCo
``reset`` resets the whole simulator state). A resumed run therefore computes what an uninterrupted
one does, bit for bit on the same machine and libraries (tests/research/test_conditioning.py checks
losses, evaluations and final weights); only the timing fields (``steps_per_s``, ``seconds``)
differ. The checkpoint is removed once done.json is written. With no checkpoint (a run stopped
before its first), an unfinished run starts again from scratch (eval/ and metrics.jsonl cleared).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
import types
import warnings
from dataclasses import asdict
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # research.campaign (the store's fingerprint) when run as a script
    sys.path.append(str(REPO))

PROGRAM = "CORL dt.py"
CORL_REPO = "corl-team/CORL"
CORL_FILE = "algorithms/offline/dt.py"
DEFAULT_CORL_DIR = "/work/ref/CORL"
DEFAULT_ROOT = "/work/conditioning"  # $CONDITIONING_ROOT: exports under data/, runs under corl/

# The main table's settings (seqrl/configs/dt/base.yaml with research/campaign/specs/01_main_table.yaml)
# as CORL's TrainConfig names them. seqrl's single dropout 0.1 is CORL's three (attention weights,
# residual branches, embeddings); returns-to-go / 1000 is CORL's reward_scale 0.001.
MAIN_TABLE: dict[str, Any] = {
    "embedding_dim": 128,
    "num_layers": 3,
    "num_heads": 1,
    "seq_len": 20,
    "episode_len": 1000,
    "attention_dropout": 0.1,
    "residual_dropout": 0.1,
    "embedding_dropout": 0.1,
    "max_action": 1.0,
    "learning_rate": 1e-4,
    "betas": (0.9, 0.999),
    "weight_decay": 1e-4,
    "clip_grad": 0.25,
    "batch_size": 64,
    "warmup_steps": 10_000,
    "reward_scale": 0.001,
    "num_workers": 0,
    "device": "cpu",
    "deterministic_torch": False,
}
EVAL_SEED = 1_000_000  # seqrl's EvalConfig.seed: episode i of each target resets with EVAL_SEED + i
PATCHES = [
    "dt.trange: the training loop numbered 1..steps (step = updates done), so that CORL's "
    "`step % eval_every == 0` evaluates after eval_every, 2 eval_every, ..., steps updates; between "
    "steps it checkpoints (and on resuming restores) the model, optimizer, scheduler and RNG states "
    "held in CORL's train() frame",
    "dt.eval_rollout: wrapped (CORL's function plays each episode); records each episode's target "
    "and skips CORL's extra evaluation at step == update_steps - 1",
]
SHIMS = [
    "gym: OldApiEnv over seqrl's Gymnasium v5 env (env_factory, episodes capped at max_episode_steps); "
    "get_dataset reads the `seqrl data export --tail-timeout` HDF5; get_normalized_score = seqrl's "
    "normalized_score / 100; env.seed(s) makes the next resets use seeds s, s+1, ...",
    "d4rl: empty module",
    "wandb: records what CORL logs (train_loss, learning_rate, eval/*) into the run folder",
]


# ----------------------------------------------------------------------------------------------
# Pure conversions: what CORL logs -> seqrl's records


def corl_logged_by_target(logged: dict[str, float]) -> dict[float, dict[str, float]]:
    """CORL's evaluation log rows (``eval/{target}_return_mean`` etc., as ``wandb.log`` got them,
    one dict per target or merged) by target: ``{3600.0: {"return_mean": ..., ...}}``.

    >>> corl_logged_by_target({"eval/3600.0_return_mean": 1.0, "eval/3600.0_normalized_score_std": 2.0})
    {3600.0: {'return_mean': 1.0, 'normalized_score_std': 2.0}}
    """
    out: dict[float, dict[str, float]] = {}
    for key, value in logged.items():
        if not key.startswith("eval/"):
            continue
        target, _, name = key[len("eval/"):].partition("_")
        out.setdefault(float(target), {})[name] = float(value)
    return out


def eval_record(env_id: str, step: int, episodes: list[dict[str, Any]], seconds: float = 0.0,
                corl_logged: dict[float, dict[str, float]] | None = None) -> dict[str, Any]:
    """One evaluation as seqrl's eval/step_XXXXXXXX.json holds it, from the episodes played.

    ``episodes``: one dict per episode in play order, with ``seed``, ``target_return``, ``return``
    (undiscounted, unscaled), ``length`` and ``terminated``. Summaries and normalized scores are
    seqrl's own (``seqrl.evaluation.rollout.summarize``, which calls ``normalized_score``).
    ``corl_logged`` (``corl_logged_by_target``) is kept beside them under ``corl_logged``, with
    ``corl_logged_max_abs_diff``: the largest difference between CORL's logged return and
    normalized-score means and stds and seqrl's summaries of the same episodes (float rounding
    only; CORL sums rewards scaled by its reward_scale and divides again).
    """
    from seqrl.evaluation.rollout import Rollouts, summarize

    lengths = np.asarray([int(e["length"]) for e in episodes], dtype=np.int64)
    rollouts = Rollouts(
        returns=np.asarray([float(e["return"]) for e in episodes], dtype=np.float64),
        lengths=lengths,
        terminated=np.asarray([bool(e["terminated"]) for e in episodes], dtype=bool),
        target_returns=np.asarray([float(e["target_return"]) for e in episodes], dtype=np.float64),
        seeds=[int(e["seed"]) for e in episodes],
        env_steps=int(lengths.sum()),
        seconds=float(seconds),
    )
    record = summarize(env_id, rollouts).to_dict()
    record["step"] = int(step)
    if corl_logged is not None:
        record["corl_logged"] = {format(t, "g"): values for t, values in corl_logged.items()}
        record["corl_logged_max_abs_diff"] = logged_difference(record["summaries"], corl_logged)
    return record


def logged_difference(summaries: list[dict[str, Any]], corl_logged: dict[float, dict[str, float]]) -> float:
    """The largest absolute difference between CORL's logged means/stds and seqrl's summaries; inf
    when a target is missing from either side."""
    pairs = {"return_mean": "return_mean", "return_std": "return_std",
             "normalized_score_mean": "normalized_mean", "normalized_score_std": "normalized_std"}
    by_target = {float(s["target_return"]): s for s in summaries}
    if set(by_target) != set(corl_logged):
        return math.inf
    diff = 0.0
    for target, logged in corl_logged.items():
        for corl_key, seqrl_key in pairs.items():
            if corl_key in logged and by_target[target][seqrl_key] is not None:
                diff = max(diff, abs(logged[corl_key] - by_target[target][seqrl_key]))
    return diff


def train_row(step: int, losses: list[float], learning_rate: float, corl_learning_rate: float,
              steps_per_s: float | None) -> dict[str, Any]:
    """A metrics.jsonl training row (seqrl's ``{"step", "kind": "train", "loss", "learning_rate",
    "steps_per_s"}``) from CORL's logged losses since the last row, the last one being ``step``'s.

    ``loss``: CORL's ``train_loss`` at ``step`` (seqrl logs the loss of the step it logs at);
    ``loss_mean``: the mean over the steps since the last row. ``learning_rate``: the rate the
    update at ``step`` used, as seqrl logs it; ``corl_learning_rate``: what CORL logged at
    ``step`` (``scheduler.get_last_lr()`` after ``scheduler.step()``: the next update's rate).

    >>> train_row(2, [0.5, 0.25], 1e-8, 2e-8, None)["loss_mean"]
    0.375
    """
    row = {"step": int(step), "kind": "train", "loss": float(losses[-1]), "loss_mean": float(np.mean(losses)),
           "learning_rate": float(learning_rate), "corl_learning_rate": float(corl_learning_rate)}
    if steps_per_s is not None:
        row["steps_per_s"] = float(steps_per_s)
    return row


def eval_row(record: dict[str, Any]) -> dict[str, Any]:
    """The metrics.jsonl evaluation row seqrl writes for an evaluation (``EvalResult.metrics``)."""
    from seqrl.evaluation.rollout import EvalResult

    result = EvalResult(record["env_id"], record["summaries"], record["episodes"], record["env_steps"], record["seconds"])
    return {"step": record["step"], "kind": "eval", **result.metrics()}


def eval_path(out: Path, step: int) -> Path:
    return Path(out) / "eval" / f"step_{int(step):08d}.json"


# ----------------------------------------------------------------------------------------------
# The recorder: what the shims see, written as a run folder


class RunRecorder:
    """Collects what CORL logs and what the environment shim sees, and writes the run's files."""

    def __init__(self, out: Path, env_id: str, steps: int, eval_every: int, targets: tuple[float, ...],
                 initial_learning_rate: float, log_every: int = 100, verbose: bool = True):
        self.out, self.env_id, self.steps, self.eval_every = Path(out), env_id, steps, eval_every
        self.targets, self.log_every, self.verbose = tuple(float(t) for t in targets), log_every, verbose
        self.corl_config: dict[str, Any] | None = None
        self.step = 0  # the last training step CORL logged
        self.losses: list[float] = []
        self.lr_used = initial_learning_rate  # the rate of the next update (CORL's LambdaLR at 0)
        self.episodes: list[dict[str, Any]] = []  # this evaluation's
        self.logged: dict[str, float] = {}  # CORL's eval/ logs at this evaluation
        self.episode: dict[str, Any] | None = None  # the one playing
        self.target: float | None = None
        self.eval_started: float | None = None
        self.mark: float | None = None  # the end of the last timed training interval
        self.train_seconds = self.eval_seconds = 0.0
        self.block_seconds, self.block_steps = 0.0, 0
        self.evaluations: list[dict[str, Any]] = []
        self.metrics = None

    # -- files ---------------------------------------------------------------------------------
    def open(self) -> None:
        (self.out / "eval").mkdir(parents=True, exist_ok=True)
        self.metrics = open(self.out / "metrics.jsonl", "a", buffering=1)

    def close(self) -> None:
        if self.metrics is not None:
            self.metrics.close()
            self.metrics = None

    def _write_row(self, row: dict[str, Any]) -> None:
        if self.metrics is not None:
            self.metrics.write(json.dumps(row) + "\n")

    def say(self, text: str) -> None:
        if self.verbose:
            print(text, flush=True)

    # -- checkpoints ---------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps of the recorder, between two training steps (not within an
        evaluation); ``metrics_bytes``: metrics.jsonl's length, flushed."""
        if self.episodes or self.logged or self.episode is not None or self.eval_started is not None:
            raise RuntimeError("a checkpoint in the middle of an evaluation")
        size = None
        if self.metrics is not None:
            self.metrics.flush()
            size = os.fstat(self.metrics.fileno()).st_size
        return {"step": self.step, "losses": list(self.losses), "lr_used": self.lr_used,
                "train_seconds": self.train_seconds, "eval_seconds": self.eval_seconds,
                "block_seconds": self.block_seconds, "block_steps": self.block_steps,
                "evaluations": list(self.evaluations), "metrics_bytes": size}

    def restore(self, state: dict[str, Any]) -> None:
        """Take over ``state`` (``state()``'s), as training goes on from its step; the next step's
        interval is timed from now."""
        self.step, self.losses, self.lr_used = int(state["step"]), [float(x) for x in state["losses"]], float(state["lr_used"])
        self.train_seconds, self.eval_seconds = float(state["train_seconds"]), float(state["eval_seconds"])
        self.block_seconds, self.block_steps = float(state["block_seconds"]), int(state["block_steps"])
        self.evaluations = list(state["evaluations"])
        self.mark = time.perf_counter()

    # -- wandb ---------------------------------------------------------------------------------
    def init(self, config: dict[str, Any]) -> None:
        self.corl_config = config

    def log(self, data: dict[str, Any], step: int | None = None) -> None:
        if "train_loss" in data:
            self._train(int(step), float(data["train_loss"]), float(data["learning_rate"]))
        elif any(k.startswith("eval/") for k in data):
            if self.scheduled(int(step)):
                self.logged.update({k: float(v) for k, v in data.items()})
                if len(corl_logged_by_target(self.logged)) == len(self.targets):
                    self._finish_evaluation(int(step))

    def _train(self, step: int, loss: float, corl_lr: float) -> None:
        now = time.perf_counter()
        if self.mark is not None:  # the first step's interval holds CORL's dataset loading: untimed
            self.block_seconds += now - self.mark
            self.block_steps += 1
            self.train_seconds += now - self.mark
        self.mark = now
        self.step = step
        self.losses.append(loss)
        lr_used, self.lr_used = self.lr_used, corl_lr
        if step % self.log_every == 0 or step == self.steps:
            rate = self.block_steps / self.block_seconds if self.block_seconds > 0 else None
            row = train_row(step, self.losses, lr_used, corl_lr, rate)
            self._write_row(row)
            if step % (self.log_every * 10) == 0 or step == self.steps:
                self.say(f"step {step}: loss {row['loss']:.4f} (mean {row['loss_mean']:.4f}), lr {lr_used:.3g}"
                         + (f", {rate:.2f} steps/s" if rate else ""))
            self.losses, self.block_seconds, self.block_steps = [], 0.0, 0

    def scheduled(self, step: int) -> bool:
        """Whether seqrl's schedule evaluates after ``step`` updates."""
        return step > 0 and step % self.eval_every == 0

    # -- evaluation episodes -------------------------------------------------------------------
    def rollout_begins(self, target: float) -> None:
        if self.eval_started is None:
            self.eval_started = time.perf_counter()
        self.target = float(target)

    def rollout_ends(self, corl_return: float, corl_length: float) -> None:
        episode = self.episode
        if episode is None:
            raise RuntimeError("CORL's eval_rollout returned without the environment shim seeing an episode")
        if not episode["done"]:
            # CORL's loop stops at its episode_len; the env's cap (max_episode_steps <= episode_len) is
            # meant to end every episode first
            episode["truncated"] = True
        if int(corl_length) != episode["length"]:
            raise RuntimeError(f"CORL counted {corl_length} steps, the environment {episode['length']}")
        self.episodes.append({"seed": episode["seed"], "target_return": self.target, "return": episode["return"],
                              "length": episode["length"], "terminated": episode["terminated"],
                              "corl_return": float(corl_return)})
        self.episode = None

    def env_reset(self, seed: int | None) -> None:
        self.episode = {"seed": seed, "return": 0.0, "length": 0, "terminated": False, "truncated": False, "done": False}

    def env_step(self, reward: float, terminated: bool, truncated: bool) -> None:
        if self.episode is None:
            return
        self.episode["return"] += float(reward)
        self.episode["length"] += 1
        self.episode["terminated"] = bool(terminated)
        self.episode["truncated"] = bool(truncated)
        self.episode["done"] = bool(terminated or truncated)

    def _finish_evaluation(self, step: int) -> None:
        seconds = time.perf_counter() - (self.eval_started or time.perf_counter())
        corl_logged = corl_logged_by_target(self.logged)
        record = eval_record(self.env_id, step, self.episodes, seconds, corl_logged)
        from seqrl.utils.io import atomic_write_json

        atomic_write_json(eval_path(self.out, step), record)
        self._write_row(eval_row(record))
        self.evaluations.append({"step": step, "summaries": record["summaries"]})
        self.eval_seconds += seconds
        parts = [f"target {s['target_return']:g}: {s['normalized_mean']:.1f} (length {s['length_mean']:.0f})"
                 for s in record["summaries"]]
        self.say(f"step {step}: evaluated {len(self.episodes)} episodes in {seconds:.1f} s; " + "; ".join(parts)
                 + f" (CORL's logged means differ by {record['corl_logged_max_abs_diff']:.2g})")
        self.episodes, self.logged, self.eval_started = [], {}, None
        self.mark = time.perf_counter()  # the evaluation's time is not training time


# ----------------------------------------------------------------------------------------------
# Shims: gym (old API over Gymnasium), d4rl, wandb


def read_d4rl_arrays(path: str | Path) -> dict[str, np.ndarray]:
    """D4RL's ``get_dataset()`` of a D4RL-layout HDF5 file: its flat arrays as numpy arrays."""
    import h5py

    with h5py.File(path, "r") as f:
        out = {key: f[key][()] for key in ("observations", "actions", "rewards", "terminals", "timeouts")}
        if "next_observations" in f:
            out["next_observations"] = f["next_observations"][()]
    out["terminals"], out["timeouts"] = out["terminals"].astype(bool), out["timeouts"].astype(bool)
    return out


def make_gym_shim(envs: dict[str, dict[str, Any]], recorder: RunRecorder | None) -> types.ModuleType:
    """A ``gym`` module with the parts of gym 0.23 CORL's dt.py calls. ``envs``: for each name
    CORL may pass to ``gym.make`` (its ``env_name``), ``{"env_id", "hdf5", "max_episode_steps"}``."""
    gym = types.ModuleType("gym")
    gym.__doc__ = "seqrl's stand-in for gym 0.23 (research/conditioning/corl_dt.py)"

    class Env:
        """Old gym's base class (CORL's annotations name it)."""

    class OldApiEnv(Env):
        def __init__(self, name: str, env_id: str, hdf5: str | None, max_episode_steps: int):
            self.name, self.env_id, self.hdf5, self.max_episode_steps = name, env_id, hdf5, max_episode_steps
            self._env = None
            self._next_seed: int | None = None

        @property
        def env(self):
            if self._env is None:
                from seqrl.envs.make import env_factory

                self._env = env_factory(self.env_id, max_episode_steps=self.max_episode_steps)()
            return self._env

        @property
        def observation_space(self):
            return self.env.observation_space

        @property
        def action_space(self):
            return self.env.action_space

        def seed(self, seed=None):
            self._next_seed = None if seed is None else int(seed)
            return [seed]

        def reset(self):
            seed = self._next_seed
            if seed is not None:
                self._next_seed = seed + 1
            obs, _ = self.env.reset(seed=seed)
            if recorder is not None:
                recorder.env_reset(seed)
            return obs

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(np.asarray(action))
            if recorder is not None:
                recorder.env_step(reward, terminated, truncated)
            info = dict(info)
            if truncated and not terminated:
                info["TimeLimit.truncated"] = True
            return obs, float(reward), bool(terminated or truncated), info

        def get_dataset(self):
            if self.hdf5 is None:
                raise RuntimeError(f"{self.name}: no HDF5 file given")
            return read_d4rl_arrays(self.hdf5)

        def get_normalized_score(self, returns):
            from seqrl.envs.scores import normalized_score

            score = normalized_score(self.env_id, np.asarray(returns, dtype=np.float64))
            if score is None:
                raise ValueError(f"{self.env_id}: seqrl has no reference scores")
            return score / 100.0

        def close(self):
            if self._env is not None:
                self._env.close()

    class Wrapper(Env):
        def __init__(self, env):
            self.env = env

        def __getattr__(self, name):  # old gym's wrappers forward what they do not define
            if name == "env":
                raise AttributeError(name)
            return getattr(self.env, name)

        def reset(self):
            return self.env.reset()

        def step(self, action):
            return self.env.step(action)

    class TransformObservation(Wrapper):
        def __init__(self, env, f):
            super().__init__(env)
            self.f = f

        def reset(self):
            return self.f(self.env.reset())

        def step(self, action):
            obs, reward, done, info = self.env.step(action)
            return self.f(obs), reward, done, info

    class TransformReward(Wrapper):
        def __init__(self, env, f):
            super().__init__(env)
            self.f = f

        def step(self, action):
            obs, reward, done, info = self.env.step(action)
            return obs, self.f(reward), done, info

    def make(name, **kwargs):
        if name not in envs:
            raise ValueError(f"gym shim: unknown environment '{name}' (known: {', '.join(envs)})")
        spec = envs[name]
        return OldApiEnv(name, spec["env_id"], spec.get("hdf5"), spec.get("max_episode_steps", 1000))

    wrappers = types.ModuleType("gym.wrappers")
    wrappers.Wrapper, wrappers.TransformObservation, wrappers.TransformReward = Wrapper, TransformObservation, TransformReward
    gym.Env, gym.Wrapper, gym.OldApiEnv, gym.make, gym.wrappers = Env, Wrapper, OldApiEnv, make, wrappers
    return gym


class FakeWandb(types.ModuleType):
    """``wandb`` as CORL's dt.py calls it: ``init(config=..., ...)``, ``run.save()``, ``log(data, step=)``."""

    def __init__(self, recorder: RunRecorder | None):
        super().__init__("wandb")
        self.recorder = recorder
        self.run = types.SimpleNamespace(save=lambda *a, **k: None, id=None)
        self.calls: list[tuple[dict[str, Any], int | None]] = []  # without a recorder: what was logged

    def init(self, config=None, **kwargs):
        self.run.id = kwargs.get("id")
        if self.recorder is not None:
            self.recorder.init(dict(config or {}))
        return self.run

    def log(self, data, step=None, **kwargs):
        if self.recorder is not None:
            self.recorder.log(dict(data), step)
        else:
            self.calls.append((dict(data), step))

    def finish(self, *args, **kwargs):
        pass


SHIMMED = ("gym", "gym.wrappers", "d4rl", "wandb", "corl_dt_reference")


def install_shims(envs: dict[str, dict[str, Any]], recorder: RunRecorder | None) -> dict[str, Any]:
    """Put the ``gym``, ``gym.wrappers``, ``d4rl`` and ``wandb`` stand-ins into ``sys.modules``;
    returns what those names held before, for ``restore_modules``."""
    saved = {name: sys.modules.get(name) for name in SHIMMED}
    gym = make_gym_shim(envs, recorder)
    sys.modules.update({"gym": gym, "gym.wrappers": gym.wrappers, "d4rl": types.ModuleType("d4rl"),
                        "wandb": FakeWandb(recorder)})
    return saved


def restore_modules(saved: dict[str, Any]) -> None:
    for name, module in saved.items():
        if module is None:
            sys.modules.pop(name, None)
        else:
            sys.modules[name] = module


def import_corl_dt(corl_dir: str | Path) -> types.ModuleType:
    """CORL's dt.py from its checkout, as module ``corl_dt_reference`` (shims installed first)."""
    path = Path(corl_dir) / CORL_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no CORL checkout there (research/conditioning/README.md says how to make one)")
    spec = importlib.util.spec_from_file_location("corl_dt_reference", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["corl_dt_reference"] = module
    spec.loader.exec_module(module)
    return module


def patch_corl(dt: types.ModuleType, recorder: RunRecorder, reward_scale: float,
               training_steps: TrainingSteps | None = None) -> None:
    """The two monkeypatches the module docstring describes (``PATCHES``); ``reward_scale``:
    CORL's config's, by which its rollouts scale targets and returns. ``training_steps``: what the
    training loop iterates over (None: ``range(1, steps + 1)``, without checkpoints)."""
    corl_trange = dt.trange
    quiet = not sys.stderr.isatty()

    def trange(*args, **kwargs):
        if kwargs.get("desc") == "Training":
            if training_steps is None:
                return range(1, int(args[0]) + 1)
            return training_steps.loop(int(args[0]))
        kwargs.setdefault("disable", quiet)
        return corl_trange(*args, **kwargs)

    corl_rollout = dt.eval_rollout

    def eval_rollout(model, env, target_return, device="cpu"):
        if not recorder.scheduled(recorder.step):
            return 0.0, 0.0  # CORL's `step == update_steps - 1` evaluation: not on seqrl's schedule
        recorder.rollout_begins(target_return / reward_scale)
        episode_return, episode_len = corl_rollout(model=model, env=env, target_return=target_return, device=device)
        recorder.rollout_ends(episode_return / reward_scale, episode_len)
        return episode_return, episode_len

    dt.trange, dt.eval_rollout = trange, eval_rollout


# ----------------------------------------------------------------------------------------------
# Checkpoints: CORL's training state, read from (and restored into) its train() frame

CHECKPOINT = "checkpoint"  # DIR/checkpoint/: tensors.safetensors + state.json
CHECKPOINT_TENSORS, CHECKPOINT_STATE = "tensors.safetensors", "state.json"
CHECKPOINT_FORMAT = 1
CORL_LOCALS = ("model", "optim", "scheduler", "trainloader_iter")  # in CORL's train() when it asks for a step


class CheckpointError(RuntimeError):
    pass


class Stopped(RuntimeError):
    """Raised by ``--stop-after STEP`` (a test's stand-in for a kill) after that step."""


def corl_objects(frame: types.FrameType) -> dict[str, Any]:
    """The training state CORL's ``train()`` holds in ``frame``'s locals (``CORL_LOCALS``), checked
    to be what the checkpoints assume: a torch module, optimizer and LR scheduler, and the
    DataLoader's single-process iterator over an iterable dataset."""
    import torch
    from torch.utils.data import IterableDataset
    from torch.utils.data.dataloader import _SingleProcessDataLoaderIter

    names = frame.f_locals
    missing = [n for n in CORL_LOCALS if n not in names]
    if frame.f_code.co_name != "train" or missing:
        raise CheckpointError(f"the training loop's caller is {frame.f_code.co_name}() without {missing or 'nothing'}: "
                              f"not CORL's train() with locals {', '.join(CORL_LOCALS)} (has dt.py changed?)")
    objects = {n: names[n] for n in CORL_LOCALS}
    kinds = {"model": torch.nn.Module, "optim": torch.optim.Optimizer,
             "scheduler": torch.optim.lr_scheduler.LRScheduler, "trainloader_iter": _SingleProcessDataLoaderIter}
    for name, kind in kinds.items():
        if not isinstance(objects[name], kind):
            raise CheckpointError(f"CORL's train(): {name} is a {type(objects[name]).__name__}, not a {kind.__name__}")
    if not isinstance(objects["trainloader_iter"]._dataset, IterableDataset):
        raise CheckpointError("CORL's dataset is no longer an IterableDataset: restoring the RNGs would not restore its draws")
    return objects


def capture_training(objects: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(tensors, plain data) of CORL's training state between two steps: model and optimizer,
    scheduler, the torch / numpy / Python global RNGs, the data iterator's batch count."""
    import random

    import torch

    from seqrl.training.checkpoint import optimizer_to_tensors

    tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in objects["model"].state_dict().items()}
    optimizer_tensors, optimizer_plain = optimizer_to_tensors(objects["optim"])
    tensors.update({k: v.detach().cpu().contiguous() for k, v in optimizer_tensors.items()})
    tensors["rng.torch"] = torch.get_rng_state()
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss = random.getstate()
    plain = {"optimizer": optimizer_plain, "scheduler": objects["scheduler"].state_dict(),
             "rng": {"numpy": [kind, [int(k) for k in keys], int(pos), int(has_gauss), float(cached)],
                     "python": [version, list(internal), gauss]},
             "data_loader": {"num_yielded": int(objects["trainloader_iter"]._num_yielded)}}
    return tensors, plain


def restore_training(objects: dict[str, Any], tensors: dict[str, Any], plain: dict[str, Any]) -> None:
    """Load ``capture_training``'s record into CORL's own objects, in place."""
    import random

    import torch

    from seqrl.training.checkpoint import optimizer_from_tensors

    prefix = "model."
    objects["model"].load_state_dict({k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)})
    optim = objects["optim"]
    template = [dict(group) for group in optim.param_groups]
    optimizer_from_tensors(optim, tensors, plain["optimizer"])
    for group, before in zip(optim.param_groups, template):  # JSON keeps tuples (betas) as lists
        for key, value in before.items():
            if isinstance(value, tuple) and isinstance(group.get(key), list):
                group[key] = tuple(group[key])
    objects["scheduler"].load_state_dict(dict(plain["scheduler"]))
    torch.set_rng_state(tensors["rng.torch"])
    kind, keys, pos, has_gauss, cached = plain["rng"]["numpy"]
    np.random.set_state((kind, np.asarray(keys, dtype=np.uint32), int(pos), int(has_gauss), float(cached)))
    version, internal, gauss = plain["rng"]["python"]
    random.setstate((version, tuple(internal), gauss))
    objects["trainloader_iter"]._num_yielded = int(plain["data_loader"]["num_yielded"])


def save_checkpoint(out: Path, tensors: dict[str, Any], state: dict[str, Any]) -> Path:
    """``out/checkpoint/`` with ``tensors`` and ``state``, written as ``out/.checkpoint.tmp`` and
    swapped into place whole (the previous one is deleted)."""
    import shutil

    from seqrl.utils.io import atomic_write_json, json_ready, replace_dir, save_safetensors

    out = Path(out)
    folder, tmp = out / CHECKPOINT, out / f".{CHECKPOINT}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_safetensors(tmp / CHECKPOINT_TENSORS, tensors)
    state = {**state, "format": CHECKPOINT_FORMAT, "sha256": {CHECKPOINT_TENSORS: file_sha256(tmp / CHECKPOINT_TENSORS)}}
    atomic_write_json(tmp / CHECKPOINT_STATE, json_ready(state))
    replace_dir(tmp, folder)
    return folder


def checkpoint_folders(out: Path) -> list[Path]:
    """Every checkpoint folder or leftover of one in ``out`` (the newest, a temporary one, the one
    ``replace_dir`` moves aside where it cannot swap)."""
    out = Path(out)
    return [p for p in (out / CHECKPOINT, out / f".{CHECKPOINT}.tmp", out / f".{CHECKPOINT}.old") if p.exists()]


def remove_checkpoints(out: Path) -> None:
    for folder in checkpoint_folders(out):
        shutil.rmtree(folder, ignore_errors=True)


def load_checkpoint(out: Path) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """(tensors, state) of ``out``'s checkpoint, checksum verified; None where there is none.
    ``out/.checkpoint.old`` stands in when ``out/checkpoint`` is missing (a kill between
    ``replace_dir``'s two renames where the system cannot swap folders)."""
    from safetensors.torch import load_file

    out = Path(out)
    for folder in (out / CHECKPOINT, out / f".{CHECKPOINT}.old"):
        if (folder / CHECKPOINT_STATE).exists():
            break
    else:
        return None
    try:
        state = json.loads((folder / CHECKPOINT_STATE).read_text())
        if file_sha256(folder / CHECKPOINT_TENSORS) != state["sha256"][CHECKPOINT_TENSORS]:
            raise CheckpointError(f"{folder / CHECKPOINT_TENSORS}: checksum mismatch with {CHECKPOINT_STATE} (corrupt)")
        tensors = load_file(str(folder / CHECKPOINT_TENSORS))
    except CheckpointError:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure is the checkpoint's
        raise CheckpointError(f"{folder}: unreadable checkpoint ({exc.__class__.__name__}: {exc}); "
                              "--fresh starts the run again") from None
    if state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{folder}: checkpoint format {state.get('format')}, this program reads {CHECKPOINT_FORMAT}")
    return tensors, state


def rewind_records(out: Path, step: int, metrics_bytes: int | None, eval_every: int) -> None:
    """Put ``out``'s records back as they were at a checkpoint of ``step``: metrics.jsonl cut to
    ``metrics_bytes`` (the rows written since are written again), evaluations after ``step``
    deleted; the evaluations up to it must be there."""
    out = Path(out)
    metrics = out / "metrics.jsonl"
    if metrics_bytes is not None:
        size = metrics.stat().st_size if metrics.exists() else -1
        if size < metrics_bytes:
            raise CheckpointError(f"{metrics}: {max(size, 0)} bytes, shorter than the {metrics_bytes} it had at the "
                                  f"checkpoint of step {step}; --fresh starts the run again")
        os.truncate(metrics, metrics_bytes)
    for path in sorted((out / "eval").glob("step_*.json")) if (out / "eval").exists() else []:
        if int(path.stem.split("_")[1]) > step:
            path.unlink()
    missing = [s for s in range(eval_every, step + 1, eval_every) if not eval_path(out, s).exists()]
    if missing:
        raise CheckpointError(f"{out}: the evaluations at steps {missing} are missing, the checkpoint of step {step} "
                              "follows them; --fresh starts the run again")


class TrainingSteps:
    """CORL's training loop's iterable (``dt.trange(update_steps, desc="Training")``): the steps
    1 .. steps, or from a checkpoint's step + 1; before handing out step k + 1 it writes a
    checkpoint of step k when k is a multiple of ``every`` (0: never) and k < steps.

    ``resume``: (tensors, state) of ``load_checkpoint``, restored into CORL's objects at the first
    request. ``meta``: what each checkpoint keeps besides the training state (the run's key,
    start, resumptions); ``seconds``: a callable giving the run's wall seconds so far, all
    sessions. ``stop_after``: raise ``Stopped`` after that step (and its checkpoint)."""

    def __init__(self, out: Path, steps: int, recorder: RunRecorder, every: int = 1000,
                 resume: tuple[dict[str, Any], dict[str, Any]] | None = None, meta: dict[str, Any] | None = None,
                 seconds=None, stop_after: int | None = None, save_weights: Path | None = None):
        self.out, self.steps, self.recorder, self.every = Path(out), int(steps), recorder, int(every)
        self.resume, self.meta, self.stop_after = resume, dict(meta or {}), stop_after
        self.seconds = seconds or (lambda: None)
        self.save_weights = save_weights
        self.saved: list[int] = []  # the steps checkpointed in this session

    def loop(self, steps: int):
        if steps != self.steps:
            raise ValueError(f"CORL's loop runs {steps} steps, the checkpoints were set up for {self.steps}")
        return self._steps()

    def _steps(self):
        objects = corl_objects(sys._getframe(1))  # the generator's caller: CORL's train(), at its first request
        start = 1
        if self.resume is not None:
            tensors, state = self.resume
            restore_training(objects, tensors, state["training"])
            self.recorder.restore(state["recorder"])
            start = int(state["step"]) + 1
            self.recorder.say(f"resumed from the checkpoint of step {start - 1}")
        for step in range(start, self.steps + 1):
            if step > start:
                self.after(step - 1, objects)
            yield step
        if self.save_weights is not None:
            from seqrl.utils.io import save_safetensors

            save_safetensors(self.save_weights, {k: v.detach().cpu().contiguous()
                                                 for k, v in objects["model"].state_dict().items()})

    def after(self, step: int, objects: dict[str, Any]) -> None:
        """Update ``step`` and its evaluation are done, the next not begun."""
        if self.every and step % self.every == 0 and step < self.steps:
            self.save(step, objects)
        if self.stop_after is not None and step >= self.stop_after:
            raise Stopped(f"stopped after step {step} (--stop-after)")

    def save(self, step: int, objects: dict[str, Any]) -> Path:
        tensors, training = capture_training(objects)
        state = {**self.meta, "step": step, "training": training, "recorder": self.recorder.state(),
                 "seconds": self.seconds(), "saved_at": datetime.now(UTC).isoformat(timespec="seconds")}
        folder = save_checkpoint(self.out, tensors, state)
        self.saved.append(step)
        return folder


# ----------------------------------------------------------------------------------------------
# Dataset, provenance, machine


def default_root() -> Path:
    return Path(os.environ.get("CONDITIONING_ROOT", DEFAULT_ROOT))


def dataset_stem(dataset: str) -> str:
    return Path(dataset).stem if dataset.endswith((".hdf5", ".h5")) else dataset


def ensure_export(dataset: str, hdf5: Path, log=print) -> Path:
    """``hdf5``, written by ``seqrl data export DATASET HDF5 --tail-timeout`` if missing; a dataset
    seqrl makes is made first (``seqrl data make NAME --if-missing``, which waits for another
    process making it) when the local store lacks it."""
    hdf5 = Path(hdf5)
    if hdf5.exists():
        return hdf5
    from seqrl.collection.datasets import makeable

    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    if dataset in makeable():
        log(f"seqrl data make {dataset} --if-missing")
        subprocess.run([sys.executable, "-m", "seqrl.cli", "data", "make", dataset, "--if-missing", "--no-progress"],
                       check=True, env=env)
    hdf5.parent.mkdir(parents=True, exist_ok=True)
    log(f"seqrl data export {dataset} {hdf5} --tail-timeout")
    subprocess.run([sys.executable, "-m", "seqrl.cli", "data", "export", dataset, str(hdf5), "--tail-timeout"],
                   check=True, env=env)
    return hdf5


def hdf5_env_id(hdf5: Path, dataset: str) -> str:
    """The environment of an exported dataset: its ``env_id`` attribute, else from its name."""
    import h5py

    with h5py.File(hdf5, "r") as f:
        env_id = f.attrs.get("env_id")
    if env_id:
        return str(env_id)
    from seqrl.setup import infer_env_id

    return infer_env_id(types.SimpleNamespace(env_id=None, name=dataset_stem(dataset)), None)


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def dataset_info(dataset: str, hdf5: Path, env_id: str) -> dict[str, Any]:
    """What run.json records of the data: the export's sha256, its size as CORL reads it (episodes
    split at terminals or timeouts), and for a dataset of seqrl's store its provenance and the
    store's ``files_fingerprint`` (research/campaign/datasets.py)."""
    arrays = read_d4rl_arrays(hdf5)
    flags = arrays["terminals"] | arrays["timeouts"]
    info: dict[str, Any] = {"name": dataset, "env_id": env_id, "hdf5": str(hdf5), "hdf5_sha256": file_sha256(hdf5),
                            "transitions": int(arrays["rewards"].shape[0]), "episodes_corl_reads": int(flags.sum()),
                            "unflagged_tail": int(arrays["rewards"].shape[0] - (np.flatnonzero(flags)[-1] + 1 if flags.any() else 0))}
    try:
        from seqrl.collection.datasets import makeable, read_provenance
        from seqrl.data.formats import minari_store_root, resolve_minari_id

        if dataset in makeable():
            dataset_id = resolve_minari_id(dataset)
            folder = minari_store_root() / dataset_id
            info["minari_id"] = dataset_id
            info["provenance"] = read_provenance(folder)
            info["files_fingerprint"] = store_fingerprint(folder)
    except Exception as exc:  # provenance is a record, never a reason to fail a run
        info["provenance_error"] = repr(exc)
    return info


def store_fingerprint(folder: Path) -> str | None:
    for module in ("research.campaign.datasets", "seqrl.experiments.dataset_report"):
        try:
            return importlib.import_module(module).files_fingerprint(folder)
        except (ImportError, AttributeError):
            continue
    return None


def corl_source(corl_dir: Path) -> dict[str, Any]:
    """Where CORL's dt.py comes from: the checkout's commit, the file's sha256, whether it was edited."""
    if not (corl_dir / CORL_FILE).is_file():
        raise FileNotFoundError(f"{corl_dir / CORL_FILE}: no CORL checkout there "
                                "(research/conditioning/README.md says how to make one)")
    def git(*args: str) -> str | None:
        try:
            return subprocess.run(["git", "-C", str(corl_dir), *args], capture_output=True, text=True,
                                  check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return None

    status = git("status", "--porcelain", "--", CORL_FILE)
    return {"repo": CORL_REPO, "dir": str(corl_dir), "commit": git("rev-parse", "HEAD"), "file": CORL_FILE,
            "file_sha256": file_sha256(corl_dir / CORL_FILE), "file_modified": None if status is None else bool(status)}


def machine() -> dict[str, Any]:
    model = None
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
                break
    except (OSError, subprocess.CalledProcessError):
        pass
    return {"cpu_model": model or platform.processor() or None, "cpus": os.cpu_count(), "platform": platform.platform()}


def versions() -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("torch", "numpy", "gymnasium", "mujoco", "pyrallis", "h5py", "seqrl"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


# ----------------------------------------------------------------------------------------------
# The run


def resume_key(seed: int, settings: dict[str, Any], source: dict[str, Any], dataset: dict[str, Any],
               libraries: dict[str, str | None]) -> dict[str, Any]:
    """What must be the same for a checkpoint to be resumed: the run's settings and seed, CORL's
    file, the data, and the libraries that compute the numbers."""
    from seqrl.utils.io import json_ready

    return json_ready({"program": PROGRAM, "seed": seed, "settings": settings, "corl_file_sha256": source["file_sha256"],
                       "hdf5_sha256": dataset["hdf5_sha256"],
                       "versions": {k: libraries.get(k) for k in ("python", "torch", "numpy", "gymnasium", "mujoco")}})


def key_differences(saved: dict[str, Any], now: dict[str, Any], prefix: str = "") -> list[str]:
    """The entries where two ``resume_key``s differ, as ``name: saved -> now``.

    >>> key_differences({"seed": 0, "settings": {"steps": 10}}, {"seed": 0, "settings": {"steps": 20}})
    ['settings.steps: 10 -> 20']
    """
    out = []
    for key in sorted(set(saved) | set(now)):
        a, b = saved.get(key), now.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += key_differences(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(f"{prefix}{key}: {a!r} -> {b!r}")
    return out


def run(dataset: str, seed: int, out: Path, steps: int = 20_000, eval_every: int = 2500, episodes: int = 20,
        corl_dir: Path | None = None, hdf5: Path | None = None, max_episode_steps: int = 1000,
        log_every: int = 100, threads: int = 1, verbose: bool = True, checkpoint_every: int = 1000,
        fresh: bool = False, stop_after: int | None = None, save_weights: bool = False) -> Path | None:
    """Train CORL's DT on ``dataset`` with seed ``seed`` into run folder ``out``; returns done.json's
    path, or None when the run was done already. An unfinished run with a checkpoint resumes from
    it (``fresh``: starts again instead). ``checkpoint_every``: steps between checkpoints (0:
    none). ``stop_after``: raise ``Stopped`` after that step, as a kill would stop the run there
    (tests). ``save_weights``: write the final model's state_dict to ``out/model.safetensors``."""
    out = Path(out)
    done = out / "done.json"
    if done.exists():
        remove_checkpoints(out)  # a kill between done.json and their removal
        if verbose:
            print(f"{done}: exists; run done already")
        return None
    if steps % eval_every:
        raise ValueError(f"--steps {steps} must be a multiple of --eval-every {eval_every}")
    if max_episode_steps > MAIN_TABLE["episode_len"]:
        raise ValueError(f"--max-episode-steps must be at most CORL's episode_len {MAIN_TABLE['episode_len']}")
    if checkpoint_every < 0:
        raise ValueError("--checkpoint-every must be 0 (no checkpoints) or more")
    corl_dir = Path(corl_dir or os.environ.get("CORL_DIR", DEFAULT_CORL_DIR))
    source = corl_source(corl_dir)  # fails before any work when the checkout is missing
    hdf5 = Path(hdf5) if hdf5 else default_root() / "data" / f"{dataset_stem(dataset)}.hdf5"
    say = print if verbose else (lambda *a, **k: None)
    ensure_export(dataset, hdf5, say)
    env_id = hdf5_env_id(hdf5, dataset)
    from seqrl.envs.scores import env_info

    info = env_info(env_id)
    if info is None:
        raise ValueError(f"{env_id}: seqrl has no target returns or reference scores for it")
    targets = tuple(info.target_returns)

    import torch

    from seqrl.utils.io import atomic_write_json

    torch.set_num_threads(threads)
    started, clock = datetime.now(UTC), time.perf_counter()
    settings = {"steps": steps, "eval_every": eval_every, "episodes_per_target": episodes,
                "target_returns": list(targets), "eval_seeds": [EVAL_SEED, EVAL_SEED + episodes - 1],
                "max_episode_steps": max_episode_steps, "precision": "fp32", "torch_threads": threads,
                "log_every": log_every, "main_table": _plain(MAIN_TABLE)}
    data, libraries = dataset_info(dataset, hdf5, env_id), versions()
    key = resume_key(seed, settings, source, data, libraries)
    out.mkdir(parents=True, exist_ok=True)
    resume = None if fresh else load_checkpoint(out)
    if resume is not None:
        state = resume[1]
        differences = key_differences(state["key"], key)
        if differences:
            raise CheckpointError(f"{out / CHECKPOINT}: a checkpoint of another run ({'; '.join(differences)}); "
                                  "--fresh starts this one from scratch")
        rewind_records(out, int(state["step"]), state["recorder"]["metrics_bytes"], eval_every)
        shutil.rmtree(out / f".{CHECKPOINT}.tmp", ignore_errors=True)
        meta = {"key": key, "started_at": state["started_at"],
                "resumed": [*state.get("resumed", []), {"at": started.isoformat(timespec="seconds"), "step": int(state["step"]),
                                                 "cpu_model": machine()["cpu_model"]}]}
        seconds_before = float(state["seconds"])
        say(f"{out}: resuming from its checkpoint of step {state['step']}")
    else:  # a fresh start
        remove_checkpoints(out)
        for old in sorted((out / "eval").glob("step_*.json")) if (out / "eval").exists() else []:
            old.unlink()
        (out / "metrics.jsonl").unlink(missing_ok=True)
        (out / "model.safetensors").unlink(missing_ok=True)
        meta = {"key": key, "started_at": started.isoformat(timespec="seconds"), "resumed": []}
        seconds_before = 0.0

    name = dataset_stem(dataset)
    recorder = RunRecorder(out, env_id, steps, eval_every, targets,
                           initial_learning_rate=MAIN_TABLE["learning_rate"] * min(1 / MAIN_TABLE["warmup_steps"], 1.0),
                           log_every=log_every, verbose=verbose)
    training = TrainingSteps(out, steps, recorder, every=checkpoint_every, resume=resume, meta=meta,
                             seconds=lambda: seconds_before + time.perf_counter() - clock, stop_after=stop_after,
                             save_weights=out / "model.safetensors" if save_weights else None)
    saved = install_shims({name: {"env_id": env_id, "hdf5": str(hdf5), "max_episode_steps": max_episode_steps}},
                          recorder)
    try:
        dt = import_corl_dt(corl_dir)
        config = dt.TrainConfig(
            **MAIN_TABLE, env_name=name, update_steps=steps, eval_every=eval_every, eval_episodes=episodes,
            target_returns=targets, eval_seed=EVAL_SEED, train_seed=seed, checkpoints_path=None,
            project="seqrl-conditioning", group="corl-dt", name="DT",
        )
        record: dict[str, Any] = {
            "program": PROGRAM, "corl": source, "dataset": data, "seed": seed,
            "settings": {**settings, "checkpoint_every": checkpoint_every},
            "corl_config": _plain(asdict(config)),
            "shims": SHIMS, "monkeypatches": PATCHES, "machine": machine(), "versions": libraries,
            "command": [Path(sys.argv[0]).name, *sys.argv[1:]], "started_at": meta["started_at"],
            "resumed": meta["resumed"],
        }
        atomic_write_json(out / "run.json", record)
        recorder.open()
        patch_corl(dt, recorder, config.reward_scale, training)
        # CORL's DataLoader asks for pinned memory, which a CPU-only torch warns it cannot give
        warnings.filterwarnings("ignore", message="'pin_memory' argument is set as true but no accelerator")
        say(f"CORL dt.py ({source['commit']}) on {name} ({env_id}), seed {seed}: {steps} steps, "
            f"evaluated every {eval_every} ({episodes} episodes per target {', '.join(f'{t:g}' for t in targets)})")
        dt.train.__wrapped__(config)
    finally:
        recorder.close()
        restore_modules(saved)
    missing = [s for s in range(eval_every, steps + 1, eval_every) if not eval_path(out, s).exists()]
    if missing:
        raise RuntimeError(f"CORL's training ended without the evaluations at steps {missing}")
    seconds = seconds_before + time.perf_counter() - clock
    record.update(seconds=seconds, train_seconds=recorder.train_seconds, eval_seconds=recorder.eval_seconds,
                  train_steps_per_s=(steps - 1) / recorder.train_seconds if recorder.train_seconds else None)
    atomic_write_json(out / "run.json", record)
    last = recorder.evaluations[-1]
    atomic_write_json(done, {"name": f"{name}/seed={seed}", "program": PROGRAM, "final_step": steps,
                             "finished_at": datetime.now(UTC).isoformat(timespec="seconds"), "seconds": seconds,
                             "summaries": last["summaries"], "corl_commit": source["commit"],
                             "resumed": len(meta["resumed"])})
    remove_checkpoints(out)
    say(f"wrote {done} ({seconds / 60:.1f} minutes)")
    return done


def _plain(settings: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in settings.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="a seqrl dataset name (hopper-medium-v5) or a dataset file")
    parser.add_argument("--seed", type=int, required=True, help="CORL's train_seed")
    parser.add_argument("--out", type=Path, required=True, help="the run folder")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--eval-every", type=int, default=2500)
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per target return")
    parser.add_argument("--max-episode-steps", type=int, default=1000)
    parser.add_argument("--log-every", type=int, default=100, help="metrics.jsonl's training rows (seqrl's train.log_every)")
    parser.add_argument("--corl-dir", type=Path, help=f"the CORL checkout (default $CORL_DIR or {DEFAULT_CORL_DIR})")
    parser.add_argument("--hdf5", type=Path, help="the export to read (default $CONDITIONING_ROOT/data/NAME.hdf5, "
                                                  f"CONDITIONING_ROOT defaulting to {DEFAULT_ROOT}); made if missing")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the main table's: 1)")
    parser.add_argument("--checkpoint-every", type=int, default=1000,
                        help="steps between checkpoints (DIR/checkpoint/, removed when the run is done; 0: none)")
    parser.add_argument("--fresh", action="store_true", help="start again from scratch even where a checkpoint exists")
    parser.add_argument("--save-weights", action="store_true", help="also write the final weights to DIR/model.safetensors")
    parser.add_argument("--stop-after", type=int, help=argparse.SUPPRESS)  # tests: stop as a kill would, after STEP
    args = parser.parse_args(argv)
    try:
        run(args.dataset, args.seed, args.out, steps=args.steps, eval_every=args.eval_every, episodes=args.episodes,
            corl_dir=args.corl_dir, hdf5=args.hdf5, max_episode_steps=args.max_episode_steps, log_every=args.log_every,
            threads=args.threads, checkpoint_every=args.checkpoint_every, fresh=args.fresh,
            stop_after=args.stop_after, save_weights=args.save_weights)
    except Stopped as exc:
        print(exc)
        return 3
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
