"""Every checkpoint of a seqrl run evaluated as its training evaluations are, to see whether a
collapse is a phase of training or one checkpoint's luck.

seqrl's runs of the comparison keep a checkpoint every 1000 steps (``train.keep_checkpoints=0``)
and evaluate every 2500. This plays each kept checkpoint with the run's own evaluation settings
(20 episodes per target, episode i reset with seed 1000000 + i, as every evaluation), so at the
steps the run evaluated itself the result is that evaluation's, episode for episode (the check
``table`` makes), and in between it shows how the score moves over 1000 updates.

    python research/conditioning/dense_eval.py RUN_DIR --dataset hopper-medium-v5 --name seqrl-bf16-seed=0
    python research/conditioning/dense_eval.py CONVERTED --dataset hopper-medium-v5 --name corl-seed=0   # corl_model.py's folders
    python research/conditioning/dense_eval.py RUN_DIR --dataset hopper-medium-v5 --name seqrl-bf16-avg3-seed=0 --average 3
    python research/conditioning/dense_eval.py table [--check]   # the block in docs/results/conditioning.md

Records: research/results/conditioning/dense/<dataset>/<name>/step_XXXXXXXX.json (seqrl's eval
JSON); a checkpoint with a record is not played again.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent.parent))  # run as a file: the repository's root

ROOT = Path(__file__).resolve().parent.parent.parent
RECORDS = ROOT / "research" / "results" / "conditioning" / "dense"
DOC = ROOT / "docs" / "results" / "conditioning.md"
BEGIN = "<!-- conditioning-dense:begin (made by `python research/conditioning/dense_eval.py table`: do not edit by hand) -->"
END = "<!-- conditioning-dense:end -->"


def play(run_dir: Path, out: Path, every: int = 1000, average: int = 1) -> None:
    """Evaluate every ``every``-th checkpoint of ``run_dir`` into ``out``; with ``average`` > 1,
    the mean of the weights of that checkpoint and the ``average - 1`` before it (a weight average
    over their span, with no training: what averaging would do to the curve)."""
    import tempfile

    from seqrl.offline import evaluate_checkpoint

    out.mkdir(parents=True, exist_ok=True)
    folders = run_dir / "checkpoints" if (run_dir / "checkpoints").is_dir() else run_dir
    by_step = {int(folder.name.split("_")[1]): folder for folder in sorted(folders.glob("step_*"))}
    for step, folder in by_step.items():
        target = out / f"step_{step:08d}.json"
        span = [step - i * every for i in range(average)]
        if step % every or target.exists() or not all(s in by_step for s in span):
            continue
        with tempfile.TemporaryDirectory() as tmp:
            played = folder if average == 1 else averaged([by_step[s] for s in span], Path(tmp) / "model")
            result = evaluate_checkpoint(played)
        result.extra["step"] = step
        if average > 1:
            result.extra["averaged_steps"] = span
        result.save(target)
        print(f"step {step}: {result.status_line()}", flush=True)


def averaged(folders: list[Path], out: Path) -> Path:
    """A model folder holding the mean of the weights of the model folders ``folders``."""
    import torch

    from seqrl.training.checkpoint import load_model, save_model

    models = [load_model(folder) for folder in folders]
    model, info = models[-1]
    states = [m.state_dict() for m, _ in models]
    model.load_state_dict({k: torch.stack([s[k].float() for s in states]).mean(0).to(v.dtype) for k, v in states[0].items()})
    return save_model(out, model, info)


def summary(path: Path) -> dict:
    data = json.loads(path.read_text())
    rows = {}
    for s in data["summaries"]:
        episodes = [e for e in data["episodes"] if e["target_return"] == s["target_return"]]
        falls = sum(1 for e in episodes if e["terminated"])
        rows[s["target_return"]] = (s["normalized_mean"], s["return_mean"], falls, len(episodes))
    return {"step": data["step"], "targets": rows, "episodes": data["episodes"]}


def training_eval(dataset: str, name: str, step: int) -> Path | None:
    """The run's own evaluation at ``step``, where the committed records hold it (the campaign's
    for seqrl, the queue's for CORL)."""
    from research.conditioning.table import CAMPAIGN, CORL, DATASETS

    arm, seed = name.rsplit("-seed=", 1)
    if arm == "corl":
        folder = CORL / dataset
    elif dataset in DATASETS:
        spec, task = DATASETS[dataset]
        folder = CAMPAIGN / spec / f"{task}-{arm.removeprefix('seqrl-')}"
    else:
        return None
    path = folder / f"seed={seed}" / "eval" / f"step_{step:08d}.json"
    return path if path.exists() else None


def same_episodes(a: list[dict], b: list[dict]) -> bool:
    key = [(e["seed"], e["target_return"]) for e in a] == [(e["seed"], e["target_return"]) for e in b]
    return key and all(abs(x["return"] - y["return"]) < 1e-6 and x["length"] == y["length"] for x, y in zip(a, b))


def own_check(name: str, own: Path, point: dict, targets: list[float]) -> str:
    """seqrl's: whether the run's own evaluation played the same episodes; CORL's (its own
    evaluation loop, float32 returns-to-go): its scores beside these."""
    theirs = summary(own)
    if name.startswith("corl-"):
        return "CORL's own: " + " / ".join(f"{theirs['targets'][t][0]:.1f}" for t in targets)
    return "same episodes" if same_episodes(theirs["episodes"], point["episodes"]) else "**differs**"


FROM_STEP = 2000  # the summary's checkpoints: from here on (CORL's kept checkpoints start at 2000)
LATE_STEP = 10000  # the remedies' spread: over the evaluations from here to the end


def render(records: Path = RECORDS) -> str:
    lines = []
    for dataset_dir in sorted(p for p in records.iterdir() if p.is_dir()) if records.exists() else []:
        runs = {run.name: [summary(p) for p in sorted(run.glob("step_*.json"))]
                for run in sorted(p for p in dataset_dir.iterdir() if p.is_dir())}
        runs = {name: points for name, points in runs.items() if points}
        if not runs:
            continue
        targets = sorted(next(iter(runs.values()))[0]["targets"], reverse=True)
        lines += [f"### {dataset_dir.name}", "",
                  f"Over each run's checkpoints from step {FROM_STEP} on: the mean normalized score at each target, "
                  f"the mean conditioning gap (raw return), how far the high-target score moves from one "
                  f"checkpoint to the next (mean and largest change), and its standard deviation over the "
                  f"checkpoints from {LATE_STEP} on (the spread the remedies are measured by).", "",
                  "| run | checkpoints | " + " | ".join(f"target {t:g}" for t in targets) +
                  f" | gap | change: mean | change: largest | std from {LATE_STEP} |",
                  "| --- | --- | " + " | ".join("---:" for _ in targets) + " | ---: | ---: | ---: | ---: |"]
        for name, points in runs.items():
            kept = [p for p in points if p["step"] >= FROM_STEP]
            high = [p["targets"][targets[0]][0] for p in kept]
            changes = [abs(b - a) for a, b in zip(high, high[1:])] or [0.0]
            gaps = [p["targets"][targets[0]][1] - p["targets"][targets[-1]][1] for p in kept]
            means = [np.mean([p["targets"][t][0] for p in kept]) for t in targets]
            late = [p["targets"][targets[0]][0] for p in kept if p["step"] >= LATE_STEP]
            spread = f"{np.std(late, ddof=1):.1f} ({len(late)})" if len(late) > 1 else "–"
            lines.append(f"| {name} | {kept[0]['step']}-{kept[-1]['step']} ({len(kept)}) | " +
                         " | ".join(f"{m:.1f}" for m in means) +
                         f" | {np.mean(gaps):.0f} | {np.mean(changes):.1f} | {max(changes):.1f} | {spread} |")
        lines.append("")
        for name, points in runs.items():
            lines += [f"<details><summary>{dataset_dir.name}, {name}: every checkpoint</summary>", "",
                      "| step | " + " | ".join(f"target {t:g}: score, falls" for t in targets) +
                      " | gap (return) | the run's own evaluation |",
                      "| ---: | " + " | ".join("---" for _ in targets) + " | ---: | --- |"]
            for p in points:
                cells = [f"{p['targets'][t][0]:.1f}, {p['targets'][t][2]}/{p['targets'][t][3]}" for t in targets]
                gap = p["targets"][targets[0]][1] - p["targets"][targets[-1]][1]
                own = training_eval(dataset_dir.name, name, p["step"])
                check = "" if own is None else own_check(name, own, p, targets)
                lines.append(f"| {p['step']} | " + " | ".join(cells) + f" | {gap:.0f} | {check} |")
            lines += ["", "</details>", ""]
    return "\n".join(lines).rstrip() + "\n" if lines else "No records yet.\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["table"]:
        from research.campaign.docblocks import write_or_check

        return write_or_check(DOC, render(), BEGIN, END, "--check" in argv, "python research/conditioning/dense_eval.py table")
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--name", required=True, help="the record's name: <arm>-seed=<N>, e.g. seqrl-bf16-seed=0")
    parser.add_argument("--average", type=int, default=1, help="evaluate the mean weights of this many checkpoints "
                        "ending at each one (default 1: each checkpoint as it is)")
    args = parser.parse_args(argv)
    if "-seed=" not in args.name:
        parser.error(f"--name {args.name}: must end in -seed=<N>")
    if args.average < 1:
        parser.error(f"--average {args.average}: must be >= 1")
    play(args.run_dir, RECORDS / args.dataset / args.name, average=args.average)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
