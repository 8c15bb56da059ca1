"""Batch sampling: seqrl's vectorised ``WindowSampler`` against the per-sample ``get_batch`` loop,
and as a fraction of one training update (seqrl's trainer, the sampling itself left out)."""

from __future__ import annotations

from benchmarks.baselines import ReferenceBatcher
from benchmarks.common import Goal, Result, Row, hopper_model, interleaved_rates, ratio, state_stats, synthetic_hopper

SAMPLING_SIZES = {
    "smoke": dict(transitions=3_000, batches=(8,), calls=3, repeats=1, update_calls=1),
    "quick": dict(transitions=200_000, batches=(64, 256), calls=20, repeats=3, update_calls=3),
    "full": dict(transitions=1_000_000, batches=(64, 256), calls=200, repeats=5, update_calls=10),
}


def update_seconds(dataset, mean, std, size: str, batch_size: int, precision: str, calls: int, threads: int) -> float:
    """Seconds of one ``Trainer.train_step`` on an already sampled batch."""
    import time

    from seqrl.config import TrainConfig
    from seqrl.data.sampling import SamplerConfig, WindowSampler
    from seqrl.training.trainer import Trainer, batch_to_tensors

    model = hopper_model(size)
    trainer = Trainer(model, TrainConfig(batch_size=batch_size, precision=precision, device="cpu", num_threads=threads),
                      progress=False)
    sampler = WindowSampler(dataset, SamplerConfig(context_length=model.config.context_length), mean, std, seed=0)
    batches = [batch_to_tensors(sampler.sample(batch_size), trainer.device) for _ in range(calls + 1)]
    trainer.train_step(batches[0])
    start = time.perf_counter()
    for batch in batches[1:]:
        trainer.train_step(batch)
    return (time.perf_counter() - start) / calls


def sampling(size: str, threads: int, precision: str = "bf16") -> Result:
    import torch

    from seqrl.data.sampling import SamplerConfig, WindowSampler
    from seqrl.training.trainer import batch_to_tensors

    torch.set_num_threads(threads)
    s = SAMPLING_SIZES[size]
    dataset = synthetic_hopper(s["transitions"])
    mean, std = state_stats(dataset)
    K = hopper_model(size).config.context_length
    result = Result("sampling", f"Batch sampling time (K = {K}, {dataset.num_transitions} transitions)", size, settings=dict(s))
    worst = 0.0
    for batch_size in s["batches"]:
        sampler = WindowSampler(dataset, SamplerConfig(context_length=K, batch_size=batch_size), mean, std, seed=0)
        reference = ReferenceBatcher(dataset, mean, std, K, seed=0)
        rates = interleaved_rates({
            "reference": lambda reference=reference, batch_size=batch_size: reference.sample(batch_size),
            "seqrl": lambda sampler=sampler, batch_size=batch_size: batch_to_tensors(sampler.sample(batch_size),
                                                                                    torch.device("cpu")),
        }, calls=s["calls"], repeats=s["repeats"])
        ms = {k: 1000.0 / v for k, v in rates.items()}
        update_ms = 1000.0 * update_seconds(dataset, mean, std, size, batch_size, precision, s["update_calls"], threads)
        fraction = ms["seqrl"] / (ms["seqrl"] + update_ms)
        result.rows.append(Row(f"batch {batch_size}, reference: per-sample get_batch", ms["reference"], "ms/batch", 1.0))
        result.rows.append(Row(f"batch {batch_size}, seqrl: WindowSampler.sample + batch_to_tensors", ms["seqrl"], "ms/batch",
                               ratio(ms["reference"], ms["seqrl"]), "ratio: reference time / seqrl time"))
        result.rows.append(Row(f"batch {batch_size}, seqrl: the update it feeds ({precision} train_step)", update_ms, "ms/step"))
        result.goals.append(Goal(f"batch sampling, batch {batch_size}", "< 2% of a training step",
                                 f"{100 * fraction:.2f}% of a {precision} step ({ms['seqrl']:.2f} of {ms['seqrl'] + update_ms:.1f} ms)",
                                 fraction < 0.02 if size != "smoke" else None))
        worst = max(worst, fraction)
    if worst < 0.02:
        result.notes.append(f"No prefetch thread: sampling is at most {100 * worst:.2f}% of a step here, "
                            "all that overlapping it with the update could save.")
    else:
        result.notes.append(f"Sampling reaches {100 * worst:.1f}% of a step: a prefetch thread would pay here.")
    return result
