"""seqrl's Decision Transformer against CORL's own (``DecisionTransformer`` of corl-team/CORL's
``algorithms/offline/dt.py``, imported from its checkout): with CORL's weights copied in
(research/conditioning/corl_model.py) and GELU, CORL's activation, the same windows give the same
actions, and, loss for loss, the same gradients. The windows are left-padded for seqrl (its
sampler's) and right-padded with timesteps running on for CORL (its dataset's). CORL's loss
averages over every entry of the batch, padding included, seqrl's over the real ones: CORL's
gradient is seqrl's times the batch's real fraction, which the test checks too. Skipped without a
CORL checkout at $CORL_DIR or /work/ref/CORL."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from research.conditioning import corl_dt
from research.conditioning.corl_model import seqrl_model, seqrl_names
from seqrl.training.losses import masked_mean

CORL_DIR = Path(os.environ.get("CORL_DIR", corl_dt.DEFAULT_CORL_DIR))
needs_corl = pytest.mark.skipif(not (CORL_DIR / corl_dt.CORL_FILE).is_file() or
                                __import__("importlib").util.find_spec("pyrallis") is None,
                                reason=f"no CORL checkout at {CORL_DIR} or pyrallis not installed")
K, S, A, C = 6, 11, 3, 32


@pytest.fixture(scope="module")
def corl():
    saved = corl_dt.install_shims({}, None)
    try:
        yield corl_dt.import_corl_dt(CORL_DIR)
    finally:
        corl_dt.restore_modules(saved)


def corl_model(dt, dropout=0.0):
    torch.manual_seed(0)
    return dt.DecisionTransformer(state_dim=S, action_dim=A, seq_len=K, episode_len=100, embedding_dim=C, num_layers=2,
                                  num_heads=2, attention_dropout=dropout, residual_dropout=dropout,
                                  embedding_dropout=dropout, max_action=1.0)


def windows(lengths, generator):
    """The same real steps as CORL's right-padded windows and as seqrl's left-padded ones."""
    B = len(lengths)
    values = (torch.randn(B, K, S, generator=generator), torch.randn(B, K, A, generator=generator).tanh(),
              torch.randn(B, K, generator=generator))
    out = {}
    for side in ("right", "left"):
        states, actions, rtg = (torch.zeros_like(v) for v in values)
        timesteps, mask = torch.zeros(B, K, dtype=torch.long), torch.zeros(B, K, dtype=torch.bool)
        for i, n in enumerate(lengths):
            at = slice(0, n) if side == "right" else slice(K - n, K)
            for array, value in zip((states, actions, rtg), values):
                array[i, at] = value[i, :n]
            mask[i, at] = True
            start = 40 + i
            timesteps[i] = torch.arange(start, start + K) if side == "right" else torch.arange(start + n - K, start + n)
        out[side] = (states, actions, rtg, timesteps, mask)
    return out


@needs_corl
def test_every_corl_tensor_has_one_place_in_seqrls_model(corl):
    names = seqrl_names(2)
    theirs = {k: v for k, v in corl_model(corl).state_dict().items() if not k.endswith("causal_mask")}
    mine = seqrl_model(theirs, n_head=2, context_length=K).state_dict()
    assert set(names) == set(theirs) and sorted(names.values()) == sorted(mine)
    assert all(torch.equal(mine[names[k]], v) for k, v in theirs.items())


@needs_corl
def test_same_weights_give_the_same_actions_and_gradients(corl):
    reference = corl_model(corl)
    mine = seqrl_model(reference.state_dict(), n_head=2, context_length=K, dropout=0.0)
    lengths = [K, 4, 1, 5]
    batch = windows(lengths, torch.Generator().manual_seed(1))
    states, actions, rtg, timesteps, mask = batch["right"]
    theirs = reference(states, actions, rtg, timesteps, ~mask)  # CORL's padding_mask is True at padding
    corl_loss = (((theirs - actions) ** 2) * mask.unsqueeze(-1)).mean()  # as dt.py's train() computes it
    corl_loss.backward()
    states, actions, rtg, timesteps, left_mask = batch["left"]
    ours = mine(states, actions, rtg[..., None], timesteps, left_mask)["action"]
    torch.testing.assert_close(ours[left_mask], theirs[mask], rtol=1e-5, atol=1e-6)
    loss = masked_mean((ours - actions) ** 2, left_mask)
    loss.backward()
    real = mask.float().mean()
    names = seqrl_names(2)
    grads = dict(mine.named_parameters())
    for name, p in reference.named_parameters():
        expected = p.grad
        if name == "timestep_emb.weight":  # rows of the padding's timesteps: CORL's pads, seqrl's none
            expected = expected.clone()
            used = torch.unique(timesteps[left_mask])
            expected, got = expected[used], grads[names[name]].grad[used]
        else:
            got = grads[names[name]].grad
        torch.testing.assert_close(got * real, expected, rtol=1e-4, atol=1e-7, msg=name)
