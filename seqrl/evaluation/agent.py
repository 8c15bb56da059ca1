"""A Decision Transformer acting in many episodes at once.

``DTAgent`` keeps, for each of N episodes, the last K states, actions, returns-to-go and
timesteps (a ring buffer, so memory does not grow with the episode length), and produces the
actions of all live episodes with one forward pass. Every episode of a batch starts together and
advances one step per call, so all live episodes share the same window length: the window is
recomputed exactly, with no padding at all (left padding plus an attention mask, as the original
code does, gives the same real-token outputs).

For frame stacks the ring buffer holds each step's CNN state embedding instead of its stack: the
embedding depends on that step's observation only (the timestep embedding is added later, in the
model), so each step encodes just the new observation, and the window the transformer sees is
the one full recomputation gives. Vector states are stored as they are (their linear embedding
costs next to nothing).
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
    ):
        self.model = model
        self.config = model.config
        self.K = model.config.context_length
        self.state_mean = None if state_mean is None else np.asarray(state_mean, dtype=np.float32)
        self.state_std = None if state_std is None else np.asarray(state_std, dtype=np.float32)
        self.return_scale = float(return_scale)
        self.device = torch.device(device)
        self.deterministic = deterministic
        self.generator = generator
        self.precision = precision
        self.n = 0
        self.t = 0

    def spawn(self) -> "DTAgent":
        """Another agent with the same model and settings, for another group of episodes."""
        return DTAgent(self.model, self.state_mean, self.state_std, self.return_scale, self.device,
                       self.deterministic, self.generator, self.precision)

    def reset(self, target_returns: np.ndarray) -> None:
        """Start N = len(target_returns) episodes, each conditioned on its own target return."""
        target_returns = np.asarray(target_returns, dtype=np.float64)
        n, K, cfg = target_returns.shape[0], self.K, self.config
        self.n = n
        self.t = 0
        self.cache_embeddings = len(cfg.observation_shape) == 3  # frames: keep CNN outputs, not stacks
        self.states = None if self.cache_embeddings else np.zeros((n, K, *cfg.observation_shape), dtype=np.float32)
        self.state_embeddings: torch.Tensor | None = None  # (n, K, C), made at the first step in the encoder's dtype
        if cfg.discrete_actions:
            self.actions = np.zeros((n, K), dtype=np.int64)
        else:
            self.actions = np.zeros((n, K, cfg.act_dim), dtype=np.float32)
        self.returns_to_go = np.zeros((n, K), dtype=np.float64)
        self.current_return_to_go = target_returns / self.return_scale

    def _normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.state_mean is None:
            return obs
        return ((obs - self.state_mean) / self.state_std).astype(np.float32)

    def act(self, obs: np.ndarray, live: np.ndarray) -> np.ndarray:
        """Actions for the live episodes ``live`` (indices into 0..N-1) given their observations."""
        slot = self.t % self.K
        self.returns_to_go[live, slot] = self.current_return_to_go[live]
        # the current action is unknown: a zero placeholder, never seen by its own prediction
        self.actions[live, slot] = 0
        length = min(self.t + 1, self.K)
        order = (np.arange(self.t - length + 1, self.t + 1)) % self.K  # oldest .. newest
        timesteps = np.minimum(np.arange(self.t - length + 1, self.t + 1), self.config.max_episode_len - 1)

        actions = torch.from_numpy(self.actions[live][:, order]).to(self.device)
        rtg = torch.from_numpy(self.returns_to_go[live][:, order].astype(np.float32)).to(self.device)[..., None]
        ts = torch.from_numpy(np.broadcast_to(timesteps, (len(live), length)).copy()).to(self.device)
        self.model.eval()
        with torch.no_grad(), self._autocast():
            states, state_embeddings = self._window_states(obs, live, slot, order)
            params = self.model.predict_last_action(states, actions, rtg, ts, state_embeddings=state_embeddings)
            action = self.model.act(params, deterministic=self.deterministic, generator=self.generator)
        action = action.float().cpu().numpy() if action.is_floating_point() else action.cpu().numpy()
        self.actions[live, slot] = action
        return action

    def _window_states(self, obs: np.ndarray, live: np.ndarray, slot: int, order: np.ndarray):
        """Store the new observations; the window's states (L, k, *obs_shape), or for frames their
        state embeddings (L, k, C), of which only the new ones are computed here."""
        if not self.cache_embeddings:
            self.states[live, slot] = self._normalize(obs)
            return torch.from_numpy(self.states[live][:, order]).to(self.device), None
        frames = torch.from_numpy(np.asarray(obs, dtype=np.uint8)).to(self.device)
        new = self.model.embed_states(frames[:, None])  # (L, 1, C)
        if self.state_embeddings is None:
            self.state_embeddings = torch.zeros((self.n, self.K, new.shape[-1]), dtype=new.dtype, device=self.device)
        rows = torch.as_tensor(np.asarray(live), device=self.device)
        self.state_embeddings[rows, slot] = new[:, 0]
        return None, self.state_embeddings[rows][:, torch.as_tensor(order, device=self.device)]

    def observe(self, rewards: np.ndarray, live: np.ndarray) -> None:
        """Rewards of the step just taken by the live episodes; advances time by one step."""
        self.current_return_to_go[live] -= np.asarray(rewards, dtype=np.float64) / self.return_scale
        self.t += 1

    def _autocast(self):
        import contextlib

        if self.precision == "bf16":
            return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()
