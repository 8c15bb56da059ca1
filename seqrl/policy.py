"""A trained Decision Transformer as a plain single-environment policy.

    policy = seqrl.load_policy("runs/my_run")
    obs, _ = env.reset(seed=0)
    policy.reset(target_return=3600)
    action = policy.act(obs)                       # first step: no reward yet
    obs, reward, terminated, truncated, _ = env.step(action)
    action = policy.act(obs, reward)               # later steps: the reward of the last step
    policy.replace_action(other_action)            # optional: the episode took another action
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from seqrl.config import EvalConfig
from seqrl.evaluation.agent import DTAgent, saved_model_precision
from seqrl.training.checkpoint import load_model


class Policy:
    def __init__(self, agent: DTAgent, info: dict):
        self.agent = agent
        self.info = info
        self.env_id = info.get("env_id")
        self._started = False
        self._live = np.array([0])

    def reset(self, target_return: float | None = None) -> None:
        if target_return is None:
            targets = self.info.get("target_returns") or []
            if not targets:
                raise ValueError("this checkpoint has no default target return: pass target_return")
            target_return = targets[0]
        self.agent.reset(np.array([float(target_return)]))
        self._started = False

    def act(self, observation: np.ndarray, reward: float | None = None) -> np.ndarray:
        if self._started:
            if reward is None:
                raise ValueError("pass the reward of the previous step to act() after the first step")
            self.agent.observe(np.array([float(reward)]), self._live)
        self._started = True
        return self.agent.act(np.asarray(observation)[None], self._live)[0]

    def replace_action(self, action: np.ndarray) -> None:
        """The episode took ``action`` at this step, not the one ``act`` returned: the policy's
        history holds it from now on (call it before the next ``act``)."""
        if not self._started:
            raise ValueError("replace_action() replaces the action of a step: call act() first")
        self.agent.replace_actions(np.asarray(action)[None], self._live)


def load_policy(path: str | Path, device: str = "cpu", deterministic: bool = True,
                context_length: int | None = None, precision: str | None = None) -> Policy:
    """The policy of a run folder or saved model folder, acting as ``seqrl eval`` does: with
    ``context_length=None`` on as many timesteps as the run evaluated with (its
    ``eval.context_length``, the model's K when it set none), with ``precision=None`` in the
    inference precision ``seqrl eval`` picks for it (its ``eval.precision``, ``auto`` when it set
    none: bf16 for a bf16-trained model where the hardware computes bf16 natively)."""
    path = Path(path)
    if (path / "model" / "model.json").exists():
        path = path / "model"
    model, info = load_model(path, device)
    info.setdefault("return_scale", 1000.0)
    saved_eval = (info.get("experiment") or {}).get("eval") or {}
    if context_length is None:
        context_length = saved_eval.get("context_length")
    if precision is None:
        precision = saved_model_precision(info, saved_eval.get("precision", EvalConfig.precision),
                                          next(model.parameters()).device)
    agent = DTAgent(model, info.get("state_mean"), info.get("state_std"), info["return_scale"], device,
                    deterministic=deterministic, context_length=context_length, precision=precision)
    return Policy(agent, info)
