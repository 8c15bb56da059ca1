"""The campaign part of ``docs/results/README.md``, made from the committed ``research/results/campaign/`` files.

``render`` reads the campaign specs (what should exist) and the collected result files (what does:
``seqrl.experiments.campaign.collect``), and writes markdown: the status of every spec, the
calibration curves, the main table (v5 and v4 scores beside the DT paper's and CORL's published
D4RL numbers), and one table per study. ``write_report`` puts it between ``BEGIN`` and ``END`` in
the results page and draws the plots; ``python -m research.campaign report --check`` says whether the page
holds what the files give. Conventions: a run's result is its last evaluation; a seed's value is
the mean over its episodes; "± across seeds" is numpy's population std (ddof = 0) of those means.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from research.campaign.run import DATASETS_DIR, PROGRESS, RESULTS_DIR, SPECS_DIR, campaign_specs, committed_folder
from seqrl.envs.scores import normalized_score
from research.campaign.datasets import D4RL_RETURNS, load_records
from seqrl.experiments.other_envs import EXTRA_EVAL_DIR, other_version
from seqrl.experiments.report import RunRecord, load_run, episodes_by_target
from seqrl.experiments.spec import RunPlan, SweepSpec, expand, load_spec, ran_as_planned
from seqrl.experiments.timing import cost_seconds, step_arithmetic
from research.campaign.docblocks import current_block, replace_block
from seqrl.utils.io import atomic_write_text

DOC = Path("docs/results/README.md")
IMAGES = Path("docs/images/campaign")
BEGIN = "<!-- campaign:begin (made by `python -m research.campaign report` from research/results/campaign/: do not edit by hand) -->"
END = "<!-- campaign:end -->"

# Published normalized scores on D4RL's v2 datasets (other data than seqrl's v5 datasets): the DT
# paper's (Chen et al. 2021, Table 2) and CORL's DT (last and best evaluation); "" where none is published.
PUBLISHED = {
    "halfcheetah-medium": ("42.6 ± 0.1", "42.20 / 42.73"),
    "halfcheetah-medium-replay": ("36.6 ± 0.8", "38.91 / 40.31"),
    "halfcheetah-medium-expert": ("86.8 ± 1.3", "91.55 / 93.40"),
    "hopper-medium": ("67.6 ± 1.0", "65.10 / 69.42"),
    "hopper-medium-replay": ("82.7 ± 7.0", "81.77 / 88.74"),
    "hopper-medium-expert": ("107.6 ± 1.8", "110.44 / 111.18"),
    "walker2d-medium": ("74.0 ± 1.4", "67.63 / 74.70"),
    "walker2d-medium-replay": ("66.6 ± 3.0", "59.86 / 68.22"),
    "walker2d-medium-expert": ("108.1 ± 0.2", "107.11 / 108.71"),
}
MAIN, MAIN_SEEDS, CALIBRATION, CONTEXT = "main_table", "main_table_seeds", "calibration", "context_length"
WINDOW_SAMPLING = "window_sampling"  # its rows get the main table's beside them (the start-drawn arm)

# Offline vs online (the Survey report's Tables 12-13): the offline DT is the context-length
# study's K = 20 (the report's batch 8, 5 x 10k updates); ODT is `odt/<task>-medium-dt-architecture` as
# shipped, run by research/odt_finetune_ablation.sh (arm ODT_ARM) and collected by
# research/odt_ablation_table.py into ODT_RESULTS/<task>/<arm>_seed<N>/ (first evaluation: the
# pretrained model, last: the finetuned one).
ODT_RESULTS = Path("research/results/odt-ablation")
ODT_ARM = "lamb_untimed"
OFFLINE_K = 20
# The "Survey on Reinforcement Learning via Sequence Modeling using Decision Transformer" report's
# Tables 12-13 (D4RL v2 data): offline DT, ODT pretrained, ODT finetuned; return mean ± std over
# 100 episodes at the ODT config's target
SURVEY_TABLES_12_13 = {
    "hopper": ("1866.7 ± 220.0", "1903.0 ± 179.1", "1998.0 ± 289.0"),
    "walker2d": ("2832.9 ± 1433.7", "2630.4 ± 480.0", "3335.6 ± 216.9"),
    "halfcheetah": ("4839.1 ± 652.1", "4184.6 ± 1383.9", "5026.9 ± 212.9"),
}


@dataclass
class RunResult:
    plan: RunPlan
    state: str  # done | stale (finished with another config than the spec's now) | started | failed | pending
    step: int | None = None  # started/failed: the last step logged when collected
    checkpoint: int | None = None  # started/failed: the step of its latest checkpoint (0: none); None: not recorded
    normalized: dict[str, dict[str, float]] = field(default_factory=dict)  # started: step -> target -> score so far
    record: RunRecord | None = None
    extra: dict[str, dict[str, Any]] = field(default_factory=dict)  # env id -> eval_envs/<env id>.json


@dataclass
class SpecResults:
    path: Path
    spec: SweepSpec
    runs: list[RunResult]

    def finished(self) -> list[RunResult]:
        return [r for r in self.runs if r.record is not None and r.record.evaluations]


# ----------------------------------------------------------------------------------------------
# Reading


def load_campaign(specs_dir: str | Path = SPECS_DIR, results_dir: str | Path = RESULTS_DIR) -> list[SpecResults]:
    out = []
    for path in campaign_specs(specs_dir):
        spec = load_spec(path)
        folder = Path(results_dir) / spec.name
        progress = _read_json(folder / PROGRESS).get("runs", {})
        out.append(SpecResults(path, spec, [_run_result(plan, results_dir, spec.name, progress.get(plan.name))
                                            for plan in expand(spec)]))
    return out


def _run_result(plan: RunPlan, results_dir: str | Path, spec_name: str, progress: dict[str, Any] | None) -> RunResult:
    run_dir = committed_folder(results_dir, spec_name, plan.setting, plan.seed)
    done = _read_json(run_dir / "done.json")
    if not done:
        if progress:
            return RunResult(plan, progress["state"], progress.get("step"), progress.get("checkpoint"),
                             normalized=progress.get("normalized", {}))
        return RunResult(plan, "pending")
    record = load_run(run_dir, {"name": plan.name, "setting": plan.setting, "seed": plan.seed})
    extra = {p.stem: _read_json(p) for p in sorted((run_dir / EXTRA_EVAL_DIR).glob("*.json"))}
    if ran_as_planned(run_dir, done, plan.config):
        return RunResult(plan, "done", record=record, extra=extra)
    # committed with an older config; the step its new run reached, if one is training
    return RunResult(plan, "stale", (progress or {}).get("step"), record=record, extra=extra)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


# ----------------------------------------------------------------------------------------------
# Numbers (per seed: the mean and std over the episodes of its final evaluation)


def by_target(evaluation: dict[str, Any]) -> dict[float, dict[str, np.ndarray]]:
    """{target: {"returns", "normalized"}} of one evaluation (its env is the evaluation's)."""
    return {target: groups for (_, target), groups in episodes_by_target(evaluation).items()}


def final(run: RunResult) -> dict[str, Any]:
    return run.record.evaluations[-1]


def _first_target(run: RunResult) -> float:
    """The first (higher) target return of a run's final evaluation."""
    return next(iter(by_target(final(run))))


def _pm(values: np.ndarray | None, digits: int = 1) -> str:
    return "n/a" if values is None or not len(values) else f"{values.mean():.{digits}f} ± {values.std():.{digits}f}"


def _across_seeds(means: np.ndarray, digits: int = 1) -> str:
    """Mean ± std of the seeds' means; one seed has no spread to show."""
    return f"{means.mean():.{digits}f}" if len(means) == 1 else _pm(means, digits)


def _se(values: np.ndarray) -> str:
    return f"{values.mean():.1f} ± {values.std() / np.sqrt(len(values)):.1f}"


def _se_cell(values: np.ndarray | None) -> str:
    return "" if values is None else _se(values)


PLATEAU_MIN_NOISE = 1.0  # normalized points: the smallest difference judged real, as the bf16-quality benchmark's goal


def plateau_step(steps: list[int], scores: list[float],
                 min_noise: float = PLATEAU_MIN_NOISE) -> tuple[int, float, float] | None:
    """The first checkpoint within noise of the curve's later level: (step, level, noise).

    The later level of checkpoint i is the mean score of the checkpoints after it, and the noise
    the standard deviation across those checkpoints (one run's score swings from checkpoint to
    checkpoint far more than the standard error of one evaluation says), but at least
    ``min_noise``: a flat curve's checkpoints agree to a few tenths of a point, and a drift that
    small is no reason to train longer. Checkpoint i qualifies when ``|score_i - level| <= noise``;
    at least two later checkpoints are needed. None if no checkpoint qualifies.
    """
    for i in range(len(steps) - 2):
        later = np.asarray(scores[i + 1:], dtype=float)
        level, noise = later.mean(), max(later.std(), min_noise)
        if abs(scores[i] - level) <= noise:
            return steps[i], float(level), float(noise)
    return None


def _scores(evaluation: dict[str, Any], target: float) -> np.ndarray | None:
    """One evaluation's episodes at a target return: normalized scores, or returns where the
    environment has no reference scores."""
    groups = by_target(evaluation).get(target)
    return None if groups is None else groups["normalized"] if groups["normalized"] is not None else groups["returns"]


def scores_by_step(run: RunResult, target: float) -> dict[int, np.ndarray]:
    """A run's episode scores at each evaluation step, at one target return (``_scores``)."""
    return {int(e["step"]): scores for e in run.record.evaluations if (scores := _scores(e, target)) is not None}


def curve(run: RunResult, target: float) -> tuple[list[int], list[float]]:
    """A run's mean score per evaluation step, at one target return."""
    scores = scores_by_step(run, target)
    return list(scores), [float(v.mean()) for v in scores.values()]


# ----------------------------------------------------------------------------------------------
# Sections


def status_section(specs: list[SpecResults]) -> list[str]:
    out = ["### Status", "",
           "Computed from the specs in `research/campaign/specs/` and the files committed in `research/results/campaign/`; "
           "\"in progress\" is the step a run had logged when its files were last collected, and the checkpoint it "
           "resumes from if its process ends; \"trained in\" the "
           "precision each finished run's `config.yaml` records (`train.precision=auto`: bf16 autocast where the "
           "CPU computes bf16 natively, fp32 where it would be emulated; BENCHMARKS.md's bf16-quality found "
           "bf16 training to keep the evaluation return).", ""]
    for s in specs:
        counts = {state: [r for r in s.runs if r.state == state] for state in ("done", "stale", "started", "failed", "pending")}
        parts = [f"{len(counts['done'])} done"]
        if counts["started"]:
            parts.append(f"{len(counts['started'])} in progress")
        if counts["failed"]:
            parts.append(f"{len(counts['failed'])} failed ({', '.join(r.plan.name for r in counts['failed'])})")
        if counts["stale"]:
            parts.append(f"{len(counts['stale'])} finished with another config than the spec's now "
                         f"({', '.join(r.plan.name + _again(r) for r in counts['stale'])})")
        parts.append(f"{len(counts['pending'])} pending")
        out.append(f"- `{s.path.name}` ({s.spec.name}, {len(s.runs)} runs): {', '.join(parts)}{_time_left(s)}"
                   f"{_precisions(s)}")
        out += [f"  - {r.plan.name}: at step {r.step} of {r.plan.train_steps}{_resumes(r)}{_so_far(r)}"
                for r in counts["started"]]
    return out + [""]


def run_seconds(run: RunResult) -> float:
    """``cost_seconds`` of a run's committed files (its evaluations in other versions too)."""
    return cost_seconds(run.record.train_rows, [*run.record.evaluations, *run.extra.values()])


def _time_left(s: SpecResults) -> str:
    """'; about 21 hours of a core left at the 77 minutes a finished run took' (``run_seconds``
    of its finished runs, each under whatever else the machine was running), or nothing."""
    took = [run_seconds(r) for r in s.runs if r.state == "done"]
    left = sum(r.state != "done" for r in s.runs)
    if not took or not left:
        return ""
    minutes = float(np.mean(took)) / 60
    runs = "a finished run" if len(took) == 1 else f"its {len(took)} finished runs"
    total = left * minutes
    amount = f"{total:.0f} minutes" if total < 90 else f"{total / 60:.0f} hours"  # never "1 hours" or "0 hours"
    return f"; about {amount} of a core left at the {minutes:.0f} minutes {runs} took{_heavier(s)}"


def _heavier(s: SpecResults) -> str:
    """' (3 pending settings do more arithmetic per step than any finished run, up to 9.5 times as
    much: expect longer)', where the estimate from the finished runs' time is low (``step_arithmetic``)."""
    done = [a for r in s.runs if r.state == "done" and (a := step_arithmetic(r.plan.config))]
    finished_settings = {r.plan.setting for r in s.runs if r.state == "done"}
    pending = {r.plan.setting: a for r in s.runs if r.state != "done" and r.plan.setting not in finished_settings
               and (a := step_arithmetic(r.plan.config))}
    heavier = {setting: a for setting, a in pending.items() if done and a > 1.05 * max(done)}
    if not heavier:
        return ""
    settings = "1 pending setting does" if len(heavier) == 1 else f"{len(heavier)} pending settings do"
    return (f" ({settings} more arithmetic per step than any finished run, up to {max(heavier.values()) / max(done):.2g} "
            "times as much: expect longer)")


def trained_in(run: RunResult) -> str:
    """The precision a finished run's config.yaml records (train.precision=auto: bf16 where the CPU
    computes it natively, else fp32)."""
    return ((run.record.config or {}).get("train") or {}).get("precision", "fp32")


def _counted(precisions: list[str]) -> str:
    """'bf16: 6, fp32: 2'."""
    return ", ".join(f"{p}: {precisions.count(p)}" for p in sorted(set(precisions)))


def _precisions(s: SpecResults) -> str:
    """'; trained in bf16: 6, fp32: 2' of a spec's finished runs."""
    used = [trained_in(r) for r in s.runs if r.state == "done"]
    return "" if not used else f"; trained in {_counted(used)}"


def _again(run: RunResult) -> str:
    """A stale run's new run, where one is training: ': trained again, at step 2500 of 20000'."""
    return "" if run.step is None else f": trained again, at step {run.step} of {run.plan.train_steps}"


def _resumes(run: RunResult) -> str:
    """Where a started run goes on from if its process ends: ', resumes from 10000' or ', no
    checkpoint yet: starts over'; nothing where progress.json did not record it."""
    if run.checkpoint is None or run.checkpoint == run.step:
        return ""
    return f", resumes from {run.checkpoint}" if run.checkpoint else ", no checkpoint yet: starts over"


def _so_far(run: RunResult) -> str:
    """A started run's evaluations so far: '; normalized score so far, target 3600: 24.8 at 5000, ...'."""
    if not run.normalized:
        return ""
    steps = sorted(run.normalized, key=int)
    targets = sorted({t for s in steps for t in run.normalized[s]}, key=float, reverse=True)
    curves = ["target " + t + ": " + ", ".join(f"{run.normalized[s][t]:.1f} at {s}" for s in steps if t in run.normalized[s])
              for t in targets]
    return "; normalized score so far, " + "; ".join(curves)


def calibration_section(s: SpecResults, image: str | None, specs: list[SpecResults]) -> list[str]:
    out = [f"### {study_title(s)} (`{s.path.name}`)", ""]
    runs = s.finished()
    if not runs:
        return out + ["No evaluations committed yet.", ""]
    columns = [(r, target) for r in runs for target in by_target(final(r))]
    steps = sorted({int(e["step"]) for r in runs for e in r.record.evaluations})
    out += ["| step | " + " | ".join(f"{r.plan.setting}, target {t:g}" for r, t in columns) + " |",
            "| ---: | " + " | ".join("---:" for _ in columns) + " |"]
    scores = [scores_by_step(r, target) for r, target in columns]
    for step in steps:
        cells = [_se(by_step[step]) if step in by_step else "" for by_step in scores]
        out.append(f"| {step} | " + " | ".join(cells) + " |")
    out += ["", "D4RL-normalized score, mean ± standard error over the evaluation's episodes (seed 0)."]
    if image:
        out += ["", f"![Calibration: normalized score vs. training step]({image})"]
    out += ["", "Where each curve reaches its later level: the first step whose score lies within one standard "
            "deviation of the mean of the later evaluations, that deviation taken across those evaluations and "
            f"at least {PLATEAU_MIN_NOISE:g} normalized point (`plateau_step`):", ""]
    found = [plateau_step(*curve(r, target)) for r, target in columns]
    for (r, target), f in zip(columns, found, strict=True):
        where = "none yet" if f is None else f"{f[0]} (later level {f[1]:.1f} ± {f[2]:.1f})"
        out.append(f"- {r.plan.setting}, target {target:g}: {where}")
    return out + ["", *budget_lines(s, found, specs)]


def budget_lines(calibration: SpecResults, found: list[tuple[int, float, float] | None],
                 specs: list[SpecResults]) -> list[str]:
    """Each other spec's step budget, against the calibration's latest plateau."""
    if len(calibration.finished()) < len(calibration.runs) or any(f is None for f in found):
        return ["The campaign's budget is set once every calibration run has finished and reached its plateau.", ""]
    latest = max(f[0] for f in found)
    budgets = []
    for s in specs:
        if s is calibration:
            continue
        steps = sorted({r.plan.train_steps for r in s.runs} - {None})  # an ODT spec's runs go on online
        if not steps:
            continue
        flag = " (below the latest plateau)" if steps[0] < latest else ""
        budgets.append(f"`{s.path.name}` {' / '.join(str(n) for n in steps)}{flag}")
    return [f"Latest plateau: step {latest}. The calibration covers two of the twenty datasets, and others "
            "(medium-replay, expert, Walker2d, Ant) may take longer, so the campaign trains for about twice that. "
            "Steps per run: " + ", ".join(budgets) + ".", ""]


def data_mean_cell(dataset: str, env_id: str, records: dict[str, dict[str, Any]]) -> str:
    """The normalized mean return of the episodes a run learned from, seqrl's dataset / D4RL's v2
    one of that level: the level a DT that only imitated its data would reach."""
    record = records.get(dataset)
    mine = "–" if record is None else f"{normalized_score(env_id, record['statistics']['return_mean']):.1f}"
    d4rl = D4RL_RETURNS.get(dataset.rsplit("-v", 1)[0])
    return f"{mine} / {'–' if d4rl is None else f'{normalized_score(env_id, d4rl[2]):.1f}'}"


def main_table_section(main: SpecResults, seeds: SpecResults | None, records: dict[str, dict[str, Any]],
                       curves_image: str | None = None, loss_image: str | None = None) -> list[str]:
    out = [f"### Main table (`{main.path.name}`)", ""]
    runs = main.finished()
    if not runs:
        return out + ["No finished runs committed yet.", ""]
    others = [] if seeds is None else seeds.finished()
    out += ["| dataset | target | v5, seed 0 | v5 best evaluation (step) | v4, seed 0 | seeds 0-2 "
            "| data's mean: seqrl / D4RL v2 | DT paper (D4RL v2) | CORL last / best (D4RL v2) |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in runs:
        for i, (target, groups) in enumerate(by_target(final(r)).items()):
            published = PUBLISHED.get(r.plan.setting, ("", "")) if i == 0 else ("", "")
            data = data_mean_cell(r.plan.config["data"]["dataset"], final(r)["env_id"], records) if i == 0 else ""
            out.append(f"| {r.plan.setting} | {target:g} | {_pm(groups['normalized'])} | {_best_cell(r, target)} "
                       f"| {_v4_cell(r, target)} "
                       f"| {_seeds_cell([r, *(o for o in others if o.plan.setting == r.plan.setting)], target)} | {data} "
                       f"| {published[0]} | {published[1]} |")
    out += ["", "D4RL-normalized scores (0 = random, 100 = expert, D4RL's reference returns) of the final model; "
            "v5 and v4: mean ± std over the episodes of seed 0 (the same episode seeds in both); best evaluation: "
            "the highest mean of seed 0's evaluations during training and at the end, as CORL's \"best\" (a "
            "maximum over noisy evaluations, biased upward; those before the last have fewer episodes); seeds 0-2: "
            "mean ± std across the seeds' means, where seeds 1 and 2 are done (`06_main_table_seeds.yaml`). "
            "Data's mean: the normalized mean return of the dataset's episodes (seqrl's from its committed record, "
            "D4RL's from the Exploration report's Table 2), what imitating the data would score. "
            "The published columns are on D4RL's v2 datasets (other data, made with other behaviour policies "
            "in the v2 environments), for orientation only.", ""]
    out += curves_lines(runs, curves_image)
    out += loss_lines(runs, loss_image)
    pairs = [line for r in runs if (line := versions_compared(r))]
    if pairs:
        envs = dict.fromkeys(final(r)["env_id"].rsplit("-v", 1)[0] for r in runs if versions_compared(r))
        out += ["v4 against v5, episode by episode (the same episode seeds):", "", *pairs, "",
                "What v5 changed that a policy meets, from each environment's version history in Gymnasium:", "",
                *(f"- {env}: {VERSION_CHANGES[env]}" for env in envs if env in VERSION_CHANGES), ""]
    return out


_HEALTHY = "the healthy reward (1 a step) is no longer paid on the step that ends an episode by a fall"
VERSION_CHANGES = {  # Gymnasium 1.x, gymnasium/envs/mujoco/<env>_v5.py, "Version History", v5; asset XMLs
    "Hopper": f"{_HEALTHY}; the dynamics are unchanged",
    "HalfCheetah": "neither the dynamics nor the reward changed",
    "Walker2d": f"{_HEALTHY}; the right foot's friction is 1.9, as the left's (0.9 in v4), so the dynamics differ",
    "Ant": f"{_HEALTHY}; the contact cost is always in the reward (in v4 only with `use_contact_forces`); "
           "the observation leaves out the world body's contact forces, always zero",
}


CALIBRATION_PLOT = "calibration.png"


def curves_plot(spec_name: str) -> str:
    return f"{spec_name}_curves.png"


def with_curve(runs: list[RunResult]) -> list[RunResult]:
    """The runs evaluated more than once (the main table evaluates every 5000 steps)."""
    return [r for r in runs if len(r.record.evaluations) > 1]


def curves_lines(runs: list[RunResult], image: str | None) -> list[str]:
    """The main table's learning curves: each run's score per evaluation step at its first (higher)
    target return, mean ± standard error over the episodes, and the plot of them."""
    runs = with_curve(runs)
    if not runs:
        return []
    steps = sorted({int(e["step"]) for r in runs for e in r.record.evaluations})
    out = ["Learning curves (the Exploration report's Figures 3-5): D4RL-normalized score at each evaluation, "
           "mean ± standard error over its episodes, at the environment's higher target return, seed 0.", "",
           *by_step_table(runs, steps, lambda r, target, e: _se_cell(_scores(e, target))), ""]
    if image:
        out += [f"![Main table: normalized score vs. training step]({image})", ""]
    return out + falls_lines(runs, steps)


LOSS_PLOT = "main_table_loss.png"
LOSS_WINDOW = 10  # logged rows (train.log_every steps each) a point of the loss curve averages


def smoothed_loss(train_rows: list[dict[str, Any]], window: int = LOSS_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """(steps, loss) of a run's training rows, each loss the mean of the last ``window`` logged ones
    (fewer at the start): a row logs one batch's loss, too noisy to read alone."""
    rows = [r for r in train_rows if "loss" in r]
    steps = np.array([r["step"] for r in rows], dtype=np.int64)
    total = np.concatenate([[0.0], np.cumsum([r["loss"] for r in rows])])
    ends = np.arange(1, len(rows) + 1)
    counts = np.minimum(ends, window)
    return steps, (total[ends] - total[ends - counts]) / counts


def loss_lines(runs: list[RunResult], image: str | None) -> list[str]:
    if image is None or not any(r.record.train_rows for r in runs):
        return []
    return [f"Training loss (the Exploration report's Figure 2): the action loss each run logged, the mean of the last "
            f"{LOSS_WINDOW} logged batches, seed 0.", "", f"![Main table: training loss vs. training step]({image})", ""]


def plot_losses(s: SpecResults, path: Path) -> Path | None:
    """The main table's training loss: a panel per environment, a line per dataset level (``smoothed_loss``)."""
    runs = [r for r in s.finished() if r.record.train_rows]
    if not runs:
        return None
    import matplotlib

    from seqrl.utils.plotting import STYLE, figure, save

    panels: dict[str, list[RunResult]] = {}
    for run in runs:
        panels.setdefault(run.plan.setting.split("-", 1)[0], []).append(run)
    with matplotlib.rc_context(STYLE):
        fig, axes = figure(len(panels), ncols=min(len(panels), 2))
        for ax, (family, mine) in zip(axes, panels.items(), strict=True):
            for run in mine:
                ax.plot(*smoothed_loss(run.record.train_rows), label=run.plan.setting.split("-", 1)[1])
            ax.set(title=family, xlabel="training step", ylabel="training loss", yscale="log")
            ax.legend(frameon=False)
        fig.suptitle(f"Main table: training loss, the mean of the last {LOSS_WINDOW} logged batches, seed 0")
        return save(fig, path)


def falls(evaluation: dict[str, Any], target: float) -> tuple[int, int, float | None]:
    """(episodes that ended by termination, i.e. a fall, episodes, the fallen ones' median length)
    of one evaluation at a target return."""
    episodes = [e for e in evaluation["episodes"] if float(e["target_return"]) == target]
    fell = [e["length"] for e in episodes if e.get("terminated")]
    return len(fell), len(episodes), float(np.median(fell)) if fell else None


def _falls_cell(evaluation: dict[str, Any], target: float) -> str:
    fell, episodes, length = falls(evaluation, target)
    return f"{fell / episodes:.0%}" + (f" at {length:.0f}" if fell else "")


def falls_lines(runs: list[RunResult], steps: list[int]) -> list[str]:
    """Where a curve dips, the policy often falls early in every episode (imitating the data's
    falls): for each run any of whose evaluations has a fall, the share of episodes that fell at
    each evaluation and their median length, at the higher target return."""
    runs = [r for r in runs if any(falls(e, _first_target(r))[0] for e in r.record.evaluations)]
    if not runs:
        return []
    out = ["Falls along the curves: the share of the evaluation's episodes that ended by a fall (termination) "
           "and the median length of those, at the higher target return, seed 0 (episodes last at most 1000 steps).", "",
           *by_step_table(runs, steps, lambda r, target, e: _falls_cell(e, target))]
    return out + [""]


def by_step_table(runs: list[RunResult], steps: list[int], cell) -> list[str]:
    """A row per run, a column per evaluation step: ``cell(run, target, evaluation)`` at the run's
    higher target return, empty where the run has no evaluation at that step."""
    out = ["| dataset | target | " + " | ".join(f"step {s}" for s in steps) + " |", "| --- | ---: |" + " ---: |" * len(steps)]
    for r in runs:
        target = _first_target(r)
        at = {int(e["step"]): e for e in r.record.evaluations}
        out.append(f"| {r.plan.setting} | {target:g} | " + " | ".join(cell(r, target, at[s]) if s in at else "" for s in steps) + " |")
    return out


Line = tuple[list[RunResult], float]  # the runs whose episodes a line pools, and its target return


def _draw_curves(panels: dict[str, dict[str, Line]], path: Path, title: str, band: str = "se") -> Path:
    """A panel per entry of ``panels`` (its title), a line per label: the score at each evaluation
    step at the line's target return (its runs' episodes pooled: one run, or the seeds of a
    setting) ± its standard error (``band`` "se") or the episodes' standard deviation ("std")."""
    import matplotlib

    from seqrl.utils.plotting import STYLE, figure, save

    with matplotlib.rc_context(STYLE):
        fig, axes = figure(len(panels), ncols=min(len(panels), 2))
        for ax, (panel, lines) in zip(axes, panels.items(), strict=True):
            for label, (runs, target) in lines.items():
                pooled: dict[int, list[np.ndarray]] = {}
                for run in runs:
                    for step, scores in scores_by_step(run, target).items():
                        pooled.setdefault(step, []).append(scores)
                steps = np.array(sorted(pooled))
                values = [np.concatenate(pooled[step]) for step in steps]
                mean = np.array([v.mean() for v in values])
                half = np.array([v.std() / (np.sqrt(v.size) if band == "se" else 1.0) for v in values])
                ax.plot(steps, mean, marker="o", markersize=3, label=label)
                ax.fill_between(steps, mean - half, mean + half, alpha=0.2 if band == "se" else 0.12, linewidth=0)
            normalized = by_target(final(runs[0]))[target]["normalized"] is not None
            ax.set(title=panel, xlabel="training step", ylabel="D4RL-normalized score" if normalized else "return")
            ax.legend(frameon=False)
        fig.suptitle(title)
        return save(fig, path)


def plot_curves(s: SpecResults, path: Path) -> Path | None:
    """The main table's curves: a panel per environment, a line per dataset level, at the higher target."""
    runs = with_curve(s.finished())
    if not runs:
        return None
    panels: dict[str, dict[str, Line]] = {}
    for run in runs:
        family, level = run.plan.setting.split("-", 1)
        target = _first_target(run)
        panels.setdefault(f"{family} (target {target:g})", {})[level] = ([run], target)
    return _draw_curves(panels, path, "Main table: DT per dataset level, mean ± standard error over episodes, seed 0")


def study_panels(runs: list[RunResult]) -> dict[str, dict[str, list[RunResult]]]:
    """A study's runs by panel and line (a setting, its seeds' runs). A study of several datasets
    gets a panel per dataset; a study of one, a panel per setting name's key (``n_layer`` of
    ``n_layer=4``), as the Exploration report draws its Figures 6-11, each also showing the settings
    whose name has no key (``baseline``)."""
    datasets = {r.plan.config["data"]["dataset"] for r in runs}
    panels: dict[str, dict[str, list[RunResult]]] = {}
    if len(datasets) > 1:
        for run in runs:
            panels.setdefault(run.plan.config["data"]["dataset"], {}).setdefault(run.plan.setting, []).append(run)
        return panels
    [dataset] = datasets
    keys = list(dict.fromkeys(r.plan.setting.split("=", 1)[0] for r in runs if "=" in r.plan.setting))
    plain = [r for r in runs if "=" not in r.plan.setting]
    for key in keys or [dataset]:
        for run in plain + [r for r in runs if r.plan.setting.split("=", 1)[0] == key]:
            panels.setdefault(f"{dataset}: {key}" if keys else dataset, {}).setdefault(run.plan.setting, []).append(run)
    return panels


def study_curves(s: SpecResults, baseline: SpecResults | None = None) -> dict[str, dict[str, tuple[list[RunResult], float]]]:
    """What ``plot_study_curves`` draws: {panel title: {line label: (runs, target)}}, a panel per
    ``study_panels`` entry and a line per setting (its seeds' runs) at the higher target; with
    ``baseline`` (the main table), also its runs on each line's dataset and seeds, every line
    labelled with its spec's file."""
    runs = with_curve(s.finished())
    if not runs:
        return {}
    panels = {}
    for panel, lines in study_panels(runs).items():
        drawn = {}
        for setting, mine in lines.items():
            target = _first_target(mine[0])
            if baseline is None:
                drawn[setting] = (mine, target)
                continue
            drawn[f"{setting} ({s.path.name})"] = (mine, target)
            if theirs := with_curve(baseline_runs(baseline, mine)):
                drawn[f"{setting} ({baseline.path.name})"] = (theirs, target)
        panels[f"{panel} (target {_first_target(next(iter(lines.values()))[0]):g})"] = drawn
    return panels


def plot_study_curves(s: SpecResults, path: Path, band: str = "se", baseline: SpecResults | None = None) -> Path | None:
    """A study's ``study_curves``, ± the episodes' standard error (``band="se"``) or deviation."""
    panels = study_curves(s, baseline)
    if not panels:
        return None
    what = "standard error" if band == "se" else "standard deviation"
    runs = with_curve(s.finished())
    return _draw_curves(panels, path, f"{s.path.name}: mean ± {what} over the episodes of {_seeds_text(runs)}", band)


def _seeds_text(runs: list[RunResult]) -> str:
    """'seed 0', 'seeds 0, 1, 2': the seeds of ``runs``."""
    seeds = sorted({r.plan.seed for r in runs})
    return f"seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}"


CONTEXT_BY_K_PLOT = "context_length_by_k.png"


def by_context_length(runs: list[RunResult]) -> dict[str, dict[float, dict[int, tuple[np.ndarray, np.ndarray]]]]:
    """{dataset: {target: {K: (the seeds' return means, their episodes' return standard deviations)}}}
    from the runs' final evaluations, K in increasing order: what the Survey report's Figures 7-9
    plot against the context length."""
    pooled: dict[str, dict[float, dict[int, tuple[list[float], list[float]]]]] = {}
    for run in runs:
        k = int(run.plan.config["model"]["context_length"])
        for target, group in by_target(final(run)).items():
            means, stds = pooled.setdefault(run.plan.config["data"]["dataset"], {}).setdefault(target, {}).setdefault(k, ([], []))
            means.append(float(group["returns"].mean()))
            stds.append(float(group["returns"].std()))
    return {dataset: {target: {k: (np.array(m), np.array(sd)) for k, (m, sd) in sorted(by_k.items())}
                      for target, by_k in targets.items()}
            for dataset, targets in pooled.items()}


def plot_context_by_k(s: SpecResults, path: Path) -> Path | None:
    """The context-length study against K: a column per dataset, the return's mean over the final
    evaluation's episodes (top) and their standard deviation (bottom), a line per target return;
    each point the mean over seeds, its bar the standard deviation across seeds."""
    points = by_context_length(s.finished())
    if not points:
        return None
    import matplotlib

    from seqrl.utils.plotting import STYLE, figure, save

    with matplotlib.rc_context(STYLE):
        fig, axes = figure(2 * len(points), ncols=len(points))
        for column, (dataset, targets) in enumerate(points.items()):
            for row, (what, index) in enumerate((("return mean", 0), ("return std over episodes", 1))):
                ax = axes[row * len(points) + column]
                for i, (target, by_k) in enumerate(targets.items()):
                    ks = list(by_k)
                    values = [by_k[k][index] for k in ks]
                    dodge = 0.3 * (i - (len(targets) - 1) / 2)  # the targets' bars side by side, not on top of each other
                    ax.errorbar([k + dodge for k in ks], [v.mean() for v in values], yerr=[v.std() for v in values],
                                marker="o", markersize=4, capsize=3, label=f"target {target:g}")
                ax.set(title=dataset, xlabel="context length K", ylabel=what, xticks=sorted({k for t in targets.values() for k in t}))
                ax.legend(frameon=False)
        fig.suptitle(f"{s.path.name}: final evaluation against K, mean over {_seeds_text(s.finished())} "
                     "± their standard deviation")
        return save(fig, path)


def context_by_k_lines(s: SpecResults, image: str | None) -> list[str]:
    if image is None or not s.finished():
        return []
    return ["The same final evaluations against K, as the Survey report's Figures 7-9 draw them: the mean "
            "return over each seed's episodes (top) and the standard deviation of the return over them (bottom), "
            "each point the mean over the seeds finished so far, its bar their standard deviation.", "",
            f"![{s.path.name}: return mean and standard deviation vs. context length]({image})", ""]


def versions_compared(run: RunResult) -> str | None:
    """How a run's v4 episodes differ from its v5 ones, matched by episode seed and target."""
    other = v4_evaluation(run)
    if other is None or "skipped" in other:
        return None
    mine = {(e["seed"], e["target_return"]): e for e in final(run)["episodes"]}
    matched = [(mine[key], e) for e in other["episodes"] if (key := (e["seed"], e["target_return"])) in mine]
    if not matched:
        return None
    same_length = sum(a["length"] == b["length"] for a, b in matched)
    gap = max(abs(a["return"] - b["return"]) for a, b in matched)
    observed = (other.get("env_kwargs") or {}).get("observe_as")
    how = "" if observed is None else (f" ({other['env_id']} observed as {observed}: with its contact forces, "
                                       "the world body's, always zero, left out; `seqrl.envs.versions`)")
    return (f"- {run.plan.setting}: the same length in {same_length} of {len(matched)} episodes; "
            f"returns differ by at most {gap:.1f}{how}")


def v4_evaluation(run: RunResult) -> dict[str, Any] | None:
    """The run's evaluation in the v4 version of its environment (``eval_envs/``), if it has one."""
    return run.extra.get(other_version(final(run)["env_id"], 4))


def _v4_cell(run: RunResult, target: float) -> str:
    data = v4_evaluation(run)
    if data is None:
        return "pending"
    if "skipped" in data:
        return f"skipped ({data['skipped']})"
    groups = by_target(data).get(target)
    return "n/a" if groups is None else _pm(groups["normalized"])


def _best_cell(run: RunResult, target: float) -> str:
    """'82.5 (15000)': a run's highest mean score over its evaluations at ``target``, and its step."""
    steps, means = curve(run, target)
    if not steps:
        return ""
    best = int(np.argmax(means))
    return f"{means[best]:.1f} ({steps[best]})"


def _seeds_cell(runs: list[RunResult], target: float) -> str:
    means = [g["normalized"].mean() for r in runs if (g := by_target(final(r)).get(target)) is not None
             and g["normalized"] is not None]
    return "" if len(means) < 2 else f"{_pm(np.array(means))} ({len(means)} seeds)"


def study_title(s: SpecResults) -> str:
    """A study's heading, on its page and in the lists that link it."""
    return "Budget calibration" if s.spec.name == CALIBRATION else s.spec.name.replace("_", " ").capitalize()


def settings_section(s: SpecResults, curves_image: str | None = None, baseline: SpecResults | None = None) -> list[str]:
    """One row per setting and target: the seeds' final evaluations; the plot of their learning
    curves where the runs evaluated during training. With ``baseline`` (the main table), each row
    also gets that study's score on the same dataset, target and seeds."""
    out = [f"### {study_title(s)} (`{s.path.name}`)", ""]
    out += [s.spec.description, ""] if s.spec.description else []
    runs = s.finished()
    if not runs:
        return out + ["No finished runs committed yet.", ""]
    header = ("| setting | env | target | seeds | return: mean ± std across seeds | return std over episodes (mean over seeds) "
              "| D4RL-normalized: mean ± std across seeds |")
    rule = "| --- | --- | ---: | ---: | ---: | ---: | ---: |"
    if baseline is not None:
        header += f" {baseline.path.name}, the same dataset and seeds: D4RL-normalized |"
        rule += " ---: |"
    out += [header, rule]
    mixed = len({trained_in(r) for r in runs}) > 1
    for setting in dict.fromkeys(r.plan.setting for r in runs):
        mine = [r for r in runs if r.plan.setting == setting]
        seeds = f" ({_counted([trained_in(r) for r in mine])})" if mixed else ""
        for target in dict.fromkeys(t for r in mine for t in by_target(final(r))):
            groups = [g for r in mine if (g := by_target(final(r)).get(target)) is not None]
            means = np.array([g["returns"].mean() for g in groups])
            spreads = np.array([g["returns"].std() for g in groups])
            normalized = None if any(g["normalized"] is None for g in groups) else np.array([g["normalized"].mean() for g in groups])
            row = (f"| {setting} | {final(mine[0])['env_id']} | {target:g} | {len(groups)}{seeds} | {_across_seeds(means)} "
                   f"| {spreads.mean():.1f} | {_across_seeds(normalized)} |")
            if baseline is not None:
                row += f" {_baseline_cell(baseline, mine, target)} |"
            out.append(row)
    out += ["", f"Each seed's final evaluation: {_episodes(runs)} episodes per target return."]
    if mixed:
        out[-1] += (" The runs trained in more than one precision (machines with and without native bf16), "
                    "so the seeds column says which: bf16 training was found to keep the return within "
                    "max(2 standard errors, 1 point) (BENCHMARKS.md's bf16-quality), so settings closer than "
                    "that are compared within one precision.")
    out += [""]
    if curves_image and with_curve(runs):
        out += [f"![{s.path.name}: score vs. training step]({curves_image})", ""]
    return out


def _baseline_of(s: SpecResults, by_name: dict[str, SpecResults]) -> SpecResults | None:
    """The study ``s``'s rows and curves are set beside: the main table (with its extra seeds) for
    the window-sampling check."""
    if s.spec.name != WINDOW_SAMPLING or MAIN not in by_name:
        return None
    main = by_name[MAIN]
    extra = by_name[MAIN_SEEDS].runs if MAIN_SEEDS in by_name else []
    return SpecResults(main.path, main.spec, main.runs + extra)


def baseline_runs(baseline: SpecResults, runs: list[RunResult]) -> list[RunResult]:
    """``baseline``'s finished runs on the dataset and seeds of ``runs`` (one setting's)."""
    dataset = runs[0].plan.config["data"]["dataset"]
    seeds = {r.plan.seed for r in runs}
    return [r for r in baseline.finished() if r.plan.config["data"]["dataset"] == dataset and r.plan.seed in seeds]


def _baseline_cell(baseline: SpecResults, runs: list[RunResult], target: float) -> str:
    """The normalized score of ``baseline``'s runs on the dataset and seeds of ``runs``, at ``target``."""
    groups = [g for r in baseline_runs(baseline, runs) if (g := by_target(final(r)).get(target)) is not None]
    if len(groups) < len({r.plan.seed for r in runs}) or any(g["normalized"] is None for g in groups):
        return "–"
    return _across_seeds(np.array([g["normalized"].mean() for g in groups]))


def odt_evaluations(folder: Path, arm: str = ODT_ARM) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """(pretrained, finetuned) evaluations of each collected seed of ``arm`` in ``folder``, by seed."""
    runs = sorted(folder.glob(f"{arm}_seed*"), key=lambda r: int(r.name.rsplit("seed", 1)[1]))
    out = []
    for run in runs:
        rounds = sorted((run / "eval").glob("round_*.json"))
        if len(rounds) >= 2:
            out.append((_read_json(rounds[0]), _read_json(rounds[-1])))
    return out


def offline_online_section(context: SpecResults, odt_dir: Path) -> list[str]:
    """Offline DT (context length K = OFFLINE_K) against ODT before and after finetuning, per medium dataset."""
    from seqrl.config import load_finetune_config

    out = [f"### {OFFLINE_ONLINE_TITLE}", "",
           f"Offline DT: the context-length study's K = {OFFLINE_K} runs (batch 8, 50k updates). ODT: "
           f"`odt/<env>-medium-dt-architecture` as shipped (LAMB, evaluation context 5, no timestep embedding), 25k "
           f"pretraining updates then 100 online rounds, from `research/odt_finetune_ablation.sh` (arm `{ODT_ARM}`; "
           f"files in `{ODT_RESULTS.as_posix()}/`). Mean actions, 100 episodes per seed at the ODT config's target "
           "return, the same episode seeds before and after finetuning.", "",
           "| dataset | phase | target | seeds | return: mean ± std across seeds | return std over episodes "
           "(mean over seeds) | all episodes: mean ± std | Survey report (D4RL v2) |",
           "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for task, published in SURVEY_TABLES_12_13.items():
        target = float(load_finetune_config(f"odt/{task}-medium-dt-architecture").eval.target_returns[0])
        offline = [final(r) for r in context.finished() if r.plan.config["data"]["dataset"] == f"{task}-medium-v5"
                   and r.plan.config["model"]["context_length"] == OFFLINE_K]
        odt = odt_evaluations(odt_dir / task)
        phases = (("offline DT", offline), ("ODT pretrained", [b for b, _ in odt]), ("ODT finetuned", [a for _, a in odt]))
        for (phase, evaluations), report in zip(phases, published, strict=True):
            returns = [g["returns"] for e in evaluations if (g := by_target(e).get(target)) is not None]
            if not returns:
                cells = ["0", "pending", "", ""]
            else:
                means, spreads = np.array([r.mean() for r in returns]), np.array([r.std() for r in returns])
                cells = [str(len(returns)), _across_seeds(means, 0), f"{spreads.mean():.0f}", _pm(np.concatenate(returns), 0)]
            out.append(f"| {task}-medium | {phase} | {target:g} | " + " | ".join(cells) + f" | {report} |")
    return out + ["", "The report's rows are one run each on D4RL's data (another behaviour policy, other "
                  "episodes), for orientation only; its Table 13 lists the pretrained rows at the exploration "
                  "returns (7200, 10000, 12000).", ""]


def _episodes(runs: list[RunResult]) -> str:
    counts = sorted({int(g["returns"].size) for r in runs for g in by_target(final(r)).values()})
    return ", ".join(str(c) for c in counts)


# ----------------------------------------------------------------------------------------------
# The block, the page, the plots


def render(specs: list[SpecResults], images: str | None, odt_dir: Path = ODT_RESULTS,
           records: dict[str, dict[str, Any]] | None = None) -> tuple[str, dict[str, str]]:
    """The index's block (the main table, the list of studies, the status) and each study's page,
    by file name: the markdown of each; ``images``: the link to the plots' folder from the pages
    (each plot shown with its data; None: no plots); ``odt_dir``: the collected ODT runs the
    offline-vs-online table reads; ``records``: the dataset records (``research.campaign.datasets``),
    by dataset name."""
    def link(name: str) -> str | None:
        return None if images is None else f"{images}/{name}"

    by_name = {s.spec.name: s for s in specs}
    ordered = sorted(specs, key=lambda s: s.spec.name != MAIN)  # the main table first, the studies in campaign order
    out = ["## Results campaign", "",
           "DT on the datasets seqrl makes (Gymnasium MuJoCo v5), run by `python -m research.campaign run` "
           "(specs: `research/campaign/specs/`); every number below and on the study pages is computed by "
           "`python -m research.campaign report` from the files in `research/results/campaign/` (each run's config, "
           "metrics and every evaluation episode). `seqrl report research/results/campaign/<study> --output-dir DIR` "
           "aggregates the same files into the generic report of a sweep (docs/experiments.md, \"Reports\"): every "
           "setting, seed and episode.", ""]
    pages: dict[str, str] = {}
    studies: list[tuple[str, str, SpecResults | None, str]] = []  # page, title, spec, what it asks
    for s in ordered:
        if s.spec.name == MAIN:
            out += main_table_section(s, by_name.get(MAIN_SEEDS), records or {}, link(curves_plot(MAIN)), link(LOSS_PLOT))
            continue
        if s.spec.name == MAIN_SEEDS and MAIN in by_name:
            continue
        if s.spec.name == CALIBRATION:
            section = calibration_section(s, link(CALIBRATION_PLOT), specs)
        else:
            section = settings_section(s, link(curves_plot(s.spec.name)), _baseline_of(s, by_name))
        if s.spec.name == CONTEXT:
            section += context_by_k_lines(s, link(CONTEXT_BY_K_PLOT))
        name = study_page_name(s)
        pages[name] = study_page(section, s.spec.description, f"--only {s.path.stem}")
        studies.append((name, study_title(s), s, s.spec.description))
        if s.spec.name == CONTEXT:
            section = offline_online_section(s, Path(odt_dir))
            pages[OFFLINE_ONLINE_PAGE] = study_page(section[:1] + section[3:], section[2],
                                                    f"--only {s.path.stem}` and `research/odt_finetune_ablation.sh")
            studies.append((OFFLINE_ONLINE_PAGE, OFFLINE_ONLINE_TITLE, None, "Offline DT against ODT before and "
                            "after online finetuning on the three medium datasets."))
    out += studies_section(studies)
    out += status_section(specs)
    return "\n".join(out).rstrip() + "\n", pages


OFFLINE_ONLINE_PAGE = "offline-vs-online.md"
OFFLINE_ONLINE_TITLE = "Offline vs online (Survey report, Tables 12-13)"
PAGE_NOTE = "<!-- made by `python -m research.campaign report` from research/results/campaign/: do not edit by hand -->"


def study_page_name(s: SpecResults) -> str:
    """The file name of a study's page: ``02_context_length.yaml`` -> ``context-length.md``."""
    return s.spec.name.replace("_", "-") + ".md"


def section_title(section: list[str]) -> str:
    """A section's heading without its level and its spec file: 'Context length'."""
    return section[0].lstrip("# ").split(" (`")[0]


def study_page(section: list[str], what: str | None, only: str) -> str:
    """A study's page: its title, what was run, how to reproduce it, then what it shows (the section
    after its heading and ``what``, when the section repeats it)."""
    body = _lstrip_blank(section[1:])
    if what and body and body[0] == what:
        body = _lstrip_blank(body[1:])
    out = [f"# {section_title(section)}", "", PAGE_NOTE, ""]
    out += [what, ""] if what else []
    out += [f"Reproduce: `python -m research.campaign run {only}`, then `python -m research.campaign collect` and "
            "`python -m research.campaign report` (research/README.md). [All results](README.md).", ""]
    return "\n".join(out + [line.replace("### ", "## ", 1) if line.startswith("### ") else line for line in body]
                     ).rstrip() + "\n"


def _lstrip_blank(lines: list[str]) -> list[str]:
    while lines and not lines[0]:
        lines = lines[1:]
    return lines


def studies_section(studies: list[tuple[str, str, SpecResults | None, str]]) -> list[str]:
    out = ["### Studies", "", "Each on its own page: what was run, how to reproduce it, what it shows.", "",
           "| study | spec | finished runs | what it asks |", "| --- | --- | ---: | --- |"]
    for page, title, s, what in studies:
        spec = "" if s is None else f"`{s.path.name}`"
        done = "" if s is None else f"{len(s.finished())} of {len(s.runs)}"
        out.append(f"| [{title}]({page}) | {spec} | {done} | {what or ''} |")
    return out + [""]


README = Path("README.md")
GLANCE_BEGIN = "<!-- results-glance:begin (made by `python -m research.campaign report` from research/results/campaign/: do not edit by hand) -->"
GLANCE_END = "<!-- results-glance:end -->"
LEVELS = ("random", "medium", "medium-replay", "medium-expert", "expert")
_STATES = {"started": "running", "failed": "failed", "pending": "pending", "stale": "other config"}


def glance_block(specs: list[SpecResults]) -> str:
    """The README's results at a glance: the main table's seed-0 score at each environment's higher
    target, a row per environment and a column per dataset level, the DT paper's beside it."""
    main = next((s for s in specs if s.spec.name == MAIN), None)
    if main is None or not main.runs:
        return "No campaign results committed yet.\n"
    runs = {r.plan.setting: r for r in main.runs if r.plan.seed == 0}
    envs = list(dict.fromkeys(setting.split("-", 1)[0] for setting in runs))
    out = ["| DT, normalized score | " + " | ".join(LEVELS) + " |", "| --- |" + " ---: |" * len(LEVELS)]
    for env in envs:
        cells = [_glance_cell(runs.get(f"{env}-{level}")) for level in LEVELS]
        out.append(f"| {env} | " + " | ".join(cells) + " |")
    config = main.runs[0].plan.config
    steps = config["train"]["steps"]
    steps = f"{steps // 1000}k" if steps % 1000 == 0 else str(steps)
    out += ["", f"seqrl's DT (the DT paper's gym settings, {steps} updates, seed 0) on "
            "the datasets seqrl makes (Gymnasium MuJoCo v5): the D4RL-normalized score of the final model, "
            f"mean over {config['eval']['episodes']} episodes at the environment's higher target return. In "
            "parentheses, the DT paper's score on D4RL's v2 datasets (Chen et al. 2021, Table 2; other data, "
            "100k updates), for orientation only. [docs/results/](docs/results/README.md) has every target, v4, "
            "the learning curves and what differs from the published numbers; "
            "`python -m research.campaign report` writes this table from `research/results/campaign/`."]
    links = [f"[{title}](docs/results/{page})" for page, title in study_pages(specs)]
    if links:
        out += ["", "The studies, a page each: " + ", ".join(links) + "."]
    return "\n".join(out) + "\n"


def study_pages(specs: list[SpecResults]) -> list[tuple[str, str]]:
    """(page, title) of each study page, in campaign order."""
    names = {s.spec.name for s in specs}
    out = []
    for s in specs:
        if s.spec.name == MAIN or (s.spec.name == MAIN_SEEDS and MAIN in names):
            continue
        out.append((study_page_name(s), study_title(s)))
        if s.spec.name == CONTEXT:
            out.append((OFFLINE_ONLINE_PAGE, OFFLINE_ONLINE_TITLE))
    return out


def _glance_cell(run: RunResult | None) -> str:
    if run is None:
        return "–"
    if run.state != "done":
        return _STATES.get(run.state, run.state)
    groups = next(iter(by_target(final(run)).values()))  # the higher target's
    published = PUBLISHED.get(run.plan.setting, ("",))[0].split(" ")[0]
    return f"{groups['normalized'].mean():.1f}" + (f" ({published})" if published else "")


def plot_calibration(s: SpecResults, path: Path) -> Path | None:
    """Normalized score vs. step, a panel per dataset, a line per target (± standard error over episodes)."""
    runs = s.finished()
    if not runs:
        return None
    panels = {run.plan.setting: {f"target {target:g}": ([run], target)
                                 for target in dict.fromkeys(t for e in run.record.evaluations for t in by_target(e))}
              for run in runs}
    return _draw_curves(panels, path, "Budget calibration: mean ± standard error over episodes, seed 0")


def image_link(doc: Path, images: Path) -> str:
    return Path(os.path.relpath(images, doc.parent)).as_posix()


def make_block(specs_dir=SPECS_DIR, results_dir=RESULTS_DIR, doc=DOC, images=IMAGES,
               odt_dir=ODT_RESULTS) -> tuple[str, list[SpecResults], dict[str, str]]:
    """The index's block, the campaign's results and the study pages (by file name, beside ``doc``)."""
    specs = load_campaign(specs_dir, results_dir)
    records = load_records(Path(results_dir) / DATASETS_DIR)
    block, pages = render(specs, image_link(Path(doc), Path(images)), odt_dir, records)
    return block, specs, pages


def _pages(specs_dir, results_dir, doc, images, odt_dir, readme) -> tuple[dict[Path, tuple[str, str | None, str | None]],
                                                                          list[SpecResults]]:
    """Each page's generated text and its markers (None, None: the whole page is generated), from
    one read of the committed files."""
    block, specs, studies = make_block(specs_dir, results_dir, doc, images, odt_dir)
    pages: dict[Path, tuple[str, str | None, str | None]] = {Path(doc): (block, BEGIN, END)}
    pages.update({Path(doc).parent / name: (text, None, None) for name, text in studies.items()})
    if readme is not None:
        pages[Path(readme)] = (glance_block(specs), GLANCE_BEGIN, GLANCE_END)
    return pages, specs


def _page_text(page: Path, generated: str, begin: str | None, end: str | None) -> str:
    if begin is None:
        return generated
    return replace_block(page.read_text(), generated, begin, end, str(page))


def write_report(specs_dir=SPECS_DIR, results_dir=RESULTS_DIR, doc=DOC, images=IMAGES, odt_dir=ODT_RESULTS,
                 readme: str | Path | None = None) -> list[Path]:
    """Rewrite the campaign block of ``doc``, the study pages beside it (and the results at a glance
    of ``readme``, if given), and draw the plots into ``images``; returns the plots."""
    pages, specs = _pages(specs_dir, results_dir, doc, images, odt_dir, readme)
    # every page is made before any is written: a page without its markers stops them all
    texts = {page: _page_text(page, *made) for page, made in pages.items()}
    for page, text in texts.items():
        if not page.exists() or page.read_text() != text:
            atomic_write_text(page, text)
    by_name = {s.spec.name: s for s in specs}
    plots = []
    for s in specs:
        if s.spec.name == CALIBRATION:
            plots.append(plot_calibration(s, Path(images) / CALIBRATION_PLOT))
        elif s.spec.name == MAIN:
            plots.append(plot_curves(s, Path(images) / curves_plot(MAIN)))
            plots.append(plot_losses(s, Path(images) / LOSS_PLOT))
        elif s.spec.name != MAIN_SEEDS:  # the context-length figures show the episodes' spread
            band = "std" if s.spec.name == CONTEXT else "se"
            baseline = _baseline_of(s, by_name)
            plots.append(plot_study_curves(s, Path(images) / curves_plot(s.spec.name), band, baseline))
            if s.spec.name == CONTEXT:
                plots.append(plot_context_by_k(s, Path(images) / CONTEXT_BY_K_PLOT))
    return [p for p in plots if p]


def stale_pages(specs_dir=SPECS_DIR, results_dir=RESULTS_DIR, doc=DOC, images=IMAGES, odt_dir=ODT_RESULTS,
                readme: str | Path | None = None) -> list[Path]:
    """The pages (``doc``, the study pages, and ``readme`` if given) whose generated text is not
    what the committed files give."""
    pages, _ = _pages(specs_dir, results_dir, doc, images, odt_dir, readme)
    stale = []
    for page, (generated, begin, end) in pages.items():
        if begin is None:
            if not page.exists() or page.read_text() != generated:
                stale.append(page)
        elif current_block(page.read_text(), begin, end, str(page)) != generated:
            stale.append(page)
    return stale


def check_report(specs_dir=SPECS_DIR, results_dir=RESULTS_DIR, doc=DOC, images=IMAGES, odt_dir=ODT_RESULTS) -> bool:
    """Whether ``doc``'s campaign block and the study pages are what the committed files give."""
    return not stale_pages(specs_dir, results_dir, doc, images, odt_dir)


