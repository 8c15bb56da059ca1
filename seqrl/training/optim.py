"""Optimiser construction and the learning-rate schedule (a pure function of the step)."""

from __future__ import annotations

import math
from collections.abc import Collection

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


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig, carried: Collection[str] = ()) -> torch.optim.Optimizer:
    """AdamW with weight decay on matrices only, or LAMB with it on every parameter, as the ODT
    code builds LAMB over ``model.parameters()`` (main.py there). ``carried``: the names of the
    parameters a run took over from another model (``seqrl.training.transfer``), which learn at
    ``cfg.carried_lr_scale`` times the rate."""
    if cfg.optimizer == "lamb":
        groups = carried_groups(model, [{"params": list(model.parameters())}], carried, cfg.carried_lr_scale)
        return Lamb(groups, lr=cfg.learning_rate, betas=cfg.betas, eps=1e-8, weight_decay=cfg.weight_decay)
    groups = carried_groups(model, model.parameter_groups(cfg.weight_decay), carried, cfg.carried_lr_scale)
    # the fused kernel: one pass over each parameter (on the CPU about 3x faster than the
    # default foreach implementation, a few per cent of a DT training step); same update
    device = next(model.parameters()).device.type
    return torch.optim.AdamW(groups, lr=cfg.learning_rate, betas=cfg.betas, weight_decay=cfg.weight_decay,
                             fused=device in ("cpu", "cuda") or None)


def carried_groups(model: torch.nn.Module, groups: list[dict], carried: Collection[str],
                   lr_scale: float) -> list[dict]:
    """``groups`` each split into its new parameters and its carried-over ones, these with
    ``lr_scale`` (empty parts left out); ``groups`` as they are where nothing is carried over."""
    if not carried:
        return groups
    carried_ids = {id(p) for name, p in model.named_parameters() if name in carried}
    out = []
    for group in groups:
        new = [p for p in group["params"] if id(p) not in carried_ids]
        taken = [p for p in group["params"] if id(p) in carried_ids]
        out += [{**group, "params": params, "lr_scale": scale}
                for params, scale in ((new, 1.0), (taken, lr_scale)) if params]
    return out


def set_learning_rate(optimizer: torch.optim.Optimizer, lr: float) -> None:
    """``lr`` in every group, times the group's ``lr_scale`` where it has one (the carried-over
    parameters'), so that warm-up and schedule move every group in proportion."""
    for group in optimizer.param_groups:
        group["lr"] = lr * group.get("lr_scale", 1.0)
