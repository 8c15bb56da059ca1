"""Training objectives. Each maps (model, batch) to a loss and metrics, with padding excluded.

``DTObjective``: masked MSE on continuous actions (DT), cross-entropy on discrete ones (DT Atari),
plus optional next-state and return-to-go losses with their own weights. ODT's objective lives in
``seqrl.training.odt_objective`` and plugs into the same trainer.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` (B, K, ...) over the positions where ``mask`` (B, K) is True."""
    mask = mask.to(values.dtype)
    while mask.dim() < values.dim():
        mask = mask.unsqueeze(-1)
    per_position = values.numel() // mask.numel()
    return (values * mask).sum() / (mask.sum() * per_position).clamp_min(1.0)


class Objective:
    """What the trainer minimises. Subclasses may own extra parameters and their optimisers."""

    heads: tuple[str, ...] = ("action",)

    def __call__(self, model, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, Any]]:
        raise NotImplementedError

    def after_step(self, model, batch, outputs) -> dict[str, float]:
        """Called after the model's optimiser step (e.g. ODT's temperature update)."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


class DTObjective(Objective):
    def __init__(self, state_loss_weight: float = 0.0, return_loss_weight: float = 0.0):
        self.state_loss_weight = state_loss_weight
        self.return_loss_weight = return_loss_weight
        # heads whose loss weight is 0 are not computed at all
        self.heads = ("action",) + (("state",) if state_loss_weight else ()) + (("return",) if return_loss_weight else ())

    def __call__(self, model, batch):
        if model.config.action_head == "tanh_gaussian":
            raise ValueError("DTObjective trains deterministic or categorical heads; a tanh_gaussian head needs seqrl.online.ODTObjective")
        out = model(batch["states"], batch["actions"], batch["returns_to_go"], batch["timesteps"],
                    batch["mask"], heads=self.heads)
        mask = batch["mask"]
        if model.config.discrete_actions:
            logits = out["action"]  # (B, K, n_actions)
            ce = F.cross_entropy(logits.flatten(0, 1).float(), batch["actions"].flatten(), reduction="none")
            action_loss = masked_mean(ce.view(mask.shape), mask)
        else:
            action_loss = masked_mean((out["action"].float() - batch["actions"]) ** 2, mask)
        loss = action_loss
        metrics = {"action_loss": action_loss.detach()}
        # next-step targets exist where both t and t+1 are real steps of the window
        next_mask = mask[:, 1:] & mask[:, :-1]
        if "state" in out:
            state_loss = masked_mean((out["state"][:, :-1].float() - batch["states"][:, 1:]) ** 2, next_mask)
            loss = loss + self.state_loss_weight * state_loss
            metrics["state_loss"] = state_loss.detach()
        if "return" in out:
            return_loss = masked_mean((out["return"][:, :-1].float() - batch["returns_to_go"][:, 1:]) ** 2, next_mask)
            loss = loss + self.return_loss_weight * return_loss
            metrics["return_loss"] = return_loss.detach()
        return loss, metrics


class MultiEnvObjective(Objective):
    """DT's action loss over a batch of several environments' windows (``MixedSampler``'s, for a
    ``MultiEnvDecisionTransformer``): each real step's squared error averaged over its action
    dimensions, then over every real step of the batch, so that an environment weighs by its
    steps in the batch whatever its action size. Also logged per environment."""

    def __call__(self, model, batch):
        states = {name: batch[f"states/{name}"] for name in model.names}
        actions = {name: batch[f"actions/{name}"] for name in model.names}
        out = model(states, actions, batch["returns_to_go"], batch["timesteps"], batch["mask"])
        masks = batch["mask"].split([states[name].shape[0] for name in model.names])
        steps = [mask.sum() for mask in masks]
        metrics, total = {}, 0.0
        for name, mask, n in zip(model.names, masks, steps):
            loss = masked_mean((out[name].float() - actions[name]) ** 2, mask)
            metrics[f"action_loss/{name}"] = loss.detach()
            total = total + loss * n
        loss = total / torch.stack(steps).sum().clamp_min(1)
        metrics["action_loss"] = loss.detach()
        return loss, metrics
