"""Behaviour policies shipped with seqrl: SAC actors stored as small safetensors files.

Each actor file holds torch-layout MLP weights (``layers.{i}.weight``/``bias``) and its metadata
(observation/action sizes, log-std bounds, action scale, the training step it was saved at).
Inference is batched over a vector env and runs in torch, so making a dataset needs neither
JAX nor the SAC trainer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch


class ActorMLP(torch.nn.Module):
    """The SAC actor: ReLU MLP to (mean, log_std) of a tanh-squashed Gaussian."""

    def __init__(self, sizes: list[int], log_std_min: float, log_std_max: float):
        super().__init__()
        self.layers = torch.nn.ModuleList(torch.nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = obs
        for layer in self.layers[:-1]:
            x = torch.relu(layer(x))
        mean, log_std = self.layers[-1](x).chunk(2, dim=-1)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(log_std) + 1.0)
        return mean, log_std


@dataclass
class BehaviourPolicy:
    actor: ActorMLP
    metadata: dict[str, Any]
    action_scale: np.ndarray
    action_bias: np.ndarray

    @torch.no_grad()
    def act(self, obs: np.ndarray, generator: torch.Generator | None = None, deterministic: bool = False) -> np.ndarray:
        """Actions for a batch of observations (N, obs_dim), in the environment's action range."""
        mean, log_std = self.actor(torch.as_tensor(obs, dtype=torch.float32))
        if deterministic:
            action = torch.tanh(mean)
        else:
            noise = torch.randn(mean.shape, generator=generator)
            action = torch.tanh(mean + log_std.exp() * noise)
        return action.numpy() * self.action_scale + self.action_bias


def load_behaviour_policy(path: str | Path) -> BehaviourPolicy:
    from safetensors import safe_open

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such policy file")
    with safe_open(str(path), framework="pt") as f:
        meta = {k: json.loads(v) for k, v in (f.metadata() or {}).items()}
        tensors = {k: f.get_tensor(k).float() for k in f.keys()}
    n_layers = len([k for k in tensors if k.endswith(".weight")])
    sizes = [tensors["layers.0.weight"].shape[1]] + [tensors[f"layers.{i}.weight"].shape[0] for i in range(n_layers)]
    actor = ActorMLP(sizes, float(meta.get("log_std_min", -5.0)), float(meta.get("log_std_max", 2.0)))
    actor.load_state_dict(tensors)
    act_dim = sizes[-1] // 2
    scale = np.asarray(meta.get("action_scale", [1.0] * act_dim), dtype=np.float32)
    bias = np.asarray(meta.get("action_bias", [0.0] * act_dim), dtype=np.float32)
    return BehaviourPolicy(actor.eval(), meta, scale, bias)


def compress_actor_file(source: str | Path, target: str | Path, extra_metadata: dict[str, Any] | None = None) -> None:
    """Re-save an actor in float16 (half the bytes; the shipped file *is* the behaviour policy)."""
    from safetensors import safe_open

    from seqrl.utils.io import save_safetensors

    with safe_open(str(source), framework="pt") as f:
        meta = dict(f.metadata() or {})
        tensors = {k: f.get_tensor(k).to(torch.float16) for k in f.keys()}
    for key, value in (extra_metadata or {}).items():
        meta[key] = json.dumps(value)
    save_safetensors(target, tensors, meta)
