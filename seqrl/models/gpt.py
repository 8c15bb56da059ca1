"""A GPT backbone: pre-LayerNorm transformer blocks with causal self-attention.

It knows nothing about reinforcement learning: it maps a sequence of input embeddings to a
sequence of hidden states, each depending only on the inputs at or before its position. The
Decision Transformer (decision_transformer.py) wraps it with embeddings and heads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

ACTIVATIONS = {"relu": nn.ReLU, "gelu": nn.GELU, "gelu_new": lambda: nn.GELU(approximate="tanh")}


@dataclass(frozen=True)
class GPTConfig:
    n_layer: int = 3
    n_head: int = 1
    n_embd: int = 128
    dropout: float = 0.1
    activation: str = "relu"  # the DT code uses ReLU; GPT-2 uses gelu_new
    mlp_ratio: int = 4  # inner MLP size = mlp_ratio * n_embd
    layer_norm_eps: float = 1e-5

    def __post_init__(self):
        for key in ("n_layer", "n_head", "n_embd", "mlp_ratio"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.n_embd % self.n_head != 0:
            raise ValueError(f"n_head ({self.n_head}) must divide the embedding size ({self.n_embd})")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got '{self.activation}'")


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

    For CPU training: torch's CPU ``scaled_dot_product_attention`` has no fused kernel with dropout
    and falls back to a math path (bf16 upcast to fp32, ``bernoulli_`` dropout), and its fused
    kernel's backward is slower than this. The softmax is taken in fp32. ``attn_mask`` (bool,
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


class CausalSelfAttention(nn.Module):
    def __init__(self, config: GPTConfig):
        super().__init__()
        self.n_head = config.n_head
        self.dropout = config.dropout
        self.qkv = nn.Linear(config.n_embd, 3 * config.n_embd)
        self.proj = nn.Linear(config.n_embd, config.n_embd)
        self.resid_dropout = Dropout(config.dropout)

    def forward(
        self,
        x: torch.Tensor,
        attn_mask: torch.Tensor | None = None,
        query_positions: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Outputs (B, T, C), or (B, P, C) for the queries at ``query_positions`` (P,) only, which
        then need an explicit ``attn_mask`` (B or 1, 1, P, T)."""
        B, T, C = x.shape
        if query_positions is None:
            q, k, v = self.qkv(x).split(C, dim=2)
        else:
            # project queries only where they are needed; keys and values everywhere
            q = F.linear(x[:, query_positions], self.qkv.weight[:C], self.qkv.bias[:C])
            k, v = F.linear(x, self.qkv.weight[C:], self.qkv.bias[C:]).split(C, dim=2)
        P = q.shape[1]
        q = q.view(B, P, self.n_head, C // self.n_head).transpose(1, 2)  # (B, nh, P, hs)
        k = k.view(B, T, self.n_head, C // self.n_head).transpose(1, 2)  # (B, nh, T, hs)
        v = v.view(B, T, self.n_head, C // self.n_head).transpose(1, 2)  # (B, nh, T, hs)
        if self.training and x.device.type == "cpu":
            y = attention(q, k, v, attn_mask, self.dropout)
        else:
            y = F.scaled_dot_product_attention(
                q, k, v, attn_mask=attn_mask, dropout_p=self.dropout if self.training else 0.0, is_causal=attn_mask is None
            )
        y = y.transpose(1, 2).contiguous().view(B, P, C)  # (B, P, C)
        return self.resid_dropout(self.proj(y))


class MLP(nn.Module):
    def __init__(self, config: GPTConfig):
        super().__init__()
        self.fc = nn.Linear(config.n_embd, config.mlp_ratio * config.n_embd)
        self.act = ACTIVATIONS[config.activation]()
        self.proj = nn.Linear(config.mlp_ratio * config.n_embd, config.n_embd)
        self.dropout = Dropout(config.dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.dropout(self.proj(self.act(self.fc(x))))


class Block(nn.Module):
    def __init__(self, config: GPTConfig):
        super().__init__()
        self.ln_1 = nn.LayerNorm(config.n_embd, eps=config.layer_norm_eps)
        self.attn = CausalSelfAttention(config)
        self.ln_2 = nn.LayerNorm(config.n_embd, eps=config.layer_norm_eps)
        self.mlp = MLP(config)

    def forward(
        self,
        x: torch.Tensor,
        attn_mask: torch.Tensor | None = None,
        query_positions: torch.Tensor | None = None,
    ) -> torch.Tensor:
        residual = x if query_positions is None else x[:, query_positions]
        x = residual + self.attn(self.ln_1(x), attn_mask, query_positions)
        x = x + self.mlp(self.ln_2(x))
        return x


class GPT(nn.Module):
    def __init__(self, config: GPTConfig):
        super().__init__()
        self.config = config
        self.drop = Dropout(config.dropout)
        self.blocks = nn.ModuleList([Block(config) for _ in range(config.n_layer)])
        self.ln_f = nn.LayerNorm(config.n_embd, eps=config.layer_norm_eps)
        self.apply(_init_weights)

    def forward(
        self,
        x: torch.Tensor,
        key_mask: torch.Tensor | None = None,
        query_positions: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Hidden states (B, T, C) for input embeddings ``x`` (B, T, C).

        ``key_mask`` (B, T) marks real tokens; padded tokens are never attended to by any real
        token. ``None`` means all tokens are real and uses the fused causal kernel.

        ``query_positions`` (P,): return the hidden states of those positions only, (B, P, C).
        The last block then computes nothing for the other positions (no later layer reads
        them); the result equals the full forward's at those positions.
        """
        x = self.drop(x)
        attn_mask = None if key_mask is None else causal_padding_mask(key_mask)
        blocks = self.blocks if query_positions is None else self.blocks[:-1]
        for block in blocks:
            x = block(x, attn_mask)
        if query_positions is not None:
            last_mask = causal_padding_mask(key_mask, query_positions, x.shape[1])
            x = self.blocks[-1](x, last_mask, query_positions)
        return self.ln_f(x)


def causal_padding_mask(
    key_mask: torch.Tensor | None,
    query_positions: torch.Tensor | None = None,
    length: int | None = None,
) -> torch.Tensor:
    """Boolean attention mask (B, 1, P, T): query i sees key j iff j <= i and key j is real.

    Queries are all T positions, or those at ``query_positions`` (P,). Every query also sees
    itself, so that a padded query's softmax row is never empty (which would give NaN); padded
    outputs are discarded by the caller. ``key_mask=None`` (no padding) gives (1, 1, P, T).
    """
    T = key_mask.shape[1] if key_mask is not None else length
    device = key_mask.device if key_mask is not None else query_positions.device
    keys = torch.arange(T, device=device)
    queries = keys if query_positions is None else query_positions.to(device)
    causal = keys[None, :] <= queries[:, None]  # (P, T)
    if key_mask is None:
        return causal[None, None]  # (1, 1, P, T)
    itself = keys[None, :] == queries[:, None]  # (P, T)
    allowed = (causal & key_mask[:, None, :]) | itself  # (B, P, T)
    return allowed[:, None]  # (B, 1, P, T)


def _init_weights(module: nn.Module) -> None:
    # GPT-2 initialisation, as the transformers implementation the DT code builds on
    if isinstance(module, nn.Linear):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)
