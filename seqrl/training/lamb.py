"""LAMB (You et al. 2019, arXiv:1904.00962), the optimiser the ODT code trains with.

The ODT code (facebookresearch/online-dt, main.py and lamb.py) builds it over all of
``model.parameters()`` with lr 1e-4, weight decay 5e-4 and eps 1e-8, bias correction and
averaged gradients, no trust-ratio clipping. Per parameter ``p`` with gradient ``g``::

    m = beta1 m + (1 - beta1) g                 v = beta2 v + (1 - beta2) g^2
    u = (m / (1 - beta1^t)) / (sqrt(v / (1 - beta2^t)) + eps) + weight_decay * p
    r = ||p|| / ||u||   (1 when either norm is 0; only for weight_decay != 0)
    p = p - lr * r * u

The trust ratio r makes every tensor move by lr times its own norm per step, whatever its
gradient's scale; Adam moves every element by up to about lr (less when gradients are noisy). For
weights of std 0.02 that makes Adam's step up to 50x LAMB's at the same lr; on the report002
model at batch 8 the measured ratio is 10x (docs/results.md, the ODT finetuning ablation).
The ODT code's LAMB also rescales the global gradient norm to at most 1.0; it runs after the
0.25 norm clip of its trainer, so it never acts, and this implementation leaves it out (the
trainer's ``train.grad_clip`` is the only clip).
"""

from __future__ import annotations

import torch


class Lamb(torch.optim.Optimizer):
    def __init__(self, params, lr: float = 1e-3, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 weight_decay: float = 0.0):
        if lr <= 0 or eps <= 0 or weight_decay < 0 or not all(0.0 <= b < 1.0 for b in betas):
            raise ValueError(f"invalid LAMB settings: lr={lr}, betas={betas}, eps={eps}, weight_decay={weight_decay}")
        super().__init__(params, dict(lr=lr, betas=tuple(betas), eps=eps, weight_decay=weight_decay))

    @torch.no_grad()
    def step(self, closure=None):
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is not None:
                    self._update(p, group)
        return loss

    def _update(self, p: torch.Tensor, group: dict) -> None:
        beta1, beta2 = group["betas"]
        state = self.state[p]
        if not state:
            state["step"] = torch.zeros((), dtype=torch.float32)
            state["exp_avg"] = torch.zeros_like(p)
            state["exp_avg_sq"] = torch.zeros_like(p)
        state["step"] += 1
        t = float(state["step"])
        m, v = state["exp_avg"], state["exp_avg_sq"]
        m.mul_(beta1).add_(p.grad, alpha=1.0 - beta1)
        v.mul_(beta2).addcmul_(p.grad, p.grad, value=1.0 - beta2)
        update = (m / (1.0 - beta1**t)) / ((v / (1.0 - beta2**t)).sqrt() + group["eps"])
        if group["weight_decay"] != 0:
            update.add_(p, alpha=group["weight_decay"])
            update.mul_(trust_ratio(p, update))
        p.add_(update, alpha=-group["lr"])


def trust_ratio(p: torch.Tensor, update: torch.Tensor) -> torch.Tensor:
    """||p|| / ||update||, or 1 when either norm is zero (a zero-initialised bias, a zero step)."""
    w_norm, u_norm = p.norm(), update.norm()
    ok = (w_norm > 0) & (u_norm > 0)
    return torch.where(ok, w_norm / torch.where(ok, u_norm, torch.ones_like(u_norm)), torch.ones_like(w_norm))
