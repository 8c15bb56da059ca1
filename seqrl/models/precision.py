"""The precision a model runs in, for training (``train.precision``) and acting
(``eval.precision``) alike: bf16 is autocast over fp32 weights; fp32 is no context at all."""

from __future__ import annotations

import contextlib

import torch


def autocast(precision: str, device: torch.device):
    """The context to run the model's forward pass in, for ``precision`` "fp32" or "bf16"."""
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()
