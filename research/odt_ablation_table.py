"""The ODT finetuning ablation (research/odt_finetune_ablation.sh) in docs/results/odt.md, made from the
result files committed in research/results/odt-ablation/.

    python research/odt_ablation_table.py collect runs/odt_ablation/hopper   # copy finished runs' small files
    python research/odt_ablation_table.py                                    # rewrite the block in docs/results/odt.md
    python research/odt_ablation_table.py --check                            # exit 1 if the block is out of step

What `collect` keeps of a finished run (one whose model/model.json exists): config.yaml;
metrics.jsonl with every online round and evaluation row but only every TRAIN_EVERY-th training
row; the first and the last evaluation with mean and with sampled actions (every episode, with
its seed). No weights, checkpoints or buffers. The table: per arm and seed, the mean-action and
sampled-action returns before (round 0) and after (the last round) finetuning on the same
episode seeds, and the issue's test: after >= before and a lower standard deviation, per seed
and for an arm's seeds together. Without --check it also draws docs/images/odt-ablation/<task>.png
(the returns by round of the shipped arm and its control, from the committed metrics).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a file: the repository's root
from research.campaign.docblocks import write_or_check  # noqa: E402
from seqrl.utils.logger import read_jsonl

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "research" / "results" / "odt-ablation"
DOC = ROOT / "docs" / "results" / "odt.md"
IMAGES = ROOT / "docs" / "images" / "odt-ablation"  # <task>.png: PLOT_ARMS' returns by round
PLOT_ARMS = ("lamb_untimed", "lamb_untimed_no_rollouts")  # the shipped settings and their control
BEGIN = "<!-- odt-ablation:begin (made by `python research/odt_ablation_table.py`: do not edit by hand) -->"
END = "<!-- odt-ablation:end -->"
TRAIN_EVERY = 1000  # training rows kept in the committed metrics.jsonl (every update's row is in the run folder)
EVAL_KINDS = {"eval": "mean", "eval_sampled": "sampled"}  # folder of a run -> the actions evaluated
RUN_NAME = re.compile(r"(?P<arm>.+)_seed(?P<seed>\d+)")
TASKS = ("hopper", "walker2d", "halfcheetah")  # research/odt_finetune_ablation.sh's; other folders hold diagnostics


# ----------------------------------------------------------------------------------------------
# Collecting


def thin_metrics(rows: list[dict], every: int = TRAIN_EVERY) -> list[dict]:
    """Every row but the training rows whose step is not a multiple of ``every``."""
    return [r for r in rows if r.get("kind") != "train" or int(r["step"]) % every == 0]


def first_and_last(folder: Path) -> list[Path]:
    rounds = sorted(folder.glob("round_*.json"))
    return sorted({rounds[0], rounds[-1]}) if rounds else []


def collect_run(run: Path, dest: Path) -> None:
    """``run``'s small result files into ``dest`` (replaced as a whole, unless only their timing differs)."""
    staging = dest.with_name(dest.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    shutil.copyfile(run / "config.yaml", staging / "config.yaml")
    rows = thin_metrics(read_jsonl(run / "metrics.jsonl"))
    (staging / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    for kind in EVAL_KINDS:
        for path in first_and_last(run / kind):
            (staging / kind).mkdir(exist_ok=True)
            (staging / kind / path.name).write_text(json.dumps(json.loads(path.read_text()), separators=(",", ":")))
    if dest.is_dir() and _timeless(staging) == _timeless(dest):
        shutil.rmtree(staging)  # the same run again (a rerun on a wiped machine): keep what is committed
        return
    shutil.rmtree(dest, ignore_errors=True)
    staging.rename(dest)


TIMING_KEYS = ("seconds", "steps_per_s")  # what a rerun of the same run changes


def _timeless(folder: Path) -> dict[str, list]:
    """A collected run's files as JSON values without their timing, by file."""
    def strip(value):
        return {k: v for k, v in value.items() if k not in TIMING_KEYS} if isinstance(value, dict) else value

    out = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        text = path.read_text()
        rows = [json.loads(line) for line in text.splitlines()] if path.suffix in (".json", ".jsonl") else [text]
        out[str(path.relative_to(folder))] = [strip(row) for row in rows]
    return out


def collect(runs_root: Path, results: Path = RESULTS) -> list[str]:
    """Every finished run under ``runs_root`` (a task's folder, e.g. runs/odt_ablation/hopper) into
    ``results/<task>/<run>``; returns the collected runs' names."""
    if not runs_root.is_dir():
        raise SystemExit(f"odt_ablation_table.py collect: {runs_root}: no such folder")
    done = []
    for run in sorted(runs_root.iterdir()):
        if RUN_NAME.fullmatch(run.name) and (run / "model" / "model.json").exists():
            collect_run(run, results / runs_root.name / run.name)
            done.append(run.name)
    return done


# ----------------------------------------------------------------------------------------------
# The table


def task_folders(results: Path) -> list[Path]:
    """The committed tasks' folders in ``results``, in TASKS' order."""
    return [results / name for name in TASKS if (results / name).is_dir()]


def episode_field(path: Path, field: str) -> np.ndarray:
    """One field ("return", "length") of every episode of an evaluation file."""
    return np.array([e[field] for e in json.loads(path.read_text())["episodes"]])


def return_key(row: dict) -> str | None:
    """The return-mean key (``target_3600/return_mean``) of an evaluation row; the dt-architecture configs have one target."""
    return next((k for k in row if k.endswith("/return_mean")), None)


def run_summary(run: Path) -> dict:
    """Before/after returns per action choice, and the last round's online statistics."""
    out: dict = {}
    for kind, actions in EVAL_KINDS.items():
        files = first_and_last(run / kind)
        if len(files) == 2:
            out[actions] = tuple(episode_field(p, "return") for p in files)
        if kind == "eval" and files:
            out["length_after"] = episode_field(files[-1], "length")
    rows = read_jsonl(run / "metrics.jsonl")
    out["curve"] = [(r["round"], r[return_key(r)]) for r in rows if r["kind"] == "eval" and return_key(r)]
    online = [r for r in rows if r["kind"] == "online"]
    if online:
        last = online[-1]
        out.update(rounds=last["round"], temperature=last["temperature"], entropy=last.get("policy_entropy"),
                   buffer_median=last["buffer_return_median"],
                   exploration=float(np.mean([r["return_mean"] for r in online[-10:]])))
    return out


def _pm(values: np.ndarray) -> str:
    return f"{values.mean():.0f} ± {values.std():.0f}"


def verdict(before: np.ndarray, after: np.ndarray) -> str:
    """The issue's acceptance for one seed: the mean at least as high and the spread lower."""
    return "yes" if after.mean() >= before.mean() and after.std() < before.std() else "no"


def table(results: Path = RESULTS) -> str:
    out = []
    for task in task_folders(results):
        runs = [(RUN_NAME.fullmatch(r.name), r) for r in sorted(task.iterdir()) if r.is_dir()]
        arms = [(m["arm"], int(m["seed"]), r) for m, r in runs if m and not m["arm"].startswith("pretrain_")]
        if not arms:
            continue
        out += [f"**{task.name}-medium-v5** (100 rounds unless the round column says otherwise):", "",
                "| arm | seed | rounds | mean action: before → after | better and steadier | length after | "
                "mean action by round | sampled actions: before → after | temperature | entropy | "
                "buffer median return | exploration return, last 10 rounds |",
                "| --- | ---: | ---: | ---: | :---: | ---: | --- | ---: | ---: | ---: | ---: | ---: |"]
        summaries = {}
        for arm, seed, run in sorted(arms, key=lambda a: (a[0], a[1])):
            s = summaries.setdefault(arm, {})[seed] = run_summary(run)
            mean, sampled = s.get("mean"), s.get("sampled")
            cells = [f"{_pm(mean[0])} → {_pm(mean[1])}" if mean else "n/a", verdict(*mean) if mean else "",
                     _pm(s["length_after"]) if "length_after" in s else "",
                     ", ".join(f"{ret:.0f} ({r})" for r, ret in s["curve"]),
                     f"{_pm(sampled[0])} → {_pm(sampled[1])}" if sampled else "n/a"]
            online = [f"{s['temperature']:.2g}", "" if s.get("entropy") is None else f"{s['entropy']:.2f}",
                      f"{s['buffer_median']:.0f}", f"{s['exploration']:.0f}"] if "rounds" in s else ["", "", "", ""]
            out.append(f"| `{arm}` | {seed} | {s.get('rounds', 0)} | " + " | ".join(cells + online) + " |")
        out += [row for arm, by_seed in summaries.items() if (row := pooled_row(arm, by_seed))]
        out += ["", *failures_table(summaries)]
        if any(arm in summaries for arm in PLOT_ARMS):
            out += ["", f"![{task.name}: ODT returns by online round](../images/odt-ablation/{task.name}.png)"]
        out += [""] + pretrainings(runs) + [""]
    if not out:
        return "No finished ablation runs committed yet.\n"
    out.append("Returns: mean ± std over the evaluation's episodes (100, the same seeds before and after); "
               "length after: the mean-action episodes' length at the last round; by round: the mean-action "
               "return of each evaluation (its round in brackets). Temperature, entropy and buffer median: "
               "the last round's; \"better and steadier\": the finetuned "
               "mean-action return at least the pretrained one with a lower standard deviation. "
               "Seeds \"all\": every finished seed's episodes taken together (100 per seed), and in brackets "
               "the mean ± std of the seeds' means.")
    return "\n".join(out + diagnostics(results)) + "\n"


def pooled_row(arm: str, by_seed: dict[int, dict]) -> str | None:
    """The issue's test over an arm's seeds together: every finished seed's episodes before and after,
    taken as one sample (the spread includes the seeds' differences); None for fewer than two seeds."""
    seeds = sorted(seed for seed, s in by_seed.items() if "mean" in s and s.get("rounds"))
    if len(seeds) < 2:
        return None
    before, after = (np.concatenate([by_seed[seed]["mean"][i] for seed in seeds]) for i in (0, 1))
    means = [np.array([by_seed[seed]["mean"][i].mean() for seed in seeds]) for i in (0, 1)]
    label = "all (" + ", ".join(map(str, seeds)) + ")"
    return (f"| `{arm}` | {label} | | {_pm(before)} → {_pm(after)} ({_pm(means[0])} → {_pm(means[1])}) "
            f"| {verdict(before, after)} | | | | | | | |")


def failures(before: np.ndarray, after: np.ndarray) -> tuple[float, float, int, int]:
    """The median return before and after, and how many episodes before and after scored under
    half the median before: the episodes a policy fails (a hopper's or walker's early fall, a
    cheetah on its back), which decide a mean and spread over 100 episodes far more than the rest."""
    bar = np.median(before) / 2
    return float(np.median(before)), float(np.median(after)), int((before < bar).sum()), int((after < bar).sum())


def failures_table(summaries: dict[str, dict[int, dict]]) -> list[str]:
    """Per arm and seed, the mean-action episodes' median and failures (``failures``), before → after."""
    rows = [f"| `{arm}` | {seed} | {m0:.0f} → {m1:.0f} | {f0} → {f1} |"
            for arm, by_seed in summaries.items() for seed, s in sorted(by_seed.items()) if "mean" in s
            for m0, m1, f0, f1 in [failures(*s["mean"])]]
    if not rows:
        return []
    return ["The same mean-action episodes, their median and their failures (episodes under half the median "
            "before finetuning), before → after:", "",
            "| arm | seed | median return | failed episodes |", "| --- | ---: | ---: | ---: |", *rows]


def plot_rounds(task: Path, path: Path) -> Path | None:
    """The mean-action and sampled-action return of every evaluation of PLOT_ARMS' runs in ``task``,
    a line per run, from the committed metrics.jsonl; None when there are no such runs."""
    import matplotlib

    from seqrl.utils.plotting import STYLE, figure, save

    runs = [(m["arm"], int(m["seed"]), r) for r in sorted(task.iterdir())
            if (m := RUN_NAME.fullmatch(r.name)) and m["arm"] in PLOT_ARMS]
    if not runs:
        return None
    with matplotlib.rc_context(STYLE):
        fig, axes = figure(2)
        for ax, actions in zip(axes, EVAL_KINDS.values(), strict=True):
            for arm, seed, run in sorted(runs):
                rows = [r for r in read_jsonl(run / "metrics.jsonl")
                        if r["kind"] in EVAL_KINDS and r.get("actions") == actions and return_key(r)]
                ax.plot([r["round"] for r in rows], [r[return_key(r)] for r in rows], marker="o", markersize=3,
                        linestyle="--" if arm != PLOT_ARMS[0] else "-", label=f"{arm}, seed {seed}")
            ax.set(title=f"{task.name}-medium-v5, {actions} actions", xlabel="online round",
                   ylabel="return (mean over 100 episodes)")
        handles, labels = axes[0].get_legend_handles_labels()
        path.parent.mkdir(parents=True, exist_ok=True)
        return save(fig, path, handles, labels)


def pretrainings(runs: list) -> list[str]:
    """The end of each pretraining the arms continue, evaluated with its own settings."""
    rows = []
    for m, run in runs:
        files = first_and_last(run / "eval") if m and m["arm"].startswith("pretrain_") else []
        if files:
            rows.append(f"| `{m['arm']}` | {m['seed']} | {_pm(episode_field(files[-1], 'return'))} |")
    if not rows:
        return []
    return ["Pretrainings (the end of each, evaluated with mean actions on its own settings):", "",
            "| pretraining | seed | mean action |", "| --- | ---: | ---: |"] + rows


def diagnostics(results: Path) -> list[str]:
    """One row per evaluation file in the folders beside the tasks' (a model of an arm evaluated another way)."""
    files = sorted(p for d in sorted(results.iterdir()) if d.is_dir() and d.name not in TASKS for p in d.rglob("*.json"))
    if not files:
        return []
    out = ["", "**Diagnostic evaluations** (models of the runs above evaluated another way; mean-action episodes "
           "on the runs' seeds):", "", "| evaluation | episodes | return | length |", "| --- | ---: | ---: | ---: |"]
    for path in files:
        returns, lengths = episode_field(path, "return"), episode_field(path, "length")
        out.append(f"| `{path.relative_to(results).with_suffix('').as_posix()}` | {len(returns)} | {_pm(returns)} "
                   f"| {_pm(lengths)} |")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", nargs="?", choices=["collect"], help="collect RUNS_ROOT's finished runs first")
    parser.add_argument("runs_root", nargs="?", type=Path)
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/results/odt.md's block is out of step")
    args = parser.parse_args(argv)
    if args.command == "collect":
        if args.runs_root is None:
            parser.error("collect needs the runs' folder, e.g. runs/odt_ablation/hopper")
        names = collect(args.runs_root)
        print(f"collected {len(names)} finished run(s) of {args.runs_root} into {RESULTS / args.runs_root.name}")
    if not args.check:
        for task in task_folders(RESULTS):
            plot_rounds(task, IMAGES / f"{task.name}.png")
    return write_or_check(DOC, table(), BEGIN, END, args.check, "python research/odt_ablation_table.py")

if __name__ == "__main__":
    sys.exit(main())
