"""``predict_last_action`` drops the tokens after its query and runs the last GPT block for one
token only: it must give what the full forward gives at the last timestep, in every variant."""

import itertools

import pytest
import torch

from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.models.gpt import GPT, GPTConfig, causal_padding_mask

ORDERS = ["".join(p) for p in itertools.permutations("RSA")]


def inputs(B=3, K=5, S=4, A=2, seed=0, discrete=False):
    g = torch.Generator().manual_seed(seed)
    return {
        "states": torch.randn(B, K, S, generator=g),
        "actions": torch.randint(0, A, (B, K), generator=g) if discrete else torch.rand(B, K, A, generator=g) * 2 - 1,
        "returns_to_go": torch.randn(B, K, 1, generator=g),
        "timesteps": torch.randint(0, 40, (B, K), generator=g),
        "mask": torch.ones(B, K, dtype=torch.bool),
    }


def model_for(**kw):
    torch.manual_seed(0)
    cfg = DTConfig(observation_shape=(4,), act_dim=2, embed_dim=16, n_layer=3, n_head=2, context_length=5,
                   dropout=0.1, timestep_table_size=40, **kw)
    model = DecisionTransformer(cfg).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.3)  # large weights: a missing token or layer would show
    return model


def full_last(model, x):
    with torch.no_grad():
        return model(**x)["action"]


def assert_same(a, b):
    if isinstance(a, tuple):
        for u, v in zip(a, b):
            assert_same(u, v)
        return
    if a.is_floating_point():
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    else:
        assert torch.equal(a, b)


def last_step(params):
    return tuple(p[:, -1] for p in params) if isinstance(params, tuple) else params[:, -1]


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("position_embedding", ["none", "learned", "constant"])
def test_equals_full_forward_for_every_order(order, position_embedding):
    model = model_for(token_order=order, position_embedding=position_embedding)
    x = inputs()
    assert_same(model.predict_last_action(**x), last_step(full_last(model, x)))


@pytest.mark.parametrize("order", ["RSA", "ASR"])
def test_equals_full_forward_with_left_padding(order):
    model = model_for(token_order=order)
    x = inputs()
    x["mask"][0, :3] = False
    x["mask"][2, :1] = False
    assert_same(model.predict_last_action(**x), last_step(full_last(model, x)))


@pytest.mark.parametrize("head", ["tanh_gaussian", "categorical"])
def test_equals_full_forward_for_other_heads(head):
    model = model_for(action_head=head)
    x = inputs(discrete=head == "categorical")
    assert_same(model.predict_last_action(**x), last_step(full_last(model, x)))


def test_single_layer_and_single_step_window():
    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(4,), act_dim=2, embed_dim=16, n_layer=1, n_head=1,
                                         context_length=5, timestep_table_size=40)).eval()
    x = {k: v[:, -1:] for k, v in inputs().items()}  # K = 1: the first step of an episode
    assert_same(model.predict_last_action(**x), last_step(full_last(model, x)))


def test_gpt_query_positions_equal_full_hidden_states():
    torch.manual_seed(0)
    gpt = GPT(GPTConfig(n_layer=2, n_head=2, n_embd=8, dropout=0.0)).eval()
    x = torch.randn(2, 7, 8)
    key_mask = torch.ones(2, 7, dtype=torch.bool)
    key_mask[1, :2] = False
    positions = torch.tensor([2, 6])
    for mask in (None, key_mask):
        with torch.no_grad():
            torch.testing.assert_close(gpt(x, mask, query_positions=positions), gpt(x, mask)[:, positions],
                                       atol=1e-6, rtol=1e-6)


def test_query_mask_rows_are_the_full_mask_rows():
    key_mask = torch.tensor([[False, True, True, True], [True, True, True, True]])
    positions = torch.tensor([0, 3])
    assert torch.equal(causal_padding_mask(key_mask, positions), causal_padding_mask(key_mask)[:, :, positions])
    # no padding: plain causal rows, broadcast over the batch
    expected = torch.tensor([[True, False, False, False], [True, True, True, True]])
    assert torch.equal(causal_padding_mask(None, positions, length=4), expected[None, None])
