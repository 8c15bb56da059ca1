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
weights of std 0.02 that makes Adam's step up to 50x LAMB's at the same lr; on the dt-architecture
model at batch 8 the measured ratio is 10x (docs/results/odt.md, the finetuning ablation).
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
            params = [p for p in group["params"] if p.grad is not None]
            if params:
                self._update(params, group)
        return loss

    def _update(self, params: list[torch.Tensor], group: dict) -> None:
        """One step of every tensor of a group as whole-list (foreach) operations, the same arithmetic
        as a loop over the tensors in fewer calls (on the odt/dt-architecture model's 50 tensors, 4.3 ms a
        step against the loop's 5.2 on one contended core)."""
        beta1, beta2 = group["betas"]
        states = [self._state(p) for p in params]
        grads = [p.grad for p in params]
        m, v = [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states]
        for s in states:
            s["step"] += 1
        steps = [float(s["step"]) for s in states]
        torch._foreach_mul_(m, beta1)
        torch._foreach_add_(m, grads, alpha=1.0 - beta1)
        torch._foreach_mul_(v, beta2)
        torch._foreach_addcmul_(v, grads, grads, value=1.0 - beta2)
        denom = torch._foreach_div(v, [1.0 - beta2**t for t in steps])
        torch._foreach_sqrt_(denom)
        torch._foreach_add_(denom, group["eps"])
        update = torch._foreach_div(m, [1.0 - beta1**t for t in steps])
        torch._foreach_div_(update, denom)
        if group["weight_decay"] != 0:
            torch._foreach_add_(update, params, alpha=group["weight_decay"])
            torch._foreach_mul_(update, trust_ratios(params, update))
        torch._foreach_add_(params, update, alpha=-group["lr"])

    def _state(self, p: torch.Tensor) -> dict:
        state = self.state[p]
        if not state:
            state["step"] = torch.zeros((), dtype=torch.float32)
            state["exp_avg"] = torch.zeros_like(p)
            state["exp_avg_sq"] = torch.zeros_like(p)
        return state


def trust_ratios(params: list[torch.Tensor], updates: list[torch.Tensor]) -> list[torch.Tensor]:
    """||p|| / ||update|| per tensor, or 1 where either norm is zero (a zero-initialised bias, a zero step)."""
    w_norm, u_norm = torch.stack(torch._foreach_norm(params)), torch.stack(torch._foreach_norm(updates))
    ok = (w_norm > 0) & (u_norm > 0)
    ratio = torch.where(ok, w_norm / torch.where(ok, u_norm, torch.ones_like(u_norm)), torch.ones_like(w_norm))
    return list(ratio.unbind())
