"""Soft Actor-Critic for training the behaviour policies that datasets are made from.

Twin Q critics, a tanh-squashed Gaussian actor and automatic entropy tuning (Haarnoja et al.
2018, "Soft Actor-Critic Algorithms and Applications"). The whole gradient step (critic, actor,
temperature, Polyak average) and the choice of the next action run in one ``jax.jit`` call per
environment step: on a CPU the update of two 256x256 networks, not the simulator, is the
bottleneck, and one compiled call removes the per-op dispatch that eager frameworks pay
(see BENCHMARKS.md for the measured comparison with Stable-Baselines3).

A run directory holds::

    config.json              the SACConfig
    metrics.jsonl            one JSON row per log/eval event
    eval_return.png          evaluation return vs environment steps
    snapshots/actor_XXXXXXXX.safetensors   actor weights every ``snapshot_every`` steps
    checkpoint/              full training state (params, optimiser, replay buffer, RNGs, env)

and resumes exactly from ``checkpoint/`` after an interruption. ``pack_run`` copies the rest (the
run's record) to be committed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.envs import MAX_SEED
from seqrl.utils.io import atomic_path, atomic_write_json, atomic_write_text, file_sha256, save_safetensors
from seqrl.utils.runs import SAC_RUN_NAMES, RunFolderError, check_run_dir, run_lock

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclass(frozen=True)
class SACConfig:
    env_id: str = "Hopper-v5"
    seed: int = 0
    total_steps: int = 1_000_000
    learning_starts: int = 10_000  # uniform random actions before the first update (rl-zoo3 MuJoCo setting)
    batch_size: int = 256
    buffer_size: int = 1_000_000
    gamma: float = 0.99
    tau: float = 0.005
    learning_rate: float = 3e-4
    hidden_sizes: tuple[int, ...] = (256, 256)
    init_temperature: float = 1.0
    eval_every: int = 10_000
    eval_episodes: int = 10
    snapshot_every: int = 10_000
    checkpoint_every: int = 50_000
    log_every: int = 1_000
    max_episode_steps: int = 1000

    def __post_init__(self):
        if not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must be in [0, {MAX_SEED}], got {self.seed}")
        if self.total_steps <= self.learning_starts:
            raise ValueError(f"total_steps (--steps {self.total_steps}) must be more than learning_starts "
                             f"({self.learning_starts}): those first steps act at random, so nothing would be trained")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SACConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown SAC config key(s): {', '.join(unknown)}")
        d = dict(d)
        if "hidden_sizes" in d:
            d["hidden_sizes"] = tuple(int(h) for h in d["hidden_sizes"])
        return cls(**d)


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


def _make_functions(cfg: SACConfig, obs_dim: int, act_dim: int):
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
# Replay buffer (numpy, host memory).


class ReplayBuffer:
    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        self.capacity = capacity
        self.observations = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_observations = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((capacity, act_dim), dtype=np.float32)
        self.rewards = np.zeros((capacity,), dtype=np.float32)
        self.terminated = np.zeros((capacity,), dtype=np.float32)
        self.position = 0
        self.size = 0

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        i = self.position
        self.observations[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_observations[i] = next_obs
        self.terminated[i] = terminated
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int):
        idx = rng.integers(0, self.size, size=batch_size)
        return (
            self.observations[idx],
            self.actions[idx],
            self.rewards[idx],
            self.next_observations[idx],
            self.terminated[idx],
        )

    _FIELDS = ("observations", "next_observations", "actions", "rewards", "terminated")

    def save(self, path: Path) -> None:
        n = self.size
        arrays = {name: getattr(self, name)[:n] for name in self._FIELDS}
        arrays["position"] = np.asarray(self.position)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)

    def load(self, path: Path) -> None:
        with np.load(path, allow_pickle=False) as data:
            n = data["rewards"].shape[0]
            for name in self._FIELDS:
                getattr(self, name)[:n] = data[name]
            self.size = n
            self.position = int(data["position"])


# ----------------------------------------------------------------------------------------------
# Saving parameters: safetensors for arrays, JSON for everything else.


def _flatten(tree) -> dict[str, np.ndarray]:
    import jax

    leaves = jax.tree_util.tree_leaves(tree)
    return {f"{i:04d}": np.asarray(leaf) for i, leaf in enumerate(leaves)}


def _unflatten(template, arrays: dict[str, np.ndarray]):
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
    atomic_save_tensors(path, actor_to_torch_layout(actor_params), meta)


def atomic_save_tensors(path: Path, tensors: dict[str, np.ndarray], metadata: dict[str, str] | None = None):
    save_safetensors(path, tensors, metadata)


# ----------------------------------------------------------------------------------------------
# Environment state capture, so that a resumed run continues the same episode bit for bit.


def _capture_env(env) -> dict[str, Any]:
    import mujoco

    base = env.unwrapped
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(base.model, spec), dtype=np.float64)
    mujoco.mj_getState(base.model, base.data, state, spec)
    return {
        "mujoco_state": state.tolist(),
        "elapsed_steps": int(env.get_wrapper_attr("_elapsed_steps")),
        "np_random": base.np_random.bit_generator.state,
    }


def _restore_env(env, saved: dict[str, Any]) -> None:
    import mujoco

    base = env.unwrapped
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    mujoco.mj_setState(base.model, base.data, np.asarray(saved["mujoco_state"], dtype=np.float64), spec)
    mujoco.mj_forward(base.model, base.data)
    env.set_wrapper_attr("_elapsed_steps", int(saved["elapsed_steps"]))
    base.np_random.bit_generator.state = saved["np_random"]


def _find_time_limit(env):
    import gymnasium as gym

    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            return env
        env = env.env
    raise ValueError("environment has no TimeLimit wrapper")


# ----------------------------------------------------------------------------------------------
# Training loop.


class SACRun:
    """A resumable SAC training run in ``run_dir``."""

    def __init__(self, cfg: SACConfig, run_dir: str | os.PathLike):
        self.cfg = cfg
        self.run_dir = Path(run_dir)

    # -- evaluation ---------------------------------------------------------------------------
    def _evaluate(self, actor, deterministic_action, eval_index: int) -> tuple[float, float, float]:
        import gymnasium as gym

        cfg = self.cfg
        envs = gym.vector.SyncVectorEnv(
            [lambda: gym.make(cfg.env_id, max_episode_steps=cfg.max_episode_steps) for _ in range(cfg.eval_episodes)],
            autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
        )
        obs, _ = envs.reset(seed=[10_000_000 + 1000 * eval_index + i for i in range(cfg.eval_episodes)])
        returns = np.zeros(cfg.eval_episodes)
        lengths = np.zeros(cfg.eval_episodes, dtype=np.int64)
        active = np.ones(cfg.eval_episodes, dtype=bool)
        while active.any():
            action = np.asarray(deterministic_action(actor, obs.astype(np.float32)))
            obs, reward, terminated, truncated, _ = envs.step(action)
            returns += reward * active
            lengths += active
            active &= ~(terminated | truncated)
        envs.close()
        return float(returns.mean()), float(returns.std()), float(lengths.mean())

    # -- checkpointing ------------------------------------------------------------------------
    def _save_checkpoint(self, step, state, buffer, rng, env, obs, episode, next_action) -> None:
        ckpt_root = self.run_dir / "checkpoint"
        target = ckpt_root / f"step_{step:08d}"
        target.mkdir(parents=True, exist_ok=True)
        atomic_save_tensors(target / "learner.safetensors", _flatten(state))
        buffer.save(target / "replay.npz")
        digests = {name: file_sha256(target / name) for name in CHECKPOINT_FILES}
        atomic_write_json(
            target / "state.json",
            {
                "step": step,
                "numpy_rng": rng.bit_generator.state,
                "env": _capture_env(env),
                "obs": np.asarray(obs).tolist(),
                "episode": episode,
                "buffer_size": buffer.size,
                # the action already drawn for the next step (float32 values round-trip through JSON)
                "next_action": None if next_action is None else np.asarray(next_action).tolist(),
                "sha256": digests,
            },
        )
        # the pointer is written last: a checkpoint exists only once it is complete
        atomic_write_json(ckpt_root / "latest.json", {"step": step, "dir": target.name})
        for old in ckpt_root.glob("step_*"):
            if old.name != target.name:
                shutil.rmtree(old, ignore_errors=True)

    def _load_checkpoint(self):
        pointer = self.run_dir / "checkpoint" / "latest.json"
        if not pointer.exists():
            return None
        try:
            name = json.loads(pointer.read_text())["dir"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise RunFolderError(f"{pointer}: corrupt checkpoint pointer ({exc.__class__.__name__}: {exc})") from None
        if not isinstance(name, str) or not name.startswith("step_") or Path(name).name != name:
            raise RunFolderError(f"{pointer}: corrupt checkpoint pointer ('dir' must name a step_* folder, "
                                 f"got {name!r})")
        return self.run_dir / "checkpoint" / name

    def _log(self, row: dict[str, Any]) -> None:
        with open(self.run_dir / "metrics.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")

    def _truncate_log(self, step: int) -> None:
        """Drop log rows written after the checkpoint we resume from (they will be written again)."""
        path = self.run_dir / "metrics.jsonl"
        if not path.exists():
            return
        kept = []
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # a row cut short by a kill: it came after the checkpoint anyway
            if row["step"] <= step:
                kept.append(line)
        atomic_write_text(path, "".join(line + "\n" for line in kept))

    def _plot(self) -> None:
        plot_training_curve(read_metrics(self.run_dir), self.run_dir / "eval_return.png", self.cfg)

    # -- main loop ----------------------------------------------------------------------------
    def train(self, progress: bool = True, stop_after: int | None = None) -> None:
        """Train until ``cfg.total_steps`` (or ``stop_after`` more steps), resuming if possible."""
        check_run_dir(self.run_dir, SAC_RUN_NAMES, True, ("config.json",))
        with run_lock(self.run_dir):
            check_run_dir(self.run_dir, SAC_RUN_NAMES, True, ("config.json",))  # again, now that it is ours
            self._train(progress, stop_after)

    def _train(self, progress: bool, stop_after: int | None) -> None:
        import gymnasium as gym

        from seqrl.utils.extras import require

        require("jax", "sac", "SAC training")
        require("optax", "sac", "SAC training")
        import jax
        import jax.numpy as jnp

        cfg = self.cfg
        if (self.run_dir / PACK_MARKER).exists() and self._load_checkpoint() is None:
            from seqrl.config import ConfigError

            raise ConfigError(f"{self.run_dir}: a pack (seqrl sac pack) holds no learner checkpoint: ship it with "
                              f"seqrl sac ship, or continue the run in its own folder")
        cfg_path = self.run_dir / "config.json"
        if cfg_path.exists():
            saved = SACConfig.from_dict(json.loads(cfg_path.read_text()))
            if saved != cfg:
                raise ValueError(f"{cfg_path}: run directory holds a different SAC config; use a new run directory")
        else:
            atomic_write_json(cfg_path, cfg.to_dict())

        env = gym.make(cfg.env_id, max_episode_steps=cfg.max_episode_steps)
        time_limit = _find_time_limit(env)
        obs_dim = env.observation_space.shape[0]
        act_dim = env.action_space.shape[0]
        low, high = env.action_space.low.astype(np.float32), env.action_space.high.astype(np.float32)
        action_scale, action_bias = (high - low) / 2.0, (high + low) / 2.0

        init, update_and_act, act, deterministic_action = _make_functions(cfg, obs_dim, act_dim)
        state = init(jax.random.PRNGKey(cfg.seed))
        buffer = ReplayBuffer(min(cfg.buffer_size, cfg.total_steps), obs_dim, act_dim)
        rng = np.random.default_rng(cfg.seed)

        next_action = None
        ckpt = self._load_checkpoint()
        if ckpt is not None:
            from safetensors.numpy import load_file

            saved = json.loads((ckpt / "state.json").read_text())
            verify_checkpoint_files(ckpt, saved.get("sha256", {}))
            state = _unflatten(state, load_file(str(ckpt / "learner.safetensors")))
            refill_until = 0
            if (ckpt / "replay.npz").exists():
                buffer.load(ckpt / "replay.npz")
            else:
                # a checkpoint copied without its replay buffer (too big to move): refill the buffer
                # with the current policy before updating again; not bitwise-exact
                refill_until = saved_step(ckpt) + min(cfg.learning_starts, cfg.buffer_size)
                print(f"{ckpt}: no replay buffer; refilling {refill_until - saved_step(ckpt)} steps before updates resume")
            step = saved["step"]
            rng.bit_generator.state = saved["numpy_rng"]
            env.reset(seed=cfg.seed)
            _restore_env(time_limit, saved["env"])
            obs = np.asarray(saved["obs"], dtype=np.float64)
            episode = saved["episode"]
            if saved["next_action"] is not None:
                next_action = np.asarray(saved["next_action"], dtype=np.float32)
            self._truncate_log(step)
        else:
            step = 0
            refill_until = 0
            obs, _ = env.reset(seed=cfg.seed)
            episode = {"return": 0.0, "length": 0, "count": 0}
            self._truncate_log(-1)

        end_step = cfg.total_steps if stop_after is None else min(cfg.total_steps, step + stop_after)
        meta = {"env_id": cfg.env_id, "obs_dim": obs_dim, "act_dim": act_dim,
                "hidden_sizes": list(cfg.hidden_sizes), "log_std_min": LOG_STD_MIN,
                "log_std_max": LOG_STD_MAX, "action_scale": action_scale.tolist(),
                "action_bias": action_bias.tolist(), "seed": cfg.seed}

        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=cfg.total_steps, initial=step, desc=f"SAC {cfg.env_id}", unit="step",
                       mininterval=5.0, dynamic_ncols=True)
        metrics = None
        t_last, step_last = time.perf_counter(), step
        while step < end_step:
            # ---- act
            if step < cfg.learning_starts:
                action = rng.uniform(-1.0, 1.0, size=act_dim).astype(np.float32)
            elif next_action is not None:
                action = np.asarray(next_action)
            else:
                state["key"], a = act(state, jnp.asarray(obs, dtype=jnp.float32))
                action = np.asarray(a)
            env_action = action * action_scale + action_bias
            next_obs, reward, terminated, truncated, _ = env.step(env_action)
            buffer.add(obs, action, reward, next_obs, float(terminated))
            episode["return"] += float(reward)
            episode["length"] += 1
            step += 1
            if terminated or truncated:
                self._log({"kind": "episode", "step": step, "return": episode["return"],
                           "length": episode["length"], "terminated": bool(terminated)})
                episode = {"return": 0.0, "length": 0, "count": episode["count"] + 1}
                next_obs, _ = env.reset()
            obs = next_obs

            # ---- learn (and pick the next action in the same compiled call)
            if step >= max(cfg.learning_starts, refill_until):
                batch = buffer.sample(rng, cfg.batch_size)
                state, next_action, metrics = update_and_act(state, batch, jnp.asarray(obs, dtype=jnp.float32))
            else:
                next_action = None

            # ---- bookkeeping
            if bar is not None:
                bar.update(1)
            if step % cfg.log_every == 0 and metrics is not None:
                now = time.perf_counter()
                row = {"kind": "train", "step": step, "steps_per_s": (step - step_last) / (now - t_last)}
                row.update({k: float(v) for k, v in metrics.items()})
                self._log(row)
                t_last, step_last = now, step
            if step % cfg.snapshot_every == 0:
                save_actor(self.run_dir / "snapshots" / f"actor_{step:08d}.safetensors", state["actor"],
                           {**meta, "step": step})
            if step % cfg.eval_every == 0:
                mean, std, length = self._evaluate(state["actor"], deterministic_action, step // cfg.eval_every)
                self._log({"kind": "eval", "step": step, "return_mean": mean, "return_std": std,
                           "length_mean": length})
                if bar is not None:
                    bar.set_postfix(eval_return=f"{mean:.0f}")
                self._plot()
            if step % cfg.checkpoint_every == 0 or step == end_step:
                self._save_checkpoint(step, state, buffer, rng, time_limit, obs, episode, next_action)
        if bar is not None:
            bar.close()
        if step >= cfg.total_steps:
            save_actor(self.run_dir / "actor_final.safetensors", state["actor"], {**meta, "step": step})
        env.close()


CHECKPOINT_FILES = ("learner.safetensors", "replay.npz")  # their digests are in state.json


def verify_checkpoint_files(folder: Path, digests: dict[str, str]) -> None:
    """Compare the files of a checkpoint with the digests written with it (a pack has no replay.npz)."""
    for name, expected in digests.items():
        if (folder / name).exists() and file_sha256(folder / name) != expected:
            raise RunFolderError(f"{folder / name}: checksum mismatch with state.json (the file is corrupt)")


def saved_step(checkpoint_dir: Path) -> int:
    return int(json.loads((checkpoint_dir / "state.json").read_text())["step"])


def plot_training_curve(rows: list[dict[str, Any]], out_path: Path, cfg: SACConfig,
                        marks: dict[str, int] | None = None) -> Path | None:
    """The evaluation return (mean ± std) against environment steps, each evaluation a point (a
    run with one evaluation shows it), with a vertical line at each of ``marks`` ({"medium":
    step}); None when nothing was evaluated yet."""
    evals = [r for r in rows if r["kind"] == "eval"]
    if not evals:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["step"] for r in evals])
    mean = np.array([r["return_mean"] for r in evals])
    std = np.array([r["return_std"] for r in evals])
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    ax.plot(steps, mean, marker="o", markersize=3, label=f"SAC seed {cfg.seed}")
    ax.fill_between(steps, mean - std, mean + std, alpha=0.25)
    for (name, step), color in zip((marks or {}).items(), ("tab:orange", "tab:green", "tab:red")):
        ax.axvline(step, color=color, linestyle="--", label=f"{name} (step {step:,})")
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"evaluation return ({cfg.eval_episodes} episodes)")
    ax.set_title(cfg.env_id)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(out_path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out_path


def read_metrics(run_dir: str | os.PathLike) -> list[dict[str, Any]]:
    path = Path(run_dir) / "metrics.jsonl"
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


PACK_MARKER = "pack.json"


def pack_run(run_dir: str | os.PathLike, out_dir: str | os.PathLike) -> Path:
    """Copy the record of a run to commit it: config, log, plot, the actor snapshots in float16 and
    the final actor; everything ``seqrl sac ship`` reads, so a pack can be shipped on any machine.

    No learner checkpoint or optimiser state: rewritten at every pack, they made most of the
    repository's history. An unfinished run continues from its own folder (``checkpoint/``,
    optionally copied between machines outside git); if that folder is lost, the pack still ships
    the policies of the steps it reached. A ``checkpoint/`` left in ``out_dir`` by an older pack
    is removed; ``pack.json`` marks the folder as a pack, which ``SACRun`` refuses to resume.
    """
    from seqrl.collection.policies import compress_actor_file

    run_dir, out_dir = Path(run_dir), Path(out_dir)
    if not (run_dir / "config.json").exists():
        raise FileNotFoundError(f"{run_dir}: no config.json (is it a seqrl sac train run folder?)")
    (out_dir / "snapshots").mkdir(parents=True, exist_ok=True)
    for name in ("config.json", "metrics.jsonl", "eval_return.png"):
        if (run_dir / name).exists():
            shutil.copy(run_dir / name, out_dir / name)
    for snap in sorted((run_dir / "snapshots").glob("actor_*.safetensors")):
        target = out_dir / "snapshots" / snap.name
        if not target.exists():
            compress_actor_file(snap, target)
    if (run_dir / "actor_final.safetensors").exists():
        shutil.copy(run_dir / "actor_final.safetensors", out_dir / "actor_final.safetensors")
    shutil.rmtree(out_dir / "checkpoint", ignore_errors=True)
    pointer = run_dir / "checkpoint" / "latest.json"
    step = json.loads(pointer.read_text())["step"] if pointer.exists() else None
    atomic_write_json(out_dir / PACK_MARKER, {"run_dir": str(run_dir.resolve()), "checkpoint_step": step,
                                              "finished": (run_dir / "actor_final.safetensors").exists()})
    return out_dir
