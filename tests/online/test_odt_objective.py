"""ODT's objective: the squashed Gaussian's log-probability and entropy, the temperature's update
direction, and padding kept out of both loss terms. Checked against numbers computed by hand or
by numerical integration, in float64."""

import math

import numpy as np
import pytest
import torch

from seqrl.evaluation.agent import DTAgent
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.models.heads import TanhGaussianHead, tanh_gaussian_entropy, tanh_gaussian_log_prob
from seqrl.training.odt_objective import ODTObjective


def normal_cdf(x):
    return 0.5 * (1.0 + torch.special.erf(x / math.sqrt(2.0)))


def test_log_prob_matches_numerical_derivative_of_the_cdf():
    # P(tanh(u) <= a) = Phi((atanh(a) - mu) / sigma); its numerical derivative is the density of a
    mu, log_sigma = 0.3, -0.5
    a = torch.linspace(-0.95, 0.95, 39, dtype=torch.float64)
    h = 1e-6
    cdf = lambda x: normal_cdf((torch.atanh(x) - mu) / math.exp(log_sigma))  # noqa: E731
    numerical = torch.log((cdf(a + h) - cdf(a - h)) / (2 * h))
    params = (torch.full((39, 1), mu, dtype=torch.float64), torch.full((39, 1), log_sigma, dtype=torch.float64))
    analytic = tanh_gaussian_log_prob(params, a[:, None])
    assert torch.allclose(analytic, numerical, atol=1e-6)


def test_log_prob_sums_over_dimensions_and_integrates_to_one():
    mean = torch.tensor([0.3, -1.0], dtype=torch.float64)
    log_std = torch.tensor([-0.5, 0.2], dtype=torch.float64)
    a = torch.linspace(-1 + 1e-7, 1 - 1e-7, 400_001, dtype=torch.float64)
    per_dim = [tanh_gaussian_log_prob((mean[i : i + 1].expand(len(a), 1), log_std[i : i + 1].expand(len(a), 1)), a[:, None])
               for i in range(2)]
    for lp in per_dim:  # each one-dimensional density integrates to 1 over (-1, 1)
        assert torch.trapezoid(lp.exp(), a).item() == pytest.approx(1.0, abs=1e-4)
    joint = tanh_gaussian_log_prob((mean, log_std), torch.tensor([0.5, -0.25], dtype=torch.float64))
    single = [tanh_gaussian_log_prob((mean[i : i + 1], log_std[i : i + 1]), torch.tensor([[0.5], [-0.25]][i], dtype=torch.float64))
              for i in range(2)]
    assert joint.item() == pytest.approx(float(single[0] + single[1]), abs=1e-12)


def test_entropy_estimate_matches_numerical_integration():
    mean, log_std = 0.4, -0.3
    a = torch.linspace(-1 + 1e-7, 1 - 1e-7, 400_001, dtype=torch.float64)
    params = (torch.full((len(a), 1), mean, dtype=torch.float64), torch.full((len(a), 1), log_std, dtype=torch.float64))
    log_p = tanh_gaussian_log_prob(params, a[:, None])
    exact = -torch.trapezoid(log_p.exp() * log_p, a).item()
    generator = torch.Generator().manual_seed(0)
    one = (torch.tensor([mean], dtype=torch.float64), torch.tensor([log_std], dtype=torch.float64))
    estimate = tanh_gaussian_entropy(one, n_samples=200_000, generator=generator).item()
    assert estimate == pytest.approx(exact, abs=0.01)


def test_entropy_limits():
    generator = torch.Generator().manual_seed(0)
    # a narrow Gaussian at 0 is barely squashed: entropy ~ 0.5 log(2 pi e sigma^2) per dimension
    narrow = (torch.zeros(3), torch.full((3,), -4.0))
    expected = 3 * (0.5 * math.log(2 * math.pi * math.e) - 4.0)
    assert tanh_gaussian_entropy(narrow, 20_000, generator).item() == pytest.approx(expected, abs=0.01)
    # no density on (-1, 1) has more entropy than the uniform one: log 2 per dimension
    wide = (torch.zeros(3), torch.full((3,), 1.5))
    assert tanh_gaussian_entropy(wide, 20_000, generator).item() < 3 * math.log(2.0)


class FixedPolicy:
    """A stand-in model whose head parameters are given tensors (B, K, A)."""

    def __init__(self, mean, log_std):
        self.mean, self.log_std = mean, log_std

    def __call__(self, states, actions, returns_to_go, timesteps, mask, heads):
        return {"action": (self.mean, self.log_std)}


def batch_for(actions, mask):
    B, K, _ = actions.shape
    return {"states": torch.zeros(B, K, 2), "actions": actions, "returns_to_go": torch.zeros(B, K, 1),
            "timesteps": torch.zeros(B, K, dtype=torch.long), "mask": mask}


@pytest.mark.parametrize("log_std, direction", [(-4.0, +1), (0.5, -1)])
def test_temperature_rises_below_target_entropy_and_falls_above(log_std, direction):
    # target -3 for 3 action dimensions; log_std -4 gives entropy ~ -7.7, log_std 0.5 about +0.5
    objective = ODTObjective(act_dim=3, init_temperature=0.1, temperature_lr=1e-4)
    assert objective.target_entropy == -3.0
    policy = FixedPolicy(torch.zeros(4, 5, 3), torch.full((4, 5, 3), log_std))
    batch = batch_for(torch.zeros(4, 5, 3), torch.ones(4, 5, dtype=torch.bool))
    torch.manual_seed(0)
    _, metrics = objective(policy, batch)
    assert (metrics["entropy"].item() < -3.0) == (direction > 0)
    before = objective.log_temperature.item()
    objective.after_step(policy, batch, None)
    # Adam's first step moves log(lambda) by lr against the sign of d/dlog(lambda) = lambda (H - beta)
    assert objective.log_temperature.item() - before == pytest.approx(direction * 1e-4, abs=1e-6)  # float32 spacing


def test_padding_is_excluded_from_both_loss_terms():
    torch.manual_seed(1)
    mask = torch.tensor([[False, True, True], [False, False, True]])
    mean, log_std = torch.randn(2, 3, 2) * 0.5, torch.randn(2, 3, 2) * 0.3 - 1.0
    actions = torch.rand(2, 3, 2) * 1.6 - 0.8
    objective = ODTObjective(act_dim=2, init_temperature=0.5)

    torch.manual_seed(7)
    loss, metrics = objective(FixedPolicy(mean, log_std), batch_for(actions, mask))
    # by hand: NLL and Monte-Carlo entropy (same noise) averaged over the three real steps only
    torch.manual_seed(7)
    entropy = tanh_gaussian_entropy((mean, log_std), 1)[mask].mean()
    nll = -tanh_gaussian_log_prob((mean, log_std), actions)[mask].mean()
    assert metrics["nll"].item() == pytest.approx(nll.item(), rel=1e-6)
    assert metrics["entropy"].item() == pytest.approx(entropy.item(), rel=1e-6)
    assert loss.item() == pytest.approx((nll - 0.5 * entropy).item(), rel=1e-6)

    # anything at padded positions (outputs and targets) leaves the loss unchanged
    pad = ~mask
    mean2, log_std2, actions2 = mean.clone(), log_std.clone(), actions.clone()
    mean2[pad], log_std2[pad], actions2[pad] = 40.0, 2.0, 0.999
    torch.manual_seed(7)
    loss2, metrics2 = objective(FixedPolicy(mean2, log_std2), batch_for(actions2, mask))
    assert loss2.item() == loss.item() and metrics2["entropy"].item() == metrics["entropy"].item()
    # ... while a real position does change it
    mean2[0, 1] += 1.0
    torch.manual_seed(7)
    assert objective(FixedPolicy(mean2, log_std2), batch_for(actions2, mask))[0].item() != loss.item()


def test_gradients_reach_the_policy_but_not_the_temperature():
    mean = torch.zeros(1, 2, 3, requires_grad=True)
    log_std = torch.full((1, 2, 3), -1.0, requires_grad=True)
    objective = ODTObjective(act_dim=3)
    batch = batch_for(torch.full((1, 2, 3), 0.2), torch.ones(1, 2, dtype=torch.bool))
    loss, _ = objective(FixedPolicy(mean, log_std), batch)
    loss.backward()
    assert mean.grad.abs().sum() > 0 and log_std.grad.abs().sum() > 0
    assert objective.log_temperature.grad is None


def test_state_dict_round_trip_continues_identically():
    def steps(objective, n):
        policy = FixedPolicy(torch.zeros(2, 3, 3), torch.full((2, 3, 3), -3.0))
        batch = batch_for(torch.zeros(2, 3, 3), torch.ones(2, 3, dtype=torch.bool))
        for _ in range(n):
            objective(policy, batch)
            objective.after_step(policy, batch, None)

    a = ODTObjective(act_dim=3)
    torch.manual_seed(0)
    steps(a, 3)
    state = a.state_dict()
    b = ODTObjective(act_dim=3)
    b.load_state_dict({"tensors": {k: v.clone() for k, v in state["tensors"].items()}, "plain": state["plain"]})
    torch.manual_seed(1)
    steps(a, 2)
    torch.manual_seed(1)
    steps(b, 2)
    assert a.log_temperature.item() == b.log_temperature.item()
    assert not np.isclose(a.log_temperature.item(), math.log(0.1))


def test_the_evaluated_action_is_tanh_of_the_gaussian_mean_as_in_the_odt_code():
    # the ODT code evaluates SquashedNormal.mean, which is tanh(loc) (not E[tanh(u)]), clamped to the bounds
    head = TanhGaussianHead(4, 2)
    mean, log_std = torch.tensor([[0.3, -2.0]]), torch.tensor([[1.0, 1.0]])  # wide: E[tanh(u)] is far from it
    assert head.act((mean, log_std), deterministic=True)[0].tolist() == pytest.approx([math.tanh(0.3), math.tanh(-2.0)])
    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(3,), act_dim=2, embed_dim=16, n_layer=1, n_head=1,
                                         context_length=4, action_head="tanh_gaussian")).eval()
    agent = DTAgent(model, None, None, 1.0, deterministic=True)
    agent.reset(np.array([1.0]))
    obs = np.array([[0.5, -0.2, 0.1]], np.float32)
    action = agent.act(obs, np.array([0]))
    with torch.no_grad():
        mu, _ = model.predict_last_action(torch.from_numpy(obs)[:, None], torch.zeros(1, 1, 2), torch.ones(1, 1, 1),
                                          torch.zeros(1, 1, dtype=torch.long))
    np.testing.assert_allclose(action, np.tanh(mu.numpy()), atol=1e-6)
