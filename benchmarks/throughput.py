"""campaign-throughput: how the results campaign should use the two cores.

The campaign trains many independent DT runs. Two ways to spend two cores on two runs: both at
once with one torch thread each, or one after the other with two threads each. This benchmark
times both on the campaign's workload (the DT paper's gym config on hopper-medium-v5, bf16
autocast, then an evaluation of every target) and reports finished runs per hour; the campaign
runs the faster way (``python -m research.campaign run --workers``, ``train.num_threads``).
"""

from __future__ import annotations

import multiprocessing
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

from benchmarks.common import Goal, Result, Row

THROUGHPUT_SIZES = {
    "smoke": dict(transitions=2_000, steps=4, episodes=1, max_len=10, tiny=True),
    "quick": dict(transitions=50_000, steps=300, episodes=2, max_len=1000, tiny=False),
    "full": dict(transitions=1_000_000, steps=2_000, episodes=10, max_len=1000, tiny=False),
}


def _run(seed: int, threads: int, size: str, dataset: str, run_dir: str) -> float:
    """One campaign-like run in its own process; its wall seconds."""
    from seqrl import api
    from seqrl.config import load_config
    from seqrl.data.formats import load_dataset

    s = THROUGHPUT_SIZES[size]
    overrides = [f"train.seed={seed}", f"train.steps={s['steps']}", f"train.warmup_steps={max(1, s['steps'] // 10)}",
                 f"train.num_threads={threads}", "train.device=cpu", "train.precision=bf16",
                 f"train.checkpoint_every={s['steps']}", f"eval.episodes={s['episodes']}",
                 f"eval.max_episode_steps={s['max_len']}", "data.dataset=unused"]
    if s["tiny"]:
        overrides += ["model.embed_dim=16", "model.n_layer=1", "model.context_length=5"]
    start = time.perf_counter()
    api.train(load_config(None, overrides), run_dir=run_dir, progress=False, dataset=load_dataset(dataset))
    return time.perf_counter() - start


def campaign_throughput(size: str, threads: int, dataset_spec: str | None = None) -> Result:
    from benchmarks.training import _quality_dataset
    from seqrl.data.formats import dataset_exists

    s = THROUGHPUT_SIZES[size]
    result = Result("campaign-throughput", "Campaign throughput: two DT runs side by side with one thread each, or "
                    "one after the other with two threads each (hopper-medium-v5, bf16)", size, settings=dict(s))
    spawn = multiprocessing.get_context("spawn")
    if dataset_spec is None and size == "full" and dataset_exists("hopper-medium-v5"):
        dataset_spec = "hopper-medium-v5"  # the local store's: the same kind of data, without making it again
    result.settings["dataset"] = dataset_spec or f"hopper-medium-v5 made here ({s['transitions']} transitions)"
    with tempfile.TemporaryDirectory(prefix="seqrl-throughput-") as tmp:
        dataset = _quality_dataset(dataset_spec, s["transitions"], tmp)
        start = time.perf_counter()
        with ProcessPoolExecutor(2, mp_context=spawn) as pool:
            side = [pool.submit(_run, seed, 1, size, dataset, f"{tmp}/side-{seed}") for seed in (0, 1)]
            side_seconds = [f.result() for f in side]
        side_wall = time.perf_counter() - start
        start = time.perf_counter()
        with ProcessPoolExecutor(1, mp_context=spawn) as pool:
            serial_seconds = [pool.submit(_run, seed, 2, size, dataset, f"{tmp}/serial-{seed}").result() for seed in (0, 1)]
        serial_wall = time.perf_counter() - start
    per_hour = {"side": 2 * 3600 / side_wall, "serial": 2 * 3600 / serial_wall}
    result.rows.append(Row("reference: one run at a time, two torch threads", per_hour["serial"], "runs/hour", 1.0,
                           ", ".join(f"{t:.0f} s" for t in serial_seconds)))
    result.rows.append(Row("two runs side by side, one torch thread each", per_hour["side"], "runs/hour",
                           per_hour["side"] / per_hour["serial"], ", ".join(f"{t:.0f} s" for t in side_seconds)))
    faster = "side by side (--workers 2, train.num_threads=1)" if per_hour["side"] >= per_hour["serial"] else \
        "one at a time (--workers 1, train.num_threads=2)"
    result.goals.append(Goal("the campaign's way to use two cores", "the one with more finished runs per hour",
                             f"{faster}: {max(per_hour.values()):.1f} runs/hour against {min(per_hour.values()):.1f}", None))
    return result
