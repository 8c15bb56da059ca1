"""DT training: steps/s against the reference step, and whether bf16 keeps the results.

``train_speed``: one training step (batch sampling included) of the DT paper's gym model at batch
64 and 256; the reference (fp32, eager, per-sample ``get_batch``) against seqrl's trainer in fp32
and bf16 autocast, eager and ``torch.compile``d. The variants' timing blocks alternate.

``bf16_quality``: trains the same model on a real dataset twice, fp32 and bf16, same seeds, and
evaluates both on the same episode seeds: bf16 is only worth its speed if the returns agree.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.baselines import ReferenceBatcher, ReferenceTrainer
from benchmarks.common import Goal, Result, Row, hopper_model, interleaved_rates, ratio, state_stats, synthetic_hopper

TRAIN_SIZES = {
    # transitions, batch sizes, steps per timing block, blocks, warm-up steps, torch.compile variants
    "smoke": dict(transitions=3_000, batches=(8,), calls=2, repeats=1, warmup=1, compile=False),
    "quick": dict(transitions=200_000, batches=(64, 256), calls=3, repeats=2, warmup=1, compile=False),
    "full": dict(transitions=1_000_000, batches=(64, 256), calls=20, repeats=5, warmup=5, compile=True),
}


def seqrl_step(dataset, mean, std, size: str, batch_size: int, precision: str, compile: bool, threads: int):
    """One step as ``Trainer.fit`` takes it: sample, convert, update."""
    from seqrl.config import TrainConfig
    from seqrl.data.sampling import SamplerConfig, WindowSampler
    from seqrl.training.trainer import Trainer, batch_to_tensors

    model = hopper_model(size)
    config = TrainConfig(batch_size=batch_size, precision=precision, compile=compile, device="cpu",
                         num_threads=threads, warmup_steps=10_000)
    trainer = Trainer(model, config, progress=False)
    sampler = WindowSampler(dataset, SamplerConfig(context_length=model.config.context_length, batch_size=batch_size),
                            mean, std, seed=0)

    def step():
        trainer.train_step(batch_to_tensors(sampler.sample(batch_size), trainer.device))

    return step


def reference_step(dataset, mean, std, size: str, batch_size: int):
    # the DT code's model computes next-state and return predictions in every forward as well
    model = hopper_model(size, predict_state=True, predict_return=True)
    batcher = ReferenceBatcher(dataset, mean, std, model.config.context_length, seed=0)
    return ReferenceTrainer(model, batcher, batch_size=batch_size).train_step


def train_speed(size: str, threads: int) -> Result:
    import torch

    torch.set_num_threads(threads)
    s = TRAIN_SIZES[size]
    dataset = synthetic_hopper(s["transitions"])
    mean, std = state_stats(dataset)
    result = Result("train-speed", "DT training steps/s (paper model: embedding 128, 3 layers, 1 head, K = 20)", size,
                    settings={k: v for k, v in s.items()})
    for batch_size in s["batches"]:
        variants = {"reference: fp32 eager, per-sample get_batch": reference_step(dataset, mean, std, size, batch_size)}
        for precision in ("fp32", "bf16"):
            for compile in (False, True) if s["compile"] else (False,):
                label = f"seqrl: {precision} {'torch.compile' if compile else 'eager'}"
                step = seqrl_step(dataset, mean, std, size, batch_size, precision, compile, threads)
                if compile:
                    seconds = first_call_seconds(step)
                    result.notes.append(f"batch {batch_size}, {label}: first step (compilation) took {seconds:.0f} s")
                variants[label] = step
        rates = interleaved_rates(variants, calls=s["calls"], repeats=s["repeats"], warmup=s["warmup"])
        baseline = rates["reference: fp32 eager, per-sample get_batch"]
        for label, rate in rates.items():
            result.rows.append(Row(f"batch {batch_size}, {label}", rate, "steps/s", ratio(rate, baseline)))
        best_label = max((k for k in rates if k.startswith("seqrl")), key=rates.get)
        result.goals.append(Goal(
            f"DT train steps/s, batch {batch_size}" + (" (paper config)" if batch_size == 64 else ""),
            "≥ 2.5× the fp32 eager baseline" if batch_size == 64 else "(no goal; reported)",
            f"{rates[best_label] / baseline:.2f}× ({best_label}, {rates[best_label]:.2f} vs {baseline:.2f} steps/s)",
            rates[best_label] / baseline >= 2.5 if batch_size == 64 and size != "smoke" else None,
        ))
    if not s["compile"]:
        result.notes.append("torch.compile variants run at the full size only (each compilation takes minutes here).")
    result.notes.append("bf16 changes the numerics: `--only bf16-quality` checks that it reaches the fp32 returns.")
    return result


def first_call_seconds(step) -> float:
    start = time.perf_counter()
    step()
    return time.perf_counter() - start


# ----------------------------------------------------------------------------------------------
# bf16 quality: the same training in fp32 and bf16 on a real dataset

QUALITY_SIZES = {
    "smoke": dict(transitions=2_000, steps=3, warmup=1, episodes=2, max_len=20, tiny=True),
    "quick": dict(transitions=50_000, steps=500, warmup=100, episodes=5, max_len=1000, tiny=False),
    # 10k steps, a tenth of the paper's 100k (warm-up scaled alike), so that both trainings fit in
    # about half an hour on one core each: the check compares the precisions at equal steps, not
    # with the paper's final score (DT reaches about 40 normalized here, against 67.6 at 100k)
    "full": dict(transitions=1_000_000, steps=10_000, warmup=2_500, episodes=50, max_len=1000, tiny=False),
}
QUALITY_TARGETS = "[3600,1800]"  # the DT paper's Hopper targets


def _train_at(precision: str, size: str, threads: int, dataset_path: str, run_dir: str) -> tuple[dict, float]:
    """One side of the quality check (runs in its own process): train, evaluate; summaries by target."""
    from seqrl import api
    from seqrl.config import load_config
    from seqrl.data.formats import load_dataset

    s = QUALITY_SIZES[size]
    overrides = [f"train.precision={precision}", f"train.steps={s['steps']}", f"train.warmup_steps={s['warmup']}",
                 f"train.num_threads={threads}", "train.device=cpu", f"train.checkpoint_every={s['steps']}",
                 f"eval.episodes={s['episodes']}", f"eval.max_episode_steps={s['max_len']}",
                 f"eval.target_returns={QUALITY_TARGETS}", "data.dataset=unused"]
    if s["tiny"]:
        overrides += ["model.embed_dim=16", "model.n_layer=1", "model.context_length=5"]
    start = time.perf_counter()
    trained = api.train(load_config(None, overrides), run_dir=run_dir, progress=False,
                        dataset=load_dataset(dataset_path))
    return {sm["target_return"]: sm for sm in trained.final.summaries}, time.perf_counter() - start


def _evaluate_at(precision: str, size: str, threads: int, run_dir: str) -> dict:
    """The fp32-trained model evaluated with ``precision`` inference, on the same episode seeds."""
    import json

    import torch

    from seqrl import api

    torch.set_num_threads(threads)
    s = QUALITY_SIZES[size]
    result = api.evaluate_checkpoint(run_dir, target_returns=tuple(json.loads(QUALITY_TARGETS)),
                                     episodes=s["episodes"], max_episode_steps=s["max_len"], device="cpu",
                                     precision=precision)
    return {sm["target_return"]: sm for sm in result.summaries}


def _agreement_rows(result: Result, label: str, reference: dict, other: dict, episodes: int) -> bool:
    """Rows comparing ``other`` with the fp32 ``reference``, per target; True when all agree."""
    all_within = True
    for target, fp32 in reference.items():
        sm = other[target]
        key = "normalized" if fp32["normalized_mean"] is not None else "return"
        m32, m = fp32[f"{key}_mean"], sm[f"{key}_mean"]
        se = np.sqrt((fp32[f"{key}_std"] ** 2 + sm[f"{key}_std"] ** 2) / episodes)
        tolerance = max(2 * se, 1.0)
        within = abs(m - m32) <= tolerance
        all_within &= bool(within)
        result.rows.append(Row(f"target {target:g}, {label} {key} score", m, "mean", None,
                               f"std {sm[f'{key}_std']:.1f}; |Δ| = {abs(m - m32):.1f}, tolerance max(2·SE, 1) = "
                               f"{tolerance:.1f}: " + ("within noise" if within else "OUTSIDE the tolerance")))
    return all_within


def bf16_quality(size: str, threads: int, dataset_spec: str | None = None) -> Result:
    """fp32 and bf16 training with the same seed, each evaluated on the same episode seeds, and the
    fp32-trained model evaluated again with bf16 inference.

    The two trainings run side by side, each in its own process with ``threads // 2`` torch
    threads (at least one). The tolerance: the difference of the two normalized-score means is
    within twice its standard error (two independent samples of ``episodes`` episodes each, about
    a 95% band), or within one normalized point (returns: one unit) where the episodes barely vary."""
    import multiprocessing
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    from seqrl.data.formats import load_dataset

    s = QUALITY_SIZES[size]
    result = Result("bf16-quality", "bf16 vs fp32: same seeds, evaluation returns (bf16 training with bf16 "
                    "inference; bf16 inference of the fp32 model)", size, settings=dict(s))
    side_threads = max(1, threads // 2)
    with tempfile.TemporaryDirectory(prefix="seqrl-bf16-") as tmp:
        dataset_path = _quality_dataset(dataset_spec, s["transitions"], tmp)
        dataset = load_dataset(dataset_path)
        result.settings["dataset"] = f"{dataset.name} ({dataset.num_transitions} transitions, {dataset.num_episodes} episodes)"
        del dataset  # each side loads its own copy
        result.settings["threads_per_side"] = side_threads
        with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {p: pool.submit(_train_at, p, size, side_threads, dataset_path, f"{tmp}/{p}")
                       for p in ("fp32", "bf16")}
            trained = {p: f.result() for p, f in futures.items()}
            bf16_inference = pool.submit(_evaluate_at, "bf16", size, threads, f"{tmp}/fp32").result()
        for precision, (_, seconds) in trained.items():
            result.notes.append(f"{precision}: {s['steps']} steps and the evaluation took {seconds:.0f} s "
                                f"({side_threads} torch thread(s), the other training beside it)")
        reference = trained["fp32"][0]
        for target, fp32 in reference.items():
            key = "normalized" if fp32["normalized_mean"] is not None else "return"
            result.rows.append(Row(f"target {target:g}, fp32 {key} score", fp32[f"{key}_mean"], "mean", None,
                                   f"std {fp32[f'{key}_std']:.1f}"))
        training_ok = _agreement_rows(result, "bf16 training (bf16 inference)", reference, trained["bf16"][0], s["episodes"])
        inference_ok = _agreement_rows(result, "fp32 model, bf16 inference", reference, bf16_inference, s["episodes"])
        judged = size == "full"
        result.goals.append(Goal("bf16 training keeps the evaluation return",
                                 "|Δ mean| ≤ max(2 standard errors, 1 point), every target",
                                 "within" if training_ok else "outside", training_ok if judged else None))
        result.goals.append(Goal("bf16 inference keeps the evaluation return (fp32-trained model)",
                                 "|Δ mean| ≤ max(2 standard errors, 1 point), every target",
                                 "within" if inference_ok else "outside", inference_ok if judged else None))
    return result


def _quality_dataset(spec: str | None, transitions: int, tmp: str) -> str:
    """What to train on, as ``load_dataset`` takes it: ``spec`` if given, else hopper-medium-v5 made
    from the shipped policy (in a temporary Minari store, so the user's store is left alone)."""
    import os

    if spec:
        return spec
    from seqrl.collection.datasets import make_dataset

    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = f"{tmp}/minari"
    try:
        return str(make_dataset("hopper-medium-v5", transitions=transitions, progress=False))
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH")
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous
