"""Summarise scripts/odt_finetune_ablation.sh: per arm, the evaluation before and after online
finetuning with mean and sampled actions (mean ± std over episodes, then over seeds), and the
last round's temperature, policy entropy and buffer returns.

    python scripts/odt_ablation_summary.py runs/odt_ablation/hopper
"""

from __future__ import annotations

import re
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from seqrl.utils.logger import read_jsonl


def arm_rows(run: Path) -> dict[str, float]:
    rows = read_jsonl(run / "metrics.jsonl")
    out = {}
    for kind, name in (("eval", "mean"), ("eval_sampled", "sampled")):
        evals = [r for r in rows if r["kind"] == kind]
        if evals:
            first, last = evals[0], evals[-1]
            target = first_target(first)
            out.update({f"{name}_before": first[f"{target}/return_mean"], f"{name}_before_std": first[f"{target}/return_std"],
                        f"{name}_after": last[f"{target}/return_mean"], f"{name}_after_std": last[f"{target}/return_std"],
                        "round": last["round"]})
    online = [r for r in rows if r["kind"] == "online"]
    if online:
        out.update(temperature=online[-1]["temperature"], entropy=online[-1]["policy_entropy"],
                   buffer_median=online[-1]["buffer_return_median"], exploration=np.mean([r["return_mean"] for r in online[-10:]]))
    return out


def first_target(row: dict) -> str:
    """The prefix (``target_3600``) of an evaluation row's first target; the report002 configs have one."""
    return next(k.rsplit("/", 1)[0] for k in row if k.endswith("/return_mean"))


def main(root: str) -> None:
    arms = defaultdict(list)
    for run in sorted(Path(root).glob("*_seed*")):
        match = re.fullmatch(r"(.+)_seed(\d+)", run.name)
        if match and not run.name.startswith("pretrain_") and (run / "metrics.jsonl").exists():
            arms[match.group(1)].append(arm_rows(run))
    cols = ["mean_before", "mean_after", "mean_before_std", "mean_after_std", "sampled_before", "sampled_after",
            "temperature", "entropy", "buffer_median", "exploration"]
    print("| arm | seeds | round | " + " | ".join(cols) + " |")
    print("| --- " * (len(cols) + 3) + "|")
    for arm, rows in arms.items():
        cells = []
        for c in cols:
            values = [r[c] for r in rows if c in r]
            cells.append(f"{np.mean(values):.4g} ± {np.std(values):.2g}" if values else "n/a")
        print(f"| {arm} | {len(rows)} | {rows[0].get('round', 'n/a')} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs/odt_ablation/hopper")
