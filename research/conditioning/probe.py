"""How much a DT's action depends on its return-to-go input, checkpoint by checkpoint, in seqrl's
runs and in CORL's, on the same windows of the same dataset.

A model that has learned return conditioning acts differently when asked for more return; one
that ignores it imitates the data's average behaviour, and on hopper-medium falls as the data
does (about 230 steps). Per checkpoint of a run, on 512 windows of K = 20 steps drawn whole from
inside the dataset's episodes (seed 0: the same windows for every checkpoint and both programs)
and on the first step of 256 of its episodes:

- ``window_sensitivity``: mean over windows and action dimensions of |a(g + 1800) - a(g)|, the
  action for the last step with every return-to-go of the window raised by 1800 (the gap between
  hopper's two evaluation targets, 3600 and 1800) against the action at the data's own;
- ``start_sensitivity``: the same at an episode's first step, target 3600 against 1800;
- ``imitation_error``: mean |a(g) - the data's action| on the windows.

Each program sees its own inputs as it trains on them: states standardized with its own
statistics (seqrl's model.json; CORL's from the HDF5 export, std + 1e-6), returns-to-go / 1000.

    python research/conditioning/probe.py seqrl RUN_DIR/checkpoints --dataset hopper-medium-v5 --seed 0
    python research/conditioning/probe.py corl /work/conditioning/kept/hopper-medium-v5/seed=0 --dataset hopper-medium-v5 --seed 0
    python research/conditioning/probe.py table [--check]   # the block in docs/results/conditioning.md, from the records

Each writes research/results/conditioning/probe/<dataset>/<name>-seed=<N>.json (``--name``, default
the program; merged with the steps already there).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent.parent))  # run as a file: the repository's root

ROOT = Path(__file__).resolve().parent.parent.parent
RECORDS = ROOT / "research" / "results" / "conditioning" / "probe"
K = 20
RAISE = 1800.0
TARGETS = (3600.0, 1800.0)
RETURN_SCALE = 1000.0


def draw_windows(dataset, count: int = 512, starts: int = 256, seed: int = 0) -> dict[str, np.ndarray]:
    """``count`` windows of K steps inside the dataset's episodes (raw states, actions,
    returns-to-go, timesteps) and the first states of ``starts`` episodes."""
    rng = np.random.default_rng(seed)
    bounds = list(zip(dataset.episode_starts.tolist(), (dataset.episode_starts + dataset.episode_lengths).tolist()))
    long = [(a, b) for a, b in bounds if b - a >= K]
    picks = rng.integers(len(long), size=count)
    rows, timesteps, rtg = [], [], []
    for p in picks:
        a, b = long[p]
        start = int(rng.integers(b - a - K + 1))
        rewards = dataset.rewards[a:b].astype(np.float64)
        to_go = np.cumsum(rewards[::-1])[::-1]
        rows.append(np.arange(a + start, a + start + K))
        timesteps.append(np.arange(start, start + K))
        rtg.append(to_go[start:start + K])
    rows = np.array(rows)
    firsts = np.array([a for a, _ in bounds])[rng.choice(len(bounds), size=min(starts, len(bounds)), replace=False)]
    return {"states": dataset.observations[rows].astype(np.float32), "actions": dataset.actions[rows].astype(np.float32),
            "rtg": np.array(rtg, dtype=np.float32), "timesteps": np.array(timesteps), "first_states":
            dataset.observations[firsts].astype(np.float32)}


def probe(act, windows: dict[str, np.ndarray]) -> dict[str, float]:
    """The three measures for ``act(states, actions, rtg, timesteps) -> last actions`` (raw inputs)."""
    base = act(windows["states"], windows["actions"], windows["rtg"], windows["timesteps"])
    raised = act(windows["states"], windows["actions"], windows["rtg"] + RAISE, windows["timesteps"])
    first = windows["first_states"][:, None]
    zeros = np.zeros((len(first), 1, windows["actions"].shape[-1]), np.float32)
    t0 = np.zeros((len(first), 1), np.int64)
    high, low = (act(first, zeros, np.full((len(first), 1), g, np.float32), t0) for g in TARGETS)
    return {"window_sensitivity": float(np.abs(raised - base).mean()),
            "start_sensitivity": float(np.abs(high - low).mean()),
            "imitation_error": float(np.abs(base - windows["actions"][:, -1]).mean())}


def seqrl_actor(folder: Path):
    import torch

    from seqrl.training.checkpoint import load_model

    model, info = load_model(folder)
    model.eval()
    mean, std = np.asarray(info["state_mean"], np.float32), np.asarray(info["state_std"], np.float32)
    scale = float(info.get("return_scale", RETURN_SCALE))

    def act(states, actions, rtg, timesteps):
        with torch.no_grad():
            out = model.predict_last_action(torch.from_numpy((states - mean) / std), torch.from_numpy(actions),
                                            torch.from_numpy(rtg[..., None] / scale), torch.from_numpy(timesteps))
        return np.asarray(out)

    return act


def corl_actor(folder: Path, state_mean: np.ndarray, state_std: np.ndarray, state_dim: int, action_dim: int):
    import torch
    from safetensors.torch import load_file

    from research.conditioning.corl_dt import DEFAULT_CORL_DIR, import_corl_dt, install_shims

    install_shims({}, None)
    dt = import_corl_dt(os.environ.get("CORL_DIR", DEFAULT_CORL_DIR))
    model = dt.DecisionTransformer(state_dim=state_dim, action_dim=action_dim, seq_len=K, episode_len=1000,
                                   embedding_dim=128, num_layers=3, num_heads=1, attention_dropout=0.1,
                                   residual_dropout=0.1, embedding_dropout=0.1, max_action=1.0)
    tensors = load_file(str(folder / "tensors.safetensors"))
    model.load_state_dict({k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")})
    model.eval()

    def act(states, actions, rtg, timesteps):
        with torch.no_grad():
            out = model(torch.from_numpy(((states - state_mean) / state_std).astype(np.float32)),
                        torch.from_numpy(actions), torch.from_numpy(rtg / RETURN_SCALE), torch.from_numpy(timesteps))
        return out[:, -1].numpy()

    return act


def checkpoints(folder: Path) -> list[tuple[int, Path]]:
    """(step, folder) of each step_* checkpoint in ``folder``, in step order."""
    found = [(int(p.name.split("_")[1]), p) for p in folder.glob("step_*") if p.is_dir()]
    return sorted(found)


DOC = ROOT / "docs" / "results" / "conditioning.md"
BEGIN = "<!-- conditioning-probe:begin (made by `python research/conditioning/probe.py table`: do not edit by hand) -->"
END = "<!-- conditioning-probe:end -->"
MEASURES = (("window_sensitivity", "window sensitivity"), ("start_sensitivity", "start sensitivity"),
            ("imitation_error", "imitation error"))


def render(records_dir: Path = RECORDS) -> str:
    """Per dataset, a table per measure: a row per record (arm and seed), a column per checkpoint step."""
    out = []
    for folder in sorted(p for p in records_dir.glob("*") if p.is_dir()):
        records = [json.loads(f.read_text()) for f in sorted(folder.glob("*.json"))]
        if not records:
            continue
        steps = sorted({int(s) for r in records for s in r["steps"]})
        out += [f"### {folder.name}", ""]
        for key, title in MEASURES:
            out += [f"{title.capitalize()}:", "", "| arm | seed | " + " | ".join(str(s) for s in steps) + " |",
                    "| --- | ---: |" + " ---: |" * len(steps)]
            for r in records:
                cells = [f"{r['steps'][str(s)][key]:.3f}" if str(s) in r["steps"] else "" for s in steps]
                out.append(f"| {r.get('arm', r['program'])} | {r['seed']} | " + " | ".join(cells) + " |")
            out.append("")
    return "\n".join(out) + "\n" if out else "No probe records committed yet.\n"


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if argv[:1] == ["table"]:
        from research.campaign.docblocks import write_or_check

        return write_or_check(DOC, render(), BEGIN, END, "--check" in argv, "python research/conditioning/probe.py table")
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("program", choices=("seqrl", "corl"))
    parser.add_argument("folder", type=Path, help="the run's folder of step_* checkpoints")
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--seed", type=int, required=True, help="the run's seed (names the record)")
    parser.add_argument("--out", type=Path, default=RECORDS)
    parser.add_argument("--name", help="the record's name before -seed=N (default: the program; e.g. seqrl-gelu-bf16 for an arm)")
    args = parser.parse_args(argv)
    import torch

    from seqrl.data.formats import load_dataset

    torch.set_num_threads(1)
    dataset = load_dataset(args.dataset)
    windows = draw_windows(dataset)
    path = args.out / args.dataset / f"{args.name or args.program}-seed={args.seed}.json"
    record = json.loads(path.read_text()) if path.exists() else {"program": args.program, "arm": args.name or args.program,
                                                                 "dataset": args.dataset, "seed": args.seed, "steps": {}}
    if args.program == "corl":
        obs = dataset.observations.astype(np.float64)
        mean, std = obs.mean(0, keepdims=True).astype(np.float32), (obs.std(0, keepdims=True) + 1e-6).astype(np.float32)
    for step, folder in checkpoints(args.folder):
        if str(step) in record["steps"]:
            continue
        act = seqrl_actor(folder) if args.program == "seqrl" else corl_actor(
            folder, mean, std, dataset.observations.shape[1], dataset.actions.shape[1])
        record["steps"][str(step)] = probe(act, windows)
        print(step, record["steps"][str(step)], flush=True)
    record["steps"] = dict(sorted(record["steps"].items(), key=lambda kv: int(kv[0])))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
