"""Dataset regeneration time and the peak memory of training, each measured in a fresh process.

``dataset_time``: ``seqrl data make hopper-medium-v5`` from the shipped behaviour policy, into a
temporary Minari store (the user's store is left alone).

``memory``: the peak resident set size (``ru_maxrss`` of the child, from ``os.wait4``) of
``seqrl train`` on a 1M-transition Hopper-shaped D4RL file, and of ``benchmarks/atari_memory.py``
on a 500k-step Atari frame dataset: the first 500k steps of a made Pong or Breakout dataset when
the local Minari store has one (real frames, whose compressibility is what counts), else
synthetic Atari-like frames.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import Goal, Result, Row, synthetic_hopper

ROOT = Path(__file__).resolve().parents[1]
GIB = 2**30

DATASET_SIZES = {"smoke": 500, "quick": 20_000, "full": 1_000_000}
MEMORY_SIZES = {
    "smoke": dict(transitions=3_000, steps=2, tiny=True,
                  atari=["--steps", "3000", "--episode-len", "500", "--batch-size", "2", "--context-length", "4", "--updates", "1"]),
    "quick": dict(transitions=1_000_000, steps=5, tiny=False,
                  atari=["--steps", "50000", "--batch-size", "32", "--updates", "1"]),
    "full": dict(transitions=1_000_000, steps=50, tiny=False, atari=["--steps", "500000", "--updates", "2"]),
}


# made Atari datasets the full-size memory figure prefers, in order (seqrl data make NAME)
ATARI_MEMORY_DATASETS = ("pong-ppo-replay-v5", "breakout-ppo-replay-v5", "pong-dqn-replay-v5", "breakout-dqn-replay-v5")


def atari_memory_dataset() -> list[str]:
    """``--dataset NAME`` for the first made dataset of ATARI_MEMORY_DATASETS with >= 500k steps."""
    import minari

    from seqrl.collection.atari import parse_name

    for name in ATARI_MEMORY_DATASETS:
        try:  # reads the dataset's metadata only
            if minari.load_dataset(parse_name(name).dataset_id).total_steps >= 500_000:
                return ["--dataset", name]
        except (FileNotFoundError, ValueError):
            continue
    return []


def run_child(command: list[str], env: dict[str, str] | None = None) -> tuple[float, int, str]:
    """(wall seconds, peak RSS in bytes, captured output) of one child process."""
    # this checkout first on the child's path, whether or not (and wherever) seqrl is installed
    env = dict(os.environ if env is None else env)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    start = time.perf_counter()
    with tempfile.TemporaryFile(mode="w+") as log:
        child = subprocess.Popen(command, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
        _, status, usage = os.wait4(child.pid, 0)
        child.returncode = os.waitstatus_to_exitcode(status)
        seconds = time.perf_counter() - start
        log.seek(0)
        output = log.read()
    if child.returncode != 0:
        raise RuntimeError(f"{' '.join(command[:4])} ... failed ({child.returncode}):\n{output[-2000:]}")
    return seconds, usage.ru_maxrss * 1024, output  # ru_maxrss is in KiB on Linux


def dataset_time(size: str, threads: int) -> Result:
    transitions = DATASET_SIZES[size]
    result = Result("dataset-time", f"Dataset regeneration: hopper-medium-v5, {transitions} transitions", size,
                    settings={"transitions": transitions, "num_envs": 32})
    with tempfile.TemporaryDirectory(prefix="seqrl-make-") as tmp:
        env = {**os.environ, "MINARI_DATASETS_PATH": tmp}
        seconds, _, _ = run_child([sys.executable, "-m", "seqrl.cli", "data", "make", "hopper-medium-v5",
                                   "--transitions", str(transitions), "--no-progress"], env)
    result.rows.append(Row("seqrl data make (wall, process start and Minari writing included)", seconds, "s"))
    result.rows.append(Row("  as a rate", transitions / seconds, "transitions/s"))
    per_million = seconds * 1_000_000 / transitions
    result.goals.append(Goal("1M-transition dataset regeneration", "< 5 minutes",
                             f"{per_million / 60:.1f} min" + ("" if transitions == 1_000_000 else f" (extrapolated from {transitions})"),
                             per_million < 300 if size == "full" else None))
    return result


def memory(size: str, threads: int) -> Result:
    from seqrl.data.formats import write_d4rl_hdf5

    s = MEMORY_SIZES[size]
    result = Result("memory", "Peak RSS of training", size, settings={k: v for k, v in s.items() if k != "atari"})
    with tempfile.TemporaryDirectory(prefix="seqrl-mem-") as tmp:
        path = write_d4rl_hdf5(synthetic_hopper(s["transitions"]), Path(tmp) / "hopper-synthetic.hdf5")
        command = [sys.executable, "-m", "seqrl.cli", "train", f"data.dataset={path}", "eval.env_id=Hopper-v5",
                   f"train.steps={s['steps']}", f"train.checkpoint_every={s['steps']}", f"train.num_threads={threads}",
                   "train.device=cpu", "eval.episodes=1", "eval.max_episode_steps=10", "eval.target_returns=[3600]",
                   "--run-dir", f"{tmp}/run", "--no-progress"]
        if s["tiny"]:
            command += ["model.embed_dim=16", "model.n_layer=1", "model.context_length=5"]
        seconds, peak, _ = run_child(command)
    result.rows.append(Row(f"seqrl train, {s['transitions']} Hopper transitions, {s['steps']} steps + 1 evaluation episode",
                           peak / GIB, "GiB", None, f"{seconds:.0f} s"))
    result.goals.append(Goal("peak RSS, training on 1M MuJoCo transitions", "< 2 GiB", f"{peak / GIB:.2f} GiB",
                             peak < 2 * GIB if s["transitions"] == 1_000_000 else None))

    with tempfile.TemporaryDirectory(prefix="seqrl-mem-") as tmp:
        out = Path(tmp) / "atari.json"
        source = atari_memory_dataset() if size == "full" else []
        seconds, peak, _ = run_child([sys.executable, str(ROOT / "benchmarks" / "atari_memory.py"), *s["atari"], *source,
                                      "--threads", str(threads), "--output", str(out)])
        figures = json.loads(out.read_text())
    result.rows.append(Row(f"benchmarks/atari_memory.py, {figures['dataset_steps']} steps ({figures['frames']} frames), "
                           f"batch {figures['batch_size']}, K = {figures['context_length']}", peak / GIB, "GiB", None,
                           f"{seconds:.0f} s; frames in memory {figures['dataset_nbytes_per_step']:.0f} bytes/step"))
    result.notes.append(
        f"Atari: frames LZ4-compressed in memory ({figures['dataset_nbytes_per_step']:.0f} bytes a step; raw 7082); "
        f"peak after loading the dataset {figures['dataset_peak_gib']:.2f} GiB, so the rest of the peak is the "
        f"training step itself ({figures['batch_size']} × {figures['context_length']} stacks through the CNN, fp32)")
    # the goal: training on a 500k-step pixel dataset stays under 4 GiB (the DT paper's Atari sample size)
    result.goals.append(Goal(f"peak RSS, training on a {figures['dataset_steps']}-step Atari dataset", "< 4 GiB",
                             f"{peak / GIB:.2f} GiB", peak < 4 * GIB if figures["dataset_steps"] >= 500_000 else None))
    return result
