"""The precision a model runs in, for training (``train.precision``) and acting
(``eval.precision``) alike: bf16 is autocast over fp32 weights; fp32 is no context at all."""

from __future__ import annotations

import contextlib

import torch


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` computes bf16 natively: a CUDA device of compute capability 8 or more, a
    CPU with AMX or AVX-512 BF16 instructions. Elsewhere bf16 autocast is emulated and far slower
    than fp32 (the DT paper's model on an AVX2-only AMD EPYC, one thread: 0.35 training steps/s in
    bf16 against 3.2 in fp32)."""
    if device.type == "cuda":
        return torch.cuda.get_device_capability(device)[0] >= 8
    return device.type == "cpu" and _cpu_has_native_bf16()


def _cpu_has_native_bf16() -> bool:
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line for line in f if line.startswith("flags")), "").split()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def resolve_train_precision(precision: str, device: torch.device) -> str:
    """``train.precision`` "auto": bf16 where ``device`` computes it natively, else fp32 (bf16
    training keeps the evaluation return: BENCHMARKS.md, bf16-quality); "fp32" and "bf16" as they are."""
    if precision != "auto":
        return precision
    return "bf16" if native_bf16(device) else "fp32"


def autocast(precision: str, device: torch.device):
    """The context to run the model's forward pass in, for ``precision`` "fp32" or "bf16"."""
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()
