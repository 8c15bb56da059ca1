"""Offline runs: train a Decision Transformer as a config says (``seqrl train``), evaluate a saved
model (``seqrl eval``), and the README's first command (``seqrl quickstart``).

A training run goes through each piece once, in order: ``seqrl.setup`` builds the dataset, model,
sampler and objective, ``Trainer.fit`` trains, the setup's evaluator evaluates, and the model
folder is saved. ``seqrl.online.finetune`` is the other kind of run, on the same setup.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from seqrl import setup as run_setup
from seqrl.config import ConfigError, EvalConfig, ExperimentConfig
from seqrl.data.dataset import TrajectoryDataset
from seqrl.envs import scores
from seqrl.envs.registry import check_env_id
from seqrl.evaluation.agent import saved_model_precision
from seqrl.evaluation.rollout import EvalResult, evaluate, load_eval_result
from seqrl.models.decision_transformer import DTConfig
from seqrl.setup import RunSetup, check_eval_context, make_agent
from seqrl.training.checkpoint import load_model
from seqrl.training.trainer import Trainer, check_device, resolve_device
from seqrl.utils.io import atomic_write_text
from seqrl.utils.runs import run_lock


@dataclass
class TrainResult:
    run_dir: Path
    evaluations: list[dict[str, Any]]
    final: EvalResult | None  # the last evaluation (None for a run on several datasets: ``finals``)
    finals: dict[str, EvalResult] = dataclasses.field(default_factory=dict)  # each dataset's, for a run on several


def train(
    config: ExperimentConfig,
    run_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    dataset: TrajectoryDataset | None = None,
    log: Callable[[str], None] | None = None,
    init_from: str | Path | None = None,
) -> TrainResult:
    """Train a Decision Transformer as ``config`` says; evaluate as ``config.eval`` says.

    ``log`` (``seqrl train``: print) hears the run folder first (once the dataset and model are
    ready), the step a resume starts at, and what a run started from another model carried over.
    ``init_from`` (``seqrl train --init-from``): sets ``train.init_from``, the run, model or
    checkpoint folder whose weights the model starts from (``seqrl.training.transfer``).
    """
    if init_from is not None:
        config = dataclasses.replace(config, train=dataclasses.replace(config.train, init_from=str(init_from)))
    run_dir = run_setup.chosen_run_dir(config, run_dir, resume)
    run_setup.check_run_folder(config, run_dir, resume, hint=f" (or with none: seqrl train --run-dir {run_dir} "
                                                             f"--resume reads this file)")
    check_device(config.train.device)
    config = run_setup.with_train_precision(config)
    if config.data.datasets:
        if dataset is not None:
            raise ConfigError("dataset=: a run on data.datasets loads its datasets itself")
        from seqrl import multi_env

        setup = multi_env.build(config)
    else:
        setup = run_setup.build(config, dataset, run_dir if resume else None)
    run_setup.check_batch_memory(config, setup.member_model_config)
    # once the run can start: not for a dataset or train.init_from model that fails to load
    run_setup.announce_run(run_dir, resume, log, setup.carry_over)
    with run_lock(run_dir):
        run_setup.check_run_folder(config, run_dir, resume)  # again: another process may have started in it meanwhile
        return _train(setup, run_dir, resume, progress, log)


def _train(setup: RunSetup, run_dir: Path, resume: bool, progress: bool,
           log: Callable[[str], None] | None) -> TrainResult:
    """``setup`` trained, evaluated and saved into ``run_dir``; ``setup`` may be a ``RunSetup`` or
    a run on several datasets (``seqrl.multi_env.MultiEnvSetup``), whose members' evaluations go
    to ``eval/NAME/`` and its log lines and metrics under their names."""
    config = setup.config
    atomic_write_text(run_dir / "config.yaml", config.to_yaml())
    trainer = Trainer(setup.model, config.train, objective=setup.objective, run_dir=run_dir,
                      model_info=setup.model_info, progress=progress, carry_over=setup.carry_over)

    def run_eval(tr: Trainer) -> dict[str, Any]:
        results = setup.evaluations(tr.policy_model, tr.device, progress, interim=tr.step < config.train.steps)
        row = {}
        for name, result in results.items():
            result.extra["step"] = tr.step
            result.save(run_dir / "eval" / name / f"step_{tr.step:08d}.json")
            row.update({f"{name}/{k}" if name else k: v for k, v in result.metrics().items()})
            if log is not None:
                log(f"step {tr.step}: {name + ': ' if name else ''}{result.status_line()}")
        tr.logger.log(tr.step, "eval", row)
        return results[""].to_dict() if "" in results else {name: r.to_dict() for name, r in results.items()}

    evaluations = trainer.fit(setup.sampler, evaluate=run_eval, resume=resume)
    trainer.logger.close()
    setup.save_models(run_dir, trainer.policy_model)
    finals = {}
    for name in setup.eval_names:
        path = run_dir / "eval" / name / f"step_{trainer.step:08d}.json"
        if path.exists():
            finals[name] = load_eval_result(path)
    if finals:
        tables = [final.table() if not name else f"### {name}\n\n{final.table()}" for name, final in finals.items()]
        atomic_write_text(run_dir / "eval_table.md", "\n\n".join(tables) + "\n")
    return TrainResult(run_dir, evaluations, finals.get(""), {name: r for name, r in finals.items() if name})


# ----------------------------------------------------------------------------------------------
# Evaluating a saved model


def evaluate_checkpoint(
    path: str | Path,
    env_id: str | None = None,
    target_returns: tuple[float, ...] | None = None,
    episodes: int | None = None,
    max_episode_steps: int | None = None,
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
    env_kwargs: dict[str, Any] | None = None,
    video_dir: str | Path | None = None,
    video_episodes: int = 1,
) -> EvalResult:
    """Evaluate a saved model folder (a run's ``model/`` or a ``checkpoints/step_*`` folder).

    The evaluation settings are the run's own ``eval`` section (``EvalConfig``'s defaults for a
    model without one, such as an imported one), then ``overrides`` (``"eval.episodes=100"``), then
    the keyword arguments that are not None (``deterministic=None``: as the run's
    ``eval.deterministic``; ``context_length=None``: as its ``eval.context_length``, the model's K
    when it says nothing). ``env_kwargs``: ``env_factory`` keyword arguments over the run's own
    (e.g. ``{"observe_as": "Ant-v5"}`` to play Ant-v4 with a model trained on Ant-v5).
    ``video_dir``: the first ``video_episodes`` episodes of each target return played again with
    the environment rendering, as GIF files there (``seqrl.evaluation.video``), listed under the
    result's ``videos``.
    """
    check_eval_options(episodes, max_episode_steps, seed, vector_env, precision)
    check_device(device, "--device")
    path = Path(path)
    if (path / "model" / "model.json").exists():
        path = path / "model"
    model, info = load_model(path, resolve_device(device))
    check_single_env(model, path, "seqrl eval")
    given = {"env_id": env_id, "target_returns": target_returns, "episodes": episodes, "seed": seed,
             "max_episode_steps": max_episode_steps, "vector_env": vector_env, "deterministic": deterministic,
             "precision": precision, "context_length": context_length}
    settings = eval_settings(info, overrides, {k: v for k, v in given.items() if v is not None}, str(path))
    env_id = settings.env_id or info.get("env_id")
    if not env_id:
        raise ConfigError(f"{path}: the checkpoint names no environment: pass --env")
    check_env_id(env_id)
    info["env_kwargs"] = env_kwargs_for_model(model.config, env_id, {**(info.get("env_kwargs") or {}), **(env_kwargs or {})},
                                              info.get("env_id"), path)
    check_eval_context(settings, model.config)
    if state_mean is not None:
        info["state_mean"], info["state_std"] = state_mean, state_std
    if return_scale is not None:
        info["return_scale"] = return_scale
    info.setdefault("return_scale", 1000.0)
    targets = settings.target_returns or tuple(info.get("target_returns") or ()) or scores.env_info(env_id).target_returns
    precision = saved_model_precision(info, settings.precision, next(model.parameters()).device)
    agent = make_agent(model, info, deterministic=settings.deterministic, precision=precision,
                       context_length=settings.context_length)
    if video_dir is not None:
        from seqrl.evaluation.video import check_rendering

        if not 1 <= video_episodes <= settings.episodes:
            raise ConfigError(f"--video-episodes must be between 1 and the episodes per target "
                              f"({settings.episodes}), got {video_episodes}")
        check_rendering(env_id, info["env_kwargs"])
        try:
            Path(video_dir).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--video {video_dir}: cannot make that folder ({exc.strerror or exc})") from None
    result = evaluate(agent, env_id, targets, settings.episodes, settings.max_episode_steps, settings.seed,
                      settings.vector_env, progress=progress, env_kwargs=info["env_kwargs"], slots=settings.slots)
    if "observe_as" in info["env_kwargs"]:
        result.extra["env_kwargs"] = {"observe_as": info["env_kwargs"]["observe_as"]}
    if video_dir is not None:
        from seqrl.evaluation.video import record_episodes

        first = {target: [e["seed"] for e in result.episodes if e["target_return"] == target][:video_episodes]
                 for target in targets}  # the evaluation's first episodes of each target
        result.extra["videos"] = [video for target, seeds in first.items() for video in record_episodes(
            agent, env_id, target, seeds, video_dir, settings.max_episode_steps, info["env_kwargs"])]
    return result


def eval_settings(info: dict[str, Any], overrides: list[str] | None, given: dict[str, Any], where: str) -> EvalConfig:
    """The run's ``eval`` section, then ``eval.key=value`` overrides, then ``given`` keys."""
    from seqrl.config import deep_merge, from_dict, parse_overrides, upgrade_keys

    nested = parse_overrides(list(overrides or []))
    other = [key for key in nested if key != "eval"]
    if other:
        raise ConfigError(f"override '{other[0]}...': seqrl eval takes eval.key=value overrides only")
    saved = upgrade_keys(dict(info.get("experiment", {}).get("eval") or {}), where, "eval.", warn=False)
    data = deep_merge(deep_merge(saved, nested.get("eval", {})), given)
    return from_dict(EvalConfig, data, f"{where} (eval settings)", "eval.")


def check_eval_options(episodes: int | None, max_episode_steps: int | None, seed: int | None,
                       vector_env: str | None, precision: str | None = None) -> None:
    """The checks of the eval section of a config, named as ``seqrl eval``'s options (None: not given)."""
    given = {"episodes": episodes, "max_episode_steps": max_episode_steps, "seed": seed, "vector_env": vector_env,
             "precision": precision}
    try:
        EvalConfig(**{k: v for k, v in given.items() if v is not None})
    except ConfigError as exc:
        key, rest = str(exc).split(" ", 1)
        raise ConfigError(f"--{key.removeprefix('eval.').replace('_', '-')} {rest}") from None


def check_single_env(model, path: Path, what: str) -> None:
    """A model of several environments (``seqrl.multi_env``) is used through one of its members."""
    from seqrl.models.multi_env import MultiEnvDecisionTransformer

    if isinstance(model, MultiEnvDecisionTransformer):
        raise ConfigError(f"{path}: a model of several environments; {what} takes one of its members "
                          f"({model.member_folders(path)})")


class EnvMismatchError(ConfigError):
    """An environment whose observations or actions a model cannot take."""


def env_kwargs_for_model(model_config: DTConfig, env_id: str, env_kwargs: dict[str, Any], trained_env_id: str | None,
                         path: Path) -> dict[str, Any]:
    """``env_kwargs`` under which ``env_id`` plays the model in ``path``: as given or, when its
    observations differ from the model's and nothing says how to observe them, observing ``env_id``
    as ``trained_env_id`` (the version the model was trained on) where seqrl can (Ant-v4 as Ant-v5).
    An EnvMismatchError naming ``--env`` when the observations or actions still do not fit."""
    import gymnasium as gym

    from seqrl.envs.versions import observed_as_versions

    obs_shape, space = _spaces(env_id, env_kwargs)
    observable_as = [b for a, b in observed_as_versions() if a == env_id]
    if obs_shape != model_config.observation_shape and "observe_as" not in env_kwargs and trained_env_id in observable_as:
        env_kwargs = {**env_kwargs, "observe_as": trained_env_id}
        obs_shape, space = _spaces(env_id, env_kwargs)
    if obs_shape != model_config.observation_shape:
        hint = "".join(f" (--observe-as {b} plays it observed as {b})" for b in observable_as)
        raise EnvMismatchError(f"--env {env_id}: observations have shape {obs_shape}, the model in {path} takes "
                          f"{model_config.observation_shape}{hint}")
    discrete = isinstance(space, gym.spaces.Discrete)
    size = int(space.n) if discrete else int(space.shape[0])
    if discrete != model_config.discrete_actions or size != model_config.act_dim:
        kind = "discrete actions" if discrete else "continuous actions"
        raise EnvMismatchError(f"--env {env_id}: {size} {kind}, the model in {path} has {model_config.act_dim} "
                          f"({model_config.action_head} head)")
    return env_kwargs


def _spaces(env_id: str, env_kwargs: dict[str, Any]) -> tuple[tuple[int, ...], Any]:
    from seqrl.envs.make import env_factory

    env = env_factory(env_id, **env_kwargs)()
    try:
        return tuple(env.observation_space.shape), env.action_space
    finally:
        env.close()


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
    from seqrl.data.minari_store import minari_store_root, resolve_minari_id

    if not (minari_store_root() / resolve_minari_id(QUICKSTART_DATASET) / "data").exists():
        from seqrl.collection.datasets import make_dataset

        print(f"making {QUICKSTART_DATASET} from the shipped behaviour policy (once) ...")
        make_dataset(QUICKSTART_DATASET, transitions=transitions, progress=progress)
    config = load_config(None, QUICKSTART_OVERRIDES + list(overrides or []))
    return train(config, run_dir=run_dir, progress=progress, log=log)
