"""One closed-loop run of the DT learning-gap investigation, written as a run record in
research/results/learning-gap/ (the table in docs/results/learning-gap.md is made from those records by
``python research/learning_gap_table.py``).

The setting is the ``learning`` benchmark's full size (hopper-medium-v5, 6000 updates of which 1000
warm up, fp32, one thread, 50 episodes at each of the DT paper's targets with the same episode
seeds for every run):

    python research/learning_gap_run.py seqrl-default 5      # seqrl's DT as `seqrl train` runs it
    python research/learning_gap_run.py reference 3          # the reference DT written to CORL's description
    python research/learning_gap_run.py seqrl-default 0 --machine amd --from-run runs/lg-check/s0
                                                            # the record of a seqrl run made already

``--machine`` labels runs made on another machine than the first records' (a seed's result is
not the same on another CPU: its float rounding, amplified over 6000 updates, gives another run),
so that they form their own group of the table.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the benchmarks package lives beside seqrl, not inside it

from benchmarks import learning  # noqa: E402

# arm name -> (the benchmark's arm, the record's program and arm labels, the record file's prefix)
ARMS = {
    "seqrl-default": ("default", "seqrl DT", "default (N(0, 0.02))", "seqrl-default"),
    "reference": (learning.REFERENCE_ARM, "reference DT", "GELU, N(0, 0.02), Xavier qkv, CORL-style batches",
                  "x-ref-xav"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("arm", choices=sorted(ARMS))
    parser.add_argument("seed", type=int)
    parser.add_argument("--dataset", default="hopper-medium-v5", help="a seqrl dataset name or file")
    parser.add_argument("--out", type=Path, default=ROOT / "research" / "results" / "learning-gap")
    parser.add_argument("--run-dir", type=Path, help="where seqrl's run folder is kept (default: runs/learning-gap/<record name>)")
    parser.add_argument("--machine", help="a label for the machine, when not the first records' (e.g. amd)")
    parser.add_argument("--from-run", type=Path, help="a finished seqrl run folder of this arm and seed: record it, train nothing")
    args = parser.parse_args(argv)
    arm, program, label, prefix = ARMS[args.arm]
    if args.machine:
        prefix = f"{prefix}-{args.machine}"
    path = args.out / f"{prefix}-s{args.seed}.json"
    if path.exists():
        print(f"{path}: exists; remove it to run seed {args.seed} again", file=sys.stderr)
        return 2
    run_dir = args.run_dir or ROOT / "runs" / "learning-gap" / path.stem
    if args.from_run:
        if arm == learning.REFERENCE_ARM:
            print("--from-run: the reference arm keeps no run folder", file=sys.stderr)
            return 2
        run = learning.run_record(args.from_run, learning.LEARNING_SIZES["full"]["steps"])
    elif arm == learning.REFERENCE_ARM:  # trained in memory by the benchmark: no run folder
        with tempfile.TemporaryDirectory(prefix="seqrl-learning-gap-") as scratch:
            run = learning._train_one(arm, args.seed, "full", args.dataset, scratch)
    elif run_dir.exists():
        print(f"{run_dir}: exists; remove it (or pass --run-dir) to run seed {args.seed} again", file=sys.stderr)
        return 2
    else:
        run = learning._train_one(arm, args.seed, "full", args.dataset, str(run_dir))
    record = {"program": program, "arm": label, **({"machine": args.machine} if args.machine else {}),
              "seed": args.seed, "updates": learning.LEARNING_SIZES["full"]["steps"],
              "loss": run["loss"], "loss_note": "mean of the last training losses logged",
              "source": "python research/learning_gap_run.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "seconds": round(run["seconds"]) if run.get("seconds") is not None else None,
              "targets": {f"{t:g}": entry for t, entry in run["targets"].items()}}
    args.out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1) + "\n")
    print(f"{path}: " + ", ".join(f"target {t}: {e['normalized']:.1f}" for t, e in record["targets"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
