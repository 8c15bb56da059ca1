"""SAC env-steps/s: seqrl's JAX SAC against Stable-Baselines3's SAC at the same settings.

Hopper-v5, 256x256 networks, batch 256, one gradient update per environment step, learning rate
3e-4, automatic entropy tuning; each in its own process with one compute thread, pinned to one
core (so neither can overlap work on a second core). Both run
``learning_starts`` random steps, then ``3 × window`` learning steps; the rate is the median over
the second and third windows (the first holds JAX's compilation and the allocators' warm-up).

    python -m benchmarks.sac seqrl --learning-starts 2000 --window 2000     # one side alone
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import Goal, Result, Row, ratio

SAC_SIZES = {
    "smoke": dict(learning_starts=50, window=10),
    "quick": dict(learning_starts=300, window=150),
    "full": dict(learning_starts=2000, window=2000),
}
ONE_THREAD = {
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


def run_seqrl(learning_starts: int, window: int) -> list[float]:
    from seqrl.behaviour.sac import SACConfig, SACRun
    from seqrl.behaviour.sac_plots import read_metrics

    total = learning_starts + 3 * window
    never = 10 * total
    cfg = SACConfig(env_id="Hopper-v5", seed=0, total_steps=total, learning_starts=learning_starts, batch_size=256,
                    hidden_sizes=(256, 256), log_every=window, eval_every=never, snapshot_every=never,
                    checkpoint_every=never)
    with tempfile.TemporaryDirectory(prefix="seqrl-sac-") as run_dir:
        SACRun(cfg, run_dir).train(progress=False)
        rows = [r for r in read_metrics(run_dir) if r["kind"] == "train"]
    # rows at learning_starts + window, + 2 windows, + 3 windows; the first also holds the compilation
    return [r["steps_per_s"] for r in rows if r["step"] > learning_starts + window]


def run_sb3(learning_starts: int, window: int) -> list[float]:
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    marks = [learning_starts + k * window for k in (1, 2, 3)]
    clock: dict[int, float] = {}

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps in marks:
                clock[self.num_timesteps] = time.perf_counter()
            return True

    env = gym.make("Hopper-v5")
    model = SAC("MlpPolicy", env, learning_rate=3e-4, buffer_size=marks[-1], learning_starts=learning_starts,
                batch_size=256, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1,
                policy_kwargs=dict(net_arch=[256, 256]), seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=marks[-1], callback=Clock())
    # the windows (learning_starts + window .. + 2 windows) and (+ 2 .. + 3 windows), as for seqrl
    return [window / (clock[b] - clock[a]) for a, b in zip(marks[:-1], marks[1:])]


def one_core() -> None:
    """Pin the calling (child) process to the last core it may run on."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})


def measure_in_subprocess(side: str, learning_starts: int, window: int) -> list[float]:
    env = {**os.environ, **ONE_THREAD}
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-m", "benchmarks.sac", side, "--learning-starts", str(learning_starts),
                          "--window", str(window)], cwd=root, env=env, capture_output=True, text=True, check=False,
                         preexec_fn=one_core)
    if out.returncode != 0:
        raise RuntimeError(f"SAC benchmark ({side}) failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def sac(size: str, threads: int) -> Result:
    s = SAC_SIZES[size]
    result = Result("sac", "SAC env-steps/s after learning starts (Hopper-v5, 256x256, batch 256, 1 update/step, 1 thread)",
                    size, settings=dict(s))
    rates = {}
    for side, label in (("sb3", "reference: Stable-Baselines3 SAC (PyTorch)"), ("seqrl", "seqrl: JAX SAC, one jit call per step")):
        rates[side] = statistics.median(measure_in_subprocess(side, s["learning_starts"], s["window"]))
        result.rows.append(Row(label, rates[side], "env-steps/s", ratio(rates[side], rates["sb3"])))
    speedup = rates["seqrl"] / rates["sb3"]
    result.goals.append(Goal("SAC env-steps/s", "≥ 2× Stable-Baselines3 SAC at the same settings", f"{speedup:.2f}×",
                             speedup >= 2 if size != "smoke" else None))
    learning_curves(result)
    return result


# Stable-Baselines3 SAC after 1M steps, rl-zoo3 benchmark (v3 environments), as reference-facts.md
# gives them; the SAC paper's figures for comparison
SB3_AT_1M = {"Hopper": "2326 ± 1130", "HalfCheetah": "9535", "Walker2d": "3863"}
SAC_PAPER_AT_1M = {"Hopper": "about 3250", "HalfCheetah": "about 11250", "Walker2d": "about 4800"}
PACKS = Path(__file__).resolve().parents[1] / "training" / "sac"


def learning_curves(result: Result) -> None:
    """Rows from the committed SAC runs (training/sac/*/evaluations.jsonl): evaluation return at 100k,
    500k and 1M steps, beside the published Stable-Baselines3 result at 1M: the speed-up is only
    worth having if the runs learn as well."""
    for env, sb3 in SB3_AT_1M.items():
        metrics = PACKS / f"{env}-v5_seed0" / "evaluations.jsonl"
        if not metrics.exists():
            continue
        evals = {r["step"]: r["return_mean"] for r in map(json.loads, metrics.read_text().splitlines()) if r["kind"] == "eval"}
        at = {step: evals[step] for step in (100_000, 500_000, 1_000_000) if step in evals}
        if 1_000_000 not in at:
            continue
        curve = ", ".join(f"{step // 1000}k: {value:.0f}" for step, value in at.items())
        result.rows.append(Row(f"learning: seqrl SAC on {env}-v5 (seed 0), evaluation return at 1M steps", at[1_000_000],
                               "return", None, f"{curve}; SB3 SAC at 1M (rl-zoo3, {env}-v3): {sb3}; SAC paper: "
                               f"{SAC_PAPER_AT_1M[env]}"))
    result.notes.append("Learning rows: the committed runs in `training/sac/` (10 evaluation episodes each, "
                        "deterministic actions), not re-run by this benchmark; SB3's figures are published ones (v3 "
                        "environments), not measured here.")


def main() -> None:
    parser = argparse.ArgumentParser(description="one side of the SAC speed benchmark; prints a JSON list of rates")
    parser.add_argument("side", choices=["seqrl", "sb3"])
    parser.add_argument("--learning-starts", type=int, default=2000)
    parser.add_argument("--window", type=int, default=2000)
    args = parser.parse_args()
    run = run_seqrl if args.side == "seqrl" else run_sb3
    print(json.dumps(run(args.learning_starts, args.window)))


if __name__ == "__main__":
    main()
