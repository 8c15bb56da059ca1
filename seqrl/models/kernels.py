"""CPU kernels the GPT backbone (``gpt.py``) uses in place of torch's: a dropout whose random mask
is cheaper than torch's CPU ``bernoulli_``, and attention written out, for CPU training speed and
for inference whose result for one sequence does not depend on the rest of the batch. They
compute what torch's do (the dropout's keep probability is within 2^-17 of 1 - p;
``benchmarks/learning_ablation.py`` trains with and without them); on other devices torch's own
kernels run.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F


def dropout(x: torch.Tensor, p: float, training: bool = True) -> torch.Tensor:
    """``F.dropout``, with a cheaper random mask on the CPU.

    torch's CPU ``bernoulli_`` is slow (a fifth of a CPU training step went into it). Here each
    element gets 16 random bits, four elements per 64-bit draw from torch's generator (so
    ``torch.manual_seed`` makes it repeatable), and is kept where they are at or above a threshold:
    the keep probability is ``1 - round(p * 65536) / 65536``, within 2^-17 of ``1 - p``. Kept
    elements are scaled by ``1 / (1 - p)`` as by ``nn.Dropout``; eval mode is the identity. The
    mask is made by ``torch.ge(..., out=)`` in ``x``'s dtype: a bool mask would be converted by a
    slow scalar loop. Other devices use ``F.dropout``.
    """
    if not training or p == 0.0:
        return x
    if x.device.type != "cpu":
        return F.dropout(x, p, training=True)
    n = x.numel()
    bits = torch.empty((n + 3) // 4, dtype=torch.int64).random_(-(2**63), None).view(torch.int16)[:n]
    threshold = min(round(p * 65536), 65535) - 32768  # the int16 bits are uniform on [-32768, 32767]
    keep = torch.empty(x.shape, dtype=x.dtype)
    torch.ge(bits.view(x.shape), threshold, out=keep)
    return x * keep * (1.0 / (1.0 - p))


class Dropout(nn.Module):
    """``nn.Dropout`` by the cheaper ``dropout`` above (no parameters: checkpoints are unchanged)."""

    def __init__(self, p: float):
        super().__init__()
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return dropout(x, self.p, self.training)

    def extra_repr(self) -> str:
        return f"p={self.p}"


def attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, attn_mask: torch.Tensor | None,
              dropout_p: float) -> torch.Tensor:
    """softmax(q k^T / sqrt(d)) v with dropout on the probabilities, written out.

    For the CPU: in training, torch's CPU ``scaled_dot_product_attention`` has no fused kernel with
    dropout and falls back to a math path (bf16 upcast to fp32, ``bernoulli_`` dropout), and its
    fused kernel's backward is slower than this; in inference, its fused kernel's result for one
    sequence depends, in the last bits, on the other sequences of the batch when two threads share
    the work, while these batched products give every sequence the same bits whatever the batch
    (``seqrl.evaluation.agent.MIN_ROWS``). The softmax is taken in fp32. ``attn_mask`` (bool,
    True = may attend) or None (causal)."""
    if attn_mask is None:
        T = k.shape[-2]
        attn_mask = torch.ones(T, T, dtype=torch.bool, device=q.device).tril()
    bias = torch.zeros(attn_mask.shape, device=q.device).masked_fill_(~attn_mask, float("-inf"))
    # q, k, v are strided views of the qkv projection: the CPU bf16 batched matmul is several
    # times slower on those than on contiguous copies
    q, k, v = q.contiguous(), k.contiguous(), v.contiguous()
    att = (q @ k.transpose(-2, -1)) * (1.0 / math.sqrt(q.shape[-1])) + bias  # fp32 (B, nh, P, T)
    att = dropout(F.softmax(att, dim=-1), dropout_p)
    return att.to(v.dtype) @ v
