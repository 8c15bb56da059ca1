"""The results campaign: the sweep specs of ``seqrl/configs/campaign/`` run in order, and collected.

``run_campaign`` runs each spec (file name order) with ``run_sweep`` in ``ROOT/<spec name>``, a
folder outside the repository (default ``/work/campaign``), each run making its dataset first
where the store lacks it; then, where a spec has ``also_evaluate``, it evaluates every finished run's final model in
the other environment version too (``runs/<setting>/seed=<s>/eval_envs/Hopper-v4.json``). Each
step skips what is done, so starting it again resumes the campaign.

``collect`` copies the small result files of every finished run (``RESULT_FILES``,
``RESULT_GLOBS``: config, metrics, markers, every evaluation with its episodes) to
``results/campaign/<spec name>/<setting>/seed=<s>/`` in the repository, and the step each
unfinished run had reached to ``results/campaign/<spec name>/progress.json``; never checkpoints,
model weights or TensorBoard files. ``seqrl campaign report`` (``seqrl.experiments.campaign_report``)
turns those files into the campaign part of ``docs/results.md``.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from seqrl.config import CONFIGS_DIR, ConfigError
from seqrl.experiments.runner import DONE, FAILED, run_folder, run_state, run_sweep
from seqrl.experiments.spec import RunPlan, SweepSpec, expand, load_spec
from seqrl.experiments.dataset_report import collect_datasets
from seqrl.utils.io import atomic_write_json
from seqrl.utils.logger import read_jsonl

SPECS_DIR = CONFIGS_DIR / "campaign"
DEFAULT_ROOT = Path("/work/campaign")
RESULTS_DIR = Path("results/campaign")
DEFAULT_WORKERS = 2
EXTRA_EVAL_DIR = "eval_envs"  # a run's evaluations in other environment versions: <ENV_ID>.json
RESULT_FILES = ("config.yaml", "metrics.jsonl", "run.json", DONE)
RESULT_GLOBS = ("eval/*.json", f"{EXTRA_EVAL_DIR}/*.json")
PROGRESS = "progress.json"
DATASETS_DIR = "datasets"  # the dataset records under RESULTS_DIR (seqrl.experiments.dataset_report)


# ----------------------------------------------------------------------------------------------
# The specs


def campaign_specs(specs_dir: str | Path = SPECS_DIR, only: list[str] | None = None) -> list[Path]:
    """The spec files in campaign order; ``only`` keeps those whose file stem or spec name is listed."""
    paths = sorted(Path(specs_dir).glob("*.yaml"))
    if not paths:
        raise ConfigError(f"{specs_dir}: no campaign specs (*.yaml) there")
    if not only:
        return paths
    names = {path: {path.stem, load_spec(path).name} for path in paths}
    unknown = [o for o in only if not any(o in n for n in names.values())]
    if unknown:
        raise ConfigError(f"--only {unknown[0]}: no such campaign spec in {specs_dir} "
                          f"(there: {', '.join(p.stem for p in paths)})")
    return [path for path in paths if names[path] & set(only)]


def sweep_dir_of(root: str | Path, spec: SweepSpec) -> Path:
    return Path(root) / spec.name


# ----------------------------------------------------------------------------------------------
# Running


@dataclass
class CampaignResult:
    failed: list[str] = field(default_factory=list)  # "<spec>: <run>: <error>"


def run_campaign(
    specs_dir: str | Path = SPECS_DIR,
    root: str | Path = DEFAULT_ROOT,
    workers: int = DEFAULT_WORKERS,
    only: list[str] | None = None,
    overrides: list[str] | None = None,
    make_datasets: bool = True,
    log: Callable[[str], None] = print,
    results_dir: str | Path = RESULTS_DIR,
) -> CampaignResult:
    """Each spec in order: its runs (``workers`` at once; with ``make_datasets``, each makes its
    dataset first where the store lacks it), then its extra evaluations. A run whose results are
    committed in ``results_dir`` is not trained again, even where ``root`` has lost its folder
    (``committed_runs``)."""
    result = CampaignResult()
    for path in campaign_specs(specs_dir, only):
        spec = load_spec(path, overrides)
        plans = expand(spec)
        committed = committed_runs(spec, plans, results_dir)
        if committed:
            log(f"{spec.name}: {len(committed)} runs committed in {results_dir} already, not trained again")
        sweep = run_sweep(spec, sweep_dir_of(root, spec), workers=workers, log=log, skip=committed,
                          make_datasets=make_datasets)
        result.failed += [f"{spec.name}: {o.name}: {o.error}" for o in sweep.failed]
        result.failed += [f"{spec.name}: {e}" for e in run_extra_evaluations(spec, plans, sweep_dir_of(root, spec), workers, log)]
    return result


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


def pending_extra_evaluations(spec: SweepSpec, plans: list[RunPlan], sweep_dir: Path) -> list[ExtraEvaluation]:
    """The ``also_evaluate`` evaluations of the finished runs that have none yet."""
    todo = []
    for plan in plans:
        run_dir = run_folder(sweep_dir, plan)
        if spec.also_evaluate and run_state(run_dir, plan) == "done":
            todo += [job for job in extra_evaluations(spec, plan, run_dir) if not job.path.exists()]
    return todo


def extra_evaluations(spec: SweepSpec, plan: RunPlan, run_dir: Path) -> list[ExtraEvaluation]:
    """The ``also_evaluate`` evaluations of a finished run, done or not."""
    env_id = final_env_id(run_dir)
    return [ExtraEvaluation(run_dir, other_version(env_id, entry["env_version"]), entry.get("episodes"),
                            plan.config["train"]["precision"]) for entry in spec.also_evaluate]


def committed_runs(spec: SweepSpec, plans: list[RunPlan], results_dir: str | Path = RESULTS_DIR) -> list[str]:
    """The runs whose result files are committed: finished with the plan's config, every
    ``also_evaluate`` evaluation included. A machine that lost its campaign folder (its
    checkpoints and models are never committed) does not train them again."""
    names = []
    for plan in plans:
        folder = committed_folder(results_dir, spec.name, plan.setting, plan.seed)
        if run_state(folder, plan) == "done" and all(job.path.exists() for job in extra_evaluations(spec, plan, folder)):
            names.append(plan.name)
    return names


def committed_folder(results_dir: str | Path, spec_name: str, setting: str, seed: int) -> Path:
    """Where ``collect`` puts a finished run's result files."""
    return Path(results_dir) / spec_name / setting / f"seed={seed}"


def final_env_id(run_dir: Path) -> str:
    """The environment of a run's evaluations (its last ``eval/step_*.json``)."""
    paths = sorted((run_dir / "eval").glob("step_*.json"))
    if not paths:
        raise ConfigError(f"{run_dir}: a finished run without an evaluation (eval/step_*.json)")
    return json.loads(paths[-1].read_text())["env_id"]


def run_extra_evaluations(spec: SweepSpec, plans: list[RunPlan], sweep_dir: Path, workers: int,
                          log: Callable[[str], None]) -> list[str]:
    """Run the pending extra evaluations, ``workers`` at once; returns the errors ("<run>: <error>")."""
    todo = pending_extra_evaluations(spec, plans, sweep_dir)
    if not todo:
        return []
    log(f"{spec.name}: {len(todo)} evaluations in other environment versions")
    errors = []
    with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=get_context("spawn")) as pool:
        for job, outcome in zip(todo, pool.map(evaluate_elsewhere, todo), strict=True):
            where = f"{job.run_dir.relative_to(sweep_dir)} in {job.env_id}"
            log(f"{'failed ' if outcome else 'done   '} {where}{': ' + outcome if outcome else ''}")
            if outcome:
                errors.append(f"{where}: {outcome}")
    return errors


def evaluate_elsewhere(job: ExtraEvaluation) -> str | None:
    """Evaluate a run's final model in ``job.env_id`` and write ``job.path``; the error's line, or None.

    A model whose observation size the environment does not have (Ant-v5's 105 against Ant-v4's
    27) is recorded as skipped, with the reason, in the same file.
    """
    import torch

    torch.set_num_threads(1)
    try:
        atomic_write_json(job.path, _evaluation_elsewhere(job))
    except Exception as exc:  # noqa: BLE001 -- reported by the campaign, retried on its next start
        return f"{exc.__class__.__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    return None


def _evaluation_elsewhere(job: ExtraEvaluation) -> dict[str, Any]:
    import gymnasium as gym

    from seqrl.offline import evaluate_checkpoint
    from seqrl.training.checkpoint import load_model

    model, info = load_model(job.run_dir / "model")
    done = json.loads((job.run_dir / DONE).read_text())
    wanted = tuple(model.config.observation_shape)
    env = gym.make(job.env_id)
    shape = tuple(env.observation_space.shape)
    env.close()
    common = {"env_id": job.env_id, "trained_env_id": info.get("env_id"), "step": done.get("final_step")}
    if shape != wanted:
        return {**common, "skipped": f"{job.env_id} observations have shape {list(shape)}, the model's {list(wanted)}"}
    result = evaluate_checkpoint(job.run_dir, env_id=job.env_id, episodes=job.episodes, precision=job.precision)
    return {**result.to_dict(), **common}


# ----------------------------------------------------------------------------------------------
# Collecting the small result files into the repository


@dataclass
class CollectSummary:
    copied: list[Path] = field(default_factory=list)  # files written (new or changed)
    runs: int = 0  # finished runs seen
    unfinished: int = 0


def collect(root: str | Path = DEFAULT_ROOT, dest: str | Path = RESULTS_DIR) -> CollectSummary:
    """Copy every finished run's result files under ``root`` to ``dest``, and write the record of
    every seqrl dataset in the local Minari store to ``dest/datasets/``; idempotent."""
    root, dest = Path(root), Path(dest)
    if not root.is_dir():
        raise ConfigError(f"{root}: no campaign folder there (seqrl campaign run --root {root} makes it)")
    summary = CollectSummary()
    for manifest_path in sorted(root.glob("*/sweep.json")):
        sweep_dir = manifest_path.parent
        manifest = json.loads(manifest_path.read_text())
        progress = {}
        for run in manifest["runs"]:
            run_dir = sweep_dir / run["dir"]
            if (run_dir / DONE).exists():
                summary.runs += 1
                summary.copied += copy_results(run_dir, committed_folder(dest, manifest["name"], run["setting"], run["seed"]))
            elif (entry := run_progress(run_dir)) is not None:
                progress[run["name"]] = entry
        summary.unfinished += len(progress)
        summary.copied += write_progress(dest / manifest["name"] / PROGRESS, progress)
    summary.copied += collect_datasets(dest / DATASETS_DIR)
    return summary


def result_files(run_dir: Path) -> list[Path]:
    """The files of a finished run that are committed: small, and the source of every number."""
    files = [run_dir / name for name in RESULT_FILES if (run_dir / name).is_file()]
    return files + sorted(p for pattern in RESULT_GLOBS for p in run_dir.glob(pattern) if p.is_file())


def copy_results(run_dir: Path, out_dir: Path) -> list[Path]:
    written = []
    for source in result_files(run_dir):
        target = out_dir / source.relative_to(run_dir)
        if target.exists() and target.read_bytes() == source.read_bytes():
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, target)
        written.append(target)
    return written


def run_progress(run_dir: Path) -> dict[str, Any] | None:
    """An unfinished run's state (started or failed), the last step it logged and its evaluations
    so far (step -> target -> mean normalized score, where the env has reference scores), so that
    a curve survives the loss of a run folder; None if not started."""
    if not (run_dir / "metrics.jsonl").exists() and not (run_dir / FAILED).exists():
        return None
    rows = read_jsonl(run_dir / "metrics.jsonl")
    steps = [row.get("step") for row in rows]
    progress = {"state": "failed" if (run_dir / FAILED).exists() else "started",
                "step": max((s for s in steps if isinstance(s, int)), default=0)}
    scores = {str(row["step"]): {key.split("/")[0].removeprefix("target_"): value for key, value in row.items()
                                 if key.endswith("/normalized_mean") and value is not None}
              for row in rows if row.get("kind") == "eval" and isinstance(row.get("step"), int)}
    if any(scores.values()):
        progress["normalized"] = scores
    return progress


def write_progress(path: Path, progress: dict[str, Any]) -> list[Path]:
    """``progress.json`` for the spec's unfinished runs (removed when there are none); unchanged: not rewritten."""
    if not progress:
        if path.exists():
            path.unlink()
        return []
    text = json.dumps({"runs": progress}, indent=1, sort_keys=True) + "\n"
    if path.exists() and path.read_text() == text:
        return []
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return [path]
