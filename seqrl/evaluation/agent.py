"""A Decision Transformer acting in many episodes at once.

``DTAgent`` produces the actions of all live episodes of N with one forward pass. Every episode of
a batch starts together and advances one step per call, so all live episodes share the same
window length: the window of the last K timesteps is recomputed exactly at every step, with no
padding at all (left padding plus an attention mask, as the original code does, gives the same
real-token outputs).

What it keeps from step to step (a ring buffer of K timesteps, so memory does not grow with the
episode length) is each timestep's three tokens as the model embeds them (``embed_tokens``): a
token depends on its own return-to-go, state or action and its timestep only, so each step embeds
just its new return-to-go and state (for frame stacks, one CNN pass over the new observations)
and, once chosen, its action; the transformer then runs over the whole window.

``context_length`` L < K conditions each action on the last L timesteps only, as the ODT code
evaluates (its ``eval_context_length`` 5 with K = 20: decision_transformer.py there, which
left-pads those L steps to K under the attention mask, the same real-token outputs).
"""

from __future__ import annotations

import numpy as np
import torch

from seqrl.models.decision_transformer import DecisionTransformer


class DTAgent:
    def __init__(
        self,
        model: DecisionTransformer,
        state_mean: np.ndarray | None,
        state_std: np.ndarray | None,
        return_scale: float,
        device: torch.device | str = "cpu",
        deterministic: bool = True,
        generator: torch.Generator | None = None,
        precision: str = "fp32",
        context_length: int | None = None,
    ):
        self.model = model
        self.config = model.config
        self.K = model.config.context_length
        if context_length is not None and not 1 <= context_length <= self.K:
            raise ValueError(f"context_length must be in 1..{self.K} (the model's K), got {context_length}")
        self.window = context_length or self.K  # timesteps each action is conditioned on
        self.state_mean = None if state_mean is None else np.asarray(state_mean, dtype=np.float32)
        self.state_std = None if state_std is None else np.asarray(state_std, dtype=np.float32)
        self.return_scale = float(return_scale)
        self.device = torch.device(device)
        self.deterministic = deterministic
        self.generator = generator
        self.precision = precision
        self.n = 0
        self.t = 0

    def spawn(self) -> DTAgent:
        """Another agent with the same model and settings, for another group of episodes."""
        return DTAgent(self.model, self.state_mean, self.state_std, self.return_scale, self.device,
                       self.deterministic, self.generator, self.precision, self.window)

    def reset(self, target_returns: np.ndarray) -> None:
        """Start N = len(target_returns) episodes, each conditioned on its own target return."""
        target_returns = np.asarray(target_returns, dtype=np.float64)
        self.n = target_returns.shape[0]
        self.t = 0
        self.tokens: torch.Tensor | None = None  # (n, K, 3, C) in token order, made at the first step
        self.current_return_to_go = target_returns / self.return_scale

    def _normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.state_mean is None:
            return obs
        return ((obs - self.state_mean) / self.state_std).astype(np.float32)

    def act(self, obs: np.ndarray, live: np.ndarray) -> np.ndarray:
        """Actions for the live episodes ``live`` (indices into 0..N-1) given their observations."""
        slot = self.t % self.K
        length = min(self.t + 1, self.window)
        order = torch.as_tensor((np.arange(self.t - length + 1, self.t + 1)) % self.K, device=self.device)  # oldest .. newest
        now = torch.full((len(live), 1), min(self.t, self.config.max_episode_len - 1), dtype=torch.long, device=self.device)
        rows = torch.as_tensor(np.asarray(live), device=self.device)
        self.model.eval()
        with torch.no_grad(), self._autocast():
            # this step's return-to-go and state tokens; its action token (read by no prediction
            # of this step: it comes after the query) once the action is chosen
            returns = torch.from_numpy(self.current_return_to_go[live].astype(np.float32)).to(self.device)[:, None, None]
            self._store(rows, slot, "R", self.model.embed_tokens("R", returns, now))
            self._store(rows, slot, "S", self.model.embed_tokens("S", self._states(obs), now))
            window = self.tokens[rows][:, order]  # (L, length, 3, C)
            params = self.model.predict_last_action(None, None, None, None, tokens=window)
            action = self.model.act(params, deterministic=self.deterministic, generator=self.generator)
            self._store(rows, slot, "A", self.model.embed_tokens("A", action[:, None], now))
        return action.float().cpu().numpy() if action.is_floating_point() else action.cpu().numpy()

    def _states(self, obs: np.ndarray) -> torch.Tensor:
        """The new observations as the state embedding takes them: (L, 1, *obs_shape)."""
        if len(self.config.observation_shape) == 3:  # frame stacks stay uint8 (the CNN scales them)
            return torch.from_numpy(np.asarray(obs, dtype=np.uint8)).to(self.device)[:, None]
        return torch.from_numpy(self._normalize(np.asarray(obs, dtype=np.float32))).to(self.device)[:, None]

    def _store(self, rows: torch.Tensor, slot: int, modality: str, token: torch.Tensor) -> None:
        if self.tokens is None:
            self.tokens = torch.zeros((self.n, self.K, 3, token.shape[-1]), dtype=token.dtype, device=self.device)
        self.tokens[rows, slot, self.config.token_order.index(modality)] = token[:, 0].to(self.tokens.dtype)

    def observe(self, rewards: np.ndarray, live: np.ndarray) -> None:
        """Rewards of the step just taken by the live episodes; advances time by one step."""
        self.current_return_to_go[live] -= np.asarray(rewards, dtype=np.float64) / self.return_scale
        self.t += 1

    def _autocast(self):
        import contextlib

        if self.precision == "bf16":
            return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()
