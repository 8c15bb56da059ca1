"""Runs on several datasets of different environments at once (``data.datasets``, e.g. "pretrain
on the three environments" of the "Exploration of Sequence Modeling for Reinforcement Learning"
report, its section 6.3): one ``MultiEnvDecisionTransformer`` (the transformer body shared, each
environment's state and action layers its own), batches holding every dataset's windows in
``data.mix``'s shares, each dataset's environment evaluated at every evaluation.

``seqrl train`` runs one when its config sets ``data.datasets`` (``seqrl.offline.train``). Each
dataset is a member, named after it; its settings are the run's with ``data.dataset`` set to it,
so its environment, return scale, state statistics and target returns are what a run on it alone
would have. The run folder holds ``model/`` (the whole model), ``models/NAME/`` (each member's
model folder, as a single-environment run's ``model/``: what ``seqrl eval`` plays and
``--init-from`` takes over) and each member's evaluations in ``eval/NAME/``.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from seqrl import setup as run_setup
from seqrl.config import ConfigError, ExperimentConfig
from seqrl.data.sampling import MixedSampler, batch_shares
from seqrl.evaluation.rollout import EvalResult
from seqrl.models.multi_env import MultiEnvConfig, MultiEnvDecisionTransformer
from seqrl.training.checkpoint import save_model
from seqrl.training.losses import MultiEnvObjective


def member_names(datasets: tuple[str, ...]) -> list[str]:
    """Each dataset's name in the run: a path's file or folder name without its suffix, else the
    dataset id, with characters other than letters, digits, '-' and '_' as '_'.

    >>> member_names(("hopper-medium-v5", "/data/walker2d.medium.hdf5"))
    ['hopper-medium-v5', 'walker2d_medium']
    """
    names = []
    for spec in datasets:
        stem = Path(spec).stem if Path(spec).suffix in (".hdf5", ".h5") else Path(spec).name
        names.append(re.sub(r"[^A-Za-z0-9_-]", "_", stem))
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ConfigError(f"data.datasets: two datasets have the name '{repeated[0]}' in the run; rename one's file")
    return names


def member_config(config: ExperimentConfig, dataset: str) -> ExperimentConfig:
    """The run's settings for one of its datasets: as a run on that dataset alone."""
    return dataclasses.replace(config, data=dataclasses.replace(config.data, dataset=dataset, datasets=(), mix=()))


def check_multi_env_config(config: ExperimentConfig) -> None:
    """Settings that name one environment, or a feature multi-environment runs do not have."""
    if config.eval.env_id is not None:
        raise ConfigError(f"eval.env_id ({config.eval.env_id}): a run on data.datasets evaluates each dataset "
                          f"in its own environment; leave eval.env_id unset")
    if config.eval.target_returns is not None:
        raise ConfigError("eval.target_returns: a run on data.datasets evaluates each environment at its own "
                          "default targets; leave eval.target_returns unset")
    if config.train.init_from is not None:
        raise ConfigError("train.init_from: a run on data.datasets starts from a fresh model")
    if config.train.compile:
        raise ConfigError("train.compile: not available for a run on data.datasets")


@dataclass
class MultiEnvSetup:
    """What a run on several datasets is made of: a ``RunSetup`` per member (its dataset, environment,
    sampler and evaluation; its own model is not used), the shared model, the mixed sampler."""

    config: ExperimentConfig
    members: dict[str, run_setup.RunSetup]
    model: MultiEnvDecisionTransformer
    model_info: dict[str, Any]
    sampler: MixedSampler
    objective: MultiEnvObjective
    carry_over: None = None

    @property
    def member_model_config(self):
        """The largest member's model config (for the batch-memory estimate)."""
        return max(self.model.config.members.values(), key=lambda c: int(np.prod(c.observation_shape)) + c.act_dim)

    @property
    def eval_names(self) -> tuple[str, ...]:
        return tuple(self.members)

    def evaluations(self, model: MultiEnvDecisionTransformer, device, progress: bool = False,
                    interim: bool = False) -> dict[str, EvalResult]:
        """Each member of ``model`` evaluated in its environment, by name."""
        results = {}
        for name, member in self.members.items():
            agent = member.agent(model.member(name), device, self.config.eval.deterministic, member.evaluation_precision())
            results[name] = member.evaluate(agent, progress=progress, interim=interim)
        return results

    def save_models(self, run_dir: Path, model: MultiEnvDecisionTransformer) -> None:
        """``model/`` (the whole model) and every member's ``models/NAME/``."""
        for name, member in self.members.items():
            save_model(run_dir / "models" / name, model.member(name), member.model_info)
        save_model(run_dir / "model", model, self.model_info)


def build(config: ExperimentConfig) -> MultiEnvSetup:
    """Load every dataset of ``data.datasets`` and build the shared model, the mixed sampler and
    the objective."""
    import torch

    check_multi_env_config(config)
    names = member_names(config.data.datasets)
    weights = list(config.data.mix) or [1.0] * len(names)
    try:
        shares = batch_shares(config.train.batch_size, weights)
    except ValueError as exc:
        raise ConfigError(f"data.mix: {exc} (raise train.batch_size or that dataset's share)") from None
    members = {}
    for i, (name, dataset) in enumerate(zip(names, config.data.datasets)):
        member = run_setup.build(member_config(config, dataset))
        member.sampler.rng = np.random.default_rng([config.train.seed, i])  # each dataset its own stream
        members[name] = member
    torch.manual_seed(config.train.seed)
    model = MultiEnvDecisionTransformer(MultiEnvConfig({name: m.model.config for name, m in members.items()}))
    model_info = {
        "datasets": list(config.data.datasets),
        "members": {name: m.model_info for name, m in members.items()},
        "batch_shares": shares,
        "experiment": config.to_dict(),
    }
    sampler = MixedSampler({name: m.sampler for name, m in members.items()}, weights)
    return MultiEnvSetup(config, members, model, model_info, sampler, MultiEnvObjective())
