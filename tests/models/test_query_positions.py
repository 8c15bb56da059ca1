"""``DecisionTransformer.forward`` runs the last GPT block only at the tokens its heads read: its
predictions and gradients must equal those of the full forward (every token through every block)."""

import pytest
import torch

from seqrl.models.decision_transformer import DecisionTransformer, DTConfig

HEADS = [("action",), ("action", "state", "return"), ("state",), ("return", "action")]


def inputs(B=3, K=5, S=4, A=2, seed=0, padded=False):
    g = torch.Generator().manual_seed(seed)
    x = {
        "states": torch.randn(B, K, S, generator=g),
        "actions": torch.rand(B, K, A, generator=g) * 2 - 1,
        "returns_to_go": torch.randn(B, K, 1, generator=g),
        "timesteps": torch.randint(0, 40, (B, K), generator=g),
        "mask": torch.ones(B, K, dtype=torch.bool),
    }
    if padded:
        x["mask"][0, :3] = False
        x["mask"][2, :1] = False
    return x


def model_for(order, integration, train):
    torch.manual_seed(0)
    cfg = DTConfig(observation_shape=(4,), act_dim=2, embed_dim=16, n_layer=3, n_head=2, context_length=5,
                   dropout=0.0, timestep_table_size=40, token_order=order, information_integration=integration,
                   predict_state=True, predict_return=True, position_embedding="learned")
    model = DecisionTransformer(cfg).train(train)
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.3)  # large weights: a missing token or layer would show
    return model


def full_forward(model, x, heads):
    """Every token's hidden state through every block, then the heads' positions."""
    return model(**x, heads=heads, every_token=True)


def loss_and_grads(model, out):
    loss = sum((v * torch.linspace(-1, 1, v.numel()).view_as(v)).sum() for v in out.values())
    names, params = zip(*[(n, p) for n, p in model.named_parameters()])
    grads = torch.autograd.grad(loss, params, allow_unused=True)
    return {n: g for n, g in zip(names, grads) if g is not None}


@pytest.mark.parametrize("order", ["RSA", "ASR"])
@pytest.mark.parametrize("integration", [False, True])
@pytest.mark.parametrize("padded", [False, True])
@pytest.mark.parametrize("train", [True, False])
@pytest.mark.parametrize("heads", HEADS)
def test_outputs_and_gradients_equal_the_full_forward(order, integration, padded, train, heads):
    model = model_for(order, integration, train)
    x = inputs(padded=padded)
    ours = model(**x, heads=heads)
    theirs = full_forward(model, x, heads)
    assert ours.keys() == theirs.keys() == set(heads)
    for key in ours:
        torch.testing.assert_close(ours[key], theirs[key], atol=1e-5, rtol=1e-5)
    if padded:  # padded steps are discarded by the losses: compare the real ones
        ours = {k: v * x["mask"][..., None] for k, v in ours.items()}
        theirs = {k: v * x["mask"][..., None] for k, v in theirs.items()}
    g_ours, g_theirs = loss_and_grads(model, ours), loss_and_grads(model, theirs)
    assert g_ours.keys() == g_theirs.keys()
    for name in g_ours:
        torch.testing.assert_close(g_ours[name], g_theirs[name], atol=1e-5, rtol=1e-4, msg=name)


@pytest.mark.parametrize("order", ["RSA", "ASR", "SAR"])
@pytest.mark.parametrize("integration", [False, True])
def test_last_block_runs_only_where_heads_read(order, integration):
    model = model_for(order, integration, train=False)
    K = 5
    query, read, length = model._reads(K, ("action",), torch.device("cpu"))
    assert query.tolist() == model._positions(K, "cpu")["action"].tolist()
    assert read["action"] == slice(0, K, 1)
    assert length == query[-1] + 1 < 3 * K + int(model.config.needs_begin_token)
    query, read, length = model._reads(K, ("action", "state"), torch.device("cpu"))
    assert len(query) < 3 * K + int(model.config.needs_begin_token)
    assert length == query[-1] + 1
    pos = model._positions(K, "cpu")
    for name in read:
        assert query[read[name]].tolist() == pos[name].tolist()


def test_every_token_is_the_plain_full_forward():
    model = model_for("RSA", True, train=False)
    x = inputs(padded=True)
    embedded = model.embed_sequence(x["states"], x["actions"], x["returns_to_go"], x["timesteps"])
    h = model.gpt(embedded, model._token_mask(x["mask"]))  # (B, T, C): every token's hidden state
    pos = model._positions(5, "cpu")
    out = model(**x, heads=("action", "state"), every_token=True)
    torch.testing.assert_close(out["action"], model.action_head(h[:, pos["action"]]), atol=0, rtol=0)
    torch.testing.assert_close(out["state"], model.state_head(h[:, pos["state"]] + h[:, pos["action_token"]]),
                               atol=0, rtol=0)


def test_no_heads_gives_no_predictions():
    model = model_for("RSA", False, train=False)
    assert model(**inputs(), heads=()) == {}
