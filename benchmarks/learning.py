"""learning: the normalized score the DT reaches after a fixed short budget, over several seeds.

Speed benchmarks cannot see a change that makes the model learn less per update; this one can.
The setting is the one where seqrl's DT was found to learn far less than CORL's DT
(corl-team/CORL, algorithms/offline/dt.py) from the same data: hopper-medium-v5 made from the
shipped policy, the DT paper's gym model and optimiser, 6000 updates of which 1000 warm up, fp32,
one torch thread per run, then 50 episodes at each of the DT paper's targets (3600, 1800) with the
same episode seeds for every run. The goal is the reference's level measured there.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.common import Goal, Result, Row

LEARNING_SIZES = {
    "smoke": dict(transitions=2_000, steps=3, warmup=1, episodes=2, max_len=20, tiny=True, arms={"default": (0,)}),
    "quick": dict(transitions=50_000, steps=500, warmup=100, episodes=5, max_len=1000, tiny=False,
                  arms={"default": (0, 1)}),
    "full": dict(transitions=1_000_000, steps=6_000, warmup=1_000, episodes=50, max_len=1000, tiny=False,
                 arms={"default": (0, 1, 2), "original initialisation": (0,)}),
}
ARM_OVERRIDES = {"default": [], "original initialisation": ["model.weight_init=original"]}
TARGETS = (3600.0, 1800.0)
# CORL's DT on this data and budget, mean normalized score of seeds 0 and 1 at each target
# (measured beside seqrl on this machine when the learning gap was found)
REFERENCE_LEVEL = {3600.0: 72.3, 1800.0: 64.3}


def _train_one(arm: str, seed: int, size: str, dataset_path: str, run_dir: str) -> dict:
    """One run (in its own process): train, evaluate; normalized scores by target and the last loss."""
    import json
    from pathlib import Path

    from seqrl import api
    from seqrl.config import load_config
    from seqrl.data.formats import load_dataset

    s = LEARNING_SIZES[size]
    overrides = [f"train.seed={seed}", f"train.steps={s['steps']}", f"train.warmup_steps={s['warmup']}",
                 "train.num_threads=1", "train.device=cpu", "train.precision=fp32", f"train.checkpoint_every={s['steps']}",
                 f"eval.episodes={s['episodes']}", f"eval.max_episode_len={s['max_len']}",
                 f"eval.target_returns={list(TARGETS)}", "data.dataset=unused", *ARM_OVERRIDES[arm]]
    if s["tiny"]:
        overrides += ["model.embed_dim=16", "model.n_layer=1", "model.context_length=5"]
    start = time.perf_counter()
    trained = api.train(load_config(None, overrides), run_dir=run_dir, progress=False, dataset=load_dataset(dataset_path))
    rows = [json.loads(line) for line in (Path(run_dir) / "metrics.jsonl").read_text().splitlines()]
    losses = [r["action_loss"] for r in rows if r.get("kind") == "train" and "action_loss" in r]
    scores = {float(sm["target_return"]): (sm["normalized_mean"], sm["normalized_std"]) for sm in trained.final.summaries}
    return {"scores": scores, "loss": float(np.mean(losses[-5:])) if losses else float("nan"),
            "seconds": time.perf_counter() - start}


def learning(size: str, threads: int, dataset_spec: str | None = None) -> Result:
    import multiprocessing
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    from benchmarks.training import _quality_dataset

    s = LEARNING_SIZES[size]
    settings = {k: v for k, v in s.items() if k != "arms"}
    settings["arms"] = {arm: list(seeds) for arm, seeds in s["arms"].items()}
    result = Result("learning", "DT learning: normalized score after a short fixed budget, several seeds "
                    "(hopper-medium-v5, 6000 updates)", size, settings=settings)
    workers = max(1, min(threads, 2))
    with tempfile.TemporaryDirectory(prefix="seqrl-learning-") as tmp:
        dataset_path = _quality_dataset(dataset_spec, s["transitions"], tmp)
        jobs = [(arm, seed) for arm, seeds in s["arms"].items() for seed in seeds]
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {job: pool.submit(_train_one, *job, size, dataset_path, f"{tmp}/{job[0]}-{job[1]}".replace(" ", "_"))
                       for job in jobs}
            runs = {job: f.result() for job, f in futures.items()}
    result.settings["workers"] = workers
    for arm, seeds in s["arms"].items():
        for target in TARGETS:
            means = [runs[(arm, seed)]["scores"][target][0] for seed in seeds]
            per_seed = ", ".join(f"seed {seed}: {m:.1f}" for seed, m in zip(seeds, means))
            spread = f"std across seeds {np.std(means):.1f}; " if len(means) > 1 else ""
            result.rows.append(Row(f"{arm}, target {target:g}: normalized score, mean of {len(seeds)} seed(s)",
                                   float(np.mean(means)), "score", None, spread + per_seed))
        losses = [runs[(arm, seed)]["loss"] for seed in seeds]
        result.rows.append(Row(f"{arm}: action loss, last 500 updates", float(np.mean(losses)), "MSE", None,
                               ", ".join(f"seed {seed}: {v:.4f}" for seed, v in zip(seeds, losses))))
    for (arm, seed), run in runs.items():
        result.notes.append(f"{arm}, seed {seed}: {run['seconds']:.0f} s ({workers} runs side by side, one thread each)")
    default_seeds = s["arms"]["default"]
    for target in TARGETS:
        mean = float(np.mean([runs[("default", seed)]["scores"][target][0] for seed in default_seeds]))
        result.goals.append(Goal(f"DT normalized score after 6000 updates, target {target:g}",
                                 f"≥ {REFERENCE_LEVEL[target]} (CORL's DT, same data and budget)",
                                 f"{mean:.1f} (mean of {len(default_seeds)} seeds)",
                                 mean >= REFERENCE_LEVEL[target] if size == "full" else None))
    return result
