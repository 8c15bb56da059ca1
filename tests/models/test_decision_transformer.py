import itertools

import pytest
import torch

from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.training.losses import DTObjective

ORDERS = ["".join(p) for p in itertools.permutations("RSA")]


def make_inputs(B=3, K=6, S=4, A=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "states": torch.randn(B, K, S, generator=g),
        "actions": torch.rand(B, K, A, generator=g) * 2 - 1,
        "returns_to_go": torch.randn(B, K, 1, generator=g),
        "timesteps": torch.randint(0, 50, (B, K), generator=g),
        "mask": torch.ones(B, K, dtype=torch.bool),
    }


def model_for(order="RSA", integration=False, **kw):
    torch.manual_seed(0)
    cfg = DTConfig(observation_shape=(4,), act_dim=2, embed_dim=16, n_layer=2, n_head=2, context_length=6,
                   dropout=0.0, timestep_table_size=50, token_order=order, information_integration=integration,
                   predict_state=True, predict_return=True, **kw)
    return DecisionTransformer(cfg).eval()


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("integration", [False, True])
def test_predictions_never_see_their_target_or_the_future(order, integration):
    """Action a_t must not depend on a_t or anything later; s_{t+1}, R_{t+1} not on step t+1."""
    model = model_for(order, integration)
    x = make_inputs()
    heads = ("action", "state", "return")
    base = model(**x, heads=heads)
    K = x["timesteps"].shape[1]
    for t in range(K):
        changed = {k: v.clone() for k, v in x.items()}
        changed["actions"][:, t] += 1.0  # a_t itself
        out = model(**changed, heads=heads)
        assert torch.allclose(out["action"][:, : t + 1], base["action"][:, : t + 1], atol=1e-6)
        # next-state/return predictions at t' < t do not see a_t
        assert torch.allclose(out["state"][:, :t], base["state"][:, :t], atol=1e-6)
        for key in ("states", "returns_to_go"):
            if t == 0:
                continue
            changed = {k: v.clone() for k, v in x.items()}
            changed[key][:, t] += 1.0  # step t: invisible to predictions about steps < t
            out = model(**changed, heads=heads)
            assert torch.allclose(out["action"][:, :t], base["action"][:, :t], atol=1e-6)
            assert torch.allclose(out["state"][:, : t - 1 + 1], base["state"][:, :t], atol=1e-6) or key == "states"


def test_rsa_action_depends_on_current_state_and_return():
    model = model_for("RSA")
    x = make_inputs()
    base = model(**x)["action"]
    for key in ("states", "returns_to_go"):
        changed = {k: v.clone() for k, v in x.items()}
        changed[key][:, -1] += 1.0
        assert not torch.allclose(model(**changed)["action"][:, -1], base[:, -1])


def test_padding_never_leaks_into_outputs_or_loss():
    model = model_for("RSA")
    x = make_inputs()
    x["mask"][0, :3] = False
    x["mask"][2, :1] = False
    objective = DTObjective(state_loss_weight=0.5, return_loss_weight=0.5)
    loss, _ = objective(model, x)
    out = model(**x, heads=("action", "state"))
    garbage = {k: v.clone() for k, v in x.items()}
    pad = ~x["mask"]
    garbage["states"][pad] = 123.0
    garbage["actions"][pad] = -10.0
    garbage["returns_to_go"][pad] = 55.0
    garbage["timesteps"][pad] = 7
    loss2, _ = objective(model, garbage)
    out2 = model(**garbage, heads=("action", "state"))
    assert torch.allclose(loss, loss2, atol=1e-6)
    assert torch.allclose(out["action"][x["mask"]], out2["action"][x["mask"]], atol=1e-6)


def test_unpadded_short_window_equals_left_padded_window():
    """Evaluation feeds short windows unpadded; the original left-pads with a mask. Same output."""
    model = model_for("RSA")
    x = make_inputs(B=2, K=6)
    short = {k: v[:, 4:] for k, v in x.items() if k != "mask"}
    padded = {k: v.clone() for k, v in x.items()}
    padded["mask"][:, :4] = False
    a_short = model.predict_last_action(**short)
    a_padded = model.predict_last_action(**padded)
    assert torch.allclose(a_short, a_padded, atol=1e-6)


def test_last_action_prediction_matches_full_forward():
    model = model_for("SRA")
    x = make_inputs()
    assert torch.allclose(model.predict_last_action(**x), model(**x)["action"][:, -1], atol=1e-6)


def test_config_rejects_impossible_values():
    with pytest.raises(ValueError, match="n_head"):
        DTConfig(embed_dim=10, n_head=3)
    with pytest.raises(ValueError, match="context_length"):
        DTConfig(context_length=0)
    with pytest.raises(ValueError, match="token_order"):
        DTConfig(token_order="RSS")


def test_tanh_bounded_actions_and_discrete_variant():
    model = model_for("RSA")
    out = model(**make_inputs())["action"]
    assert out.abs().max() <= 1.0
    cfg = DTConfig(observation_shape=(4,), act_dim=5, embed_dim=16, n_layer=1, n_head=1, context_length=3,
                   action_head="categorical", timestep_table_size=10)
    m = DecisionTransformer(cfg)
    x = make_inputs(K=3)
    x["actions"] = torch.randint(0, 5, (3, 3))
    x["timesteps"] = x["timesteps"] % 10
    assert m(**x)["action"].shape == (3, 3, 5)


def test_default_initialisation_keeps_the_timestep_table_small():
    # an N(0, 1) timestep table (torch's Embedding default, the DT gym code's) swamps the state and
    # return-to-go projections inside the shared embedding LayerNorm and slowed learning markedly
    # (docs/results/learning-gap.md); "normal" draws it, like every Linear, from N(0, 0.02)
    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(11,), act_dim=3))
    for layer in (model.embed_timestep, model.embed_state, model.embed_return, model.embed_action, model.action_head.linear):
        assert abs(float(layer.weight.detach().std()) - 0.02) < 0.005
        assert getattr(layer, "bias", None) is None or float(layer.bias.detach().abs().max()) == 0.0
    original = DecisionTransformer(DTConfig(observation_shape=(11,), act_dim=3, weight_init="original"))
    assert abs(float(original.embed_timestep.weight.detach().std()) - 1.0) < 0.05
    # the transformer itself is GPT-2-initialised either way
    assert abs(float(original.gpt.blocks[0].mlp.fc.weight.detach().std()) - 0.02) < 0.005
    with pytest.raises(ValueError, match="weight_init"):
        DTConfig(weight_init="xavier")


def test_without_the_timestep_embedding_outputs_ignore_the_timesteps():
    # the ODT code's model (online-dt, --ordering 0) adds no timestep embedding: its tokens carry no
    # absolute time, so shifting every timestep changes nothing; with the table it changes the action
    x = make_inputs()
    shifted = dict(x, timesteps=(x["timesteps"] + 17) % 50)
    untimed = model_for("RSA", timestep_embedding=False)
    assert untimed.embed_timestep is None
    assert not any("timestep" in name for name, _ in untimed.named_parameters())
    torch.testing.assert_close(untimed(**x)["action"], untimed(**shifted)["action"], atol=0, rtol=0)
    timed = model_for("RSA")
    assert not torch.allclose(timed(**x)["action"], timed(**shifted)["action"], atol=1e-4)
    # everything else is the same model: the timed one with a zero table gives the untimed outputs
    with torch.no_grad():
        timed.embed_timestep.weight.zero_()
    timed.load_state_dict(untimed.state_dict(), strict=False)
    torch.testing.assert_close(timed(**x)["action"], untimed(**x)["action"], atol=1e-6, rtol=0)
