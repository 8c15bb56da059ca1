"""How much a trained model's actions rest on its timestep embedding: evaluate it with the table
shifted, so that at episode step t it reads row t + SHIFT (clipped to the table), or with every
row set to row 0 ("const"), on the same seeds as its own evaluation (docs/results/odt.md).

    python research/odt_timestep_shift.py MODEL OUT_DIR [--shifts 0 -200 200 const] [--episodes 100]
                                         [eval.key=value ...]

MODEL is a run folder or its model/ folder; every variant is written to a temporary folder and
evaluated with `seqrl eval` (the run's own evaluation settings, then the overrides given); OUT_DIR gets one
`shift_<variant>.json` per variant. A model that ignores absolute time gives the same returns.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

from seqrl.training.checkpoint import load_model, save_model


def shifted_table(table: torch.Tensor, shift: str) -> torch.Tensor:
    """Rows of ``table`` (T, C) read at t + shift, clipped to [0, T - 1]; "const": row 0 for every t."""
    if shift == "const":
        return table[:1].expand_as(table).clone()
    rows = (torch.arange(len(table)) + int(shift)).clamp(0, len(table) - 1)
    return table[rows].clone()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("out_dir")
    parser.add_argument("overrides", nargs="*", help="eval.key=value, passed to seqrl eval")
    parser.add_argument("--shifts", nargs="+", default=["0", "-200", "200", "const"])
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args(argv)
    model_dir = Path(args.model)
    model_dir = model_dir / "model" if (model_dir / "model").is_dir() else model_dir
    model, info = load_model(model_dir)
    if model.embed_timestep is None:
        print(f"{model_dir}: this model has no timestep embedding", file=sys.stderr)
        return 2
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    original = model.embed_timestep.weight.detach().clone()
    for shift in args.shifts:
        with torch.no_grad():
            model.embed_timestep.weight.copy_(shifted_table(original, shift))
        with tempfile.TemporaryDirectory() as tmp:
            save_model(tmp, model, info)
            cmd = [sys.executable, "-m", "seqrl.cli", "eval", tmp, *args.overrides, "--episodes", str(args.episodes), "--no-progress",
                   "--output", str(out / f"shift_{shift}.json")]
            print(" ".join(cmd[1:]), flush=True)
            subprocess.run(cmd, check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
