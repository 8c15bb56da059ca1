"""The results campaign: the sweep specs of ``research/campaign/specs/`` run in order, and collected.

``run_campaign`` runs each spec (file name order) with ``run_sweep`` in ``ROOT/<spec name>``
(default ``sweeps/campaign``, where ``seqrl sweep`` puts its sweeps; research/campaign.sh passes a
folder outside the work tree, ``/work/campaign``), each run making its dataset first
where the store lacks it and, where a spec has ``also_evaluate``, evaluating its final model in the
other environment version too as soon as it finishes (``runs/<setting>/seed=<s>/eval_envs/Hopper-v4.json``,
``seqrl.experiments.other_envs``). Each step skips what is done, so starting it again resumes the
campaign. With a ``finish_by`` time (``--finish-by``), a run expected to end after it waits until
the runs that fit have run, through every spec (``seqrl.experiments.timing``).

``collect`` copies the small result files of every finished run (``RESULT_FILES``,
``RESULT_GLOBS``: config, metrics, markers, every evaluation with its episodes) to
``research/results/campaign/<spec name>/<setting>/seed=<s>/`` in the repository, and the step each
unfinished run had reached to ``research/results/campaign/<spec name>/progress.json``; never checkpoints,
model weights or TensorBoard files. ``python -m research.campaign report`` (``research.campaign.report``)
turns those files into the campaign part of ``docs/results/README.md``.
"""

from __future__ import annotations

import functools
import glob
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from seqrl.config import ConfigError
from seqrl.experiments.other_envs import EXTRA_EVAL_DIR, extra_evaluations
from seqrl.experiments.runner import DONE, FAILED, RunOutcome, SweepHooks, run_folder, run_state, run_sweep, select_runs
from seqrl.experiments.spec import RunPlan, SweepSpec, expand, load_spec
from seqrl.experiments.timing import checkpoint_step
from research.campaign.datasets import collect_datasets
from seqrl.utils.io import atomic_write_bytes
from seqrl.utils.logger import read_jsonl

SPECS_DIR = Path(__file__).resolve().parent / "specs"
DEFAULT_ROOT = Path("sweeps/campaign")  # relative to the working directory, as seqrl sweep's sweeps/
RESULTS_DIR = Path("research/results/campaign")
DEFAULT_WORKERS = 2
RESULT_FILES = ("config.yaml", "metrics.jsonl", "run.json", DONE)
RESULT_GLOBS = ("eval/*.json", "eval/*/*.json", f"{EXTRA_EVAL_DIR}/*.json")  # eval/NAME/: a run on several datasets
PROGRESS = "progress.json"
DATASETS_DIR = "datasets"  # the dataset records under RESULTS_DIR (research.campaign.datasets)
# specs whose runs' models other specs' runs start from (train.init_from): the models are never
# committed, so a committed run of these whose run folder lost its model is trained again
MODEL_SOURCES = ("transfer_sources",)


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


def campaign_passes(specs_dir: str | Path = SPECS_DIR, only: list[str] | None = None) -> list[tuple[Path, str | None]]:
    """What ``run_campaign`` runs, in order: (spec file, run pattern or None for all its runs).
    Without ``only``, every spec in campaign order; else one pass per entry, in the order given,
    each ``SPEC`` (file stem or spec name) or ``SPEC:PATTERN`` (only its runs whose name matches
    the glob, ``select_runs``). A spec may come more than once, so that some of its runs go first:
    ``02_context_length:hopper,* 04_tokenization 02_context_length``."""
    if not only:
        return [(path, None) for path in campaign_specs(specs_dir)]
    passes = []
    for entry in only:
        name, _, pattern = entry.partition(":")
        path = campaign_specs(specs_dir, [name])[0]
        if pattern:  # a typo is reported now, not after the passes before it have run for hours
            select_runs(expand(load_spec(path)), [pattern], option=f"--only {name}:")
        passes.append((path, pattern or None))
    return passes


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
    collect_finished: bool = False,
    finish_by: datetime | None = None,
) -> CampaignResult:
    """Each spec in order, with ``run_sweep``: its runs, ``workers`` at once (with
    ``make_datasets``, each makes its dataset first where the store lacks it; each finished run is
    evaluated in the spec's ``also_evaluate`` environments at once). A run whose results are
    committed in ``results_dir`` is not trained again, even where ``root`` has lost its folder
    (``campaign_hooks``). ``collect_finished``: each run's result files are copied to
    ``results_dir`` as soon as it finishes (what ``collect`` copies), so that they outlive ``root``.
    ``finish_by``: until then, a run expected to end later is deferred and the next that fits is
    started, through every spec; the deferred runs follow, in order, once nothing fits."""
    result = CampaignResult()
    passes = campaign_passes(specs_dir, only)
    deferred: dict[Path, list[str]] = {}
    for path, pattern in passes:
        sweep = _campaign_sweep(path, [pattern] if pattern else None, root, workers, overrides, make_datasets, log,
                                results_dir, collect_finished, finish_by, result)
        if names := [o.name for o in sweep.outcomes if o.status == "deferred"]:
            deferred[path] = list(dict.fromkeys(deferred.get(path, []) + names))  # a spec may have two passes
    for path, names in deferred.items():  # nothing fits any more: better a run that may resume than none
        log(f"{path.stem}: the {len(names)} deferred runs now")
        _campaign_sweep(path, [glob.escape(name) for name in names], root, workers, overrides, make_datasets, log,
                        results_dir, collect_finished, None, result)
    return result


def _campaign_sweep(path, patterns, root, workers, overrides, make_datasets, log, results_dir, collect_finished,
                    finish_by, result: CampaignResult):
    spec = load_spec(path, overrides)
    plans = expand(spec)
    hooks = campaign_hooks(spec, path, overrides, results_dir, _collector(spec, plans, results_dir, log) if collect_finished else None,
                           sweep_dir_of(root, spec))
    if committed := hooks.finished_elsewhere(select_runs(plans, patterns)):
        log(f"{spec.name}: {len(committed)} runs committed in {results_dir} already, not trained again")
    sweep = run_sweep(spec, sweep_dir_of(root, spec), workers=workers, log=log, make_datasets=make_datasets, runs=patterns,
                      finish_by=finish_by, hooks=hooks)
    result.failed += [f"{spec.name}: {o.name}: {o.error}" for o in sweep.failed]
    result.failed += [f"{spec.name}: {e}" for e in sweep.extra_failed]
    return sweep


def _collector(spec: SweepSpec, plans: list[RunPlan], results_dir: str | Path, log: Callable[[str], None]):
    by_name = {plan.name: plan for plan in plans}

    def collect_run(outcome: RunOutcome) -> None:
        if outcome.status == "done":
            plan = by_name[outcome.name]
            folder = committed_folder(results_dir, spec.name, plan.setting, plan.seed)
            copy_results(outcome.run_dir, folder)
            log(f"collected {outcome.name} into {folder}")

    return collect_run


def committed_elsewhere(path: Path, overrides: list[str] | None, results_dir: str | Path) -> list[tuple[RunPlan, Path]]:
    """The committed runs (plan, folder) of the specs beside ``path`` (its campaign's other specs)."""
    found = []
    for other in sorted(Path(path).parent.glob("*.yaml")):
        if other.resolve() != Path(path).resolve():
            spec = load_spec(other, overrides)
            found += [(plan, folder) for plan in expand(spec) if (folder := _committed(results_dir, spec, plan))]
    return found


def campaign_hooks(spec: SweepSpec, path: Path, overrides: list[str] | None, results_dir: str | Path = RESULTS_DIR,
                   on_finished: Callable[[RunOutcome], None] | None = None, sweep_dir: Path | None = None) -> SweepHooks:
    """How the campaign runs one spec's sweep: a run whose result files are committed in
    ``results_dir`` (finished with the plan's config, every ``also_evaluate`` evaluation included)
    is not trained again, so a machine that lost its campaign folder (checkpoints and models are
    never committed) does not train it twice; the other specs' committed runs time a spec none of
    whose runs has finished; deferred runs are left to ``run_campaign``, which fills the time with
    the later specs' runs first. A run of a spec in ``MODEL_SOURCES`` (``sweep_dir``: its sweep's
    folder) counts as committed only while its run folder holds its model, which other runs start from."""
    def complete(plan: RunPlan, folder: Path) -> bool:
        return all(job.path.exists() for job in extra_evaluations(spec.also_evaluate, plan.config, folder))

    def finished_copy(plan: RunPlan) -> Path | None:
        if spec.name in MODEL_SOURCES and not (sweep_dir and (run_folder(sweep_dir, plan) / "model").is_dir()):
            return None
        return _committed(results_dir, spec, plan)

    return SweepHooks(finished_copy=finished_copy, complete=complete,
                      other_finished=functools.cache(lambda: committed_elsewhere(path, overrides, results_dir)),
                      on_finished=on_finished, run_deferred=False)


def _committed(results_dir: str | Path, spec: SweepSpec, plan: RunPlan) -> Path | None:
    """A run's committed folder if it holds the run finished with the plan's config."""
    folder = committed_folder(results_dir, spec.name, plan.setting, plan.seed)
    return folder if run_state(folder, plan) == "done" else None


def committed_folder(results_dir: str | Path, spec_name: str, setting: str, seed: int) -> Path:
    """Where ``collect`` puts a finished run's result files."""
    return Path(results_dir) / spec_name / setting / f"seed={seed}"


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
        raise ConfigError(f"{root}: no campaign folder there (python -m research.campaign run --root {root} makes it)")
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
    """Make ``out_dir`` hold a finished run's result files, and only those: a file left there by an
    earlier run of the setting (say an evaluation step the new run does not have) would be read as
    this run's. Returns the files written or removed."""
    written, wanted = [], set()
    for source in result_files(run_dir):
        target = out_dir / source.relative_to(run_dir)
        wanted.add(target)
        data = source.read_bytes()
        if target.exists() and target.read_bytes() == data:
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(target, data)  # an interrupted copy never leaves a cut file to be committed
        written.append(target)
    for left in sorted(p for p in out_dir.rglob("*") if p.is_file() and p not in wanted):
        left.unlink()
        written.append(left)
    return written


def run_progress(run_dir: Path) -> dict[str, Any] | None:
    """An unfinished run's state (started or failed), the last step it logged, the step of its
    latest checkpoint (where it resumes; 0: it starts over) and its evaluations so far (step ->
    target -> mean normalized score, where the env has reference scores), so that a curve
    survives the loss of a run folder; None if not started."""
    if not (run_dir / "metrics.jsonl").exists() and not (run_dir / FAILED).exists():
        return None
    rows = read_jsonl(run_dir / "metrics.jsonl")
    steps = [row.get("step") for row in rows]
    progress = {"state": "failed" if (run_dir / FAILED).exists() else "started",
                "step": max((s for s in steps if isinstance(s, int)), default=0),
                "checkpoint": checkpoint_step(run_dir)}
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
