"""The return-conditioning comparison's tables in docs/results/conditioning.md, made from the
committed run records of both programs: seqrl's DT (the campaign's 08/09 specs, collected into
research/results/campaign/conditioning_<env>/) and CORL's DT (research/results/conditioning/corl/).

    python research/conditioning/table.py           # rewrite the page's generated block
    python research/conditioning/table.py --check   # exit 1 if it is out of step with the records

Per evaluation of a run: the normalized score at each target, the mean episode length, the falls
(episodes that ended by termination before the step limit) and the conditioning gap (the mean
return at the high target minus at the low one: a DT that follows its target has a large one). Per
program and step, the mean over seeds with its standard error; the comparison passes at a step
where seqrl's mean is at least CORL's minus two standard errors of the difference, for the score at
the high target and for the gap.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # run as a file: the repository's root
from research.campaign.docblocks import write_or_check  # noqa: E402
from seqrl.evaluation.rollout import load_eval_result  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CAMPAIGN = ROOT / "research" / "results" / "campaign"
CORL = ROOT / "research" / "results" / "conditioning" / "corl"
DOC = ROOT / "docs" / "results" / "conditioning.md"
COMMAND = "python research/conditioning/table.py"
BEGIN = f"<!-- conditioning:begin (made by `{COMMAND}`: do not edit by hand) -->"
END = "<!-- conditioning:end -->"
# dataset -> the campaign's spec (its sweep name) and seqrl's settings in it, by precision
DATASETS = {"hopper-medium-v5": ("conditioning_hopper", "hopper-medium"),
            "walker2d-medium-v5": ("conditioning_walker2d", "walker2d-medium")}
FROM_STEP = 5000  # the acceptance's evaluations: from this step on
ARMS = ("fp32", "bf16", "gelu-bf16")  # seqrl's settings in the specs: <setting>-<arm>


@dataclass(frozen=True)
class Evaluation:
    """One evaluation of one run: per target (high first), the score, length, falls and return."""

    program: str
    seed: int
    step: int
    targets: tuple[float, ...]
    scores: tuple[float, ...]
    lengths: tuple[float, ...]
    falls: tuple[int, ...]
    returns: tuple[float, ...]
    episodes: int

    @property
    def gap(self) -> float:
        return self.returns[0] - self.returns[-1]


def evaluation(program: str, seed: int, path: Path, max_steps: int = 1000) -> Evaluation:
    """An ``Evaluation`` from one eval JSON (seqrl's layout, which CORL's records share)."""
    result = load_eval_result(path)
    summaries = sorted(result.summaries, key=lambda s: -s["target_return"])
    targets = tuple(float(s["target_return"]) for s in summaries)
    falls = tuple(sum(1 for e in result.episodes if e["target_return"] == t and e["terminated"] and e["length"] < max_steps)
                  for t in targets)
    return Evaluation(program, seed, int(path.stem.split("_")[1]), targets,
                      tuple(float(s["normalized_mean"]) for s in summaries), tuple(float(s["length_mean"]) for s in summaries),
                      falls, tuple(float(s["return_mean"]) for s in summaries), int(summaries[0]["episodes"]))


def finished_runs(folder: Path) -> list[tuple[int, Path]]:
    """(seed, run folder) of every finished run (``done.json``) under ``folder``/seed=N."""
    runs = [(int(p.name.split("=")[1]), p) for p in folder.glob("seed=*") if (p / "done.json").exists()]
    return sorted(runs)


def load(dataset: str, campaign: Path = CAMPAIGN, corl: Path = CORL) -> list[Evaluation]:
    """Every evaluation of the dataset's finished runs: seqrl in fp32 and bf16 and the GELU arm
    (``model.activation=gelu``, CORL's activation, in bf16), CORL (fp32)."""
    spec, setting = DATASETS[dataset]
    sources = [(f"seqrl {p}", campaign / spec / f"{setting}-{p}") for p in ARMS] + [("CORL", corl / dataset)]
    out = []
    for program, folder in sources:
        for seed, run in finished_runs(folder):
            out += [evaluation(program, seed, path) for path in sorted((run / "eval").glob("step_*.json"))]
    return out


def mean_se(values: list[float]) -> tuple[float, float]:
    """The mean and its standard error (sample std / sqrt(n); 0 for one value)."""
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, 0.0
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1) / n)


def summary_rows(evals: list[Evaluation], reference: str = "CORL", candidate: str = "seqrl fp32") -> list[str]:
    """Per step: each program's mean ± SE over seeds (score at the high target, conditioning gap),
    and whether the candidate holds the reference's level (mean >= reference - 2 SE of the difference)."""
    steps = sorted({e.step for e in evals})
    programs = [p for p in (candidate, *(f"seqrl {a}" for a in ARMS), reference) if any(e.program == p for e in evals)]
    programs = list(dict.fromkeys(programs))
    rows = ["| step | " + " | ".join(f"{p}: score (seeds) | {p}: gap" for p in programs) + " | score held | gap held |",
            "| ---: |" + " ---: | ---: |" * len(programs) + " --- | --- |"]
    for step in steps:
        at = {p: [e for e in evals if e.step == step and e.program == p] for p in programs}
        cells, stats = [], {}
        for p in programs:
            if not at[p]:
                cells += ["–", "–"]
                continue
            score, gap = mean_se([e.scores[0] for e in at[p]]), mean_se([e.gap for e in at[p]])
            stats[p] = (score, gap)
            cells += [f"{score[0]:.1f} ± {score[1]:.1f} ({len(at[p])})", f"{gap[0]:.0f} ± {gap[1]:.0f}"]
        held = [_held(stats, candidate, reference, i) if step >= FROM_STEP else "" for i in (0, 1)]
        rows.append(f"| {step} | " + " | ".join(cells) + f" | {held[0]} | {held[1]} |")
    return rows


def _held(stats, candidate: str, reference: str, which: int) -> str:
    if candidate not in stats or reference not in stats:
        return "–"
    (a, a_se), (b, b_se) = stats[candidate][which], stats[reference][which]
    margin = 2 * math.sqrt(a_se ** 2 + b_se ** 2)
    return "yes" if a >= b - margin else f"**no** ({a - b:+.1f}, 2 SE {margin:.1f})"


def run_rows(evals: list[Evaluation]) -> list[str]:
    """Every evaluation of every run: program, seed, step, then per target score, length and falls, and the gap."""
    if not evals:
        return []
    targets = evals[0].targets
    rows = ["| program | seed | step | " + " | ".join(f"target {t:g}: score, length, falls" for t in targets) + " | gap |",
            "| --- | ---: | ---: |" + " --- |" * len(targets) + " ---: |"]
    for e in sorted(evals, key=lambda e: (e.program, e.seed, e.step)):
        per_target = [f"{s:.1f}, {length:.0f}, {f}/{e.episodes}" for s, length, f in zip(e.scores, e.lengths, e.falls)]
        rows.append(f"| {e.program} | {e.seed} | {e.step} | " + " | ".join(per_target) + f" | {e.gap:.0f} |")
    return rows


def block(campaign: Path = CAMPAIGN, corl: Path = CORL) -> str:
    out = []
    for dataset in DATASETS:
        evals = load(dataset, campaign, corl)
        out += [f"### {dataset}", ""]
        if not evals:
            out += ["No finished runs committed yet.", ""]
            continue
        out += summary_rows(evals) + ["", "<details><summary>every run's evaluations</summary>", ""]
        out += run_rows(evals) + ["", "</details>", ""]
    return "\n".join(out).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only say whether the page's block matches the records")
    args = parser.parse_args(argv)
    return write_or_check(DOC, block(), BEGIN, END, args.check, COMMAND)


if __name__ == "__main__":
    sys.exit(main())
