"""The report of a sweep: each setting's seeds aggregated into markdown tables and PNG plots.

Run folders of ``seqrl train`` or ``seqrl finetune`` are reported the same way, each its own
setting (``seqrl report runs/a runs/b``: two runs' curves on one plot), finished or still training.
A sweep's run folders outside their sweep (``research/results/campaign/tokenization/*/seed=*``, or that
folder itself) are grouped by setting again, from their ``run.json``.

It reads what every run writes: its evaluations, ``eval/step_XXXXXXXX.json`` (ODT runs:
``eval/round_XXXXX.json``), each an ``EvalResult`` with per-episode returns and lengths for every
target return; and ``metrics.jsonl``, whose rows of kind ``train`` hold the loss. Conventions,
written out in the report too:

* a run's result is its final evaluation (the one at its highest step); a seed's value is the
  mean over its episodes; "mean ± std" is over seeds (numpy's population std, ddof=0);
* the variance view pools the episodes of all seeds: std, coefficient of variation
  (std / |mean|) and quartiles of the per-episode returns.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from seqrl.config import ConfigError
from seqrl.experiments.other_envs import EXTRA_EVAL_DIR
from seqrl.utils.io import atomic_write_text, read_json
from seqrl.utils.plotting import STYLE, colors, figure, save
from seqrl.utils.logger import read_jsonl

Panel = tuple[str, float]  # (env_id, target return)


@dataclass
class RunRecord:
    name: str
    setting: str
    seed: int
    status: str  # done | failed | incomplete
    error: str | None
    evaluations: list[dict[str, Any]]  # EvalResult dicts, by step
    train_rows: list[dict[str, Any]]
    config: dict[str, Any] | None = None  # the run's config.yaml: the settings it used
    other_envs: list[dict[str, Any]] = field(default_factory=list)  # the final model in other env versions (eval_envs/)


@dataclass
class Study:
    name: str
    description: str
    budget: str
    settings: list[str]
    runs: list[RunRecord]
    cli_overrides: list[str] = field(default_factory=list)  # "section.key=value" given to seqrl sweep

    def runs_of(self, setting: str) -> list[RunRecord]:
        return [r for r in self.runs if r.setting == setting]


@dataclass
class Row:
    """One setting at one target return, over its seeds' final evaluations."""

    setting: str
    env_id: str
    target: float
    steps: tuple[int, ...]  # the final step of each seed (usually all equal)
    seeds: int
    episodes: int  # all seeds together
    return_mean: float
    return_std: float
    length_mean: float
    length_std: float
    normalized_mean: float | None
    normalized_std: float | None
    episode_returns: np.ndarray = field(repr=False)  # pooled over seeds

    @property
    def episode_std(self) -> float:
        return float(self.episode_returns.std())

    @property
    def cv(self) -> float | None:
        mean = float(self.episode_returns.mean())
        return None if mean == 0 else self.episode_std / abs(mean)


@dataclass
class Report:
    study: Study
    rows: list[Row]
    markdown: str
    path: Path  # report.md
    plots: list[Path]


# ----------------------------------------------------------------------------------------------
# Reading a sweep folder


def load_study(sweep_dir: str | Path) -> Study:
    sweep_dir = Path(sweep_dir)
    manifest_path = sweep_dir / "sweep.json"
    if not manifest_path.exists():
        raise ConfigError(f"{sweep_dir}: not a sweep folder (no sweep.json); `seqrl sweep SPEC` makes one")
    manifest = read_json(manifest_path, ConfigError)
    runs = [load_run(sweep_dir / run["dir"], run) for run in manifest["runs"]]
    return Study(manifest["name"], manifest.get("description") or "", manifest.get("budget") or "",
                 [s["name"] for s in manifest["settings"]], runs, list(manifest.get("cli_overrides") or []))


def load_runs(run_dirs: list[str | Path]) -> Study:
    """Run folders of ``seqrl train`` or ``seqrl finetune``, each a setting named by the end of its
    path (as much of it as tells them apart), its seed ``train.seed``; a run without its final
    model (still training, or stopped) is "incomplete" and shows the evaluations it has. A sweep's
    run folder (``SETTING/seed=N`` with its ``run.json``, as ``research/results/campaign/`` keeps them) is a
    seed of its setting instead: the seeds of one setting folder are aggregated."""
    run_dirs = [Path(d) for d in run_dirs]
    for run_dir in run_dirs:
        if not (run_dir / "config.yaml").is_file():
            raise ConfigError(f"{run_dir}: neither a sweep folder (sweep.json) nor a run folder (config.yaml) "
                              f"nor a folder of run folders; `seqrl train` and `seqrl finetune` make run folders")
    seen = set()
    for run_dir in run_dirs:
        if run_dir.resolve() in seen:
            raise ConfigError(f"{run_dir}: the same run folder is given twice")
        seen.add(run_dir.resolve())
    seeds = [sweep_seed(run_dir) for run_dir in run_dirs]
    setting_dirs = [(run_dir.parent if seed is not None else run_dir).resolve() for run_dir, seed in zip(run_dirs, seeds)]
    unique = list(dict.fromkeys(setting_dirs))
    setting_names = dict(zip(unique, distinct_names(unique)))
    runs = []
    for run_dir, seed, setting_dir in zip(run_dirs, seeds, setting_dirs):
        setting = setting_names[setting_dir]
        name = setting if seed is None else f"{setting}/seed={seed}"
        run = load_run(run_dir, {"name": name, "setting": setting, "seed": seed or 0},
                        finished=("done.json", "model/model.json"))
        if seed is None:
            config_seed = _lookup(run.config or {}, "train.seed")
            run.seed = config_seed if isinstance(config_seed, int) else 0
        runs.append(run)
    names = list(setting_names.values())
    return Study(" vs ".join(names), "", "", names, runs)


def sweep_seed(run_dir: Path) -> int | None:
    """The seed of a sweep's run folder, ``SETTING/seed=N`` whose ``run.json`` says so; None for
    any other run folder."""
    entry = _read_json(run_dir / "run.json") or {}
    seed, setting = entry.get("seed"), entry.get("setting")
    if not isinstance(seed, int) or run_dir.name != f"seed={seed}" or entry.get("name") != f"{setting}/seed={seed}":
        return None
    return seed


def find_run_folders(folder: Path) -> list[Path]:
    """The run folders (those holding a ``config.yaml``) below ``folder``, in path order; a run
    folder's own subfolders are not searched."""
    found = []
    for path, subfolders, files in os.walk(folder):
        if "config.yaml" in files and Path(path) != folder:
            found.append(Path(path))
            subfolders.clear()
        subfolders.sort()
    return sorted(found)


def distinct_names(paths: list[Path]) -> list[str]:
    """The shortest tails of ``paths`` (last parts) that differ from each other."""
    parts = [p.resolve().parts for p in paths]
    for depth in range(1, max(len(p) for p in parts) + 1):
        names = ["/".join(p[-depth:]) for p in parts]
        if len(set(names)) == len(names):
            return names
    raise ConfigError(f"{paths[0]}: the same run folder is given twice")


def load_run(run_dir: Path, entry: dict[str, Any], finished: tuple[str, ...] = ("done.json",)) -> RunRecord:
    evaluations = []
    # offline runs write eval/step_<step>.json, online (ODT) runs eval/round_<round>.json; both
    # record the training step they were made at
    for path in sorted((run_dir / "eval").glob("*.json")):
        data = _read_json(path)
        if data is None or "episodes" not in data:
            continue
        if "step" not in data and path.stem.startswith("step_"):
            data["step"] = int(path.stem.split("_")[1])
        if "step" in data:
            evaluations.append(data)
    evaluations.sort(key=lambda e: e["step"])
    failed = _read_json(run_dir / "failed.json")
    done = any((run_dir / name).exists() for name in finished)
    status = "done" if done else "failed" if failed else "incomplete"
    train_rows = [row for row in read_jsonl(run_dir / "metrics.jsonl") if row.get("kind") == "train"]
    other_envs = [data for path in sorted((run_dir / EXTRA_EVAL_DIR).glob("*.json"))
                  if (data := _read_json(path)) is not None and "episodes" in data and "step" in data]
    return RunRecord(entry["name"], entry["setting"], entry["seed"], status, failed and failed.get("error"),
                     evaluations, train_rows, _read_config(run_dir / "config.yaml"), other_envs)


def _read_config(path: Path) -> dict[str, Any] | None:
    from seqrl.config import read_yaml_mapping

    try:
        return read_yaml_mapping(path) if path.exists() else None
    except ConfigError:
        return None


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


# ----------------------------------------------------------------------------------------------
# Aggregation (pure: dicts in, numbers out)


def episodes_by_target(evaluation: dict[str, Any]) -> dict[Panel, dict[str, np.ndarray]]:
    """One EvalResult dict -> {(env_id, target): {"returns", "lengths", "normalized"}} per episode."""
    env_id = evaluation.get("env_id", "?")
    groups: dict[Panel, dict[str, list]] = {}
    for episode in evaluation["episodes"]:
        group = groups.setdefault((env_id, float(episode["target_return"])), {"returns": [], "lengths": [], "normalized": []})
        group["returns"].append(float(episode["return"]))
        group["lengths"].append(float(episode["length"]))
        group["normalized"].append(episode.get("normalized_score"))
    out = {}
    for panel, group in groups.items():
        normalized = None if any(v is None for v in group["normalized"]) else np.asarray(group["normalized"], float)
        out[panel] = {"returns": np.asarray(group["returns"]), "lengths": np.asarray(group["lengths"]), "normalized": normalized}
    return out


def aggregate(study: Study) -> list[Row]:
    """One row per (setting, env, target), from each seed's final evaluation and its final model's
    evaluations in other environment versions (a sweep's ``also_evaluate``)."""
    rows = []
    for setting in study.settings:
        finals = [final_groups(run) for run in study.runs_of(setting)]
        panels = list(dict.fromkeys(panel for groups in finals for panel in groups))
        for panel in panels:
            rows.append(_row(setting, panel, [groups[panel] for groups in finals if panel in groups]))
    return rows


def final_groups(run: RunRecord) -> dict[Panel, tuple[int, dict[str, np.ndarray]]]:
    """Each (env, target) of the run's final evaluation and of its ``eval_envs/`` files, with its step."""
    finals = ([run.evaluations[-1]] if run.evaluations else []) + run.other_envs
    return {panel: (int(evaluation["step"]), group)
            for evaluation in finals for panel, group in episodes_by_target(evaluation).items()}


def _row(setting: str, panel: Panel, per_seed: list[tuple[int, dict[str, np.ndarray]]]) -> Row:
    returns = np.array([g["returns"].mean() for _, g in per_seed])
    lengths = np.array([g["lengths"].mean() for _, g in per_seed])
    has_scores = all(g["normalized"] is not None for _, g in per_seed)
    scores = np.array([g["normalized"].mean() for _, g in per_seed]) if has_scores else None
    return Row(
        setting=setting,
        env_id=panel[0],
        target=panel[1],
        steps=tuple(sorted({int(step) for step, _ in per_seed})),
        seeds=len(per_seed),
        episodes=int(sum(g["returns"].size for _, g in per_seed)),
        return_mean=float(returns.mean()),
        return_std=float(returns.std()),
        length_mean=float(lengths.mean()),
        length_std=float(lengths.std()),
        normalized_mean=None if scores is None else float(scores.mean()),
        normalized_std=None if scores is None else float(scores.std()),
        episode_returns=np.concatenate([g["returns"] for _, g in per_seed]),
    )


@dataclass
class Curve:
    steps: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    seeds: np.ndarray  # how many seeds have a value at each step


def _curve(points: dict[int, list[float]]) -> Curve:
    steps = np.array(sorted(points))
    values = [np.asarray(points[s], float) for s in steps]
    return Curve(steps, np.array([v.mean() for v in values]), np.array([v.std() for v in values]),
                 np.array([v.size for v in values]))


def eval_curves(study: Study) -> dict[Panel, dict[str, Curve]]:
    """Evaluation return vs. training step: per panel and setting, mean and std over seeds."""
    points: dict[Panel, dict[str, dict[int, list[float]]]] = {}
    for run in study.runs:
        for evaluation in run.evaluations:
            for panel, group in episodes_by_target(evaluation).items():
                by_step = points.setdefault(panel, {}).setdefault(run.setting, {})
                by_step.setdefault(int(evaluation["step"]), []).append(float(group["returns"].mean()))
    return {panel: {s: _curve(p) for s, p in sorted(by_setting.items(), key=lambda kv: study.settings.index(kv[0]))}
            for panel, by_setting in points.items()}


def loss_keys(study: Study) -> list[str]:
    """"loss", plus its parts when there are several (action/state/return losses)."""
    keys = list(dict.fromkeys(k for run in study.runs for row in run.train_rows for k in row))
    parts = [k for k in keys if k.endswith("_loss")]
    return (["loss"] if "loss" in keys else []) + (parts if len(parts) > 1 else [])


def loss_curves(study: Study, key: str = "loss") -> dict[str, Curve]:
    out = {}
    for setting in study.settings:
        points: dict[int, list[float]] = {}
        for run in study.runs_of(setting):
            for row in run.train_rows:
                if isinstance(row.get(key), (int, float)) and math.isfinite(row[key]):
                    points.setdefault(int(row["step"]), []).append(float(row[key]))
        if points:
            out[setting] = _curve(points)
    return out


# ----------------------------------------------------------------------------------------------
# Markdown


def _pm(mean: float | None, std: float | None, digits: int = 1, seeds: int = 2) -> str:
    """"mean ± std" across seeds; the mean alone for one seed, whose spread across seeds is no number."""
    if mean is None:
        return "n/a"
    return f"{mean:.{digits}f}" if seeds == 1 else f"{mean:.{digits}f} ± {std:.{digits}f}"


def _steps(steps: tuple[int, ...]) -> str:
    return str(steps[0]) if len(steps) == 1 else f"{steps[0]}–{steps[-1]}"


def results_table(rows: list[Row]) -> str:
    from seqrl.envs.scores import score_name

    names = dict.fromkeys(score_name(r.env_id) for r in rows)
    score = next(iter(names)) if len(names) == 1 else "normalized"
    lines = [
        f"| setting | env | target | step | seeds | episodes | return mean ± std | length mean ± std | {score} score |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(
            f"| {r.setting} | {r.env_id} | {r.target:g} | {_steps(r.steps)} | {r.seeds} | {r.episodes} "
            f"| {_pm(r.return_mean, r.return_std, seeds=r.seeds)} | {_pm(r.length_mean, r.length_std, seeds=r.seeds)} "
            f"| {_pm(r.normalized_mean, r.normalized_std, seeds=r.seeds)} |"
        )
    return "\n".join(lines)


def variance_table(rows: list[Row]) -> str:
    lines = [
        "| setting | env | target | episodes | return mean | return std | CV | min | median | max |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        x = r.episode_returns
        cv = "n/a" if r.cv is None else f"{r.cv:.3f}"
        lines.append(
            f"| {r.setting} | {r.env_id} | {r.target:g} | {x.size} | {x.mean():.1f} | {r.episode_std:.1f} | {cv} "
            f"| {x.min():.1f} | {np.median(x):.1f} | {x.max():.1f} |"
        )
    return "\n".join(lines)


# the config keys that make a study's budget, as the report states them
BUDGET_KEYS = ("data.dataset", "train.steps", "train.eval_every", "eval.episodes", "eval.target_returns",
               "eval.max_episode_steps", "online.rounds", "online.updates_per_round")


def settings_used(study: Study) -> list[tuple[str, str]]:
    """(key, value) of each budget key, read from the runs' own configs; a key whose value differs
    between runs lists the values."""
    out = []
    for key in BUDGET_KEYS:
        values = [_lookup(r.config, key) for r in study.runs if r.config is not None]
        values = list(dict.fromkeys(json.dumps(v) for v in values if v is not _MISSING))
        if values == ["null"] and key == "eval.target_returns":
            values = [f"null (the environment's defaults: {_targets_evaluated(study)})"]
        if values:
            out.append((key, values[0] if len(values) == 1 else f"{', '.join(values)} (differs between runs)"))
    return out


def _targets_evaluated(study: Study) -> str:
    targets = {target for run in study.runs for evaluation in run.evaluations for _, target in episodes_by_target(evaluation)}
    return ", ".join(f"{t:g}" for t in sorted(targets, reverse=True)) or "none evaluated yet"


_MISSING = object()


def _lookup(config: dict[str, Any], dotted: str) -> Any:
    node: Any = config
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return _MISSING
        node = node[part]
    return node


def settings_section(study: Study) -> list[str]:
    used = settings_used(study)
    if not used:
        return []
    out = ["## Settings the runs used", "", "| key | value |", "| --- | --- |"]
    out += [f"| `{key}` | {value} |" for key, value in used]
    out += ["", "Read from each run's `config.yaml`."]
    if study.cli_overrides:
        out[-1] += " Overridden on the command line: " + ", ".join(f"`{o}`" for o in study.cli_overrides) + "."
    return out + [""]


_SCORE_NOTES = {
    "D4RL-normalized": "D4RL-normalized scores: 0 = random, 100 = expert (D4RL's reference returns).",
    "gamer-normalized": "Gamer-normalized scores (Atari, the DT paper's): 0 = random, 100 = human gamer.",
}


def _score_note(rows: list[Row]) -> str:
    from seqrl.envs.scores import score_name

    return " ".join(_SCORE_NOTES[n] for n in dict.fromkeys(score_name(r.env_id) for r in rows) if n in _SCORE_NOTES)


def render_markdown(study: Study, rows: list[Row], plots: list[Path]) -> str:
    counts = {s: sum(r.status == s for r in study.runs) for s in ("done", "failed", "incomplete")}
    out = [f"# Study: {study.name}", ""]
    if study.description:
        out += [study.description, ""]
    if study.budget:
        label = "Budget in the spec (the command-line overrides below changed it)" if study.cli_overrides else "Budget"
        out += [f"{label}: {study.budget}", ""]
    out += [f"Runs: {len(study.runs)} ({', '.join(f'{n} {s}' for s, n in counts.items() if n)}); "
            f"settings: {len(study.settings)}.", ""]
    out += settings_section(study)
    out += ["## Final evaluation", "", results_table(rows) if rows else "No run has an evaluation yet.", "",
            "Each row aggregates the seeds' final evaluations. A seed's value is the mean over its episodes; "
            "± is the standard deviation across seeds (population std, ddof=0), left out for a single seed "
            "(the variance table has its spread over episodes). " + _score_note(rows), ""]
    if rows:
        out += ["## Variance across episodes", "", variance_table(rows), "",
                "Per-episode returns of all seeds pooled. CV (coefficient of variation) = std / |mean|: "
                "the lower, the more stable the setting.", ""]
    if plots:
        out += ["## Plots", ""]
        out += [f"![{_PLOT_TITLES.get(p.stem, p.stem)}]({p.name})" for p in plots]
        out += [""]
    failed = [r for r in study.runs if r.status == "failed"]
    if failed:
        out += ["## Failed runs", ""] + [f"- `{r.name}`: {r.error}" for r in failed] + [""]
    return "\n".join(out)


# ----------------------------------------------------------------------------------------------
# Plots (matplotlib's object API with the Agg canvas: no pyplot, no global backend change)

_PLOT_TITLES = {
    "eval_return": "Evaluation return vs. training step",
    "train_loss": "Training loss",
    "return_conditioning": "Achieved vs. target return",
    "return_distribution": "Per-episode returns",
}
def _panel_title(panel: Panel) -> str:
    return f"{panel[0]}, target {panel[1]:g}"


def plot_eval_returns(study: Study, path: Path) -> Path | None:
    import matplotlib

    curves = eval_curves(study)
    if not curves:
        return None
    palette = colors(study.settings)
    with matplotlib.rc_context(STYLE):
        fig, axes = figure(len(curves), ncols=_targets_per_env(curves))
        handles = {}
        for ax, (panel, by_setting) in zip(axes, curves.items()):
            for setting, c in by_setting.items():
                (line,) = ax.plot(c.steps, c.mean, marker="o", markersize=3, color=palette[setting], label=setting)
                ax.fill_between(c.steps, c.mean - c.std, c.mean + c.std, color=palette[setting], alpha=0.2, linewidth=0)
                handles.setdefault(setting, line)
            ax.set(title=_panel_title(panel), xlabel="training step", ylabel="evaluation return")
        fig.suptitle(f"{study.name}: evaluation return (mean ± std over seeds)")
        return save(fig, path, list(handles.values()), list(handles))


def plot_train_loss(study: Study, path: Path) -> Path | None:
    import matplotlib

    keys = [k for k in loss_keys(study) if loss_curves(study, k)]
    if not keys:
        return None
    palette = colors(study.settings)
    with matplotlib.rc_context(STYLE):
        fig, axes = figure(len(keys))
        handles = {}
        for ax, key in zip(axes, keys):
            curves = loss_curves(study, key)
            log_scale = all((c.mean > 0).all() for c in curves.values())
            for setting, c in curves.items():
                (line,) = ax.plot(c.steps, c.mean, color=palette[setting], label=setting)
                # on a log axis the band's lower edge stays positive
                lower = np.maximum(c.mean - c.std, c.mean * 1e-3) if log_scale else c.mean - c.std
                ax.fill_between(c.steps, lower, c.mean + c.std, color=palette[setting], alpha=0.2, linewidth=0)
                handles.setdefault(setting, line)
            if log_scale:
                ax.set_yscale("log")
            ax.set(xlabel="training step", ylabel=f"{key.replace('_', ' ')} (mean ± std over seeds)")
            if len(keys) > 1:
                ax.set_title(key.replace("_", " "))
        fig.suptitle(f"{study.name}: training loss")
        return save(fig, path, list(handles.values()), list(handles))


def plot_return_conditioning(study: Study, rows: list[Row], path: Path) -> Path | None:
    """Achieved vs. target return with the y = x line (the DT paper's Figure 4)."""
    import matplotlib

    if not rows:
        return None
    envs = list(dict.fromkeys(r.env_id for r in rows))
    palette = colors(study.settings)
    with matplotlib.rc_context(STYLE):
        fig, axes = figure(len(envs), panel_size=(4.6, 4.2))
        handles = {}
        for ax, env_id in zip(axes, envs):
            env_rows = [r for r in rows if r.env_id == env_id]
            for setting in study.settings:
                mine = sorted((r for r in env_rows if r.setting == setting), key=lambda r: r.target)
                if not mine:
                    continue
                line = ax.errorbar([r.target for r in mine], [r.return_mean for r in mine],
                                   yerr=[r.return_std for r in mine], marker="o", capsize=3, color=palette[setting],
                                   label=setting)
                handles.setdefault(setting, line)
            values = [r.target for r in env_rows] + [r.return_mean + s * r.return_std for r in env_rows for s in (-1, 1)]
            low, high = min(0.0, min(values)), max(values) * 1.05
            (oracle,) = ax.plot([low, high], [low, high], linestyle="--", color="0.3", linewidth=1)
            handles.setdefault("achieved = target", oracle)
            ax.set(title=env_id, xlabel="target return", ylabel="achieved return (mean ± std over seeds)")
        fig.suptitle(f"{study.name}: return conditioning")
        return save(fig, path, list(handles.values()), list(handles))


def plot_return_distribution(study: Study, rows: list[Row], path: Path) -> Path | None:
    """Per-episode returns per setting (box plot and every episode, seeds pooled), with each setting's CV."""
    import matplotlib

    if not rows:
        return None
    panels = list(dict.fromkeys((r.env_id, r.target) for r in rows))
    palette = colors(study.settings)
    with matplotlib.rc_context(STYLE):
        n_settings = max(sum(1 for r in rows if (r.env_id, r.target) == p) for p in panels)
        fig, axes = figure(len(panels), ncols=min(len(panels), 2), panel_size=(max(4.6, 0.9 * n_settings + 1.5), 4.2))
        for ax, panel in zip(axes, panels):
            mine = [r for r in rows if (r.env_id, r.target) == panel]
            boxes = ax.boxplot([r.episode_returns for r in mine], patch_artist=True, widths=0.6, showfliers=False,
                               medianprops={"color": "black"})
            jitter = np.random.default_rng(0)  # every episode as a dot: shows modes a box hides
            for i, (patch, r) in enumerate(zip(boxes["boxes"], mine), start=1):
                patch.set(facecolor=palette[r.setting], alpha=0.5)
                x = i + jitter.uniform(-0.15, 0.15, r.episode_returns.size)
                ax.scatter(x, r.episode_returns, s=9, color="black", alpha=0.5, linewidths=0, zorder=3)
            ax.set_xticks(range(1, len(mine) + 1),
                          [f"{r.setting}\nCV {'n/a' if r.cv is None else f'{r.cv:.2f}'}" for r in mine],
                          rotation=30 if len(mine) > 4 else 0, ha="right" if len(mine) > 4 else "center")
            ax.set(title=_panel_title(panel), ylabel="episode return")
        fig.suptitle(f"{study.name}: per-episode returns, all seeds (CV = std / |mean|)")
        return save(fig, path)


def _targets_per_env(curves: dict[Panel, Any]) -> int:
    envs = [env for env, _ in curves]
    return max(envs.count(env) for env in set(envs))


# ----------------------------------------------------------------------------------------------


def make_report(folders: str | Path | list[str | Path], output_dir: str | Path | None = None) -> Report:
    """Write ``report.md`` and the plots (PNG) into ``output_dir``. ``folders``: a sweep folder
    (default output ``SWEEP_DIR/report``), one or more run folders (one: ``RUN_DIR/report``;
    several need ``output_dir``), or a folder of run folders, such as ``research/results/campaign/tokenization``
    (``FOLDER/report``)."""
    folders = [Path(folders)] if isinstance(folders, (str, Path)) else [Path(f) for f in folders]
    sweeps = [f for f in folders if (f / "sweep.json").exists()]
    if sweeps and len(folders) > 1:
        raise ConfigError(f"{sweeps[0]}: a sweep folder is reported on its own (its runs are its settings)")
    if len(folders) > 1 and output_dir is None:
        raise ConfigError("several run folders: name the report's folder with --output-dir")
    if sweeps:
        study = load_study(folders[0])
    elif len(folders) == 1 and folders[0].is_dir() and not (folders[0] / "config.yaml").exists():
        study = load_runs(find_run_folders(folders[0]) or folders)  # none found: load_runs names the folder
        study.name = folders[0].resolve().name
    else:
        study = load_runs(folders)
    output_dir = Path(output_dir) if output_dir is not None else folders[0] / "report"
    rows = aggregate(study)
    plots = [
        plot_eval_returns(study, output_dir / "eval_return.png"),
        plot_train_loss(study, output_dir / "train_loss.png"),
        plot_return_conditioning(study, rows, output_dir / "return_conditioning.png"),
        plot_return_distribution(study, rows, output_dir / "return_distribution.png"),
    ]
    plots = [p for p in plots if p is not None]
    markdown = render_markdown(study, rows, plots)
    path = output_dir / "report.md"
    atomic_write_text(path, markdown)
    return Report(study, rows, markdown, path, plots)
