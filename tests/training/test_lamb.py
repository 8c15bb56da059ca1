"""LAMB against steps computed by hand, and its place in ``make_optimizer``."""

import math

import pytest
import torch

from seqrl.config import ConfigError, TrainConfig
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.training import checkpoint as ckpt
from seqrl.training.lamb import Lamb
from seqrl.training.optim import make_optimizer


def one_step(p0, grad, **options):
    p = torch.tensor(p0, requires_grad=True)
    opt = Lamb([p], **options)
    p.grad = torch.tensor(grad)
    opt.step()
    return p, opt


def test_first_step_by_hand():
    # bias-corrected moments at step 1 are g and g^2: the Adam direction is g / (|g| + eps)
    p, _ = one_step([3.0, 4.0], [0.5, -1.0], lr=0.1, weight_decay=0.01, eps=1e-8)
    adam = [0.5 / (0.5 + 1e-8), -1.0 / (1.0 + 1e-8)]
    u = [adam[0] + 0.01 * 3.0, adam[1] + 0.01 * 4.0]  # [1.03, -0.96]
    ratio = 5.0 / math.hypot(*u)  # ||p|| = 5
    expected = [3.0 - 0.1 * ratio * u[0], 4.0 - 0.1 * ratio * u[1]]
    assert p.tolist() == pytest.approx(expected, rel=1e-6)
    assert p.tolist() == pytest.approx([2.634236, 4.340906], abs=1e-6)


def test_second_step_by_hand():
    p = torch.tensor([3.0, 4.0], requires_grad=True)
    opt = Lamb([p], lr=0.1, weight_decay=0.01, eps=1e-8)
    p.grad = torch.tensor([0.5, -1.0])
    opt.step()
    p1 = p.detach().clone()
    p.grad = torch.tensor([1.0, 1.0])
    opt.step()
    m = [0.9 * 0.05 + 0.1 * 1.0, 0.9 * -0.1 + 0.1 * 1.0]  # [0.145, 0.01]
    v = [0.999 * 0.00025 + 0.001 * 1.0, 0.999 * 0.001 + 0.001 * 1.0]
    bc1, bc2 = 1 - 0.9**2, 1 - 0.999**2
    u = [(m[i] / bc1) / (math.sqrt(v[i] / bc2) + 1e-8) + 0.01 * float(p1[i]) for i in range(2)]
    ratio = float(p1.norm()) / math.hypot(*u)
    assert p.tolist() == pytest.approx([float(p1[i]) - 0.1 * ratio * u[i] for i in range(2)], rel=1e-6)


def test_zero_norm_parameter_and_no_weight_decay_take_the_plain_adam_step():
    bias, _ = one_step([0.0, 0.0], [1.0, -2.0], lr=0.1, weight_decay=0.01)  # ||p|| = 0: ratio 1
    assert bias.tolist() == pytest.approx([-0.1, 0.1], rel=1e-6)
    plain, _ = one_step([3.0, 4.0], [0.5, -1.0], lr=0.1, weight_decay=0.0)  # no decay: no adaptation
    assert plain.tolist() == pytest.approx([2.9, 4.1], rel=1e-6)


def test_tensors_of_one_group_step_as_if_each_had_its_own_optimiser():
    # one update over the whole list: each tensor keeps its own step count, moments and trust
    # ratio (here the bias has no gradient at the second step, so it is one step behind)
    torch.manual_seed(0)
    weight, bias = torch.randn(3, 4, requires_grad=True), torch.zeros(4, requires_grad=True)
    alone = [t.detach().clone().requires_grad_(True) for t in (weight, bias)]
    together = Lamb([weight, bias], lr=0.1, weight_decay=0.01)
    separate = [Lamb([t], lr=0.1, weight_decay=0.01) for t in alone]
    for step in range(3):
        grads = [torch.randn(3, 4), None if step == 1 else torch.randn(4)]
        for t, u, g in zip((weight, bias), alone, grads):
            t.grad, u.grad = g, None if g is None else g.clone()
        together.step()
        for opt in separate:
            opt.step()
    assert torch.equal(weight, alone[0]) and torch.equal(bias, alone[1])
    assert [float(together.state[t]["step"]) for t in (weight, bias)] == [3.0, 2.0]


def test_state_round_trips_through_a_checkpoint():
    p, opt = one_step([3.0, 4.0], [0.5, -1.0], lr=0.1, weight_decay=0.01)
    tensors, plain = ckpt.optimizer_to_tensors(opt)
    tensors = {k: v.clone() for k, v in tensors.items()}  # as written to and read from a file
    q = p.detach().clone().requires_grad_(True)
    restored = Lamb([q], lr=0.1, weight_decay=0.01)
    ckpt.optimizer_from_tensors(restored, tensors, plain)
    for param, o in ((p, opt), (q, restored)):
        param.grad = torch.tensor([1.0, 1.0])
        o.step()
    assert torch.equal(p, q)


def test_make_optimizer_lamb_decays_every_parameter_as_the_odt_code():
    model = DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, n_head=1, context_length=4,
                                         action_head="tanh_gaussian"))
    opt = make_optimizer(model, TrainConfig(optimizer="lamb", weight_decay=5e-4, learning_rate=1e-4))
    assert isinstance(opt, Lamb) and len(opt.param_groups) == 1
    group = opt.param_groups[0]
    assert group["weight_decay"] == 5e-4 and group["eps"] == 1e-8
    assert len(group["params"]) == len(list(model.parameters()))
    adamw = make_optimizer(model, TrainConfig(weight_decay=5e-4))
    assert isinstance(adamw, torch.optim.AdamW) and [g["weight_decay"] for g in adamw.param_groups] == [5e-4, 0.0]


def test_unknown_optimizer_names_the_key():
    with pytest.raises(ConfigError, match="train.optimizer must be one of adamw, lamb, got 'sgd'"):
        TrainConfig(optimizer="sgd")
