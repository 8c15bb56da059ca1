"""The GPT's dropout (16 random bits per keep decision) and its written-out attention for CPU
training must behave as ``nn.Dropout`` and ``scaled_dot_product_attention`` do."""

import pytest
import torch
import torch.nn.functional as F

from seqrl.models.gpt import GPT, GPTConfig, causal_padding_mask
from seqrl.models.kernels import Dropout, attention, dropout


def test_eval_mode_is_the_identity():
    x = torch.randn(4, 7, 8)
    layer = Dropout(0.3).eval()
    assert layer(x) is x
    assert dropout(x, 0.3, training=False) is x
    assert dropout(x, 0.0) is x


@pytest.mark.parametrize("p", [0.1, 0.5])
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_keep_fraction_and_scale(p, dtype):
    torch.manual_seed(0)
    x = torch.ones(1000, 1001, dtype=dtype)  # odd size: the last 64-bit draw is partly used
    y = dropout(x, p)
    assert y.dtype == dtype and y.shape == x.shape
    kept = y != 0
    # 1e6 Bernoulli(1 - p) draws: standard error below 5e-4
    assert abs(kept.double().mean().item() - (1 - p)) < 3e-3
    # kept values are scaled by 1 / (1 - p), rounded as nn.Dropout rounds them
    expected = F.dropout(x, p, training=True)
    assert torch.equal(torch.unique(y[kept]), torch.unique(expected[expected != 0]))
    torch.testing.assert_close(y[kept].double().mean(), torch.tensor(1 / (1 - p), dtype=torch.float64), atol=1e-2, rtol=0)
    # the mask does not depend on the position (no lane of the 64-bit draws is biased)
    lanes = kept.flatten()[: 4 * (kept.numel() // 4)].view(-1, 4).double().mean(0)
    assert torch.all((lanes - (1 - p)).abs() < 6e-3)


def test_expectation_is_kept():
    torch.manual_seed(1)
    x = torch.randn(200, 500)
    mean = torch.stack([dropout(x, 0.1) for _ in range(20)]).mean(0)
    # per element: std of the average of 20 draws is |x| * sqrt(p / (1 - p) / 20) ~ 0.075 |x|
    assert ((mean - x).abs() <= 0.5 * x.abs() + 1e-6).float().mean() > 0.99
    torch.testing.assert_close(mean.sum(), x.sum(), atol=0.02 * x.abs().sum().item(), rtol=0)


def test_repeatable_under_manual_seed_and_gradient_uses_the_mask():
    x = torch.randn(3, 5, 16, requires_grad=True)
    torch.manual_seed(7)
    a = dropout(x, 0.2)
    torch.manual_seed(7)
    b = dropout(x, 0.2)
    assert torch.equal(a, b)
    assert not torch.equal(a, dropout(x, 0.2))  # the generator moved on
    a.sum().backward()
    torch.testing.assert_close(x.grad, (a != 0).float() / 0.8)


def test_module_in_the_gpt():
    gpt = GPT(GPTConfig(n_layer=1, n_embd=8, dropout=0.1))
    assert all(not isinstance(m, torch.nn.Dropout) for m in gpt.modules())
    assert "p=0.1" in repr(gpt.drop)


@pytest.mark.parametrize("padded", [False, True])
def test_written_out_attention_equals_sdpa(padded):
    torch.manual_seed(0)
    q, k, v = (torch.randn(3, 2, 6, 4, requires_grad=True) for _ in range(3))
    key_mask = torch.ones(3, 6, dtype=torch.bool)
    if padded:
        key_mask[0, :2] = False
        key_mask[2, :5] = False
    mask = causal_padding_mask(key_mask) if padded else None
    ours = attention(q, k, v, mask, 0.0)
    theirs = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, is_causal=mask is None)
    torch.testing.assert_close(ours, theirs, atol=1e-6, rtol=1e-5)
    g = torch.randn_like(ours)
    grads = torch.autograd.grad(ours, (q, k, v), g)
    expected = torch.autograd.grad(theirs, (q, k, v), g)
    for a, b in zip(grads, expected):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


def test_training_forward_without_dropout_equals_eval():
    torch.manual_seed(0)
    gpt = GPT(GPTConfig(n_layer=2, n_head=2, n_embd=8, dropout=0.0))
    x = torch.randn(2, 7, 8)
    key_mask = torch.ones(2, 7, dtype=torch.bool)
    key_mask[1, :3] = False
    for mask in (None, key_mask):
        train = gpt.train()(x, mask)
        with torch.no_grad():
            evaluated = gpt.eval()(x, mask)
        torch.testing.assert_close(train, evaluated, atol=1e-5, rtol=1e-5)
