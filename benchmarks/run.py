"""Run seqrl's benchmarks, print the figures and rewrite BENCHMARKS.md.

    python -m benchmarks.run                          # every benchmark at full size (about an hour)
    python -m benchmarks.run --quick                  # smaller sizes: minutes, for a first look
    python -m benchmarks.run --only eval-speed        # one benchmark (repeat --only for more)
    python -m benchmarks.run --only bf16-quality      # the slow quality check (not in the default set)
    python -m benchmarks.run --only learning          # DT score after 6000 updates, 3 seeds (about an hour)
    python -m benchmarks.run --only learning-ablation # which difference slowed DT learning (about an hour)
    python -m benchmarks.run --only campaign-throughput  # two runs side by side or one at a time (minutes)
    python -m benchmarks.run --report-only            # rewrite BENCHMARKS.md from the stored results

Each benchmark's figures are kept in ``research/results/benchmarks/<name>.json``; BENCHMARKS.md is made
from all of them, so a run of one benchmark leaves the others' figures in place. Every section
says when, where and at what size its figures were measured.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path
from collections.abc import Callable

from benchmarks.common import SIZES, ForeignLoad, Result, load_average, machine_info

ROOT = Path(__file__).resolve().parents[1]
NOTES = Path(__file__).with_name("report_notes.md")


def _registry() -> dict[str, Callable[[str, int], Result]]:
    from benchmarks import evaluation, learning, learning_ablation, protocol, resources, sac, sampling, throughput, training

    return {
        "train-speed": training.train_speed,
        "eval-speed": evaluation.eval_speed,
        "eval-real": evaluation.eval_real,
        "protocol": protocol.protocol,
        "sampling": sampling.sampling,
        "sac": sac.sac,
        "dataset-time": resources.dataset_time,
        "memory": resources.memory,
        "bf16-quality": training.bf16_quality,
        "learning": learning.learning,
        "learning-ablation": learning_ablation.learning_ablation,
        "campaign-throughput": throughput.campaign_throughput,
    }


NAMES = ("train-speed", "eval-speed", "eval-real", "protocol", "sampling", "sac", "dataset-time", "memory", "bf16-quality", "learning",
         "learning-ablation", "campaign-throughput")
SLOW = ("bf16-quality", "learning", "learning-ablation", "campaign-throughput")  # run only when asked for by name
DEFAULT = tuple(n for n in NAMES if n not in SLOW)


def command_for(result: Result) -> str:
    size = {"full": "", "quick": " --quick"}.get(result.size, f" --size {result.size}")
    threads = result.machine.get("threads")
    if threads and threads != result.machine.get("cores"):
        size += f" --threads {threads}"
    return f"nice -n 5 python -m benchmarks.run --only {result.name}{size}"


# figures other processes cannot change: peak memory of a child process (a loaded machine slows
# it, but does not make it use more memory) and evaluation returns (seeded: the same on any load)
LOAD_INDEPENDENT = {"memory", "bf16-quality", "learning", "learning-ablation"}


# other processes may use this much CPU (in cores, averaged over the benchmark) before its figures
# count as measured under load
FOREIGN_LOAD_LIMIT = 0.25


def measured_under_load(result: Result) -> bool:
    m = result.machine
    if result.name in LOAD_INDEPENDENT:
        return False
    if m.get("other_processes_cores") is not None:
        return m["other_processes_cores"] > FOREIGN_LOAD_LIMIT
    # results from before the foreign-load measurement: the load average, which counts the benchmark too
    cores = m.get("cores") or 1
    loads = [v for v in (m.get("load_average_start"), m.get("load_average_end")) if v is not None]
    return any(v > 0.5 * cores for v in loads)


def is_preliminary(result: Result) -> bool:
    return result.size != "full" or measured_under_load(result) or bool(result.machine.get("preliminary"))


# ----------------------------------------------------------------------------------------------
# The report


def format_value(value: float, unit: str) -> str:
    if value < 10:
        return f"{value:.3g}"
    return f"{value:.1f}" if value < 1000 else f"{value:.0f}"


def section(result: Result) -> str:
    m = result.machine
    load = f"load average {m.get('load_average_start')} → {m.get('load_average_end')}"
    if m.get("other_processes_cores") is not None:
        load += f", other processes {m['other_processes_cores']:.2f} cores"
    lines = [f"### {result.name}: {result.title}", ""]
    if is_preliminary(result):
        why = []
        if result.size != "full":
            why.append(f"size '{result.size}'")
        if m.get("preliminary"):
            why.append(m["preliminary"])
        elif measured_under_load(result):
            why.append("measured under load")
        lines += [f"**Preliminary** ({', '.join(why)}): to be measured again on a quiet machine at full size.", ""]
    lines += [
        f"Measured {m.get('date')} on {m.get('cpu')} ({m.get('cores')} cores, {m.get('threads')} torch threads), "
        f"torch {m.get('torch')}, numpy {m.get('numpy')}, gymnasium {m.get('gymnasium')}; {load}; "
        f"{result.seconds:.0f} s in all.",
        "",
        f"Reproduce: `{command_for(result)}`",
        "",
        "| measurement | value | unit | ratio | note |",
        "| --- | ---: | --- | ---: | --- |",
    ]
    for row in result.rows:
        r = "" if row.ratio is None else f"{row.ratio:.2f}×"
        lines.append(f"| {cell(row.label)} | {format_value(row.value, row.unit)} | {row.unit} | {r} | {cell(row.note)} |")
    if result.notes:
        lines.append("")
        lines += [f"- {note}" for note in result.notes]
    lines.append("")
    return "\n".join(lines)


def cell(text: str) -> str:
    """Text for a markdown table cell (a bare | would end the cell)."""
    return text.replace("|", "\\|")


def summary(results: list[Result]) -> str:
    lines = ["| figure | goal | measured | goal met | size | reproduce |", "| --- | --- | --- | --- | --- | --- |"]
    for result in results:
        size = result.size + (", preliminary" if is_preliminary(result) else "")
        for goal in result.goals:
            met = {True: "yes", False: "**no**", None: "not judged"}[goal.met if not is_preliminary(result) else None]
            lines.append(f"| {cell(goal.figure)} | {cell(goal.goal)} | {cell(goal.measured)} | {met} | {size} | `{command_for(result)}` |")
    measured = {r.name for r in results}
    for name in NAMES:
        if name not in measured:
            lines.append(f"| {name} | | not measured yet | | | `nice -n 5 python -m benchmarks.run --only {name}` |")
    return "\n".join(lines)


def render(results: list[Result]) -> str:
    parts = [
        "# seqrl benchmarks",
        "",
        "Made by `python -m benchmarks.run` from `research/results/benchmarks/*.json`; do not edit by hand "
        "(the text between the tables comes from `benchmarks/report_notes.md`).",
        "",
        "## Summary",
        "",
    ]
    if results and all(is_preliminary(r) for r in results):
        parts += ["**Every figure in this file is preliminary** (each section says why): the goals are judged "
                  "only on figures measured at full size on a quiet machine.", ""]
    parts += [
        "Ratios are against a baseline measured in the same run; \"not judged\" marks figures that are "
        "preliminary (small size, or a loaded machine) or that have no goal.",
        "",
        summary(results),
        "",
    ]
    if NOTES.exists():
        parts += [NOTES.read_text().rstrip(), ""]
    parts += ["## Figures", ""]
    parts += [section(r) for r in results]
    return "\n".join(parts).rstrip() + "\n"


DOCS_WITH_BLOCKS = (ROOT / "docs" / "results" / "learning-gap.md",)
BLOCK = re.compile(r"(<!-- benchmark:(?P<name>[\w-]+) -->\n).*?(<!-- /benchmark -->)", re.S)


def refresh_blocks(text: str, results: list[Result]) -> str:
    """``text`` with each ``<!-- benchmark:NAME -->`` ... ``<!-- /benchmark -->`` block holding that
    benchmark's section as BENCHMARKS.md shows it (blocks of benchmarks not measured are left alone)."""
    by_name = {r.name: r for r in results}

    def fill(match: re.Match) -> str:
        result = by_name.get(match["name"])
        if result is None:
            return match[0]
        body = section(result).replace("### ", "#### ", 1)
        return f"{match[1]}{body}{match[3]}"

    return BLOCK.sub(fill, text)


def load_results(folder: Path) -> list[Result]:
    results = []
    for name in NAMES:
        path = folder / f"{name}.json"
        if path.exists():
            results.append(Result.from_dict(json.loads(path.read_text())))
    return results


def print_result(result: Result) -> None:
    print(f"\n== {result.name} ({result.size}, {result.seconds:.0f} s): {result.title}")
    for row in result.rows:
        r = "" if row.ratio is None else f"  ({row.ratio:.2f}x)"
        print(f"  {row.label}: {format_value(row.value, row.unit)} {row.unit}{r}  {row.note}".rstrip())
    for goal in result.goals:
        print(f"  GOAL {goal.figure}: {goal.goal} -> {goal.measured}")
    for note in result.notes:
        print(f"  - {note}")
    sys.stdout.flush()


# ----------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the quick sizes (same as --size quick)")
    parser.add_argument("--size", choices=SIZES, default=None, help="smoke (seconds, for tests), quick or full (default)")
    parser.add_argument("--only", action="append", choices=NAMES, metavar="NAME",
                        help=f"run this benchmark only (repeatable): {', '.join(NAMES)}")
    parser.add_argument("--threads", type=int, default=os.cpu_count(), help="torch threads (default: every core)")
    parser.add_argument("--results-dir", type=Path, default=ROOT / "research" / "results" / "benchmarks")
    parser.add_argument("--output", type=Path, default=ROOT / "BENCHMARKS.md", help="the report to rewrite")
    parser.add_argument("--preliminary", metavar="WHY", help="label these figures preliminary, saying why")
    parser.add_argument("--report-only", action="store_true", help="run nothing: rewrite the report from the stored results")
    args = parser.parse_args(argv)
    size = args.size or ("quick" if args.quick else "full")
    names = [] if args.report_only else (args.only or list(DEFAULT))
    registry = _registry()

    args.results_dir.mkdir(parents=True, exist_ok=True)
    for name in names:
        machine = machine_info(args.threads)
        if args.preliminary:
            machine["preliminary"] = args.preliminary
        start = time.perf_counter()
        foreign = ForeignLoad()
        result = registry[name](size, args.threads)
        result.seconds = time.perf_counter() - start
        machine["load_average_end"] = load_average()
        machine["other_processes_cores"] = foreign.cores()
        result.machine = machine
        print_result(result)
        from seqrl.utils.io import atomic_write_json

        atomic_write_json(args.results_dir / f"{name}.json", result.to_dict())

    from seqrl.utils.io import atomic_write_text

    results = load_results(args.results_dir)
    atomic_write_text(args.output, render(results))
    if args.output == ROOT / "BENCHMARKS.md":  # the project's own report: its docs quote it too
        for doc in DOCS_WITH_BLOCKS:
            atomic_write_text(doc, refresh_blocks(doc.read_text(), results))
    print(f"\n{summary(results)}\n\nwrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
