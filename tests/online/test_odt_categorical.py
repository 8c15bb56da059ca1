"""ODT's objective for discrete actions (Atari): the categorical NLL and exact entropy on hand-made
logits, padding kept out of both terms, the default target entropy, and the temperature's update
direction."""

import math

import pytest
import torch

from seqrl.models.heads import categorical_entropy, categorical_log_prob
from seqrl.training.odt_objective import CategoricalODTObjective, ODTObjective, make_odt_objective

# p = (0.1, 0.2, 0.3, 0.4): entropy -sum p log p, by hand
P = torch.tensor([0.1, 0.2, 0.3, 0.4], dtype=torch.float64)
ENTROPY_P = -(0.1 * math.log(0.1) + 0.2 * math.log(0.2) + 0.3 * math.log(0.3) + 0.4 * math.log(0.4))  # 1.27985


def test_log_prob_and_entropy_on_hand_made_logits():
    # logits log(p) + any constant give softmax p; uniform logits give log 4
    logits = torch.stack([P.log() + 3.0, torch.zeros(4, dtype=torch.float64)])  # (2, 4)
    actions = torch.tensor([2, 0])
    assert categorical_log_prob(logits, actions).tolist() == pytest.approx([math.log(0.3), -math.log(4)], abs=1e-12)
    assert categorical_entropy(logits).tolist() == pytest.approx([ENTROPY_P, math.log(4)], abs=1e-12)
    # a (nearly) deterministic policy: entropy 0, no NaN from 0 * log 0
    peaked = torch.tensor([[200.0, 0.0, 0.0]])
    assert categorical_entropy(peaked).item() == pytest.approx(0.0, abs=1e-12)
    assert categorical_log_prob(peaked, torch.tensor([1])).item() == pytest.approx(-200.0)


class FixedLogits:
    """A stand-in model whose action head gives the logits (B, K, n) it was made with."""

    def __init__(self, logits):
        self.logits = logits

    def __call__(self, states, actions, returns_to_go, timesteps, mask, heads):
        return {"action": self.logits}


def batch_for(actions, mask):
    B, K = actions.shape
    return {"states": torch.zeros(B, K, 4, 2, 2, dtype=torch.uint8), "actions": actions,
            "returns_to_go": torch.zeros(B, K, 1), "timesteps": torch.zeros(B, K, dtype=torch.long), "mask": mask}


def test_nll_and_entropy_average_over_real_steps_only():
    uniform, skewed = torch.zeros(4), P.float().log()
    # batch 0: [pad, skewed -> action 3, uniform -> action 1]; batch 1: [pad, pad, skewed -> action 0]
    logits = torch.stack([torch.stack([torch.zeros(4), skewed, uniform]), torch.stack([torch.zeros(4), torch.zeros(4), skewed])])
    actions = torch.tensor([[0, 3, 1], [0, 0, 0]])
    mask = torch.tensor([[False, True, True], [False, False, True]])
    objective = CategoricalODTObjective(act_dim=4, init_temperature=0.5)
    loss, metrics = objective(FixedLogits(logits), batch_for(actions, mask))
    nll = -(math.log(0.4) + math.log(0.25) + math.log(0.1)) / 3
    entropy = (ENTROPY_P + math.log(4) + ENTROPY_P) / 3
    assert metrics["nll"].item() == pytest.approx(nll, rel=1e-6)
    assert metrics["entropy"].item() == pytest.approx(entropy, rel=1e-6)
    assert loss.item() == pytest.approx(nll - 0.5 * entropy, rel=1e-6)

    # logits and actions at padded positions change nothing
    logits2, actions2 = logits.clone(), actions.clone()
    logits2[~mask] = torch.tensor([30.0, -5.0, 2.0, 0.0])
    actions2[~mask] = 3
    loss2, metrics2 = objective(FixedLogits(logits2), batch_for(actions2, mask))
    assert loss2.item() == loss.item() and metrics2["entropy"].item() == metrics["entropy"].item()
    # ... while a real one does
    logits2[0, 2, 0] += 1.0
    assert objective(FixedLogits(logits2), batch_for(actions2, mask))[0].item() != loss.item()


def test_default_target_entropy_is_half_of_log_action_count():
    assert CategoricalODTObjective(act_dim=4).target_entropy == pytest.approx(0.5 * math.log(4))  # Breakout
    assert CategoricalODTObjective(act_dim=6).target_entropy == pytest.approx(0.5 * math.log(6))  # Pong
    assert CategoricalODTObjective(act_dim=4, target_entropy=0.2).target_entropy == 0.2
    assert ODTObjective(act_dim=3).target_entropy == -3.0  # the continuous default is unchanged


@pytest.mark.parametrize("logits, direction", [
    (torch.tensor([8.0, 0.0, 0.0, 0.0]), +1),  # entropy ~0.01 nats, below the target 0.69: lambda rises
    (torch.zeros(4), -1),  # uniform: log 4 = 1.39 nats, above it: lambda falls
])
def test_temperature_rises_below_target_entropy_and_falls_above(logits, direction):
    objective = CategoricalODTObjective(act_dim=4, init_temperature=0.1, temperature_lr=1e-4)
    policy = FixedLogits(logits.expand(2, 3, 4).clone())
    batch = batch_for(torch.zeros(2, 3, dtype=torch.long), torch.ones(2, 3, dtype=torch.bool))
    _, metrics = objective(policy, batch)
    assert (metrics["entropy"].item() < objective.target_entropy) == (direction > 0)
    before = objective.log_temperature.item()
    objective.after_step(policy, batch, None)
    # Adam's first step moves log(lambda) by lr against the sign of lambda (H - beta)
    assert objective.log_temperature.item() - before == pytest.approx(direction * 1e-4, abs=1e-6)


def test_gradients_reach_the_logits_and_favour_the_data_action():
    logits = torch.zeros(1, 2, 3, requires_grad=True)
    objective = CategoricalODTObjective(act_dim=3, init_temperature=1e-3)
    loss, _ = objective(FixedLogits(logits), batch_for(torch.tensor([[2, 1]]), torch.ones(1, 2, dtype=torch.bool)))
    loss.backward()
    assert logits.grad[0, 0, 2] < 0 and logits.grad[0, 1, 1] < 0  # descent raises the data actions' logits
    assert objective.log_temperature.grad is None


def test_make_odt_objective_picks_the_head_s_objective():
    assert type(make_odt_objective("categorical", 4)) is CategoricalODTObjective
    assert type(make_odt_objective("tanh_gaussian", 3, entropy_samples=2)) is ODTObjective
    with pytest.raises(ValueError, match="stochastic action head"):
        make_odt_objective("deterministic", 3)
