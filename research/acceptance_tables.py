"""The tables of the first runs' pages in docs/results/ (offline DT on hopper-medium, ODT
before and after finetuning, DT on Atari), made from the evaluation files committed in
research/results/ (every episode with its seed), so that no figure in them is typed by hand.

    python research/acceptance_tables.py           # rewrite the blocks in docs/results/*.md
    python research/acceptance_tables.py --check   # exit 1 if one is out of step with its files
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from seqrl.envs.atari import GAMES
from seqrl.evaluation.rollout import EvalResult, load_eval_result
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a file: the repository's root
from research.campaign.docblocks import write_or_check  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "research" / "results"
DOCS = ROOT / "docs" / "results"
PAGES = {"dt-hopper-table": "first-runs.md", "odt-hopper-table": "odt.md", "atari-table": "atari.md",
         "atari-replay-table": "atari.md"}  # each block's page in DOCS
COMMAND = "python research/acceptance_tables.py"

DT_HOPPER = "dt-hopper-medium-v5_step10000.json"
ODT_RUN = "odt-hopper-medium-dt-architecture"
# (file, the row's label): the runs stopped at a checkpoint to fit the session, then the same runs
# resumed and finished (their final models, the same 20 episode seeds)
ATARI_EPSILON_GREEDY = [
    ("dt-breakout-epsilon-greedy-v5_step2400.json", "Breakout"),
    ("dt-pong-epsilon-greedy-v5_step1600_argmax.json", "Pong"),
    ("dt-pong-epsilon-greedy-v5_step1600.json", "Pong"),
    ("dt-breakout-epsilon-greedy-v5_step2800.json", "Breakout, run finished"),
    ("dt-pong-epsilon-greedy-v5_step2000_argmax.json", "Pong, run finished"),
    ("dt-pong-epsilon-greedy-v5_step2000.json", "Pong, run finished"),
]
ATARI_REPLAY = [
    ("dt-breakout-ppo-replay-v5_step1500.json", "Breakout"),
    ("dt-pong-ppo-replay-v5_step1200.json", "Pong"),
]


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:begin (made by `{COMMAND}`: do not edit by hand) -->", f"<!-- {name}:end -->"


def mean_std(summary: dict, key: str) -> str:
    return f"{summary[key + '_mean']:.1f} ± {summary[key + '_std']:.1f}"


def dt_hopper_block(results: Path) -> str:
    return load_eval_result(results / DT_HOPPER).table()


def online_steps(steps: int) -> str:
    """``8824`` -> ``8.8k``, as the ODT table counts its online environment steps."""
    return "0" if steps == 0 else f"{steps / 1000:.1f}k"


def round_label(n: int, first: bool, last: bool) -> str:
    if first:
        return f"ODT after pretraining (round {n})"
    return f"ODT after finetuning (round {n})" if last else f"round {n}"


def odt_block(results: Path) -> str:
    """The offline DT at its first target, then the ODT run's evaluation after every round file."""
    offline = load_eval_result(results / DT_HOPPER).summaries[0]
    rows = [("offline DT, for comparison (section above, 10k steps)", "0", offline)]
    rounds = [load_eval_result(p) for p in sorted((results / ODT_RUN).glob("round_*.json"))]
    for i, result in enumerate(rounds):
        rows.append((round_label(result.extra["round"], first=i == 0, last=i == len(rounds) - 1),
                     online_steps(result.extra["online_env_steps"]), result.summaries[0]))
    lines = ["| phase | online env steps | return mean ± std (100 episodes) | length mean ± std | normalized score |",
             "| --- | ---: | ---: | ---: | ---: |"]
    lines += [f"| {label} | {steps} | {mean_std(s, 'return')} | {mean_std(s, 'length')} | {mean_std(s, 'normalized')} |"
              for label, steps, s in rows]
    return "\n".join(lines)


def atari_file_facts(name: str) -> tuple[str, int, str]:
    """The dataset, the DT updates and the action choice a file's name records:
    ``dt-pong-epsilon-greedy-v5_step1600_argmax.json`` -> ``("pong-epsilon-greedy-v5", 1600, "argmax")``."""
    match = re.fullmatch(r"dt-(.+)_step(\d+)(_argmax)?\.json", name)
    if match is None:
        raise ValueError(f"{name}: not a dt-<dataset>_step<N>[_argmax].json evaluation file")
    return match[1], int(match[2]), "argmax" if match[3] else "sampled"


def atari_rows(result: EvalResult, name: str, label: str) -> list[str]:
    dataset, updates, actions = atari_file_facts(name)
    game = GAMES[dataset.split("-")[0]]
    return [f"| {label} | {dataset} | {updates} | {actions} | {s['target_return']:g} | {s['episodes']} "
            f"| {mean_std(s, 'return')} | {mean_std(s, 'length')} | {mean_std(s, 'normalized')} | {game.random_score:g} |"
            for s in result.summaries]


def atari_block(results: Path, files: list[tuple[str, str]]) -> str:
    lines = ["| game | dataset | DT updates | actions | target return | episodes | return mean ± std "
             "| length mean ± std | gamer-normalized | random, published |",
             "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, label in files:
        lines += atari_rows(load_eval_result(results / name), name, label)
    return "\n".join(lines)


def blocks(results: Path) -> dict[str, str]:
    """Each block's marker name and its table."""
    return {"dt-hopper-table": dt_hopper_block(results),
            "odt-hopper-table": odt_block(results),
            "atari-table": atari_block(results, ATARI_EPSILON_GREEDY),
            "atari-replay-table": atari_block(results, ATARI_REPLAY)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only say whether the blocks match their files")
    args = parser.parse_args(argv)
    status = 0
    for name, table in blocks(RESULTS).items():
        status |= write_or_check(DOCS / PAGES[name], table + "\n", *markers(name), args.check, COMMAND)
    return status


if __name__ == "__main__":
    sys.exit(main())
