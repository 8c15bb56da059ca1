"""The closed-loop table of the DT learning-gap investigation in docs/results.md, from the run
records in docs/results/learning-gap/ (one JSON file per run: program, arm, seed, updates, last
loss, and per target the return mean and std, normalized score and episode length).

    python scripts/learning_gap_table.py           # rewrite the table's block in docs/results.md
    python scripts/learning_gap_table.py --check   # exit 1 if the block is out of step
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from seqrl.experiments.docblocks import replace_block

ROOT = Path(__file__).resolve().parent.parent
RECORDS = ROOT / "docs" / "results" / "learning-gap"
DOC = ROOT / "docs" / "results.md"
BEGIN, END = "<!-- learning-gap:begin (made by `python scripts/learning_gap_table.py`: do not edit by hand) -->", \
    "<!-- learning-gap:end -->"
TARGETS = ("3600", "1800")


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


def table(records: list[dict]) -> str:
    lines = ["| program, arm | seed | target 3600: return (normalized), length | target 1800 | loss near the end |",
             "| --- | ---: | ---: | ---: | ---: |"]
    groups: dict[tuple[str, str], list[dict]] = {}
    for record in records:
        groups.setdefault((record["program"], record["arm"]), []).append(record)
    for (program, arm), runs in groups.items():
        for run in sorted(runs, key=lambda r: r["seed"]):
            loss = f"{run['loss']:.4f}" if run.get("loss") is not None else ""
            lines.append(f"| {program}, {arm} | {run['seed']} | {_cell(run['targets'].get('3600'))} | "
                         f"{_cell(run['targets'].get('1800'))} | {loss} |")
        if len(runs) > 1:
            lines.append(_mean_row(program, arm, runs))
    return "\n".join(lines)


def refresh(text: str, records: list[dict]) -> str:
    return replace_block(text, table(records) + "\n", BEGIN, END, str(DOC))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    text = DOC.read_text()
    new = refresh(text, load_records())
    if args.check:
        if new != text:
            print(f"{DOC}: the learning-gap table is out of step: run python scripts/learning_gap_table.py",
                  file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
