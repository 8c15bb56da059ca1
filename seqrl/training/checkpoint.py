"""Checkpoints: tensors in safetensors, everything else in JSON. Nothing is ever unpickled.

A model folder holds ``model.safetensors`` and ``model.json`` (the model config, state
normalisation, environment, dataset id, return scale and seqrl version). A training checkpoint
adds ``trainer.safetensors`` (optimiser moments, RNG states) and ``trainer.json`` (step, sampler
RNG, logger position). Folders are written under a temporary name and renamed into place, and
``latest.json`` names the newest complete one.

Crash safety (docs/reliability.md): every file is written to a temporary name, flushed to disk
and renamed; a step folder gets ``trainer.*`` only after its model files are in place, and
``latest.json`` is rewritten only after all four files exist. A process killed at any moment
therefore leaves ``latest.json`` naming a complete checkpoint (or no ``latest.json`` at all).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from seqrl._version import __version__
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.models.multi_env import MultiEnvConfig, MultiEnvDecisionTransformer
from seqrl.utils.io import atomic_write_json, file_sha256, json_ready, read_json, replace_dir, save_safetensors

FORMAT_VERSION = 1


SHA256_KEY = "sha256"  # {weights file name: hex digest}, in the JSON file beside the weights


class CheckpointError(ValueError):
    pass


def verify_checksums(folder: Path, meta: dict[str, Any], meta_path: Path) -> None:
    """Compare each weights file with the digest recorded when it was written (folders written
    before seqrl recorded digests have none, and are not checked)."""
    recorded = meta.get(SHA256_KEY, {})
    if not isinstance(recorded, dict):
        raise CheckpointError(f"{meta_path}: '{SHA256_KEY}' must map file names to digests")
    for name, expected in recorded.items():
        if file_sha256(folder / name) != expected:
            raise CheckpointError(f"{folder / name}: checksum mismatch with {meta_path.name} (the file is corrupt)")


def check_finite_tensors(tensors: dict[str, torch.Tensor], path: Path) -> None:
    for name, value in tensors.items():
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise CheckpointError(f"{path}: tensor '{name}' holds NaN or inf")


# ----------------------------------------------------------------------------------------------
# Model folders


def save_model(folder: str | os.PathLike, model: DecisionTransformer, info: dict[str, Any]) -> Path:
    """Write ``model.safetensors`` + ``model.json`` into ``folder`` (replacing it atomically)."""
    folder = Path(folder)
    tmp = folder.with_name(f".{folder.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    check_finite_tensors(tensors, folder / "model.safetensors")
    save_safetensors(tmp / "model.safetensors", tensors)
    meta = {
        "format_version": FORMAT_VERSION,
        "seqrl_version": __version__,
        "model": json_ready(dataclasses.asdict(model.config)),
        **json_ready(info),
        SHA256_KEY: {"model.safetensors": file_sha256(tmp / "model.safetensors")},
    }
    atomic_write_json(tmp / "model.json", meta)
    replace_dir(tmp, folder)
    return folder


def load_model(folder: str | os.PathLike, device: str | torch.device = "cpu") -> tuple[DecisionTransformer, dict]:
    """Load a model folder written by ``save_model``; every problem is a one-line CheckpointError."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    folder = Path(folder)
    meta_path, weights_path = folder / "model.json", folder / "model.safetensors"
    if not folder.is_dir():
        raise CheckpointError(f"{folder}: no such checkpoint folder")
    for p in (meta_path, weights_path):
        if not p.exists():
            raise CheckpointError(f"{p}: missing (a seqrl checkpoint folder holds model.json and model.safetensors)")
    meta = read_json(meta_path, CheckpointError)
    if "model" not in meta:
        raise CheckpointError(f"{meta_path}: missing key 'model'")
    config = model_config(meta["model"], meta_path)
    try:
        tensors = load_file(str(weights_path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{weights_path}: unreadable safetensors file ({exc})") from None
    model = DecisionTransformer(config) if isinstance(config, DTConfig) else MultiEnvDecisionTransformer(config)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing:
        raise CheckpointError(f"{weights_path}: missing tensor '{missing[0]}' for the model in {meta_path.name}")
    if unexpected:
        raise CheckpointError(f"{weights_path}: unexpected tensor '{unexpected[0]}' for the model in {meta_path.name}")
    for name, value in tensors.items():
        if value.shape != expected[name].shape:
            raise CheckpointError(
                f"{weights_path}: tensor '{name}' has shape {tuple(value.shape)}, the config in {meta_path.name} needs {tuple(expected[name].shape)}"
            )
    verify_checksums(folder, meta, meta_path)
    check_finite_tensors(tensors, weights_path)
    meta.pop(SHA256_KEY, None)
    model.load_state_dict(tensors)
    for key in ("state_mean", "state_std"):
        if meta.get(key) is not None:
            meta[key] = np.asarray(meta[key], dtype=np.float32)
    return model.to(device), meta


def model_config(data: Any, meta_path: Path) -> DTConfig | MultiEnvConfig:
    """A model.json's ``model`` entry: one DTConfig, or a ``members`` mapping of them (a model of
    several environments, ``seqrl.models.multi_env``)."""
    from seqrl.config import ConfigError, from_dict

    members = data.get("members") if isinstance(data, dict) else None
    if members is not None and not isinstance(members, dict):
        raise CheckpointError(f"{meta_path}: 'model.members' must map environment names to model configs")
    try:
        if members is None:
            return from_dict(DTConfig, data, str(meta_path), "model.", warn_renamed=False)
        configs = {name: from_dict(DTConfig, value, str(meta_path), f"model.members.{name}.", warn_renamed=False)
                   for name, value in members.items()}
    except ConfigError as exc:
        raise CheckpointError(str(exc)) from None
    try:
        return MultiEnvConfig(configs)
    except ValueError as exc:
        raise CheckpointError(f"{meta_path}: {exc}") from None


# ----------------------------------------------------------------------------------------------
# Training checkpoints


def save_training_checkpoint(
    root: str | os.PathLike,
    step: int,
    model: DecisionTransformer,
    model_info: dict[str, Any],
    tensors: dict[str, torch.Tensor],
    state: dict[str, Any],
    keep: int = 1,
) -> Path:
    """``root/step_XXXXXXXX/`` with the model folder files plus trainer state; then ``latest.json``;
    then all but the newest ``keep`` step folders are removed (``keep=0``: none is)."""
    root = Path(root)
    folder = root / f"step_{step:08d}"
    save_model(folder, model, model_info)
    tensors = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    save_safetensors(folder / "trainer.safetensors", tensors)
    digests = {SHA256_KEY: {"trainer.safetensors": file_sha256(folder / "trainer.safetensors")}}
    atomic_write_json(folder / "trainer.json", json_ready({"step": step, **state, **digests}))
    atomic_write_json(root / "latest.json", {"step": step, "folder": folder.name})
    steps = sorted(root.glob("step_*"))
    for old in steps[:-keep] if keep else []:
        if old.name != folder.name:
            shutil.rmtree(old, ignore_errors=True)
    return folder


def latest_training_checkpoint(root: str | os.PathLike) -> Path | None:
    root = Path(root)
    pointer = root / "latest.json"
    if not pointer.exists():
        return None
    try:
        name = json.loads(pointer.read_text())["folder"]
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{pointer}: corrupt checkpoint pointer ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(name, str) or not name.startswith("step_") or Path(name).name != name:
        raise CheckpointError(f"{pointer}: corrupt checkpoint pointer ('folder' must name a step_* folder, "
                              f"got {name!r})")
    folder = root / name
    for name in ("model.safetensors", "model.json", "trainer.safetensors", "trainer.json"):
        if not (folder / name).exists():
            raise CheckpointError(f"{folder / name}: missing from the latest checkpoint")
    return folder


def load_training_state(folder: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    from safetensors.torch import load_file

    try:
        tensors = load_file(str(folder / "trainer.safetensors"))
        state = json.loads((folder / "trainer.json").read_text())
    except Exception as exc:  # noqa: BLE001 - any failure is reported as the file's problem
        raise CheckpointError(f"{folder}: unreadable trainer state ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{folder / 'trainer.json'}: must hold a JSON object")
    verify_checksums(folder, state, folder / "trainer.json")
    state.pop(SHA256_KEY, None)
    return tensors, state


def optimizer_to_tensors(optimizer: torch.optim.Optimizer, prefix: str = "optimizer") -> tuple[dict, dict]:
    """Split an optimiser state dict into tensors (safetensors) and plain data (JSON)."""
    sd = optimizer.state_dict()
    tensors, plain_state = {}, {}
    for idx, entry in sd["state"].items():
        plain_state[str(idx)] = []
        for name, value in entry.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{prefix}.{idx}.{name}"] = value
                plain_state[str(idx)].append(name)
    return tensors, {"param_groups": sd["param_groups"], "state_keys": plain_state}


def optimizer_from_tensors(optimizer: torch.optim.Optimizer, tensors: dict, plain: dict, prefix: str = "optimizer"):
    params = [p for group in optimizer.param_groups for p in group["params"]]
    state = {}
    for idx, names in plain["state_keys"].items():
        state[int(idx)] = {name: tensors[f"{prefix}.{idx}.{name}"] for name in names}
        for name, value in state[int(idx)].items():
            # moments have their parameter's shape (a mismatch would fail only at the next step)
            if value.ndim > 0 and value.shape != params[int(idx)].shape:
                raise ValueError(f"tensor '{prefix}.{idx}.{name}' has shape {tuple(value.shape)}, "
                                 f"its parameter {tuple(params[int(idx)].shape)}")
    optimizer.load_state_dict({"state": state, "param_groups": plain["param_groups"]})
