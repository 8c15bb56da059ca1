"""The reference approaches seqrl is measured against, re-implemented from their descriptions.

Each follows what the original Decision Transformer code (Chen et al. 2021, gym experiments) is
documented to do, written for this project (no code copied). They run seqrl's own
``DecisionTransformer``, so a benchmark compares ways of feeding and stepping the same network:

* ``ReferenceBatcher``: the DT code's ``get_batch``, a per-sample Python loop. Trajectories are
  kept as a list of per-episode arrays; for each of the B samples it draws a trajectory with
  probability proportional to its length, a start step uniformly inside it, slices K steps, computes
  the returns-to-go with a Python loop over the rest of the episode (the DT code's
  ``discount_cumsum``), pads on the left (states 0 before normalisation, actions -10, the rest
  0), normalises the states, and finally stacks the B samples.
* ``ReferenceTrainer``: the DT code's training step, fp32 and eager: one ``get_batch``, a forward
  pass that runs every token through every block (``every_token=True``) and computes every
  prediction head the model has, MSE on the actions where the mask is
  set, backward, gradient clipping at 0.25, AdamW (weight decay on every parameter) and a
  ``LambdaLR`` warm-up, with the loss read back to Python every step.
* ``serial_evaluate``: the DT code's ``evaluate_episode_rtg``, one environment and one episode
  at a time. The history grows by concatenation every step, the whole state history is
  normalised every step, and the last K steps are left-padded to K with an attention mask and
  run through the full model; the action is the prediction at the last state token.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch

from seqrl.data.dataset import TrajectoryDataset
from seqrl.models.decision_transformer import DecisionTransformer


def all_heads(model: DecisionTransformer) -> tuple[str, ...]:
    """Every prediction the model can make: the DT code computes all of them in each forward."""
    cfg = model.config
    return ("action",) + (("state",) if cfg.predict_state else ()) + (("return",) if cfg.predict_return else ())


# ----------------------------------------------------------------------------------------------
# (b) batching: a per-sample Python loop


def discount_cumsum_loop(rewards: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """Returns-to-go of every step of ``rewards``, by a loop from the end (as the DT code does)."""
    out = np.zeros_like(rewards, dtype=np.float64)
    out[-1] = rewards[-1]
    for t in reversed(range(rewards.shape[0] - 1)):
        out[t] = rewards[t] + gamma * out[t + 1]
    return out


class ReferenceBatcher:
    def __init__(
        self,
        dataset: TrajectoryDataset,
        state_mean: np.ndarray,
        state_std: np.ndarray,
        context_length: int = 20,
        max_episode_len: int = 1000,
        return_scale: float = 1000.0,
        seed: int = 0,
    ):
        self.trajectories = [
            {
                "observations": dataset.observations[start : start + length],
                "actions": dataset.actions[start : start + length],
                "rewards": dataset.rewards[start : start + length],
                "terminals": dataset.terminals[start : start + length],
            }
            for start, length in zip(dataset.episode_starts, dataset.episode_lengths)
        ]
        lengths = np.array([len(t["rewards"]) for t in self.trajectories])
        self.p_sample = lengths / lengths.sum()
        self.state_mean, self.state_std = state_mean, state_std
        self.K = context_length
        self.max_episode_len = max_episode_len
        self.return_scale = return_scale
        self.rng = np.random.default_rng(seed)

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        K = self.K
        picks = self.rng.choice(len(self.trajectories), size=batch_size, replace=True, p=self.p_sample)
        s, a, r, d, rtg, timesteps, mask = [], [], [], [], [], [], []
        for index in picks:
            traj = self.trajectories[int(index)]
            state_dim, act_dim = traj["observations"].shape[1], traj["actions"].shape[1]
            si = int(self.rng.integers(0, traj["rewards"].shape[0]))
            s.append(traj["observations"][si : si + K].reshape(1, -1, state_dim))
            a.append(traj["actions"][si : si + K].reshape(1, -1, act_dim))
            r.append(traj["rewards"][si : si + K].reshape(1, -1, 1))
            d.append(traj["terminals"][si : si + K].reshape(1, -1))
            tlen = s[-1].shape[1]
            timesteps.append(np.minimum(np.arange(si, si + tlen), self.max_episode_len - 1).reshape(1, -1))
            # K + 1 returns-to-go (the DT code keeps one more and drops it in the train step)
            rtg.append(discount_cumsum_loop(traj["rewards"][si:])[: tlen + 1].reshape(1, -1, 1))
            if rtg[-1].shape[1] <= tlen:
                rtg[-1] = np.concatenate([rtg[-1], np.zeros((1, 1, 1))], axis=1)

            pad = K - tlen
            s[-1] = np.concatenate([np.zeros((1, pad, state_dim)), s[-1]], axis=1)
            s[-1] = (s[-1] - self.state_mean) / self.state_std
            a[-1] = np.concatenate([np.ones((1, pad, act_dim)) * -10.0, a[-1]], axis=1)
            r[-1] = np.concatenate([np.zeros((1, pad, 1)), r[-1]], axis=1)
            d[-1] = np.concatenate([np.ones((1, pad)) * 2, d[-1]], axis=1)
            rtg[-1] = np.concatenate([np.zeros((1, pad, 1)), rtg[-1]], axis=1) / self.return_scale
            timesteps[-1] = np.concatenate([np.zeros((1, pad)), timesteps[-1]], axis=1)
            mask.append(np.concatenate([np.zeros((1, pad)), np.ones((1, tlen))], axis=1))

        return {
            "states": torch.from_numpy(np.concatenate(s, axis=0)).to(torch.float32),
            "actions": torch.from_numpy(np.concatenate(a, axis=0)).to(torch.float32),
            "rewards": torch.from_numpy(np.concatenate(r, axis=0)).to(torch.float32),
            "dones": torch.from_numpy(np.concatenate(d, axis=0)).to(torch.long),
            "returns_to_go": torch.from_numpy(np.concatenate(rtg, axis=0)).to(torch.float32),  # (B, K + 1, 1)
            "timesteps": torch.from_numpy(np.concatenate(timesteps, axis=0)).to(torch.long),
            "mask": torch.from_numpy(np.concatenate(mask, axis=0)),
        }


# ----------------------------------------------------------------------------------------------
# (c) training: fp32, eager, one get_batch per step


class ReferenceTrainer:
    def __init__(
        self,
        model: DecisionTransformer,
        batcher: ReferenceBatcher,
        batch_size: int = 64,
        learning_rate: float = 1e-4,
        weight_decay: float = 1e-4,
        warmup_steps: int = 10_000,
        grad_clip: float = 0.25,
    ):
        self.model = model
        self.batcher = batcher
        self.batch_size = batch_size
        self.grad_clip = grad_clip
        self.optimizer = torch.optim.AdamW(model.parameters(), lr=learning_rate, weight_decay=weight_decay)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, lambda step: min((step + 1) / warmup_steps, 1.0))
        self.heads = all_heads(model)

    def train_step(self) -> float:
        self.model.train()
        batch = self.batcher.sample(self.batch_size)
        mask = batch["mask"]
        action_target = torch.clone(batch["actions"])
        out = self.model(batch["states"], batch["actions"], batch["returns_to_go"][:, :-1], batch["timesteps"],
                         mask.bool(), heads=self.heads, every_token=True)
        act_dim = out["action"].shape[2]
        action_preds = out["action"].reshape(-1, act_dim)[mask.reshape(-1) > 0]
        action_target = action_target.reshape(-1, act_dim)[mask.reshape(-1) > 0]
        loss = torch.mean((action_preds - action_target) ** 2)
        self.optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.grad_clip)
        self.optimizer.step()
        self.scheduler.step()
        return loss.detach().cpu().item()


# ----------------------------------------------------------------------------------------------
# (a) evaluation: one environment, one episode at a time


def reference_get_action(model: DecisionTransformer, states, actions, returns_to_go, timesteps) -> torch.Tensor:
    """The action for the last step of a history (the DT code's ``get_action``)."""
    K = model.config.context_length
    state_dim, act_dim = states.shape[-1], actions.shape[-1]
    states = states.reshape(1, -1, state_dim)[:, -K:]
    actions = actions.reshape(1, -1, act_dim)[:, -K:]
    returns_to_go = returns_to_go.reshape(1, -1, 1)[:, -K:]
    timesteps = timesteps.reshape(1, -1)[:, -K:]
    n = states.shape[1]
    mask = torch.cat([torch.zeros(K - n), torch.ones(n)]).reshape(1, -1).bool()
    states = torch.cat([torch.zeros((1, K - n, state_dim)), states], dim=1).to(torch.float32)
    actions = torch.cat([torch.zeros((1, K - n, act_dim)), actions], dim=1).to(torch.float32)
    returns_to_go = torch.cat([torch.zeros((1, K - n, 1)), returns_to_go], dim=1).to(torch.float32)
    timesteps = torch.cat([torch.zeros((1, K - n), dtype=torch.long), timesteps], dim=1)
    out = model(states, actions, returns_to_go, timesteps, mask, heads=all_heads(model), every_token=True)
    return out["action"][0, -1]


@torch.no_grad()
def serial_episode(
    model: DecisionTransformer,
    env: gym.Env,
    target_return: float,
    seed: int | None,
    state_mean: np.ndarray,
    state_std: np.ndarray,
    return_scale: float,
    max_episode_len: int = 1000,
) -> dict[str, float]:
    model.eval()
    state_dim = env.observation_space.shape[0]
    act_dim = env.action_space.shape[0]
    mean = torch.from_numpy(np.asarray(state_mean, dtype=np.float32))
    std = torch.from_numpy(np.asarray(state_std, dtype=np.float32))
    last_timestep = model.config.timestep_table_size - 1

    obs, _ = env.reset(seed=seed)
    states = torch.from_numpy(np.asarray(obs)).reshape(1, state_dim).to(torch.float32)
    actions = torch.zeros((0, act_dim), dtype=torch.float32)
    rewards = torch.zeros(0, dtype=torch.float32)
    returns_to_go = torch.tensor(target_return / return_scale, dtype=torch.float32).reshape(1, 1)
    timesteps = torch.zeros((1, 1), dtype=torch.long)
    episode_return, length = 0.0, 0
    for t in range(max_episode_len):
        # a zero placeholder for the action about to be chosen
        actions = torch.cat([actions, torch.zeros((1, act_dim))], dim=0)
        rewards = torch.cat([rewards, torch.zeros(1)])
        action = reference_get_action(model, (states - mean) / std, actions, returns_to_go, timesteps)
        actions[-1] = action
        obs, reward, terminated, truncated, _ = env.step(action.numpy())
        states = torch.cat([states, torch.from_numpy(np.asarray(obs)).reshape(1, state_dim).to(torch.float32)], dim=0)
        rewards[-1] = float(reward)
        next_rtg = returns_to_go[0, -1] - float(reward) / return_scale
        returns_to_go = torch.cat([returns_to_go, next_rtg.reshape(1, 1)], dim=1)
        timesteps = torch.cat([timesteps, torch.full((1, 1), min(t + 1, last_timestep), dtype=torch.long)], dim=1)
        episode_return += float(reward)
        length += 1
        if terminated or truncated:
            break
    return {"return": episode_return, "length": length}


def serial_evaluate(
    model: DecisionTransformer,
    env_fn: Callable[[], gym.Env],
    target_returns: list[float],
    seeds: list[int],
    state_mean: np.ndarray,
    state_std: np.ndarray,
    return_scale: float,
    max_episode_len: int = 1000,
) -> list[dict[str, float]]:
    """One episode per (target, seed), one after the other, each in a fresh environment."""
    results = []
    for target, seed in zip(target_returns, seeds):
        env = env_fn()
        try:
            results.append(serial_episode(model, env, target, seed, state_mean, state_std, return_scale, max_episode_len))
        finally:
            env.close()
    return results
