"""The closed-loop table of the DT learning-gap investigation in docs/results/learning-gap.md, from the run
records in research/results/learning-gap/ (one JSON file per run: program, arm, seed, updates, last
loss, and per target the return mean and std, normalized score and episode length).

    python research/learning_gap_table.py           # rewrite the table's block in docs/results/learning-gap.md
    python research/learning_gap_table.py --check   # exit 1 if the block is out of step
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a file: the repository's root
from research.campaign.docblocks import write_or_check  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RECORDS = ROOT / "research" / "results" / "learning-gap"
DOC = ROOT / "docs" / "results" / "learning-gap.md"
BEGIN, END = "<!-- learning-gap:begin (made by `python research/learning_gap_table.py`: do not edit by hand) -->", \
    "<!-- learning-gap:end -->"
TARGETS = ("3600", "1800")
# the comparison below the table: seqrl's default DT (on any machine) against the reference
# programs (CORL's own code and the reference DT written to its description)
SEQRL_DEFAULT = ("seqrl DT", "default (N(0, 0.02))")
REFERENCE_PROGRAMS = ("CORL's dt.py", "reference DT")
FAILED_BELOW = 30.0  # normalized: the uniform early fall (every episode down after 200-250 steps) scores 21-26


def load_records(folder: Path = RECORDS) -> list[dict]:
    return [json.loads(path.read_text()) for path in sorted(folder.glob("*.json"))]


def _cell(target: dict | None) -> str:
    if not target:
        return ""
    text = f"{target['normalized']:.1f}"
    if target.get("return_mean") is not None:
        text = f"{target['return_mean']:.0f} ± {target['return_std']:.0f} ({text})"
    if target.get("length") is not None:
        text += f", {target['length']:.0f} steps"
    return text


def _mean_row(program: str, arm: str, runs: list[dict]) -> str:
    means = [sum(r["targets"][t]["normalized"] for r in runs) / len(runs) for t in TARGETS]
    return f"| **{program}, {arm}: mean of {len(runs)}** | | **{means[0]:.1f}** | **{means[1]:.1f}** | |"


def arm_label(record: dict) -> str:
    """The arm, and the machine where it is not the first records' (runs of another CPU form
    their own group: a seed's result differs between CPUs)."""
    return record["arm"] + (f", {record['machine']} machine" if record.get("machine") else "")


def table(records: list[dict]) -> str:
    lines = ["| program, arm | seed | target 3600: return (normalized), length | target 1800 | loss near the end |",
             "| --- | ---: | ---: | ---: | ---: |"]
    groups: dict[tuple[str, str], list[dict]] = {}
    for record in records:
        groups.setdefault((record["program"], arm_label(record)), []).append(record)
    for (program, arm), runs in groups.items():
        for run in sorted(runs, key=lambda r: r["seed"]):
            loss = f"{run['loss']:.4f}" if run.get("loss") is not None else ""
            lines.append(f"| {program}, {arm} | {run['seed']} | {_cell(run['targets'].get('3600'))} | "
                         f"{_cell(run['targets'].get('1800'))} | {loss} |")
        if len(runs) > 1:
            lines.append(_mean_row(program, arm, runs))
    return "\n".join(lines)


def permutation_p(a: list[float], b: list[float]) -> float:
    """Two-sided exact permutation test of the difference of the means: the fraction of the ways
    to split the pooled scores into groups of these sizes whose difference is at least as large.

    >>> permutation_p([1.0, 2.0], [3.0, 4.0])  # 2 of the 6 splits are as far apart
    0.3333333333333333
    """
    pooled, n = np.asarray(a + b), len(a)
    observed = abs(np.mean(a) - np.mean(b)) - 1e-12
    total = pooled.sum()
    hits = count = 0
    for chosen in itertools.combinations(range(len(pooled)), n):
        first = pooled[list(chosen)].sum()
        hits += int(abs(first / n - (total - first) / (len(pooled) - n)) >= observed)
        count += 1
    return hits / count


def fisher_p(failed_a: int, n_a: int, failed_b: int, n_b: int) -> float:
    """Two-sided Fisher's exact test of two failure counts (a 2 x 2 table with fixed margins).

    >>> round(fisher_p(3, 3, 0, 3), 3)  # 1 table in 20 is as extreme, twice over
    0.1
    """
    failed, n = failed_a + failed_b, n_a + n_b

    def probability(k: int) -> float:
        return math.comb(n_a, k) * math.comb(n_b, failed - k) / math.comb(n, failed)

    observed = probability(failed_a)
    return sum(probability(k) for k in range(max(0, failed - n_b), min(failed, n_a) + 1)
               if probability(k) <= observed * (1 + 1e-9))


def comparison(records: list[dict]) -> str:
    """seqrl's default against the reference programs, per target: mean and std across runs, the
    runs below FAILED_BELOW, and the two exact tests."""
    ours = [r for r in records if (r["program"], r["arm"]) == SEQRL_DEFAULT]
    theirs = [r for r in records if r["program"].startswith(REFERENCE_PROGRAMS)]
    if len(ours) < 2 or len(theirs) < 2:
        return ""
    lines = []
    for target in TARGETS:
        a = [r["targets"][target]["normalized"] for r in ours]
        b = [r["targets"][target]["normalized"] for r in theirs]
        failed_a, failed_b = sum(x < FAILED_BELOW for x in a), sum(x < FAILED_BELOW for x in b)
        lines.append(f"- target {target}: seqrl's default {np.mean(a):.1f} (std {np.std(a, ddof=1):.1f} across "
                     f"{len(a)} runs, {failed_a} below {FAILED_BELOW:g}), the reference programs {np.mean(b):.1f} "
                     f"(std {np.std(b, ddof=1):.1f} across {len(b)} runs, {failed_b} below {FAILED_BELOW:g}); "
                     f"difference of the means: exact permutation test p = {permutation_p(a, b):.2f}; runs below "
                     f"{FAILED_BELOW:g}: Fisher's exact test p = {fisher_p(failed_a, len(a), failed_b, len(b)):.2f}")
    return "\n".join(lines)


def block(records: list[dict]) -> str:
    out = table(records) + "\n"
    summary = comparison(records)
    if summary:
        out += ("\nseqrl's default (every machine) against CORL's code and the reference DT together, "
                "per target:\n\n" + summary + "\n")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    return write_or_check(DOC, block(load_records()), BEGIN, END, args.check, "python research/learning_gap_table.py")

if __name__ == "__main__":
    sys.exit(main())
