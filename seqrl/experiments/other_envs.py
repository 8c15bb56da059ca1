"""A finished run's final model evaluated in another version of its environment (a spec's
``also_evaluate``): the Exploration report trains on one simulator version and evaluates on another.

Each evaluation goes to ``<run>/eval_envs/<ENV_ID>.json`` (e.g. ``Hopper-v4.json``), with the same
episodes and seeds as the run's own final evaluation. A model whose observations the other
version gives otherwise plays it observing as its own version where ``seqrl.envs.versions`` knows
how (Ant-v4 as Ant-v5: ``"env_kwargs": {"observe_as": "Ant-v5"}`` in the file); elsewhere it is
recorded as skipped, with the reason.
"""

from __future__ import annotations

import json
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from seqrl.config import ConfigError
from seqrl.utils.io import atomic_write_json

EXTRA_EVAL_DIR = "eval_envs"


@dataclass(frozen=True)
class ExtraEvaluation:
    run_dir: Path
    env_id: str  # e.g. Hopper-v4
    episodes: int | None  # None: the run's eval.episodes
    precision: str

    @property
    def path(self) -> Path:
        return self.run_dir / EXTRA_EVAL_DIR / f"{self.env_id}.json"


def other_version(env_id: str, version: int) -> str:
    """'Hopper-v5', 4 -> 'Hopper-v4'."""
    return re.sub(r"-v\d+$", "", env_id) + f"-v{version}"


def final_evaluation(run_dir: Path) -> dict[str, Any]:
    """A run's last evaluation (``eval/step_*.json``)."""
    paths = sorted((run_dir / "eval").glob("step_*.json"))
    if not paths:
        raise ConfigError(f"{run_dir}: a finished run without an evaluation (eval/step_*.json)")
    return json.loads(paths[-1].read_text())


def extra_evaluations(also_evaluate, config: dict[str, Any], run_dir: Path) -> list[ExtraEvaluation]:
    """The ``also_evaluate`` evaluations (entries ``{env_version, episodes}``) of a finished run
    with ``config``, done or not; none for a run on several datasets (``data.datasets``), which has
    no one environment to be played elsewhere."""
    if not also_evaluate or (config.get("data") or {}).get("datasets"):
        return []
    env_id = final_evaluation(run_dir)["env_id"]
    return [ExtraEvaluation(run_dir, other_version(env_id, entry["env_version"]), entry.get("episodes"),
                            config["train"]["precision"]) for entry in also_evaluate]


def evaluate_elsewhere(job: ExtraEvaluation) -> str | None:
    """Evaluate a run's final model in ``job.env_id`` and write ``job.path``; the error's line, or None."""
    import torch

    torch.set_num_threads(1)
    try:
        atomic_write_json(job.path, _evaluation_elsewhere(job))
    except Exception as exc:  # noqa: BLE001 -- reported by the sweep, retried on its next start
        return f"{exc.__class__.__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    return None


def _evaluation_elsewhere(job: ExtraEvaluation) -> dict[str, Any]:
    from seqrl.offline import EnvMismatchError, evaluate_checkpoint

    own = final_evaluation(job.run_dir)
    common = {"env_id": job.env_id, "trained_env_id": own["env_id"], "step": own.get("step")}
    try:
        with warnings.catch_warnings():  # the older version is what the spec asks for: no news to its log
            warnings.filterwarnings("ignore", message=r".*is out of date", category=DeprecationWarning)
            result = evaluate_checkpoint(job.run_dir, env_id=job.env_id, episodes=job.episodes, precision=job.precision)
    except EnvMismatchError as exc:
        return {**common, "skipped": str(exc)}
    return {**result.to_dict(), **common}
