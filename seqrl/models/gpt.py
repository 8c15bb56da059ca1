"""A GPT backbone: pre-LayerNorm transformer blocks with causal self-attention.

It knows nothing about reinforcement learning: it maps a sequence of input embeddings to a
sequence of hidden states, each depending only on the inputs at or before its position. The
Decision Transformer (decision_transformer.py) wraps it with embeddings and heads.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from seqrl.models.config import GPTConfig
from seqrl.models.kernels import Dropout, attention

# one per seqrl.models.config.ACTIVATION_NAMES
ACTIVATIONS = {"relu": nn.ReLU, "gelu": nn.GELU, "gelu_new": lambda: nn.GELU(approximate="tanh")}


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
        written_out: bool = False,
    ) -> torch.Tensor:
        """Outputs (B, T, C), or (B, P, C) for the queries at ``query_positions`` (P,) only, which
        then need an explicit ``attn_mask`` (B or 1, 1, P, T). ``written_out``: attention by
        ``seqrl.models.kernels.attention`` instead of torch's fused kernel."""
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
        if written_out:
            y = attention(q, k, v, attn_mask, self.dropout if self.training else 0.0)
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
        written_out: bool = False,
    ) -> torch.Tensor:
        residual = x if query_positions is None else x[:, query_positions]
        x = residual + self.attn(self.ln_1(x), attn_mask, query_positions, written_out)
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
        # on the CPU, attention written out (seqrl.models.kernels) in training, where it is faster
        # than torch's, and for reads of chosen tokens (the evaluator's), where a sequence's result
        # is then the same bits whatever the rest of the batch (torch's fused kernel differs with
        # two threads) and, in bf16 at evaluation batch sizes, faster too
        written_out = x.device.type == "cpu" and (self.training or query_positions is not None)
        attn_mask = None if key_mask is None else causal_padding_mask(key_mask)
        blocks = self.blocks if query_positions is None else self.blocks[:-1]
        for block in blocks:
            x = block(x, attn_mask, written_out=written_out)
        if query_positions is not None:
            last_mask = causal_padding_mask(key_mask, query_positions, x.shape[1])
            x = self.blocks[-1](x, last_mask, query_positions, written_out)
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
