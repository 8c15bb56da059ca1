"""Stages of an Atari learning run: the learner's policy at one step, small enough to commit, from
which the run goes on on a machine that has lost its run folder.

A learning run takes longer than a working day of this machine's CPU, and its folder (checkpoint
and log) may not outlive the day. A stage keeps what the next day needs, in one file::

    training/atari/breakout_seed0/stages/stage_0001900000.safetensors

    policy.*         the PPO policy's tensors (float16; the shared features extractor once)
    history.step     (E,) int64    every episode the run finished so far: the learner step at its end,
    history.return   (E,) float64  its raw return,
    history.length   (E,) int64    its length
    metadata         game, seed, step, n_updates, cpu_seconds, wall_seconds, the run's config (JSON)

``seqrl atari learn GAME --run-dir NEW --continue-from STAGE`` starts a run folder at the stage's
step: the policy's weights are the stage's, the step count, the number of updates, the learning
rate and clip schedules and the CPU time go on from it, and the learning curve carries the
stage's history. What does not carry over, and so makes a continued run differ from one never
stopped: Adam's moments (they start again from zero), the episodes in progress (the copies start
new games, seeded with ``seed + step``), and the weights' rounding to float16. The log of the
continued run starts at the stage's step (its manifest's ``first_learner_step``).

The stages double as the snapshots a mixed dataset is remade from where the log is gone.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.data.dataset import DatasetError
from seqrl.utils.io import atomic_write_bytes, atomic_write_json, file_sha256, read_json, save_safetensors

FORMAT = "seqrl-atari-stage-v1"
HISTORY_FIELDS = ("step", "return", "length")
STAGE_NOTE = "stage.json"  # in a continued run's folder: the stage it started from
STAGE_COPY = "stage.safetensors"  # ... and a copy of it, so that the folder stands alone


class StageError(DatasetError):
    """A stage file that is not one, or does not fit the run it is asked to continue."""


@dataclass(frozen=True)
class Stage:
    path: Path
    sha256: str
    game: str
    seed: int
    step: int
    n_updates: int
    cpu_seconds: float
    wall_seconds: float
    config: dict[str, Any]
    policy: dict[str, Any]  # name -> float32 torch tensor
    history: dict[str, np.ndarray]

    def start_note(self) -> dict[str, Any]:
        """What a continued run's ``stage.json`` records."""
        return {"stage": self.path.name, "sha256": self.sha256, "step": self.step, "n_updates": self.n_updates,
                "cpu_seconds": self.cpu_seconds, "wall_seconds": self.wall_seconds,
                "episodes_before": int(len(self.history["step"]))}


def stage_name(step: int) -> str:
    return f"stage_{step:010d}.safetensors"


def empty_history() -> dict[str, np.ndarray]:
    return {"step": np.zeros(0, np.int64), "return": np.zeros(0, np.float64), "length": np.zeros(0, np.int64)}


def join_histories(*parts: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Episode histories one after the other.

    >>> join_histories({"step": np.array([5]), "return": np.array([1.0]), "length": np.array([5])},
    ...                {"step": np.array([9]), "return": np.array([2.0]), "length": np.array([4])})["step"].tolist()
    [5, 9]
    """
    return {f: np.concatenate([empty_history()[f], *(np.asarray(p[f]) for p in parts)]).astype(empty_history()[f].dtype)
            for f in HISTORY_FIELDS}


def write_stage(out_dir: str | os.PathLike, policy: dict[str, Any], history: dict[str, np.ndarray], *, game: str,
                seed: int, step: int, n_updates: int, cpu_seconds: float, wall_seconds: float,
                config: dict[str, Any]) -> Path:
    """``out_dir/stage_<step>.safetensors``; ``policy``: the policy's tensors (any float dtype)."""
    import torch

    tensors = {f"policy.{k}": v.detach().to(torch.float16) for k, v in policy.items()}
    tensors.update({f"history.{f}": torch.from_numpy(np.ascontiguousarray(history[f])) for f in HISTORY_FIELDS})
    metadata = {"format": FORMAT, "game": game, "seed": str(seed), "step": str(step), "n_updates": str(n_updates),
                "cpu_seconds": repr(float(cpu_seconds)), "wall_seconds": repr(float(wall_seconds)),
                "config": json.dumps(config, sort_keys=True)}
    path = Path(out_dir) / stage_name(step)
    save_safetensors(path, tensors, metadata)
    return path


def read_stage(path: str | os.PathLike) -> Stage:
    """The stage in ``path``; a StageError names the file when it is not one."""
    import torch
    from safetensors import safe_open

    path = Path(path)
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # safetensors raises several kinds for a file that is not one
        raise StageError(f"{path}: not a readable stage file ({exc.__class__.__name__}: {exc})") from None
    if meta.get("format") != FORMAT:
        raise StageError(f"{path}: not a {FORMAT} file (its metadata says format {meta.get('format')!r})")
    try:
        history = {f: tensors[f"history.{f}"].numpy() for f in HISTORY_FIELDS}
        return Stage(path=path, sha256=file_sha256(path), game=meta["game"], seed=int(meta["seed"]),
                     step=int(meta["step"]), n_updates=int(meta["n_updates"]), cpu_seconds=float(meta["cpu_seconds"]),
                     wall_seconds=float(meta["wall_seconds"]), config=json.loads(meta["config"]),
                     policy={k[len("policy."):]: v.to(torch.float32) for k, v in tensors.items() if k.startswith("policy.")},
                     history=join_histories(history))
    except (KeyError, ValueError) as exc:
        raise StageError(f"{path}: incomplete stage file ({exc.__class__.__name__}: {exc})") from None


def latest_stage(folder: str | os.PathLike) -> Path | None:
    """The stage of the highest step in ``folder`` (None if it has none)."""
    stages = sorted(Path(folder).glob("stage_*.safetensors"))
    return stages[-1] if stages else None


def note_start(run_dir: Path, stage: Stage) -> None:
    """Record in a new run folder the stage it continues (a copy of the file, and ``stage.json``)."""
    atomic_write_bytes(run_dir / STAGE_COPY, stage.path.read_bytes())
    atomic_write_json(run_dir / STAGE_NOTE, stage.start_note())


def run_start(run_dir: Path) -> Stage | None:
    """The stage a run folder continues (None for a run from scratch)."""
    if not (run_dir / STAGE_NOTE).exists():
        return None
    note = read_json(run_dir / STAGE_NOTE, StageError)
    stage = read_stage(run_dir / STAGE_COPY)
    if stage.sha256 != note.get("sha256"):
        raise StageError(f"{run_dir / STAGE_COPY}: not the stage {STAGE_NOTE} names (sha256 differs)")
    return stage
