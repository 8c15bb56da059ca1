"""learning-ablation: which difference made seqrl's DT learn slower than a reference DT.

Each arm trains on hopper-medium-v5 with the DT paper's gym model and optimiser (embedding 128,
3 layers, 1 head, K = 20, dropout 0.1, batch 64, AdamW lr 1e-4 with weight decay 1e-4, 1000
warm-up updates, clip 0.25, fp32, one thread) and reports its action MSE on fixed held-out
windows after 500 and 1000 updates: the loss gap to the reference shows by then, at a fraction of
the cost of the returns (the ``learning`` benchmark measures those).

The reference is ``ReferenceDT`` with ``reference_batches``: a DT written here to the
description of CORL's (corl-team/CORL, algorithms/offline/dt.py; no code copied): trajectories
drawn in proportion to their length, a uniform start, right padding with timesteps running on,
pre-LayerNorm blocks with GELU, every Linear and Embedding from N(0, 0.02), AdamW on every
parameter. The other arms are seqrl's ``DecisionTransformer`` with one difference changed at a
time, starting from the DT gym code's initialisation (``model.weight_init=original``, seqrl's
default before this benchmark existed).
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from unittest import mock

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from benchmarks.common import Goal, Result, Row

K, BATCH, RETURN_SCALE = 20, 64, 1000.0
SIZES = {
    "smoke": dict(transitions=2_000, checkpoints=(2, 4), val_batches=2, seeds=(0,), key_seeds=(0,)),
    "quick": dict(transitions=100_000, checkpoints=(100, 200), val_batches=4, seeds=(0,), key_seeds=(0,)),
    "full": dict(transitions=1_000_000, checkpoints=(500, 1000), val_batches=16, seeds=(0,), key_seeds=(0, 1)),
}


@dataclass(frozen=True)
class Arm:
    model: str  # "reference" or "seqrl"
    batches: str = "seqrl"  # "seqrl" (WindowSampler) or "reference"
    activation: str = "relu"
    weight_init: str = "original"  # seqrl models: "original", "normal", or "timestep" (only the table N(0, 0.02))
    fast_paths: bool = True  # seqrl models: last-block reads, CPU dropout and attention kernels
    qkv_init: str = "normal"  # reference model: "normal" or "xavier" (as nn.MultiheadAttention)
    key: bool = False  # run with every seed of the size's key_seeds


ARMS = {
    "reference DT (CORL-style batches, GELU, N(0, 0.02))": Arm("reference", "reference", "gelu", key=True),
    "reference DT, ReLU": Arm("reference", "reference", "relu"),
    "seqrl, DT gym initialisation (before)": Arm("seqrl", key=True),
    "seqrl, DT gym initialisation, CORL-style batches": Arm("seqrl", "reference"),
    "seqrl, DT gym initialisation, fast paths off": Arm("seqrl", fast_paths=False),
    "seqrl, GELU and N(0, 0.02) everywhere": Arm("seqrl", activation="gelu", weight_init="normal"),
    "seqrl, DT gym initialisation but timestep table N(0, 0.02)": Arm("seqrl", weight_init="timestep", key=True),
    "seqrl, N(0, 0.02) everywhere (the new default)": Arm("seqrl", weight_init="normal", key=True),
}


# ----------------------------------------------------------------------------------------------
# The reference DT


class ReferenceBlock(nn.Module):
    def __init__(self, width: int, activation: str, dropout: float = 0.1):
        super().__init__()
        self.ln_attention, self.ln_mlp = nn.LayerNorm(width), nn.LayerNorm(width)
        self.qkv, self.out = nn.Linear(width, 3 * width), nn.Linear(width, width)
        self.mlp = nn.Sequential(nn.Linear(width, 4 * width), nn.GELU() if activation == "gelu" else nn.ReLU(),
                                 nn.Linear(4 * width, width), nn.Dropout(dropout))
        self.residual_dropout = nn.Dropout(dropout)
        self.p = dropout

    def forward(self, x: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
        q, k, v = self.qkv(self.ln_attention(x)).split(x.shape[-1], dim=2)
        y = F.scaled_dot_product_attention(q[:, None], k[:, None], v[:, None], attn_mask=allowed,
                                           dropout_p=self.p if self.training else 0.0)[:, 0]
        x = x + self.residual_dropout(self.out(y))
        return x + self.mlp(self.ln_mlp(x))


class ReferenceDT(nn.Module):
    """Returns-to-go, states and actions as (R, s, a) tokens, one head, the action read at s.

    ``qkv_init="xavier"`` draws the attention's input projection as torch's ``nn.MultiheadAttention``
    does (Xavier-uniform weights, zero biases), which CORL's blocks use and its N(0, 0.02) pass does
    not reach (the projection is a bare parameter there, not an ``nn.Linear``)."""

    def __init__(self, state_dim: int, act_dim: int, activation: str, width: int = 128, layers: int = 3,
                 qkv_init: str = "normal"):
        super().__init__()
        self.timestep = nn.Embedding(1000 + K, width)  # right padding runs timesteps past the episode
        self.state, self.action, self.ret = nn.Linear(state_dim, width), nn.Linear(act_dim, width), nn.Linear(1, width)
        self.ln, self.dropout = nn.LayerNorm(width), nn.Dropout(0.1)
        self.blocks = nn.ModuleList([ReferenceBlock(width, activation) for _ in range(layers)])
        self.ln_out, self.head = nn.LayerNorm(width), nn.Linear(width, act_dim)
        self.apply(init_normal)
        if qkv_init == "xavier":
            for block in self.blocks:
                nn.init.xavier_uniform_(block.qkv.weight)

    def forward(self, states, actions, returns_to_go, timesteps, mask):
        B, T = timesteps.shape
        time = self.timestep(timesteps)
        tokens = torch.stack([self.ret(returns_to_go) + time, self.state(states) + time, self.action(actions) + time], 2)
        x = self.dropout(self.ln(tokens.reshape(B, 3 * T, -1)))
        real = mask.repeat_interleave(3, 1)
        causal = torch.ones(3 * T, 3 * T, dtype=torch.bool).tril()
        allowed = ((causal[None] & real[:, None, :]) | torch.eye(3 * T, dtype=torch.bool)[None])[:, None]
        for block in self.blocks:
            x = block(x, allowed)
        return torch.tanh(self.head(self.ln_out(x)[:, 1::3]))


def init_normal(module: nn.Module) -> None:
    if isinstance(module, (nn.Linear, nn.Embedding)):
        nn.init.normal_(module.weight, 0.0, 0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            nn.init.zeros_(module.bias)


# seqrl's parameter names -> the reference's (the blocks' are mapped by ``_reference_name``)
_REFERENCE_NAMES = {"embed_timestep": "timestep", "embed_return": "ret", "embed_state": "state",
                    "embed_action": "action", "embed_ln": "ln", "gpt.ln_f": "ln_out", "action_head.linear": "head"}
_REFERENCE_BLOCK_NAMES = {"ln_1": "ln_attention", "ln_2": "ln_mlp", "attn.qkv": "qkv", "attn.proj": "out",
                          "mlp.fc": "mlp.0", "mlp.proj": "mlp.2"}


def _reference_name(name: str) -> str:
    module, kind = name.rsplit(".", 1)
    if module in _REFERENCE_NAMES:
        return f"{_REFERENCE_NAMES[module]}.{kind}"
    _, _, index, *rest = module.split(".")  # gpt.blocks.<i>.<sub>
    return f"blocks.{index}.{_REFERENCE_BLOCK_NAMES['.'.join(rest)]}.{kind}"


def reference_names(seqrl_dt: nn.Module) -> dict[str, str]:
    """seqrl's parameter name -> the name of the reference's parameter it corresponds to."""
    return {name: _reference_name(name) for name, _ in seqrl_dt.named_parameters()}


@torch.no_grad()
def copy_reference_weights(seqrl_dt: nn.Module, reference: ReferenceDT) -> None:
    """Give seqrl's ``DecisionTransformer`` the reference's weights, parameter for parameter (the
    reference's timestep table is K rows longer, for its right padding: they are left out)."""
    for name, p in seqrl_dt.named_parameters():
        p.copy_(reference.get_parameter(_reference_name(name))[: p.shape[0]])


# ----------------------------------------------------------------------------------------------
# Batches


class Windows:
    """The dataset's arrays as both samplers need them: normalised states, scaled returns-to-go."""

    def __init__(self, dataset):
        from seqrl.data import transforms

        self.dataset = dataset
        self.mean, self.std = transforms.state_statistics(dataset.observations)
        self.states = ((dataset.observations - self.mean) / self.std).astype(np.float32)
        starts, lengths = dataset.episode_starts, dataset.episode_lengths
        self.rtg = (transforms.returns_to_go(dataset.rewards, starts, lengths) / RETURN_SCALE).astype(np.float32)
        self.starts, self.lengths = starts, lengths

    def draw(self, rng: np.random.Generator, right_padded: bool):
        """One batch the reference way: an episode in proportion to its length, a uniform start."""
        S, A = self.states.shape[1], self.dataset.actions.shape[1]
        st, ac = np.zeros((BATCH, K, S), np.float32), np.zeros((BATCH, K, A), np.float32)
        rt, ts, mask = np.zeros((BATCH, K, 1), np.float32), np.zeros((BATCH, K), np.int64), np.zeros((BATCH, K), bool)
        for i, episode in enumerate(rng.choice(len(self.starts), size=BATCH, p=self.lengths / self.lengths.sum())):
            start = rng.integers(0, self.lengths[episode])
            n = min(K, self.lengths[episode] - start)
            rows = slice(self.starts[episode] + start, self.starts[episode] + start + n)
            at = slice(0, n) if right_padded else slice(K - n, K)
            st[i, at], ac[i, at], rt[i, at, 0], mask[i, at] = self.states[rows], self.dataset.actions[rows], self.rtg[rows], True
            ts[i] = np.arange(start, start + K) if right_padded else np.maximum(np.arange(start + n - K, start + n), 0)
        return tuple(torch.from_numpy(x) for x in (st, ac, rt, ts, mask))


def seqrl_batches(windows: Windows, seed: int):
    from seqrl.data.sampling import SamplerConfig, WindowSampler

    sampler = WindowSampler(windows.dataset, SamplerConfig(context_length=K, batch_size=BATCH, return_scale=RETURN_SCALE),
                            windows.mean, windows.std, seed=seed)

    def draw():
        b = sampler.sample(BATCH)
        return tuple(torch.from_numpy(b[k]) for k in ("states", "actions", "returns_to_go", "timesteps", "mask"))

    return draw


# ----------------------------------------------------------------------------------------------
# seqrl's model, one difference at a time


def seqrl_model(arm: Arm, state_dim: int, act_dim: int):
    from seqrl.models.decision_transformer import DecisionTransformer, DTConfig

    init = "normal" if arm.weight_init == "normal" else "original"
    model = DecisionTransformer(DTConfig(observation_shape=(state_dim,), act_dim=act_dim, activation=arm.activation,
                                         weight_init=init))
    if arm.weight_init == "timestep":
        nn.init.normal_(model.embed_timestep.weight, 0.0, 0.02)
    return model


@contextlib.contextmanager
def without_fast_paths():
    """torch's own dropout and fused attention in place of seqrl's CPU training kernels."""
    from seqrl.models import gpt, kernels

    def plain_attention(self, x, attn_mask=None, query_positions=None, written_out=False):  # torch's kernel whatever
        B, T, C = x.shape
        q, k, v = (t.view(B, T, self.n_head, C // self.n_head).transpose(1, 2) for t in self.qkv(x).split(C, dim=2))
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask, is_causal=attn_mask is None,
                                           dropout_p=self.dropout if self.training else 0.0)
        return self.resid_dropout(self.proj(y.transpose(1, 2).reshape(B, T, C)))

    with mock.patch.object(kernels, "dropout", lambda x, p, training=True: F.dropout(x, p, training)), \
            mock.patch.object(gpt.CausalSelfAttention, "forward", plain_attention):
        yield


def train_arm(arm: Arm, seed: int, windows: Windows, checkpoints: tuple[int, ...], validation,
              steps: int | None = None, warmup: int = 1000) -> tuple[dict[int, float], nn.Module, float]:
    """Held-out losses at ``checkpoints``, the model after ``steps`` updates (default: the last
    checkpoint) and its mean training loss over the last 500 updates."""
    torch.manual_seed(seed)
    state_dim, act_dim = windows.states.shape[1], windows.dataset.actions.shape[1]
    if arm.model == "reference":
        model = ReferenceDT(state_dim, act_dim, arm.activation, qkv_init=arm.qkv_init)
        params = model.parameters()

        def predict(*batch):
            return model(*batch)
    else:
        model = seqrl_model(arm, state_dim, act_dim)
        params = model.parameter_groups(1e-4)

        def predict(*batch):
            return model(*batch, every_token=not arm.fast_paths)["action"]
    rng = np.random.default_rng(seed)
    draw = (lambda: windows.draw(rng, right_padded=True)) if arm.batches == "reference" else seqrl_batches(windows, seed)
    optimizer = torch.optim.AdamW(params, lr=1e-4, weight_decay=1e-4, betas=(0.9, 0.999))
    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: min((step + 1) / warmup, 1.0))
    losses, train_losses = {}, []
    with without_fast_paths() if not arm.fast_paths else contextlib.nullcontext():
        for step in range(1, (steps or max(checkpoints)) + 1):
            model.train()
            states, actions, rtg, timesteps, mask = draw()
            loss = masked_mse(predict(states, actions, rtg, timesteps, mask), actions, mask)
            train_losses.append(loss.item())
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 0.25)
            optimizer.step()
            schedule.step()
            if step in checkpoints:
                losses[step] = validation_loss(model, predict, validation)
    return losses, model, float(np.mean(train_losses[-500:]))


def masked_mse(predicted, actions, mask):
    from seqrl.training.losses import masked_mean

    return masked_mean((predicted - actions) ** 2, mask)  # the DT objective's own masked mean


@torch.no_grad()
def validation_loss(model, predict, batches) -> float:
    model.eval()
    return float(np.mean([masked_mse(predict(*b), b[1], b[4]).item() for b in batches]))


def learning_ablation(size: str, threads: int) -> Result:
    from seqrl.data.formats import load_dataset

    from benchmarks.training import _quality_dataset

    import tempfile

    s = SIZES[size]
    torch.set_num_threads(threads)
    result = Result("learning-ablation", "DT learning gap: held-out action MSE after 500 and 1000 updates, one "
                    "difference at a time (hopper-medium-v5)", size, settings={k: list(v) if isinstance(v, tuple) else v
                                                                          for k, v in s.items()})
    with tempfile.TemporaryDirectory(prefix="seqrl-ablation-") as tmp:
        windows = Windows(load_dataset(_quality_dataset(None, s["transitions"], tmp)))
    # held-out windows, left-padded (both models hide padding, so either padding side gives them the same)
    validation = [windows.draw(np.random.default_rng(10_000 + i), right_padded=False) for i in range(s["val_batches"])]
    finals = {}
    for name, arm in ARMS.items():
        for seed in s["key_seeds"] if arm.key else s["seeds"]:
            start = time.perf_counter()
            losses, _, _ = train_arm(arm, seed, windows, s["checkpoints"], validation)
            finals.setdefault(name, []).append(losses[max(s["checkpoints"])])
            note = ", ".join(f"after {step}: {v:.4f}" for step, v in losses.items())
            result.rows.append(Row(f"{name}, seed {seed}", losses[max(s["checkpoints"])], "MSE", None,
                                   f"{note}; {time.perf_counter() - start:.0f} s"))
    reference = np.mean(finals[next(iter(ARMS))])
    new_default = np.mean(finals["seqrl, N(0, 0.02) everywhere (the new default)"])
    result.goals.append(Goal("seqrl's default reaches the reference's held-out loss",
                             f"within 5% of the reference's {reference:.4f}", f"{new_default:.4f}",
                             bool(new_default <= 1.05 * reference) if size == "full" else None))
    return result
