"""A Decision Transformer acting in many episodes at once.

``DTAgent`` produces the actions of all live episodes of N rows (slots) with one forward pass per
window length. Each row keeps its own timestep, so an evaluator may start a new episode in a row
whose episode ended while the others play on (``start``). Rows whose windows have the same length
(every row past its first K - 1 steps has the full K) share one forward pass; the window of the
last K timesteps is recomputed exactly at every step, with no padding at all, so what a row
computes does not depend on which other rows are in the batch, bit for bit: every forward pass
runs on at least ``MIN_ROWS`` rows (see there), so an episode gives the same actions beside any
other episodes as alone. Left padding plus an attention mask, as the original code does, gives
the same real-token outputs.

What it keeps from step to step (a ring buffer of K timesteps per row, so memory does not grow
with the episode length) is each timestep's three tokens as the model embeds them
(``embed_tokens``): a token depends on its own return-to-go, state or action and its timestep
only, so each step embeds just its new return-to-go and state (for frame stacks, one CNN pass over
the new observations) and, once chosen, its action; the transformer then runs over the window.

``context_length`` L < K conditions each action on the last L timesteps only (the window is then
full, for forward passes and cohorts, from L timesteps on), as the ODT code evaluates (its
``eval_context_length`` 5 with K = 20: decision_transformer.py there, which left-pads those L
steps to K under the attention mask, the same real-token outputs).
"""

from __future__ import annotations


import numpy as np
import torch

from seqrl.models.decision_transformer import DecisionTransformer
from seqrl.models.precision import autocast, native_bf16

# A CPU matrix product gives one row the same bits however many rows it has from 12 rows on; with
# fewer, torch takes other kernels (a matrix-vector product for one row, other work splits between
# two threads up to 11 rows) whose last bits differ, which a falling Hopper amplifies into another
# episode (measured with torch 2.13's CPU kernels, fp32 and bf16, one and two threads; the
# attention's part of the same problem is handled in seqrl.models.gpt). Every forward pass of the
# agent runs on at least this many rows (the first repeated, its copies' outputs dropped);
# tests/evaluation/test_refill.py checks the result bit for bit.
MIN_ROWS = 12


def at_least_min_rows(x: torch.Tensor) -> torch.Tensor:
    """``x`` with its first row repeated up to ``MIN_ROWS`` rows (itself if it has that many)."""
    if x.shape[0] >= MIN_ROWS:
        return x
    return torch.cat([x, x[:1].expand(MIN_ROWS - x.shape[0], *x.shape[1:])])


def resolve_precision(precision: str, device: torch.device, observation_shape: tuple[int, ...]) -> str:
    """"auto": bf16 where benchmarks' bf16-quality validated it (vector observations) and the
    hardware computes bf16 natively (a CUDA device of compute capability 8 or more, a CPU with AMX
    or AVX-512 bf16 instructions), else fp32; "fp32" and "bf16" as they are.

    Only fixed facts decide (the device, the CPU's instruction set, the observations' shape), never
    a timing or the machine's load: bf16 and fp32 give different returns, so one model on one
    machine always evaluates in the same precision."""
    if precision != "auto":
        return precision
    if len(observation_shape) != 1:
        return "fp32"
    return "bf16" if native_bf16(device) else "fp32"


def evaluation_precision(train_precision: str, eval_precision: str, device: torch.device) -> str:
    """The inference precision asked of an evaluation on ``device`` of a model trained in
    ``train_precision``: eval.precision=auto means bf16 for a bf16-trained model where the device
    computes bf16 natively, fp32 where it would be emulated (``resolve_precision`` decides for an
    fp32-trained one); an explicit eval.precision as it is."""
    if eval_precision == "auto" and train_precision == "bf16":
        return "bf16" if native_bf16(device) else "fp32"
    return eval_precision


def saved_model_precision(info: dict, eval_precision: str, device: torch.device) -> str:
    """``evaluation_precision`` of a saved model (``load_model``'s info): trained in its run's
    ``train.precision``, fp32 when the info says none (an imported model)."""
    trained = ((info.get("experiment") or {}).get("train") or {}).get("precision", "fp32")
    return evaluation_precision(trained, eval_precision, device)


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
        self.precision = resolve_precision(precision, self.device, self.config.observation_shape)
        self.slots(0)

    def spawn(self) -> DTAgent:
        """Another agent with the same model and settings, for another group of episodes."""
        return DTAgent(self.model, self.state_mean, self.state_std, self.return_scale, self.device,
                       self.deterministic, self.generator, self.precision, self.window)

    def slots(self, n: int) -> None:
        """Make room for ``n`` rows, none playing yet (``start`` begins an episode in some)."""
        self.n = n
        self.t = np.zeros(n, dtype=np.int64)  # each row's steps taken in its episode
        self.current_return_to_go = np.zeros(n, dtype=np.float64)
        self.tokens: torch.Tensor | None = None  # (n, K, 3, C) in token order, made at the first step

    def reset(self, target_returns: np.ndarray) -> None:
        """Start N = len(target_returns) episodes together, each conditioned on its own target return."""
        target_returns = np.asarray(target_returns, dtype=np.float64)
        self.slots(target_returns.shape[0])
        self.start(np.arange(self.n), target_returns)

    def start(self, rows: np.ndarray, target_returns: np.ndarray) -> None:
        """Begin a new episode in each of ``rows``, conditioned on its target return."""
        self.t[rows] = 0
        self.current_return_to_go[rows] = np.asarray(target_returns, dtype=np.float64) / self.return_scale

    def youngest(self, rows: np.ndarray) -> int:
        """The fewest steps any of ``rows`` has taken (``window`` or more: every window is full)."""
        return int(self.t[rows].min()) if len(rows) else self.window

    def _normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.state_mean is None:
            return obs
        return ((obs - self.state_mean) / self.state_std).astype(np.float32)

    def act(self, obs: np.ndarray, live: np.ndarray) -> np.ndarray:
        """Actions for the live episodes ``live`` (indices into 0..N-1) given their observations."""
        live = np.asarray(live)
        t = self.t[live]
        rows, now, slot = self._position(live)
        self.model.eval()
        with torch.no_grad(), autocast(self.precision, self.device):
            # this step's return-to-go and state tokens; its action token (read by no prediction
            # of this step: it comes after the query) once the action is chosen
            returns = torch.from_numpy(self.current_return_to_go[live].astype(np.float32)).to(self.device)[:, None, None]
            self._store(rows, slot, "R", self._embed("R", returns, now))
            self._store(rows, slot, "S", self._embed("S", self._states(obs), now))
            lengths = np.minimum(t + 1, self.window)
            order = np.argsort(-lengths, kind="stable")  # one forward pass per window length
            parts = [self._predict(live[sel], t[sel], int(lengths[sel[0]]))
                     for sel in np.split(order, np.flatnonzero(np.diff(lengths[order])) + 1)]
            action = parts[0]
            if len(parts) > 1:
                action = action.new_empty((len(live), *action.shape[1:]))
                action[torch.as_tensor(order, device=self.device)] = torch.cat(parts)
            self._store(rows, slot, "A", self._embed("A", action[:, None], now))
        return action.float().cpu().numpy() if action.is_floating_point() else action.cpu().numpy()

    def replace_actions(self, actions: np.ndarray, live: np.ndarray) -> None:
        """The live episodes took ``actions`` at this step instead of the ones ``act`` returned (a
        guide policy's, say, to test what an episode's start decides): their later windows hold
        these. Call it after ``act`` and before ``observe``."""
        rows, now, slot = self._position(np.asarray(live))
        values = torch.as_tensor(np.asarray(actions), device=self.device)
        values = values.float() if values.is_floating_point() else values
        with torch.no_grad(), autocast(self.precision, self.device):
            self._store(rows, slot, "A", self._embed("A", values[:, None], now))

    def _position(self, live: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The live rows, their timesteps as the timestep table takes them (L, 1) and their slots
        in the ring of K timesteps."""
        t = self.t[live]
        now = torch.as_tensor(np.minimum(t, self.config.timestep_table_size - 1)[:, None], device=self.device)
        return torch.as_tensor(live, device=self.device), now, torch.as_tensor(t % self.K, device=self.device)

    def _predict(self, rows: np.ndarray, t: np.ndarray, length: int) -> torch.Tensor:
        """The actions of ``rows``, whose windows all hold ``length`` timesteps (oldest .. newest)."""
        ring = (t[:, None] + np.arange(1 - length, 1)) % self.K
        window = self.tokens[torch.as_tensor(rows[:, None], device=self.device), torch.as_tensor(ring, device=self.device)]
        params = self.model.predict_last_action(None, None, None, None, tokens=at_least_min_rows(window))
        n = len(rows)  # window: (n, length, 3, C); the padding rows' outputs go before any sampling
        params = tuple(p[:n] for p in params) if isinstance(params, tuple) else params[:n]
        return self.model.act(params, deterministic=self.deterministic, generator=self.generator)

    def _embed(self, modality: str, values: torch.Tensor, now: torch.Tensor) -> torch.Tensor:
        """``embed_tokens`` of the live rows' new values (L, 1, ...) at their timesteps ``now`` (L, 1)."""
        return self.model.embed_tokens(modality, at_least_min_rows(values), at_least_min_rows(now))[: len(values)]

    def _states(self, obs: np.ndarray) -> torch.Tensor:
        """The new observations as the state embedding takes them: (L, 1, *obs_shape)."""
        if len(self.config.observation_shape) == 3:  # frame stacks stay uint8 (the CNN scales them)
            return torch.from_numpy(np.asarray(obs, dtype=np.uint8)).to(self.device)[:, None]
        return torch.from_numpy(self._normalize(np.asarray(obs, dtype=np.float32))).to(self.device)[:, None]

    def _store(self, rows: torch.Tensor, slot: torch.Tensor, modality: str, token: torch.Tensor) -> None:
        if self.tokens is None:
            self.tokens = torch.zeros((self.n, self.K, 3, token.shape[-1]), dtype=token.dtype, device=self.device)
        self.tokens[rows, slot, self.config.token_order.index(modality)] = token[:, 0].to(self.tokens.dtype)

    def observe(self, rewards: np.ndarray, live: np.ndarray) -> None:
        """Rewards of the step just taken by the live episodes; advances their time by one step."""
        self.current_return_to_go[live] -= np.asarray(rewards, dtype=np.float64) / self.return_scale
        self.t[live] += 1
