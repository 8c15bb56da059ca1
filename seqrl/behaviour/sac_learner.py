"""Soft Actor-Critic's learner (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and
Applications"): twin Q critics, a tanh-squashed Gaussian actor and automatic entropy tuning, as
plain parameter pytrees. The whole gradient step (critic, actor, temperature, Polyak average) and
the choice of the next action run in one ``jax.jit`` call per environment step: on a CPU the update
of two 256x256 networks, not the simulator, is the bottleneck, and one compiled call removes the
per-op dispatch that eager frameworks pay (see BENCHMARKS.md for the measured comparison with
Stable-Baselines3). The learner state is saved as safetensors, the actor in torch's layout.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.behaviour.sac_config import SACConfig
from seqrl.utils.io import save_safetensors

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


# ----------------------------------------------------------------------------------------------
# Networks as plain parameter pytrees: a list of (W, b) pairs per MLP.


def _init_mlp(key, sizes: list[int], n_stacked: int | None = None):
    """Uniform fan-in init as torch.nn.Linear does; ``n_stacked`` adds a leading axis (twin critics)."""
    import jax

    params = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        key, k_w, k_b = jax.random.split(key, 3)
        bound = 1.0 / np.sqrt(fan_in)
        shape_w = (fan_in, fan_out) if n_stacked is None else (n_stacked, fan_in, fan_out)
        shape_b = (fan_out,) if n_stacked is None else (n_stacked, fan_out)
        params.append(
            (
                jax.random.uniform(k_w, shape_w, minval=-bound, maxval=bound),
                jax.random.uniform(k_b, shape_b, minval=-bound, maxval=bound),
            )
        )
    return params


def _mlp(params, x):
    import jax

    for w, b in params[:-1]:
        x = jax.nn.relu(x @ w + b)
    w, b = params[-1]
    return x @ w + b


def _twin_q(critic_params, obs, action):
    """Both critics in one batched pass: returns (2, B)."""
    import jax
    import jax.numpy as jnp

    x = jnp.concatenate([obs, action], axis=-1)
    return jax.vmap(_mlp, in_axes=(0, None))(critic_params, x)[..., 0]


def _actor_distribution(actor_params, obs):
    import jax.numpy as jnp

    out = _mlp(actor_params, obs)
    mean, log_std = jnp.split(out, 2, axis=-1)
    # squash log_std into [LOG_STD_MIN, LOG_STD_MAX] smoothly rather than clipping its gradient away
    log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(log_std) + 1.0)
    return mean, log_std


def _sample_action(actor_params, obs, key):
    """Reparameterised tanh-Gaussian sample and its log-probability (squash-corrected)."""
    import jax
    import jax.numpy as jnp

    mean, log_std = _actor_distribution(actor_params, obs)
    std = jnp.exp(log_std)
    noise = jax.random.normal(key, mean.shape)
    pre_tanh = mean + std * noise
    log_prob = jnp.sum(-0.5 * noise**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)
    # log(1 - tanh(u)^2) written stably as 2 * (log 2 - u - softplus(-2u))
    log_prob -= jnp.sum(2.0 * (jnp.log(2.0) - pre_tanh - jax.nn.softplus(-2.0 * pre_tanh)), axis=-1)
    return jnp.tanh(pre_tanh), log_prob


# ----------------------------------------------------------------------------------------------
# The learner state and the one compiled step.


def make_functions(cfg: SACConfig, obs_dim: int, act_dim: int):
    import jax
    import jax.numpy as jnp
    import optax

    optimizer = optax.adam(cfg.learning_rate)
    target_entropy = -float(act_dim)

    def init(key):
        k_actor, k_critic, k_state = jax.random.split(key, 3)
        actor = _init_mlp(k_actor, [obs_dim, *cfg.hidden_sizes, 2 * act_dim])
        critic = _init_mlp(k_critic, [obs_dim + act_dim, *cfg.hidden_sizes, 1], n_stacked=2)
        log_alpha = jnp.asarray(np.log(cfg.init_temperature), dtype=jnp.float32)
        return {
            "actor": actor,
            "critic": critic,
            "critic_target": jax.tree_util.tree_map(jnp.copy, critic),
            "log_alpha": log_alpha,
            "actor_opt": optimizer.init(actor),
            "critic_opt": optimizer.init(critic),
            "alpha_opt": optimizer.init(log_alpha),
            "key": k_state,
        }

    def update(state, batch):
        key, k_next, k_new = jax.random.split(state["key"], 3)
        obs, action, reward, next_obs, terminated = batch
        alpha = jnp.exp(state["log_alpha"])

        # critic: soft Bellman target from the target networks; truncation bootstraps (only
        # `terminated` stops the return)
        next_action, next_log_prob = _sample_action(state["actor"], next_obs, k_next)
        next_q = jnp.min(_twin_q(state["critic_target"], next_obs, next_action), axis=0)
        target = reward + cfg.gamma * (1.0 - terminated) * (next_q - alpha * next_log_prob)
        target = jax.lax.stop_gradient(target)

        def critic_loss_fn(critic):
            q = _twin_q(critic, obs, action)
            return 0.5 * jnp.sum(jnp.mean((q - target[None]) ** 2, axis=1)), q

        (critic_loss, q), critic_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(state["critic"])
        updates, critic_opt = optimizer.update(critic_grads, state["critic_opt"])
        critic = optax.apply_updates(state["critic"], updates)

        # actor: maximise min-Q of a fresh reparameterised action plus entropy
        def actor_loss_fn(actor):
            new_action, log_prob = _sample_action(actor, obs, k_new)
            q_new = jnp.min(_twin_q(critic, obs, new_action), axis=0)
            return jnp.mean(alpha * log_prob - q_new), log_prob

        (actor_loss, log_prob), actor_grads = jax.value_and_grad(actor_loss_fn, has_aux=True)(state["actor"])
        updates, actor_opt = optimizer.update(actor_grads, state["actor_opt"])
        actor = optax.apply_updates(state["actor"], updates)

        # temperature: keep the policy entropy near -dim(A)
        entropy_gap = jax.lax.stop_gradient(log_prob + target_entropy)

        def alpha_loss_fn(log_alpha):
            return -jnp.mean(log_alpha * entropy_gap)

        alpha_loss, alpha_grad = jax.value_and_grad(alpha_loss_fn)(state["log_alpha"])
        updates, alpha_opt = optimizer.update(alpha_grad, state["alpha_opt"])
        log_alpha = optax.apply_updates(state["log_alpha"], updates)

        critic_target = jax.tree_util.tree_map(
            lambda t, s: (1.0 - cfg.tau) * t + cfg.tau * s, state["critic_target"], critic
        )
        new_state = {
            "actor": actor,
            "critic": critic,
            "critic_target": critic_target,
            "log_alpha": log_alpha,
            "actor_opt": actor_opt,
            "critic_opt": critic_opt,
            "alpha_opt": alpha_opt,
            "key": key,
        }
        metrics = {
            "critic_loss": critic_loss,
            "actor_loss": actor_loss,
            "alpha": alpha,
            "alpha_loss": alpha_loss,
            "q_mean": jnp.mean(q),
            "entropy": -jnp.mean(log_prob),
        }
        return new_state, metrics

    def update_and_act(state, batch, next_env_obs):
        """One gradient step, then sample the next environment action with the updated actor."""
        state, metrics = update(state, batch)
        key, k_act = jax.random.split(state["key"])
        state["key"] = key
        action, _ = _sample_action(state["actor"], next_env_obs[None], k_act)
        return state, action[0], metrics

    def act(state, env_obs):
        key, k_act = jax.random.split(state["key"])
        action, _ = _sample_action(state["actor"], env_obs[None], k_act)
        return key, action[0]

    def deterministic_action(actor, obs):
        mean, _ = _actor_distribution(actor, obs)
        return jnp.tanh(mean)

    return (
        init,
        jax.jit(update_and_act, donate_argnums=0),
        jax.jit(act),
        jax.jit(deterministic_action),
    )


# ----------------------------------------------------------------------------------------------
# Saving parameters: safetensors for arrays, JSON for everything else.


def flatten_params(tree) -> dict[str, np.ndarray]:
    import jax

    leaves = jax.tree_util.tree_leaves(tree)
    return {f"{i:04d}": np.asarray(leaf) for i, leaf in enumerate(leaves)}


def unflatten_params(template, arrays: dict[str, np.ndarray]):
    import jax
    import jax.numpy as jnp

    leaves, treedef = jax.tree_util.tree_flatten(template)
    if len(arrays) != len(leaves):
        raise ValueError(f"checkpoint holds {len(arrays)} tensors, the learner expects {len(leaves)}")
    new_leaves = []
    for i, leaf in enumerate(leaves):
        arr = arrays[f"{i:04d}"]
        if arr.shape != np.shape(leaf):
            raise ValueError(f"checkpoint tensor {i} has shape {arr.shape}, expected {np.shape(leaf)}")
        new_leaves.append(jnp.asarray(arr, dtype=jnp.asarray(leaf).dtype))
    return jax.tree_util.tree_unflatten(treedef, new_leaves)


def actor_to_torch_layout(actor_params) -> dict[str, np.ndarray]:
    """Actor weights named and laid out as torch.nn.Linear expects (weight is out x in)."""
    tensors = {}
    for i, (w, b) in enumerate(actor_params):
        tensors[f"layers.{i}.weight"] = np.ascontiguousarray(np.asarray(w, dtype=np.float32).T)
        tensors[f"layers.{i}.bias"] = np.asarray(b, dtype=np.float32)
    return tensors


def save_actor(path: Path, actor_params, metadata: dict[str, Any]) -> None:
    meta = {k: json.dumps(v) for k, v in metadata.items()}
    save_safetensors(path, actor_to_torch_layout(actor_params), meta)
