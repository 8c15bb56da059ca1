"""The one place that assembles a run from its config: the dataset, the environment it is checked
against, the model, the objective, the sampler (with the model's K) and the evaluator.

``seqrl train`` (``seqrl.offline``), ``seqrl finetune`` (``seqrl.online.finetune``), the sweeps
and the benchmarks all build their runs here, so a check or a default lives in one function: the
environment a dataset is evaluated in, the return scale, the target returns, the episodes kept
(``data.top_fraction``), the run folder's name and the checks of an existing one.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.collection.datasets import say_size
from seqrl.config import ConfigError, EvalConfig, ExperimentConfig
from seqrl.data import formats, transforms
from seqrl.data.dataset import DatasetError, TrajectoryDataset
from seqrl.data.sampling import SamplerConfig, WindowSampler
from seqrl.envs import scores
from seqrl.envs.registry import EnvError, check_env_id
from seqrl.evaluation.agent import DTAgent, evaluation_precision
from seqrl.evaluation.rollout import EvalResult, evaluate, load_eval_result
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.models.precision import resolve_train_precision
from seqrl.training.checkpoint import CheckpointError, latest_training_checkpoint, save_model
from seqrl.training import transfer
from seqrl.training.odt_objective import ODTObjective
from seqrl.training.trainer import resolve_device
from seqrl.utils.io import read_json
from seqrl.utils.runs import DT_RUN_NAMES, check_run_dir

__all__ = [
    "RunSetup", "build", "assemble", "load_dataset", "infer_env_id", "check_config_env_id", "check_env_matches",
    "dataset_env_kwargs", "observation_source", "return_scale_for", "target_returns_for", "keep_top_episodes",
    "keep_random_episodes",
    "check_eval_context", "run_model_config", "carry_over_into", "make_sampler", "objective_for", "measure_train_rate",
    "make_agent",
    "default_run_dir", "chosen_run_dir", "check_run_folder", "announce_run", "resume_step", "batch_memory_bytes", "machine_memory_bytes",
    "check_batch_memory", "load_eval_result",
]


def load_dataset(spec: str | os.PathLike) -> TrajectoryDataset:
    """``seqrl.data.formats.load_dataset``, and on stderr one line when a dataset seqrl makes was
    made at another size than its level's standard (its results are not comparable)."""
    dataset = formats.load_dataset(spec)
    say_size(dataset)
    return dataset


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


def check_config_env_id(env_id: str) -> None:
    """An unknown environment id, as the config error of ``eval.env_id``."""
    try:
        check_env_id(env_id)
    except EnvError as exc:
        raise ConfigError(f"eval.env_id: {exc}") from None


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


def check_action_head(config: ExperimentConfig, dataset: TrajectoryDataset) -> None:
    if dataset.discrete_actions != config.model.discrete_actions:
        needed = "categorical" if dataset.discrete_actions else "deterministic or tanh_gaussian"
        raise ConfigError(f"model.action_head: '{config.model.action_head}' does not fit {dataset.name}'s "
                          f"{'discrete' if dataset.discrete_actions else 'continuous'} actions (use {needed})")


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


def episodes_kept(dataset: TrajectoryDataset, fraction: float) -> int:
    """How many of the dataset's episodes a fraction of them is: rounded, at least one."""
    return max(1, int(round(fraction * dataset.num_episodes)))


def keep_random_episodes(dataset: TrajectoryDataset, fraction: float) -> TrajectoryDataset:
    """``round(fraction * episodes)`` (at least one) of the dataset's episodes, drawn at random
    with a fixed seed, so that every run of a study trains on the same ones, in their order."""
    if fraction >= 1.0:
        return dataset
    kept = np.sort(np.random.default_rng(0).choice(dataset.num_episodes, episodes_kept(dataset, fraction), replace=False))
    return dataset.select_episodes(kept)


def keep_top_episodes(dataset: TrajectoryDataset, fraction: float) -> TrajectoryDataset:
    if fraction >= 1.0:
        return dataset
    returns = dataset.episode_returns()
    best = np.sort(np.argsort(-returns, kind="stable")[:episodes_kept(dataset, fraction)])
    return dataset.select_episodes(best)


def check_eval_context(eval_config: EvalConfig, model_config: DTConfig) -> None:
    length = eval_config.context_length
    if length is not None and length > model_config.context_length:
        raise ConfigError(f"eval.context_length ({length}) must be at most the model's context length "
                          f"K = {model_config.context_length}")


# ----------------------------------------------------------------------------------------------
# Building the pieces


@dataclass
class RunSetup:
    """What a run is made of. ``dataset`` is the whole dataset; ``sampler`` draws windows of the
    model's K from the episodes ``data.top_fraction`` keeps; ``objective`` is None for the
    trainer's ``DTObjective``."""

    config: ExperimentConfig
    dataset: TrajectoryDataset
    env_id: str
    model: DecisionTransformer
    model_info: dict[str, Any]
    targets: tuple[float, ...]
    sampler: WindowSampler
    objective: Any = None
    carry_over: transfer.CarryOver | None = None  # what the model took from train.init_from's

    def agent(self, model, device, deterministic: bool, precision: str, generator=None) -> DTAgent:
        return make_agent(model, self.model_info, device, deterministic, precision, self.config.eval.context_length,
                          generator)

    def evaluate(self, agent: DTAgent, progress: bool = False, interim: bool = False) -> EvalResult:
        """``agent`` at every target return, as the config's ``eval`` section says; ``interim``: an
        evaluation before the last step, with ``eval.interim_episodes`` where it is set."""
        cfg = self.config.eval
        episodes = cfg.interim_episodes if interim and cfg.interim_episodes is not None else cfg.episodes
        return evaluate(agent, self.env_id, self.targets, episodes, cfg.max_episode_steps, cfg.seed, cfg.vector_env,
                        progress=progress, env_kwargs=self.model_info.get("env_kwargs"), slots=cfg.slots)

    def evaluation_precision(self) -> str:
        return evaluation_precision(self.config.train.precision, self.config.eval.precision,
                                    resolve_device(self.config.train.device))

    @property
    def member_model_config(self) -> DTConfig:
        return self.model.config

    eval_names = ("",)  # the names evaluations are saved under (eval/NAME/); a run on several datasets has one each

    def evaluations(self, model, device, progress: bool = False, interim: bool = False) -> dict[str, EvalResult]:
        """``model`` evaluated, under the name ""."""
        agent = self.agent(model, device, self.config.eval.deterministic, self.evaluation_precision())
        return {"": self.evaluate(agent, progress=progress, interim=interim)}

    def save_models(self, run_dir: Path, model) -> None:
        save_model(run_dir / "model", model, self.model_info)


def build(config: ExperimentConfig, dataset: TrajectoryDataset | None = None,
          resume_dir: Path | None = None) -> RunSetup:
    """Load the dataset and build a fresh model, its sampler and objective as a config describes;
    the model starts from ``train.init_from``'s where the config names one. ``resume_dir``: the
    folder of a run being resumed, whose checkpoint then says what it carried over."""
    if dataset is None:
        dataset = load_dataset(config.data.dataset)
    dataset = keep_random_episodes(dataset, config.data.episode_fraction)
    env_id = infer_env_id(dataset, config.eval.env_id)
    check_config_env_id(env_id)
    act_dim = check_env_matches(env_id, dataset)
    check_action_head(config, dataset)
    scale = return_scale_for(config, env_id)
    model_config = run_model_config(config, dataset.observation_shape, act_dim)
    check_eval_context(config.eval, model_config)
    state_mean = state_std = None
    if observation_source(dataset) is None:
        # state statistics over the whole dataset, as the DT code computes them
        state_mean, state_std = transforms.state_statistics(dataset.observations)
    sampler = make_sampler(config, dataset, model_config, scale, state_mean, state_std)
    import torch

    torch.manual_seed(config.train.seed)
    model = DecisionTransformer(model_config)
    carry_over = carry_over_into(model, config, resume_dir)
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
    if carry_over is not None:
        model_info[transfer.RECORD_KEY] = carry_over.to_record()
    return RunSetup(config, dataset, env_id, model, model_info, tuple(model_info["target_returns"]), sampler,
                    objective_for(model), carry_over)


def carry_over_into(model: DecisionTransformer, config: ExperimentConfig,
                    resume_dir: Path | None) -> transfer.CarryOver | None:
    """``train.init_from``'s weights copied into the fresh ``model``, or, for a run resumed from a
    checkpoint, what it carried over when it began: the source is not read again, since the
    checkpoint's weights replace the model's."""
    train = config.train
    if train.init_from is None:
        # checked here, not in TrainConfig: seqrl.train(init_from=...) sets train.init_from after the config is made
        if train.freeze_body_steps or train.carried_lr_scale != 1.0:
            key = "freeze_body_steps" if train.freeze_body_steps else "carried_lr_scale"
            raise ConfigError(f"train.{key} applies to the parameters carried over from train.init_from, "
                              f"which is not set")
        return None
    checkpoint = None if resume_dir is None else latest_training_checkpoint(Path(resume_dir) / "checkpoints")
    if checkpoint is not None:
        return transfer.recorded_carry_over(checkpoint)
    return transfer.init_from(model, train.init_from)


def run_model_config(config: ExperimentConfig, observation_shape: tuple[int, ...], act_dim: int) -> DTConfig:
    """``config.model`` for data of these shapes, its timestep table holding every timestep the
    sampler gives (``data.timestep_limit``)."""
    return dataclasses.replace(config.model, observation_shape=observation_shape, act_dim=act_dim,
                               timestep_table_size=max(config.model.timestep_table_size, config.data.timestep_limit))


def assemble(config: ExperimentConfig, dataset: TrajectoryDataset, env_id: str, model: DecisionTransformer,
             model_info: dict[str, Any]) -> RunSetup:
    """The setup of a model that exists already (a checkpoint's): its info's return scale and
    state statistics, this config's target returns, a sampler of the model's K."""
    targets = target_returns_for(config, env_id, dataset)
    model_info["target_returns"] = list(targets)
    sampler = make_sampler(config, dataset, model.config, model_info["return_scale"], model_info.get("state_mean"),
                           model_info.get("state_std"))
    return RunSetup(config, dataset, env_id, model, model_info, targets, sampler, objective_for(model))


def make_sampler(config: ExperimentConfig, dataset: TrajectoryDataset, model_config: DTConfig, return_scale: float,
                 state_mean: np.ndarray | None, state_std: np.ndarray | None) -> WindowSampler:
    """Windows of the model's K over the episodes ``data.top_fraction`` keeps; vector states
    without statistics (a model that takes them unnormalised) pass as they are."""
    kept = keep_top_episodes(dataset, config.data.top_fraction)
    gather_observations = observation_source(kept)  # pixels: raw uint8, frame stacks rebuilt
    if gather_observations is None and state_mean is None:
        state_mean = np.zeros(dataset.observation_shape, np.float32)
        state_std = np.ones(dataset.observation_shape, np.float32)
    sampler_config = SamplerConfig.for_model(
        model_config,
        batch_size=config.train.batch_size,
        return_scale=return_scale,
        timestep_limit=config.data.timestep_limit,
        discount=config.data.discount,
        window_sampling=config.data.window_sampling,
    )
    return WindowSampler(kept, sampler_config, state_mean, state_std, seed=config.train.seed,
                         gather_observations=gather_observations)


def objective_for(model: DecisionTransformer):
    """The offline training objective a model's action head calls for (None: the trainer's DTObjective)."""
    if model.config.action_head == "tanh_gaussian":
        return ODTObjective(model.config.act_dim)
    return None


def measure_train_rate(config: ExperimentConfig, steps: int = 8, warmup: int = 2, min_seconds: float = 2.0) -> float | None:
    """Training steps/s of ``config``'s model, batch size and precision on this machine now, on
    random windows with Hopper's shapes: a transformer's work per step hardly depends on the state
    and action sizes. At least ``steps`` timed steps and ``min_seconds`` (a small model's steps
    take milliseconds, too short to time alone). None for a discrete action head (Atari), whose
    frame encoder this leaves out. ``--finish-by`` scales the committed runs' times by it
    (``seqrl.experiments.timing``)."""
    if config.model.action_head == "categorical":
        return None
    import time

    import torch

    from seqrl.training.trainer import Trainer, batch_to_tensors

    config = with_train_precision(config)
    rng = np.random.default_rng(0)
    n, obs_dim, act_dim = 20 * 100, 11, 3
    episode_ends = np.arange(n) % 100 == 99
    dataset = TrajectoryDataset(observations=rng.standard_normal((n, obs_dim), dtype=np.float32),
                                actions=rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
                                rewards=rng.uniform(0, 4, n).astype(np.float32),
                                terminals=episode_ends, timeouts=np.zeros(n, dtype=bool), name="timing windows")
    model_config = run_model_config(config, (obs_dim,), act_dim)
    threads = torch.get_num_threads()
    try:
        model = DecisionTransformer(model_config)
        trainer = Trainer(model, config.train, objective=objective_for(model), progress=False)
        sampler = make_sampler(config, dataset, model_config, 1000.0, None, None)

        def step() -> None:
            trainer.train_step(batch_to_tensors(sampler.sample(config.train.batch_size), trainer.device))

        for _ in range(warmup):
            step()
        start, timed = time.perf_counter(), 0
        while timed < steps or time.perf_counter() - start < min_seconds:
            step()
            timed += 1
        return timed / (time.perf_counter() - start)
    finally:
        torch.set_num_threads(threads)


def make_agent(model, info: dict[str, Any], device=None, deterministic: bool = True, precision: str = "fp32",
               context_length: int | None = None, generator=None) -> DTAgent:
    """An agent of ``model`` with its run's state statistics and return scale (``info``)."""
    device = device or next(model.parameters()).device
    return DTAgent(model, info.get("state_mean"), info.get("state_std"), info["return_scale"], device,
                   deterministic=deterministic, generator=generator, precision=precision, context_length=context_length)


# ----------------------------------------------------------------------------------------------
# The run folder


def default_run_dir(config: ExperimentConfig) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    specs = config.data.datasets or (config.data.dataset,)
    dataset = "+".join(re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(spec).stem) for spec in specs)
    return Path(config.output_dir) / f"{config.name}_{dataset}_seed{config.train.seed}_{stamp}"


def chosen_run_dir(config: ExperimentConfig, run_dir: str | Path | None, resume: bool) -> Path:
    """``run_dir``, or without one a new timestamped folder under ``config.output_dir`` (a resume
    needs the folder it continues)."""
    if run_dir is not None:
        return Path(run_dir)
    if resume:
        raise ConfigError("--resume needs the run folder to continue: pass --run-dir DIR (run_dir= in the API)")
    return default_run_dir(config)


def with_train_precision(config):
    """``config`` with ``train.precision`` "auto" replaced by the one this machine trains in, so
    that the run's config.yaml records it."""
    precision = resolve_train_precision(config.train.precision, resolve_device(config.train.device))
    return dataclasses.replace(config, train=dataclasses.replace(config.train, precision=precision))


def check_run_folder(config: ExperimentConfig, run_dir: Path, resume: bool, hint: str = "") -> None:
    """Refuse a folder that is not this run's: another process's, the user's own, a finished run
    without its checkpoints, or (with ``resume``) a run of another config. Reads only."""
    from seqrl.config import from_dict, load_yaml, without_execution_keys

    check_run_dir(run_dir, DT_RUN_NAMES, resume, ("config.yaml", "run.json", "log.txt"), finished="model",
                  checkpoint=run_dir / "checkpoints" / "latest.json")
    config_path = run_dir / "config.yaml"
    if resume and config_path.exists():
        saved = from_dict(type(config), load_yaml(config_path), str(config_path))
        if without_execution_keys(saved.to_dict()) != without_execution_keys(config.to_dict()):
            raise ConfigError(f"{config_path}: the run was started with a different config; "
                              f"resume with the same one{hint}")


def announce_run(run_dir: Path, resume: bool, log: Callable[[str], None] | None,
                 carry_over: transfer.CarryOver | None = None) -> None:
    """Say where a run writes before it starts (so TensorBoard can watch it train), resuming, the
    step it continues from, and starting, what it carried over from ``train.init_from``."""
    if log is None:
        return
    log(f"run folder: {run_dir}  (watch it: tensorboard --logdir {run_dir / 'tensorboard'})")
    step = resume_step(run_dir) if resume else None
    if resume:
        log(f"resuming from step {step} (checkpoint in {run_dir / 'checkpoints'})" if step is not None
            else f"no checkpoint in {run_dir / 'checkpoints'}: starting from step 0")
    if carry_over is not None and step is None:
        log(carry_over.note())


def resume_step(run_dir: Path) -> int | None:
    """The step of the run's latest training checkpoint; None when it has none."""
    folder = latest_training_checkpoint(run_dir / "checkpoints")
    state = None if folder is None else read_json(folder / "trainer.json", CheckpointError)
    step = state.get("step") if isinstance(state, dict) else None
    return step if isinstance(step, int) else None  # a malformed file is named by the resume itself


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
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"), "this machine"


def check_batch_memory(config: ExperimentConfig, model: DTConfig) -> None:
    need = batch_memory_bytes(config, model)
    have, where = machine_memory_bytes(config.train.device)
    if need > have:
        raise ConfigError(f"train.batch_size={config.train.batch_size}: one batch needs about {need / 2**30:,.1f} GiB "
                          f"(batch and activations, estimated), {where} has {have / 2**30:,.1f} GiB")
