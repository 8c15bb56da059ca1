"""Optimiser construction and the learning-rate schedule (a pure function of the step)."""

from __future__ import annotations

import math

import torch

from seqrl.config import TrainConfig
from seqrl.training.lamb import Lamb


def learning_rate_at(step: int, cfg: TrainConfig) -> float:
    """Learning rate for update ``step`` (0-based).

    Linear warm-up over ``warmup_steps`` (the DT code's ``min((step + 1) / warmup, 1)``), then
    constant, or cosine decay to 10% of the base rate at ``cfg.steps`` (the minGPT/DT-Atari shape).

    >>> from seqrl.config import TrainConfig
    >>> learning_rate_at(0, TrainConfig(learning_rate=1.0, warmup_steps=4))
    0.25
    >>> learning_rate_at(10, TrainConfig(learning_rate=1.0, warmup_steps=4))
    1.0
    """
    warm = min((step + 1) / cfg.warmup_steps, 1.0) if cfg.warmup_steps > 0 else 1.0
    if cfg.lr_schedule == "constant" or step < cfg.warmup_steps:
        return cfg.learning_rate * warm
    progress = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.learning_rate * max(0.1, 0.5 * (1.0 + math.cos(math.pi * min(progress, 1.0))))


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    """AdamW with weight decay on matrices only, or LAMB with it on every parameter, as the ODT
    code builds LAMB over ``model.parameters()`` (main.py there)."""
    if cfg.optimizer == "lamb":
        return Lamb(model.parameters(), lr=cfg.learning_rate, betas=cfg.betas, eps=1e-8, weight_decay=cfg.weight_decay)
    groups = model.parameter_groups(cfg.weight_decay)
    # the fused kernel: one pass over each parameter (on the CPU about 3x faster than the
    # default foreach implementation, a few per cent of a DT training step); same update
    device = next(model.parameters()).device.type
    return torch.optim.AdamW(groups, lr=cfg.learning_rate, betas=cfg.betas, weight_decay=cfg.weight_decay,
                             fused=device in ("cpu", "cuda") or None)


def set_learning_rate(optimizer: torch.optim.Optimizer, lr: float) -> None:
    for group in optimizer.param_groups:
        group["lr"] = lr
