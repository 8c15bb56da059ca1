"""Initialising a run from another run's model (``train.init_from``, ``seqrl train --init-from``).

Where the observation and action sizes agree, every tensor is copied. Where they differ (another
MuJoCo task), the transformer body is copied and the layers sized by the environment
(``ENV_LAYERS``: state and action embeddings, action and state heads) keep the fresh model's
initialisation, which the run's seed made. A body that differs (another embedding size, number of
layers or heads, a learned position table of another K) is a one-line error naming the first
tensor or setting that differs.

What was carried over is recorded as ``initialised_from`` in the run's model info (every
checkpoint's and the final ``model/model.json``), with the source folder and the digest of its
weights; a resumed run reads it back from its own checkpoint and never reads the source again.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from seqrl.config import ConfigError
from seqrl.models.decision_transformer import ENV_LAYERS, DecisionTransformer
from seqrl.models.multi_env import MultiEnvDecisionTransformer
from seqrl.training.checkpoint import CheckpointError, load_model
from seqrl.utils.io import file_sha256, read_json

OPTION = "train.init_from (--init-from)"
RECORD_KEY = "initialised_from"  # in the model info
# settings that change what the body computes without changing any tensor's shape
BODY_SETTINGS = ("n_head", "activation", "token_order")


@dataclass(frozen=True)
class CarryOver:
    """What a run took from the model it was initialised from."""

    source: str  # the model folder
    sha256: str  # of its model.safetensors
    carried: tuple[str, ...]  # state-dict names copied from it
    new: tuple[str, ...]  # state-dict names left as the fresh model made them
    left_out: tuple[str, ...] = ()  # the source's tensors this model has no place for (another action head)

    @property
    def body(self) -> tuple[str, ...]:
        """The carried-over tensors outside the environment's layers: what ``train.freeze_body_steps`` freezes."""
        return tuple(name for name in self.carried if not is_env_layer(name))

    def note(self) -> str:
        """One line: ``init from runs/a/model: 41 tensors carried over; new: embed_state, ...``."""
        every = "" if self.new else "all "
        line = f"init from {self.source}: {every}{len(self.carried)} tensors carried over"
        if self.new:
            line += f"; new: {', '.join(module_names(self.new))}"
        if self.left_out:
            line += f"; left out: {', '.join(module_names(self.left_out))}"
        return line

    def to_record(self) -> dict[str, Any]:
        return {"model": self.source, "sha256": self.sha256, "carried": list(self.carried), "new": list(self.new),
                "left_out": list(self.left_out)}

    @classmethod
    def from_record(cls, record: Any, where: str) -> CarryOver:
        try:
            return cls(str(record["model"]), str(record["sha256"]), tuple(record["carried"]), tuple(record["new"]),
                       tuple(record.get("left_out", ())))
        except (KeyError, TypeError, AttributeError):
            raise CheckpointError(f"{where}: '{RECORD_KEY}' must hold model, sha256, carried and new") from None


def is_env_layer(name: str) -> bool:
    return name.split(".", 1)[0] in ENV_LAYERS


def module_names(tensor_names: tuple[str, ...]) -> list[str]:
    """The top-level modules of ``tensor_names``, in order, each once."""
    return list(dict.fromkeys(name.split(".", 1)[0] for name in tensor_names))


def init_from(model: DecisionTransformer, path: str | Path) -> CarryOver:
    """Copy what ``model`` can take from the model at ``path`` (a run folder, a model folder or a
    ``checkpoints/step_*`` folder) into it; every problem is a one-line ConfigError naming the option."""
    folder = source_folder(path)
    try:
        source, _ = load_model(folder)
    except CheckpointError as exc:
        raise ConfigError(f"{OPTION} {path}: {exc}") from None
    if isinstance(source, MultiEnvDecisionTransformer):
        raise ConfigError(f"{OPTION} {path}: a model of several environments; name one of its members "
                          f"({source.member_folders(folder)})")
    carried, new, left_out = plan(model, source, folder)
    target = model.state_dict()
    with torch.no_grad():
        for name, value in source.state_dict().items():
            if name in carried:
                target[name].copy_(value)
    return CarryOver(str(folder), file_sha256(folder / "model.safetensors"), carried, new, left_out)


def source_folder(path: str | Path) -> Path:
    """The model folder ``path`` names: a run folder's ``model/``, or ``path`` itself."""
    path = Path(path)
    if (path / "model" / "model.json").exists():
        return path / "model"
    if (path / "model.json").exists():
        return path
    if (path / "checkpoints").is_dir():
        raise ConfigError(f"{OPTION} {path}: the run has no model/ yet; name one of its checkpoints/step_* folders")
    if not path.exists():
        raise ConfigError(f"{OPTION} {path}: no such run or model folder")
    raise ConfigError(f"{OPTION} {path}: not a run folder, model folder or checkpoints/step_* folder")


def plan(model: DecisionTransformer, source: DecisionTransformer,
         where: Path) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """The tensors (carried, new, left out) of ``model``'s state dict: the environment's layers are
    new where the observation or action sizes differ, or where the source has no such tensor;
    every other tensor must be the source's shape."""
    ours, theirs = model.state_dict(), source.state_dict()
    same_spaces = _spaces(model) == _spaces(source)
    carried, new = [], []
    for name, value in ours.items():
        has = name in theirs and theirs[name].shape == value.shape
        if is_env_layer(name):
            (carried if has and same_spaces else new).append(name)
        elif has:
            carried.append(name)
        else:
            shape = tuple(theirs[name].shape) if name in theirs else "absent"
            raise ConfigError(f"{OPTION} {where}: the transformer body differs: '{name}' is {tuple(value.shape)} "
                              f"in this run's model, {shape} in the source")
    for key in BODY_SETTINGS:
        mine, its = getattr(model.config, key), getattr(source.config, key)
        if mine != its:
            raise ConfigError(f"{OPTION} {where}: the transformer body differs: model.{key} is {mine!r} in this "
                              f"run's model, {its!r} in the source")
    return tuple(carried), tuple(new), tuple(name for name in theirs if name not in ours)


def _spaces(model: DecisionTransformer) -> tuple:
    config = model.config
    return config.observation_shape, config.act_dim, config.discrete_actions


def recorded_carry_over(checkpoint: Path) -> CarryOver:
    """What a run carried over when it began, as its training checkpoint ``checkpoint`` records it."""
    meta_path = checkpoint / "model.json"
    meta = read_json(meta_path, CheckpointError)
    if not isinstance(meta, dict) or RECORD_KEY not in meta:
        raise CheckpointError(f"{meta_path}: no '{RECORD_KEY}' record, though the run's config sets train.init_from")
    return CarryOver.from_record(meta[RECORD_KEY], str(meta_path))
