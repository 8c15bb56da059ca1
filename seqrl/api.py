"""The high-level API; each function is one CLI subcommand.

>>> # result = seqrl.train(seqrl.load_config("dt/hopper-medium"))
>>> # report = seqrl.evaluate_checkpoint(result.run_dir / "model", episodes=100)
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import re
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Callable
from typing import Any

import numpy as np

from seqrl.config import ConfigError, EvalConfig, ExperimentConfig
from seqrl.data.dataset import DatasetError, TrajectoryDataset
from seqrl.data.formats import load_dataset
from seqrl.data.sampling import SamplerConfig, WindowSampler
from seqrl.data import transforms
from seqrl.envs import scores
from seqrl.envs.make import EnvError, check_env_id
from seqrl.evaluation.agent import DTAgent, evaluation_precision
from seqrl.evaluation.rollout import EvalResult, evaluate
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.training.checkpoint import load_model, save_model
from seqrl.training.trainer import Trainer, check_device, resolve_device
from seqrl.utils.io import atomic_write_text
from seqrl.utils.runs import DT_RUN_NAMES, check_run_dir, run_lock


# ----------------------------------------------------------------------------------------------
# Resolving what a config refers to


def infer_env_id(dataset: TrajectoryDataset, configured: str | None) -> str:
    """The environment to evaluate in: the config's, else the dataset's own, else from its name."""
    if configured:
        return configured
    if dataset.env_id:
        return dataset.env_id
    match = re.search(r"(hopper|halfcheetah|walker2d|ant)", dataset.name.lower())
    if match:
        # D4RL files name the dataset (hopper-medium-v2) but not the simulator version; v5 is current
        return scores.gym_env_id(match.group(1), 5)
    raise ConfigError(f"dataset '{dataset.name}' does not say its environment: set eval.env_id")


def check_env_matches(env_id: str, dataset: TrajectoryDataset) -> int:
    """Check the dataset against the environment's spaces; returns the model's ``act_dim``."""
    import gymnasium as gym

    from seqrl.envs.make import env_factory

    env = env_factory(env_id, **dataset_env_kwargs(dataset))()
    try:
        obs_shape = env.observation_space.shape
        if tuple(obs_shape) != dataset.observation_shape:
            raise DatasetError(
                f"{dataset.name}: observations have shape {dataset.observation_shape}, environment {env_id} gives {tuple(obs_shape)}"
            )
        space = env.action_space
        if isinstance(space, gym.spaces.Box) and dataset.discrete_actions:
            raise DatasetError(f"{dataset.name}: discrete actions, environment {env_id} takes continuous actions of {space.shape[0]} dimensions")
        if isinstance(space, gym.spaces.Box) and space.shape[0] != dataset.action_dim:
            raise DatasetError(f"{dataset.name}: actions have {dataset.action_dim} dimensions, environment {env_id} takes {space.shape[0]}")
        if isinstance(space, gym.spaces.Discrete):
            if not dataset.discrete_actions:
                raise DatasetError(f"{dataset.name}: continuous actions, environment {env_id} has discrete actions")
            if int(dataset.actions.max()) >= space.n:
                raise DatasetError(f"{dataset.name}: action {int(dataset.actions.max())} is outside {env_id}'s {space.n} actions")
            return int(space.n)
        return int(space.shape[0])
    finally:
        env.close()


def dataset_env_kwargs(dataset: TrajectoryDataset) -> dict[str, Any]:
    """Environment settings a dataset's observations need (Atari frame datasets: the stacking)."""
    return dict(getattr(dataset, "env_kwargs", {}))


def observation_source(dataset: TrajectoryDataset):
    """How the sampler gets observations: None (normalised vector states) or a function of (B, K)
    step indices. Frame datasets rebuild their stacks; other image datasets pass raw uint8 pixels,
    which the CNN scales itself, with no per-pixel statistics."""
    if hasattr(dataset, "stacked_observations"):
        return dataset.stacked_observations
    if dataset.observations.dtype == np.uint8:
        return lambda indices: dataset.observations[indices]
    return None


def return_scale_for(config: ExperimentConfig, env_id: str) -> float:
    if config.data.return_scale is not None:
        return config.data.return_scale
    info = scores.env_info(env_id)
    return info.return_scale if info else 1000.0


def target_returns_for(config: ExperimentConfig, env_id: str, dataset: TrajectoryDataset | None = None) -> tuple[float, ...]:
    if config.eval.target_returns:
        return tuple(config.eval.target_returns)
    info = scores.env_info(env_id)
    if info:
        return info.target_returns
    if dataset is not None:
        return (float(dataset.episode_returns().max()),)
    raise ConfigError(f"no default target return for {env_id}: set eval.target_returns")


def keep_top_episodes(dataset: TrajectoryDataset, fraction: float) -> TrajectoryDataset:
    if fraction >= 1.0:
        return dataset
    returns = dataset.episode_returns()
    n_keep = max(1, int(round(fraction * dataset.num_episodes)))
    best = np.sort(np.argsort(-returns, kind="stable")[:n_keep])
    return dataset.select_episodes(best)


# ----------------------------------------------------------------------------------------------
# Building the pieces


@dataclass
class Setup:
    config: ExperimentConfig
    dataset: TrajectoryDataset
    env_id: str
    sampler: WindowSampler
    model: DecisionTransformer
    model_info: dict[str, Any]


def build(config: ExperimentConfig, dataset: TrajectoryDataset | None = None) -> Setup:
    """Load the dataset and build the sampler and the model a config describes."""
    if dataset is None:
        dataset = load_dataset(config.data.dataset)
    env_id = infer_env_id(dataset, config.eval.env_id)
    try:
        check_env_id(env_id)
    except EnvError as exc:
        raise ConfigError(f"eval.env_id: {exc}") from None
    act_dim = check_env_matches(env_id, dataset)
    if dataset.discrete_actions != config.model.discrete_actions:
        needed = "categorical" if dataset.discrete_actions else "deterministic or tanh_gaussian"
        raise ConfigError(f"model.action_head: '{config.model.action_head}' does not fit {dataset.name}'s "
                          f"{'discrete' if dataset.discrete_actions else 'continuous'} actions (use {needed})")
    full_dataset = dataset
    dataset = keep_top_episodes(dataset, config.data.top_fraction)
    scale = return_scale_for(config, env_id)
    model_config = dataclasses.replace(
        config.model,
        observation_shape=dataset.observation_shape,
        act_dim=act_dim,
        max_episode_len=max(config.model.max_episode_len, config.data.max_episode_len),
    )
    check_eval_context(config.eval, model_config)
    sampler_config = SamplerConfig(
        context_length=model_config.context_length,
        batch_size=config.train.batch_size,
        return_scale=scale,
        max_episode_len=config.data.max_episode_len,
        discount=config.data.discount,
    )
    gather_observations = observation_source(dataset)
    state_mean = state_std = None
    if gather_observations is None:
        # state statistics over the whole dataset, as the DT code computes them
        state_mean, state_std = transforms.state_statistics(full_dataset.observations)
    sampler = WindowSampler(dataset, sampler_config, state_mean, state_std, seed=config.train.seed,
                            gather_observations=gather_observations)
    import torch

    torch.manual_seed(config.train.seed)
    model = DecisionTransformer(model_config)
    model_info = {
        "env_id": env_id,
        "dataset": config.data.dataset,
        "return_scale": scale,
        "state_mean": state_mean,
        "state_std": state_std,
        "target_returns": list(target_returns_for(config, env_id, dataset)),
        "experiment": config.to_dict(),
    }
    if dataset_env_kwargs(dataset):
        model_info["env_kwargs"] = dataset_env_kwargs(dataset)
    return Setup(config, dataset, env_id, sampler, model, model_info)


def check_eval_context(eval_config: EvalConfig, model_config: DTConfig) -> None:
    length = eval_config.context_length
    if length is not None and length > model_config.context_length:
        raise ConfigError(f"eval.context_length ({length}) must be at most the model's context length "
                          f"K = {model_config.context_length}")


def objective_for(model: DecisionTransformer):
    """The training objective a model's action head calls for (None: the trainer's DTObjective)."""
    if model.config.action_head == "tanh_gaussian":
        from seqrl.online.objective import ODTObjective

        return ODTObjective(model.config.act_dim)
    return None


def default_run_dir(config: ExperimentConfig) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    dataset = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(config.data.dataset).stem)
    return Path(config.output_dir) / f"{config.name}_{dataset}_seed{config.train.seed}_{stamp}"


# ----------------------------------------------------------------------------------------------
# train / evaluate


@dataclass
class TrainResult:
    run_dir: Path
    evaluations: list[dict[str, Any]]
    final: EvalResult | None


def make_agent(model, info: dict[str, Any], device=None, deterministic: bool = True, precision: str = "fp32",
               context_length: int | None = None) -> DTAgent:
    device = device or next(model.parameters()).device
    return DTAgent(model, info.get("state_mean"), info.get("state_std"), info["return_scale"], device,
                   deterministic=deterministic, precision=precision, context_length=context_length)


def train(
    config: ExperimentConfig,
    run_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    dataset: TrajectoryDataset | None = None,
    log: Callable[[str], None] | None = None,
) -> TrainResult:
    """Train a Decision Transformer as ``config`` says; evaluate as ``config.eval`` says.

    ``log`` (``seqrl train``: print) hears the run folder first, and the step a resume starts at.
    """
    run_dir = Path(run_dir) if run_dir is not None else default_run_dir(config)
    check_run_folder(config, run_dir, resume, hint=f" (or with none: seqrl train --run-dir {run_dir} --resume "
                                                    f"reads this file)")
    check_device(config.train.device)
    announce_run(run_dir, resume, log)
    setup = build(config, dataset)
    check_batch_memory(config, setup.model.config)
    with run_lock(run_dir):
        check_run_folder(config, run_dir, resume)  # again: another process may have started in it meanwhile
        return _train(config, setup, run_dir, resume, progress, log)


def check_run_folder(config: ExperimentConfig, run_dir: Path, resume: bool, hint: str = "") -> None:
    """Refuse a folder that is not this run's: another process's, the user's own, a finished run
    without its checkpoints, or (with ``resume``) a run of another config. Reads only."""
    from seqrl.config import from_dict, load_yaml

    check_run_dir(run_dir, DT_RUN_NAMES, resume, ("config.yaml", "run.json", "log.txt"), finished="model",
                  checkpoint=run_dir / "checkpoints" / "latest.json")
    config_path = run_dir / "config.yaml"
    if resume and config_path.exists():
        saved = from_dict(type(config), load_yaml(config_path), str(config_path))
        if saved != config:
            raise ConfigError(f"{config_path}: the run was started with a different config; "
                              f"resume with the same one{hint}")


def batch_memory_bytes(config: ExperimentConfig, model: DTConfig) -> int:
    """A rough lower bound on the memory one training batch needs: the batch itself and the
    activations the backward pass keeps (per token and layer: ~16 vectors of the embedding size,
    and 3 attention rows per head)."""
    B, K, C = config.train.batch_size, model.context_length, model.embed_dim
    tokens = B * (3 * K + 1)
    per_token = model.n_layer * (16 * C + 3 * model.n_head * (3 * K + 1)) + 8 * C
    batch = B * K * (int(np.prod(model.observation_shape)) + model.act_dim + 4)
    return 4 * (tokens * per_token + batch)


def machine_memory_bytes(device: str) -> tuple[int, str]:
    import torch

    resolved = resolve_device(device)
    if resolved.type == "cuda":
        return torch.cuda.get_device_properties(resolved).total_memory, f"GPU {resolved}"
    import os

    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"), "this machine"


def check_batch_memory(config: ExperimentConfig, model: DTConfig) -> None:
    need = batch_memory_bytes(config, model)
    have, where = machine_memory_bytes(config.train.device)
    if need > have:
        raise ConfigError(f"train.batch_size={config.train.batch_size}: one batch needs about {need / 2**30:,.1f} GiB "
                          f"(batch and activations, estimated), {where} has {have / 2**30:,.1f} GiB")


def _train(config: ExperimentConfig, setup: Setup, run_dir: Path, resume: bool, progress: bool,
           log: Callable[[str], None] | None) -> TrainResult:
    atomic_write_text(run_dir / "config.yaml", config.to_yaml())
    trainer = Trainer(setup.model, config.train, objective=objective_for(setup.model),
                      run_dir=run_dir, model_info=setup.model_info, progress=progress)
    targets = target_returns_for(config, setup.env_id, setup.dataset)

    def run_eval(tr: Trainer) -> dict[str, Any]:
        precision = evaluation_precision(config.train.precision, config.eval.precision)
        agent = make_agent(tr.model, setup.model_info, tr.device, config.eval.deterministic, precision,
                           config.eval.context_length)
        result = evaluate(agent, setup.env_id, targets, config.eval.episodes, config.eval.max_episode_len,
                          config.eval.seed, config.eval.vector_env, progress=progress,
                          env_kwargs=setup.model_info.get("env_kwargs"), slots=config.eval.slots)
        result.extra["step"] = tr.step
        result.save(run_dir / "eval" / f"step_{tr.step:08d}.json")
        tr.logger.log(tr.step, "eval", result.metrics())
        if log is not None:
            log(f"step {tr.step}: {result.status_line()}")
        return result.to_dict()

    evaluations = trainer.fit(setup.sampler, evaluate=run_eval, resume=resume)
    trainer.logger.close()
    save_model(run_dir / "model", trainer.model, setup.model_info)
    final = None
    final_path = run_dir / "eval" / f"step_{trainer.step:08d}.json"
    if final_path.exists():
        final = load_eval_result(final_path)
        atomic_write_text(run_dir / "eval_table.md", final.table() + "\n")
    return TrainResult(run_dir, evaluations, final)


def announce_run(run_dir: Path, resume: bool, log: Callable[[str], None] | None) -> None:
    """Say where a run writes before it starts (so TensorBoard can watch it train) and, resuming,
    the step it continues from."""
    if log is None:
        return
    log(f"run folder: {run_dir}  (watch it: tensorboard --logdir {run_dir / 'tensorboard'})")
    if resume:
        step = resume_step(run_dir)
        log(f"resuming from step {step} (checkpoint in {run_dir / 'checkpoints'})" if step is not None
            else f"no checkpoint in {run_dir / 'checkpoints'}: starting from step 0")


def resume_step(run_dir: Path) -> int | None:
    """The step of the run's latest training checkpoint; None when it has none."""
    from seqrl.training.checkpoint import CheckpointError, latest_training_checkpoint
    from seqrl.utils.io import read_json

    folder = latest_training_checkpoint(run_dir / "checkpoints")
    state = None if folder is None else read_json(folder / "trainer.json", CheckpointError)
    step = state.get("step") if isinstance(state, dict) else None
    return step if isinstance(step, int) else None  # a malformed file is named by the resume itself


def load_eval_result(path: str | Path) -> EvalResult:
    import json

    data = json.loads(Path(path).read_text())
    extra = {k: v for k, v in data.items() if k not in ("env_id", "summaries", "episodes", "env_steps", "seconds")}
    return EvalResult(data["env_id"], data["summaries"], data["episodes"], data["env_steps"], data["seconds"], extra)


def evaluate_checkpoint(
    path: str | Path,
    env_id: str | None = None,
    target_returns: tuple[float, ...] | None = None,
    episodes: int | None = None,
    max_episode_len: int | None = None,
    seed: int | None = None,
    vector_env: str | None = None,
    device: str = "auto",
    state_mean: np.ndarray | None = None,
    state_std: np.ndarray | None = None,
    return_scale: float | None = None,
    precision: str | None = None,
    progress: bool = False,
    deterministic: bool | None = None,
    context_length: int | None = None,
    overrides: list[str] | None = None,
) -> EvalResult:
    """Evaluate a saved model folder (a run's ``model/`` or a ``checkpoints/step_*`` folder).

    The evaluation settings are the run's own ``eval`` section (``EvalConfig``'s defaults for a
    model without one, such as an imported one), then ``overrides`` (``"eval.episodes=100"``), then
    the keyword arguments that are not None (``deterministic=None``: as the run's
    ``eval.deterministic``; ``context_length=None``: as its ``eval.context_length``, the model's K
    when it says nothing).
    """
    check_eval_options(episodes, max_episode_len, seed, vector_env, precision)
    check_device(device, "--device")
    path = Path(path)
    if (path / "model" / "model.json").exists():
        path = path / "model"
    model, info = load_model(path, resolve_device(device))
    given = {"env_id": env_id, "target_returns": target_returns, "episodes": episodes, "seed": seed,
             "max_episode_len": max_episode_len, "vector_env": vector_env, "deterministic": deterministic,
             "precision": precision, "context_length": context_length}
    settings = eval_settings(info, overrides, {k: v for k, v in given.items() if v is not None}, str(path))
    env_id = settings.env_id or info.get("env_id")
    if not env_id:
        raise ConfigError(f"{path}: the checkpoint names no environment: pass --env")
    check_env_id(env_id)
    check_model_fits_env(model.config, env_id, info.get("env_kwargs") or {}, path)
    check_eval_context(settings, model.config)
    if state_mean is not None:
        info["state_mean"], info["state_std"] = state_mean, state_std
    if return_scale is not None:
        info["return_scale"] = return_scale
    info.setdefault("return_scale", 1000.0)
    targets = settings.target_returns or tuple(info.get("target_returns") or ()) or scores.env_info(env_id).target_returns
    trained = (info.get("experiment") or {}).get("train", {}).get("precision", "fp32")
    precision = evaluation_precision(trained, settings.precision)
    agent = make_agent(model, info, deterministic=settings.deterministic, precision=precision,
                       context_length=settings.context_length)
    return evaluate(agent, env_id, targets, settings.episodes, settings.max_episode_len, settings.seed,
                    settings.vector_env, progress=progress, env_kwargs=info.get("env_kwargs"), slots=settings.slots)


def eval_settings(info: dict[str, Any], overrides: list[str] | None, given: dict[str, Any], where: str) -> EvalConfig:
    """The run's ``eval`` section, then ``eval.key=value`` overrides, then ``given`` keys."""
    from seqrl.config import deep_merge, from_dict, parse_overrides

    nested = parse_overrides(list(overrides or []))
    other = [key for key in nested if key != "eval"]
    if other:
        raise ConfigError(f"override '{other[0]}...': seqrl eval takes eval.key=value overrides only")
    saved = dict(info.get("experiment", {}).get("eval") or {})
    data = deep_merge(deep_merge(saved, nested.get("eval", {})), given)
    return from_dict(EvalConfig, data, f"{where} (eval settings)", "eval.")


def check_eval_options(episodes: int | None, max_episode_len: int | None, seed: int | None,
                       vector_env: str | None, precision: str | None = None) -> None:
    """The checks of the eval section of a config, named as ``seqrl eval``'s options (None: not given)."""
    from seqrl.config import EvalConfig

    given = {"episodes": episodes, "max_episode_len": max_episode_len, "seed": seed, "vector_env": vector_env,
             "precision": precision}
    try:
        EvalConfig(**{k: v for k, v in given.items() if v is not None})
    except ConfigError as exc:
        key, rest = str(exc).split(" ", 1)
        raise ConfigError(f"--{key.removeprefix('eval.').replace('_', '-')} {rest}") from None


def check_model_fits_env(model_config: DTConfig, env_id: str, env_kwargs: dict[str, Any], path: Path) -> None:
    import gymnasium as gym

    from seqrl.envs.make import env_factory

    env = env_factory(env_id, **env_kwargs)()
    try:
        obs_shape, space = tuple(env.observation_space.shape), env.action_space
    finally:
        env.close()
    if obs_shape != model_config.observation_shape:
        raise ConfigError(f"--env {env_id}: observations have shape {obs_shape}, the model in {path} takes "
                          f"{model_config.observation_shape}")
    discrete = isinstance(space, gym.spaces.Discrete)
    size = int(space.n) if discrete else int(space.shape[0])
    if discrete != model_config.discrete_actions or size != model_config.act_dim:
        kind = "discrete actions" if discrete else "continuous actions"
        raise ConfigError(f"--env {env_id}: {size} {kind}, the model in {path} has {model_config.act_dim} "
                          f"({model_config.action_head} head)")


# ----------------------------------------------------------------------------------------------
# The README's first command


QUICKSTART_DATASET = "hopper-medium-v5"
QUICKSTART_OVERRIDES = [
    "name=quickstart",
    f"data.dataset={QUICKSTART_DATASET}",
    "train.steps=2000",
    "train.warmup_steps=500",
    "train.checkpoint_every=1000",
    "eval.episodes=10",
]


def quickstart(overrides: list[str] | None = None, run_dir: str | Path | None = None, progress: bool = True,
               transitions: int = 1_000_000, log: Callable[[str], None] | None = None) -> TrainResult:
    """Make hopper-medium-v5 from the shipped policy if it is not there, train a DT briefly on it
    (DT paper model and optimiser, 2000 steps), and evaluate 10 episodes at each paper target."""
    from seqrl.config import load_config
    from seqrl.data.formats import minari_store_root, resolve_minari_id

    if not (minari_store_root() / resolve_minari_id(QUICKSTART_DATASET) / "data").exists():
        from seqrl.collection.datasets import make_dataset

        print(f"making {QUICKSTART_DATASET} from the shipped behaviour policy (once) ...")
        make_dataset(QUICKSTART_DATASET, transitions=transitions, progress=progress)
    config = load_config(None, QUICKSTART_OVERRIDES + list(overrides or []))
    return train(config, run_dir=run_dir, progress=progress, log=log)
