"""Hugging Face ``transformers`` Decision Transformer checkpoints <-> seqrl model folders.

A ``DecisionTransformerModel`` folder holds ``config.json`` and ``model.safetensors`` (or, from
older versions, ``pytorch_model.bin``, read here only with ``torch.load(weights_only=True)``, so
nothing is ever unpickled beyond plain tensors). Its architecture is seqrl's "RSA" Decision
Transformer with a deterministic tanh action head, except that GPT-2's position embedding at
position 0 is added to every token (the model passes ``position_ids`` of zeros): seqrl's
``position_embedding="constant"`` holds that one vector.

Weight names, ``transformers`` -> seqrl (GPT-2's ``Conv1D`` stores its weight as (in, out), the
transpose of ``nn.Linear``'s)::

    embed_timestep / embed_return / embed_state / embed_action / embed_ln   (same names)
    encoder.wpe.weight[0]            -> position                  (1, 1, C)
    encoder.h.{i}.ln_1 / ln_2        -> gpt.blocks.{i}.ln_1 / ln_2
    encoder.h.{i}.attn.c_attn        -> gpt.blocks.{i}.attn.qkv    (transposed)
    encoder.h.{i}.attn.c_proj        -> gpt.blocks.{i}.attn.proj   (transposed)
    encoder.h.{i}.mlp.c_fc / c_proj  -> gpt.blocks.{i}.mlp.fc / proj (transposed)
    encoder.ln_f                     -> gpt.ln_f
    predict_action.0                 -> action_head.linear         (then tanh)
    predict_state / predict_return   -> state_head / return_head

``encoder.wte`` (a one-word vocabulary the model never reads) and ``encoder.wpe`` beyond row 0
are unused by ``transformers``' forward pass and are not kept. An exported folder also holds
``seqrl.json`` (the seqrl model config and checkpoint info), so that exporting and importing back
gives the same seqrl checkpoint, bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from seqrl._version import __version__
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.training.checkpoint import CheckpointError, load_model, save_model
from seqrl.utils.io import read_json

SIDECAR = "seqrl.json"
# the context length of the published checkpoints (K = 20, as in the DT paper for MuJoCo, and
# DTConfig's default); transformers' config does not record it
DEFAULT_CONTEXT_LENGTH = DTConfig.context_length
ACTIVATIONS_FROM_HF = {"relu": "relu", "gelu": "gelu", "gelu_new": "gelu_new", "gelu_pytorch_tanh": "gelu_new"}
# transformers' DecisionTransformerConfig defaults, for keys an older config.json may leave out
HF_DEFAULTS = {
    "n_head": 1,
    "n_inner": None,
    "activation_function": "relu",
    "resid_pdrop": 0.1,
    "embd_pdrop": 0.1,
    "attn_pdrop": 0.1,
    "layer_norm_epsilon": 1e-5,
    "action_tanh": True,
    "n_positions": 1024,
    "scale_attn_weights": True,
    "scale_attn_by_inverse_layer_idx": False,
    "add_cross_attention": False,
}
# GPT-2 attention buffers that transformers versions before 4.31 saved with the weights
_LEGACY_BUFFERS = re.compile(r"^encoder\.h\.\d+\.attn\.(bias|masked_bias)$")


# ----------------------------------------------------------------------------------------------
# The weight map, shared by both directions


def weight_map(n_layer: int) -> list[tuple[str, str, bool]]:
    """(transformers name, seqrl name, transposed) for every tensor but the position vector."""
    same = ["embed_timestep.weight"] + [f"{m}.{p}" for m in ("embed_return", "embed_state", "embed_action", "embed_ln")
                                        for p in ("weight", "bias")]
    rows = [(name, name, False) for name in same]
    for i in range(n_layer):
        hf, sq = f"encoder.h.{i}.", f"gpt.blocks.{i}."
        for hf_part, sq_part, transposed in (
            ("ln_1", "ln_1", False),
            ("attn.c_attn", "attn.qkv", True),
            ("attn.c_proj", "attn.proj", True),
            ("ln_2", "ln_2", False),
            ("mlp.c_fc", "mlp.fc", True),
            ("mlp.c_proj", "mlp.proj", True),
        ):
            rows.append((f"{hf}{hf_part}.weight", f"{sq}{sq_part}.weight", transposed))
            rows.append((f"{hf}{hf_part}.bias", f"{sq}{sq_part}.bias", False))
    for p in ("weight", "bias"):
        rows.append((f"encoder.ln_f.{p}", f"gpt.ln_f.{p}", False))
        rows.append((f"predict_action.0.{p}", f"action_head.linear.{p}", False))
        rows.append((f"predict_state.{p}", f"state_head.{p}", False))
        rows.append((f"predict_return.{p}", f"return_head.{p}", False))
    return rows


# ----------------------------------------------------------------------------------------------
# Reading a transformers folder


def read_hf_config(folder: Path) -> dict[str, Any]:
    path = folder / "config.json"
    if not folder.is_dir():
        raise CheckpointError(f"{folder}: no such folder")
    if not path.exists():
        raise CheckpointError(f"{path}: missing (a Hugging Face model folder holds config.json and model.safetensors or pytorch_model.bin)")
    config = read_json(path, CheckpointError)
    if config.get("model_type") != "decision_transformer":
        raise CheckpointError(f"{path}: model_type is '{config.get('model_type')}', not 'decision_transformer'")
    for key in ("state_dim", "act_dim", "hidden_size", "n_layer", "max_ep_len"):
        if not isinstance(config.get(key), int):
            raise CheckpointError(f"{path}: '{key}' must be an integer, got {config.get(key)!r}")
    return {**HF_DEFAULTS, **config}


def read_hf_weights(folder: Path) -> dict[str, torch.Tensor]:
    safetensors_path, bin_path = folder / "model.safetensors", folder / "pytorch_model.bin"
    if safetensors_path.exists():
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        try:
            return load_file(str(safetensors_path))
        except (SafetensorError, OSError, ValueError) as exc:
            raise CheckpointError(f"{safetensors_path}: unreadable safetensors file ({exc})") from None
    if bin_path.exists():
        import pickle

        try:
            tensors = torch.load(bin_path, map_location="cpu", weights_only=True)
        except (pickle.UnpicklingError, RuntimeError, OSError, EOFError) as exc:
            message = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
            raise CheckpointError(f"{bin_path}: not a plain tensor file that loads with weights_only=True ({message})") from None
        if not isinstance(tensors, dict) or not all(isinstance(v, torch.Tensor) for v in tensors.values()):
            raise CheckpointError(f"{bin_path}: expected a mapping of names to tensors")
        return tensors
    if any(folder.glob("*.index.json")):
        raise CheckpointError(f"{folder}: sharded checkpoints are not supported (a Decision Transformer fits in one file)")
    raise CheckpointError(f"{folder}: holds neither model.safetensors nor pytorch_model.bin")


def dt_config_from_hf(hf: dict[str, Any], context_length: int, where: str) -> DTConfig:
    """The seqrl model config for a transformers config (checked for what seqrl cannot express)."""
    C = hf["hidden_size"]
    unsupported = {
        "action_tanh": (hf["action_tanh"], True),
        "scale_attn_weights": (hf["scale_attn_weights"], True),
        "scale_attn_by_inverse_layer_idx": (hf["scale_attn_by_inverse_layer_idx"], False),
        "add_cross_attention": (hf["add_cross_attention"], False),
    }
    for key, (value, supported) in unsupported.items():
        if bool(value) != supported:
            raise CheckpointError(f"{where}: '{key}': {value} is not supported (seqrl's Decision Transformer has {supported})")
    if hf["n_inner"] not in (None, 4 * C):
        raise CheckpointError(f"{where}: 'n_inner': {hf['n_inner']} is not supported (seqrl's MLP is 4 x hidden_size = {4 * C})")
    activation = ACTIVATIONS_FROM_HF.get(hf["activation_function"])
    if activation is None:
        raise CheckpointError(f"{where}: 'activation_function': '{hf['activation_function']}' is not supported "
                              f"(supported: {', '.join(ACTIVATIONS_FROM_HF)})")
    try:
        return DTConfig(
            observation_shape=(hf["state_dim"],),
            act_dim=hf["act_dim"],
            embed_dim=C,
            n_layer=hf["n_layer"],
            n_head=hf["n_head"],
            context_length=context_length,
            # seqrl has one dropout rate; it matters only when fine-tuning the imported model
            dropout=float(hf["resid_pdrop"]),
            activation=activation,
            timestep_table_size=hf["max_ep_len"],
            predict_state=True,
            predict_return=True,
            position_embedding="constant",
            layer_norm_eps=float(hf["layer_norm_epsilon"]),
        )
    except ValueError as exc:
        raise CheckpointError(f"{where}: {exc}") from None


def seqrl_tensors_from_hf(hf_tensors: dict[str, torch.Tensor], config: DTConfig, where: str) -> dict[str, torch.Tensor]:
    tensors = {k: v for k, v in hf_tensors.items() if not _LEGACY_BUFFERS.match(k)}
    unused = {"encoder.wte.weight", "encoder.wpe.weight"}
    rows = weight_map(config.n_layer)
    expected = {hf for hf, _, _ in rows} | unused
    missing = sorted(expected - set(tensors))
    unexpected = sorted(set(tensors) - expected)
    if missing:
        raise CheckpointError(f"{where}: missing tensor '{missing[0]}'")
    if unexpected:
        raise CheckpointError(f"{where}: unexpected tensor '{unexpected[0]}' (not part of a DecisionTransformerModel)")
    out = {}
    for hf, sq, transposed in rows:
        value = tensors[hf].float()
        out[sq] = (value.t() if transposed else value).contiguous().clone()
    position = tensors["encoder.wpe.weight"][:1].float().reshape(1, 1, -1).clone()
    if config.position_embedding == "constant":
        out["position"] = position
    elif torch.count_nonzero(position):
        raise CheckpointError(f"{where}: 'encoder.wpe.weight' row 0 is not zero, but the model config has no position embedding")
    if not config.predict_state:
        del out["state_head.weight"], out["state_head.bias"]
    if not config.predict_return:
        del out["return_head.weight"], out["return_head.bias"]
    return out


def model_from_hf(folder: str | os.PathLike, context_length: int | None = None) -> tuple[DecisionTransformer, dict, dict]:
    """The seqrl model for a transformers folder, its config.json, and the info of its seqrl.json
    (empty for folders that seqrl did not write)."""
    folder = Path(folder)
    hf_config = read_hf_config(folder)
    where = str(folder / "config.json")
    sidecar = _read_sidecar(folder)
    if sidecar.get("model"):
        from seqrl.config import ConfigError, from_dict

        try:
            config = from_dict(DTConfig, sidecar["model"], str(folder / SIDECAR), "model.", warn_renamed=False)
        except ConfigError as exc:
            raise CheckpointError(str(exc)) from None
        if context_length is not None:
            try:
                config = dataclasses.replace(config, context_length=context_length)
            except ValueError as exc:
                raise CheckpointError(f"{folder}: {exc}") from None
    else:
        config = dt_config_from_hf(hf_config, context_length or DEFAULT_CONTEXT_LENGTH, where)
    weights_where = str(next((p for p in (folder / "model.safetensors", folder / "pytorch_model.bin") if p.exists()), folder))
    tensors = seqrl_tensors_from_hf(read_hf_weights(folder), config, weights_where)
    model = DecisionTransformer(config)
    expected = model.state_dict()
    for name, value in tensors.items():
        if name not in expected:
            raise CheckpointError(f"{folder / SIDECAR}: its model config has no tensor '{name}'")
        if value.shape != expected[name].shape:
            raise CheckpointError(f"{weights_where}: tensor for '{name}' has shape {tuple(value.shape)}, "
                                  f"{where} needs {tuple(expected[name].shape)}")
    model.load_state_dict(tensors)
    return model.eval(), hf_config, sidecar.get("info", {})


def _read_sidecar(folder: Path) -> dict[str, Any]:
    path = folder / SIDECAR
    if not path.exists():
        return {}
    return read_json(path, CheckpointError)


# ----------------------------------------------------------------------------------------------
# Import


def load_state_stats(path: str | os.PathLike, state_dim: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``state_mean`` and ``state_std`` from a JSON file (as published models' cards give them)."""
    from seqrl.data.dataset import DatasetError

    path = Path(path)
    try:
        stats = json.loads(path.read_text())
        mean = np.asarray(stats["state_mean"], dtype=np.float32)
        std = np.asarray(stats["state_std"], dtype=np.float32)
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: needs JSON with 'state_mean' and 'state_std' lists ({exc.__class__.__name__})") from None
    for key, value in (("state_mean", mean), ("state_std", std)):
        if value.ndim != 1 or (state_dim is not None and value.shape[0] != state_dim):
            raise DatasetError(f"{path}: '{key}' has shape {value.shape}, the model takes {state_dim}-dimensional states")
        if not np.isfinite(value).all():
            raise DatasetError(f"{path}: '{key}' holds NaN or inf")
    if (std <= 0).any():
        raise DatasetError(f"{path}: 'state_std' must be positive")
    return mean, std


def import_hf_checkpoint(
    hf_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    env_id: str | None = None,
    state_mean: np.ndarray | None = None,
    state_std: np.ndarray | None = None,
    return_scale: float | None = None,
    target_returns: tuple[float, ...] | None = None,
    context_length: int | None = None,
    overwrite: bool = False,
) -> Path:
    """Convert a transformers ``DecisionTransformerModel`` folder into a seqrl model folder.

    ``seqrl eval OUT_DIR`` then works as on a native checkpoint. Unless given, the environment,
    state statistics, return scale and target returns come from the folder's ``seqrl.json`` (for
    folders seqrl exported), else the return scale and targets from seqrl's table for the
    environment; without state statistics the model sees raw observations.
    """
    from seqrl.envs import scores

    hf_dir, out_dir = Path(hf_dir), Path(out_dir)
    _check_out_dir(out_dir, overwrite)
    model, hf_config, saved = model_from_hf(hf_dir, context_length)
    env_id = env_id or saved.get("env_id")
    if env_id:
        _check_env_spaces(env_id, model.config, hf_dir)
    if state_mean is None and saved.get("state_mean") is not None:
        state_mean, state_std = saved["state_mean"], saved["state_std"]
    if (state_mean is None) != (state_std is None):
        raise CheckpointError("pass both state_mean and state_std, or neither")
    for name, value in (("state_mean", state_mean), ("state_std", state_std)):
        if value is not None and np.shape(value) != model.config.observation_shape:
            raise CheckpointError(f"{name} has shape {np.shape(value)}, the model in {hf_dir} takes states of shape "
                                  f"{model.config.observation_shape}")
    known = scores.env_info(env_id) if env_id else None
    if return_scale is None:
        return_scale = saved.get("return_scale") or (known.return_scale if known else 1000.0)
    if not target_returns:
        target_returns = saved.get("target_returns") or (known.target_returns if known else ())
    info = {
        **{k: v for k, v in saved.items() if k not in ("format_version", "seqrl_version", "model")},
        "env_id": env_id,
        "return_scale": float(return_scale),
        "state_mean": None if state_mean is None else np.asarray(state_mean, np.float32),
        "state_std": None if state_std is None else np.asarray(state_std, np.float32),
        "target_returns": [float(t) for t in target_returns],
        "hf_source": {"path": str(hf_dir), "config": hf_config},
    }
    return save_model(out_dir, model, info)


def _check_env_spaces(env_id: str, config: DTConfig, where: Path) -> None:
    import gymnasium as gym

    from seqrl.envs.make import env_factory

    env = env_factory(env_id)()
    try:
        obs_shape, space = tuple(env.observation_space.shape or ()), env.action_space
    finally:
        env.close()
    act_shape = tuple(space.shape) if isinstance(space, gym.spaces.Box) else None
    if obs_shape != config.observation_shape or act_shape != (config.act_dim,):
        raise CheckpointError(
            f"{where}: the model takes states of shape {config.observation_shape} and {config.act_dim} continuous "
            f"action dimensions; {env_id} has observations {obs_shape} and actions {act_shape or space}"
        )


def _check_out_dir(out_dir: Path, overwrite: bool) -> None:
    if out_dir.exists() and any(out_dir.iterdir()) and not overwrite:
        raise CheckpointError(f"{out_dir}: exists and is not empty (choose another folder, or pass --overwrite)")


# ----------------------------------------------------------------------------------------------
# Export


def check_exportable(config: DTConfig, where: str) -> None:
    problems = []
    if config.token_order != "RSA":
        problems.append(f"token_order '{config.token_order}' (transformers' model uses 'RSA')")
    if config.information_integration:
        problems.append("information_integration (transformers reads state/return predictions from the action token)")
    if config.action_head != "deterministic":
        problems.append(f"action_head '{config.action_head}' (transformers' model has a deterministic tanh head)")
    if len(config.observation_shape) != 1:
        problems.append(f"image observations {config.observation_shape} (transformers' model embeds vector states)")
    if config.position_embedding == "learned":
        problems.append("position_embedding 'learned' (transformers adds the same position vector to every token)")
    if not config.timestep_embedding:
        problems.append("timestep_embedding false (transformers' model always adds a timestep embedding)")
    if problems:
        raise CheckpointError(f"{where}: cannot export to the transformers format: {problems[0]}")


def hf_config_from_dt(config: DTConfig, base: dict[str, Any] | None = None) -> dict[str, Any]:
    """transformers ``DecisionTransformerConfig`` keyword arguments for a seqrl model config."""
    base = base or {}
    activation = {"relu": "relu", "gelu": "gelu", "gelu_new": "gelu_new"}[config.activation]
    keep_activation = ACTIVATIONS_FROM_HF.get(base.get("activation_function")) == config.activation
    return {
        "state_dim": config.observation_shape[0],
        "act_dim": config.act_dim,
        "hidden_size": config.embed_dim,
        "n_layer": config.n_layer,
        "n_head": config.n_head,
        "n_inner": None,
        "max_ep_len": config.timestep_table_size,
        "action_tanh": True,
        "activation_function": base["activation_function"] if keep_activation else activation,
        "layer_norm_epsilon": config.layer_norm_eps,
        "n_positions": int(base.get("n_positions", HF_DEFAULTS["n_positions"])),
        "resid_pdrop": base.get("resid_pdrop", config.dropout),
        "embd_pdrop": base.get("embd_pdrop", config.dropout),
        "attn_pdrop": base.get("attn_pdrop", config.dropout),
        # GPT-2's token ids mean nothing to a model without a vocabulary (and transformers warns)
        "bos_token_id": None,
        "eos_token_id": None,
    }


def hf_tensors_from_seqrl(model: DecisionTransformer, n_positions: int) -> dict[str, torch.Tensor]:
    config, state = model.config, {k: v.detach().cpu().float() for k, v in model.state_dict().items()}
    C = config.embed_dim
    zeros = {  # heads that transformers always has and the seqrl model lacks predict zeros
        "state_head.weight": torch.zeros(config.observation_shape[0], C), "state_head.bias": torch.zeros(config.observation_shape[0]),
        "return_head.weight": torch.zeros(1, C), "return_head.bias": torch.zeros(1),
    }
    out = {}
    for hf, sq, transposed in weight_map(config.n_layer):
        value = state.get(sq, zeros.get(sq))
        out[hf] = (value.t() if transposed else value).contiguous().clone()
    wpe = torch.zeros(n_positions, C)
    if config.position_embedding == "constant":
        wpe[0] = state["position"].reshape(C)
    out["encoder.wpe.weight"] = wpe
    out["encoder.wte.weight"] = torch.zeros(1, C)
    return out


def export_hf_checkpoint(checkpoint: str | os.PathLike, out_dir: str | os.PathLike, overwrite: bool = False) -> Path:
    """Write a seqrl checkpoint as a folder that ``DecisionTransformerModel.from_pretrained`` loads."""
    from seqrl.utils.extras import require

    transformers = require("transformers", "interop", "Export to the Hugging Face format")
    DecisionTransformerConfig, DecisionTransformerModel = (transformers.DecisionTransformerConfig,
                                                           transformers.DecisionTransformerModel)
    from seqrl.utils.io import json_ready

    checkpoint, out_dir = Path(checkpoint), Path(out_dir)
    if (checkpoint / "model" / "model.json").exists():
        checkpoint = checkpoint / "model"
    model, info = load_model(checkpoint)
    check_exportable(model.config, str(checkpoint / "model.json"))
    _check_out_dir(out_dir, overwrite)
    base = (info.get("hf_source") or {}).get("config")
    kwargs = hf_config_from_dt(model.config, base)
    hf_model = DecisionTransformerModel(DecisionTransformerConfig(**kwargs))
    hf_model.load_state_dict(hf_tensors_from_seqrl(model, kwargs["n_positions"]), strict=True)

    tmp = out_dir.with_name(f".{out_dir.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    hf_model.save_pretrained(str(tmp))
    sidecar = {
        "format_version": 1,
        "seqrl_version": __version__,
        "model": json_ready(dataclasses.asdict(model.config)),
        "info": json_ready({k: v for k, v in info.items() if k not in ("format_version", "seqrl_version", "model")}),
    }
    (tmp / SIDECAR).write_text(json.dumps(sidecar, indent=2, sort_keys=True) + "\n")
    (tmp / "README.md").write_text(_model_card(model.config, info))
    if out_dir.exists():
        shutil.rmtree(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    os.replace(tmp, out_dir)
    return out_dir


def _model_card(config: DTConfig, info: dict[str, Any]) -> str:
    def listed(value):
        return "not recorded" if value is None else json.dumps([round(float(v), 6) for v in np.asarray(value).ravel()])

    return (
        "---\nlibrary_name: transformers\ntags:\n- decision-transformer\n- reinforcement-learning\n- seqrl\n---\n\n"
        f"# Decision Transformer for {info.get('env_id') or 'an unrecorded environment'}\n\n"
        f"Exported by seqrl {__version__}. Load with `transformers.DecisionTransformerModel.from_pretrained`, "
        f"or back into seqrl with `seqrl import-hf`.\n\n"
        f"- dataset: {info.get('dataset') or 'not recorded'}\n"
        f"- context length: {config.context_length} timesteps\n"
        f"- returns-to-go are divided by: {info.get('return_scale', 1000.0)}\n"
        f"- target returns: {info.get('target_returns') or 'not recorded'}\n"
        f"- state_mean: {listed(info.get('state_mean'))}\n"
        f"- state_std: {listed(info.get('state_std'))}\n\n"
        "States are normalised as (state - state_mean) / state_std before the model sees them.\n"
    )
