"""The Online Decision Transformer objective (Zheng et al. 2022, section 4.1).

The policy is a tanh-squashed diagonal Gaussian. Training minimises the negative log-likelihood
of the dataset actions minus a temperature lambda times the policy entropy, while lambda itself
is learned so that the entropy stays above a target beta (default -dim(A))::

    loss(theta)   = E[-log pi(a | s, g)] - lambda * H[pi(. | s, g)]
    loss(lambda)  = lambda * (H - beta)        (H held fixed)

Gradient descent on ``loss(lambda)`` raises lambda while H < beta and lowers it while H > beta,
the dual of the constraint H >= beta. lambda = exp(log_lambda) has its own Adam optimiser, as in
the ODT code (trainer.py there: the temperature loss uses the entropy of the same batch, after the
policy step). Both terms average over real steps only; the ODT code averages the entropy over
padded positions too, which lets padding shift the constraint.

``CategoricalODTObjective`` is the same objective for discrete actions (Atari, as the Survey
report extends ODT): a softmax policy, the NLL of the dataset's action indices and the exact
entropy ``-sum_a p(a) log p(a)``. Its default target entropy is ``0.5 * log|A|``: ODT's -dim(A)
cannot bind here (a categorical's entropy is never negative, so lambda would only decay to 0).
exp(H) is the number of equally likely actions the policy spreads over, so H >= 0.5 log|A| keeps
at least sqrt(|A|) "effective" actions: 2 of Breakout's 4, about 2.4 of Pong's 6. Discrete SAC
uses a much higher target, 0.98 log|A| (Christodoulou 2019, arXiv:1910.07207; CleanRL's
sac_atari.py: 0.89 log|A|), but there a Q-function shapes the policy; here the likelihood of the
data is all that does, and a near-uniform policy would be a poor imitation.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from seqrl.models.heads import categorical_entropy, categorical_log_prob, tanh_gaussian_entropy, tanh_gaussian_log_prob
from seqrl.training import checkpoint as ckpt
from seqrl.training.losses import Objective, masked_mean


STATS_SAMPLES = 16  # Monte-Carlo samples per position for policy_stats


class ODTObjective(Objective):
    """NLL minus lambda times entropy, with lambda tuned towards a target entropy.

    ``act_dim`` sets the default target entropy ``-act_dim``. The temperature stays on the CPU (a
    0-dim tensor combines with tensors on any device) so that the objective needs no device.
    """

    heads = ("action",)

    def __init__(
        self,
        act_dim: int,
        init_temperature: float = 0.1,  # ODT code default
        target_entropy: float | None = None,
        temperature_lr: float = 1e-4,  # ODT code: Adam(lr=1e-4, betas=(0.9, 0.999))
        entropy_samples: int = 1,  # Monte-Carlo samples per position (the ODT code draws 1)
    ):
        if init_temperature <= 0:
            raise ValueError(f"init_temperature must be > 0, got {init_temperature}")
        self.target_entropy = float(self.default_target_entropy(act_dim) if target_entropy is None else target_entropy)
        self.entropy_samples = entropy_samples
        self.log_temperature = torch.tensor(math.log(init_temperature), requires_grad=True)
        self.temperature_optimizer = torch.optim.Adam([self.log_temperature], lr=temperature_lr, betas=(0.9, 0.999))
        self._entropy: torch.Tensor | None = None  # the last batch's entropy, for after_step

    @property
    def temperature(self) -> torch.Tensor:
        return self.log_temperature.exp()

    # -- the policy's distribution: what the discrete sibling replaces ---------------------------
    @staticmethod
    def default_target_entropy(act_dim: int) -> float:
        return -float(act_dim)  # ODT paper and code

    def log_prob_and_entropy(self, head_params, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """log pi(a_t) of the batch's actions and the policy's entropy, each (B, K)."""
        mean, log_std = (p.float() for p in head_params)  # (B, K, A) each; log-probs in fp32 under bf16
        log_prob = tanh_gaussian_log_prob((mean, log_std), actions.float())
        return log_prob, tanh_gaussian_entropy((mean, log_std), self.entropy_samples)

    def distribution_stats(self, head_params, actions: torch.Tensor, generator: torch.Generator) -> dict[str, torch.Tensor]:
        """Per-position (B, K) diagnostics of the policy: NLL of ``actions``, entropy, the mean
        pre-squash std, and how far the evaluated action tanh(mu) is from the mean of the sampled
        ones, E[tanh(mu + sigma eps)] (they differ where the Gaussian is wide or saturates)."""
        mean, log_std = (p.float() for p in head_params)
        noise = torch.randn((STATS_SAMPLES, *mean.shape), generator=generator, device=mean.device)
        sampled_mean = torch.tanh(mean + log_std.exp() * noise).mean(0)
        return {
            "nll": -tanh_gaussian_log_prob((mean, log_std), actions.float()),
            "entropy": tanh_gaussian_entropy((mean, log_std), STATS_SAMPLES, generator),
            "std": log_std.exp().mean(-1),
            "mean_action_gap": (torch.tanh(mean) - sampled_mean).abs().mean(-1),
        }

    @torch.no_grad()
    def policy_stats(self, model, batch, generator: torch.Generator) -> dict[str, float]:
        """``distribution_stats`` averaged over the real steps of ``batch``, dropout off; draws
        only from ``generator``, so training's random streams are untouched."""
        model.eval()
        out = model(batch["states"], batch["actions"], batch["returns_to_go"], batch["timesteps"],
                    batch["mask"], heads=self.heads)
        stats = self.distribution_stats(out["action"], batch["actions"], generator)
        return {k: float(masked_mean(v, batch["mask"])) for k, v in stats.items()}

    def __call__(self, model, batch):
        out = model(batch["states"], batch["actions"], batch["returns_to_go"], batch["timesteps"],
                    batch["mask"], heads=self.heads)
        mask = batch["mask"]
        log_prob, entropy_per_step = self.log_prob_and_entropy(out["action"], batch["actions"])  # (B, K) each
        nll = -masked_mean(log_prob, mask)
        entropy = masked_mean(entropy_per_step, mask)
        temperature = self.temperature.detach()
        loss = nll - temperature * entropy
        self._entropy = entropy.detach()
        return loss, {"nll": nll.detach(), "entropy": self._entropy, "temperature": temperature}

    def after_step(self, model, batch, outputs) -> dict[str, float]:
        if self._entropy is None:
            return {}
        gap = (self._entropy.float().cpu() - self.target_entropy)
        temperature_loss = self.temperature * gap
        self.temperature_optimizer.zero_grad(set_to_none=True)
        temperature_loss.backward()
        self.temperature_optimizer.step()
        self._entropy = None
        return {"temperature_loss": temperature_loss.detach()}

    # -- checkpoints: every tensor to safetensors, the optimiser's layout to JSON ------------------
    def state_dict(self) -> dict[str, Any]:
        tensors, plain = ckpt.optimizer_to_tensors(self.temperature_optimizer, prefix="temperature_optimizer")
        tensors["log_temperature"] = self.log_temperature.detach().clone()
        return {"tensors": tensors, "plain": {"temperature_optimizer": plain, "target_entropy": self.target_entropy}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        tensors, plain = state.get("tensors", {}), state.get("plain", {})
        if "log_temperature" not in tensors:
            return  # a checkpoint written by another objective (e.g. offline DT pretraining)
        with torch.no_grad():
            self.log_temperature.copy_(tensors["log_temperature"])
        ckpt.optimizer_from_tensors(self.temperature_optimizer, tensors, plain["temperature_optimizer"],
                                    prefix="temperature_optimizer")


class CategoricalODTObjective(ODTObjective):
    """ODT's objective for a softmax policy over ``act_dim`` discrete actions, with the exact
    entropy (``entropy_samples`` is not used); default target entropy 0.5 log|A| (module doc)."""

    TARGET_ENTROPY_FRACTION = 0.5

    @staticmethod
    def default_target_entropy(act_dim: int) -> float:
        return CategoricalODTObjective.TARGET_ENTROPY_FRACTION * math.log(act_dim)

    def log_prob_and_entropy(self, head_params, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits = head_params.float()  # (B, K, n_actions)
        return categorical_log_prob(logits, actions), categorical_entropy(logits)

    def distribution_stats(self, head_params, actions: torch.Tensor, generator: torch.Generator) -> dict[str, torch.Tensor]:
        log_prob, entropy = self.log_prob_and_entropy(head_params, actions)
        return {"nll": -log_prob, "entropy": entropy}


def make_odt_objective(action_head: str, act_dim: int, **options) -> ODTObjective:
    """The ODT objective for a model's action head ("tanh_gaussian" or "categorical")."""
    if action_head == "tanh_gaussian":
        return ODTObjective(act_dim, **options)
    if action_head == "categorical":
        return CategoricalODTObjective(act_dim, **options)
    raise ValueError(f"ODT needs a stochastic action head (tanh_gaussian or categorical), got '{action_head}'")
