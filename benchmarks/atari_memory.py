"""Memory of DT training on a 500k-step Atari frame dataset (frames stored once, stacks per batch).

    nice -n 5 python benchmarks/atari_memory.py                       # the DT paper's size and batch
    nice -n 5 python benchmarks/atari_memory.py --dataset pong-ppo-replay-v5   # real frames, first 500k steps
    nice -n 5 python benchmarks/atari_memory.py --steps 50000 --batch-size 32

Takes the first ``--steps`` steps of a made Atari dataset (``--dataset``, loaded as training loads
it: frames LZ4-compressed in memory), or builds a synthetic FrameDataset of ``--steps`` 84x84
frames in episodes of ``--episode-len`` steps (``--raw-frames``: one uint8 array, as before
compression), sets it up through ``seqrl.api.build`` with atari/breakout (6 layers, 8 heads, 128,
K = 30), runs ``--updates`` training updates, and prints the resident memory after each phase and
the peak (ru_maxrss). On a GPU the activations live in GPU memory; on the CPU they add to the peak.
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import numpy as np


def rss_gib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 2**20
    return float("nan")


def peak_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def synthetic_frames(steps: int, episode_len: int, seed: int = 0, raw: bool = False):
    """Frames with a black background and a band of random pixels (Atari-like compressibility)."""
    from seqrl.data.atari import FrameDataset
    from seqrl.data.frames import CompressedFrames

    rng = np.random.default_rng(seed)
    frames = np.empty((steps, 84, 84), dtype=np.uint8) if raw else CompressedFrames((84, 84))
    for start in range(0, steps, 10_000):  # in chunks: every page touched, no full-size temporaries
        stop = min(start + 10_000, steps)
        chunk = np.zeros((stop - start, 84, 84), dtype=np.uint8)
        chunk[:, 40:44] = rng.integers(0, 256, size=(stop - start, 4, 84), dtype=np.uint8)
        if raw:
            frames[start:stop] = chunk
        else:
            frames.extend(chunk)
    terminals = np.zeros(steps, dtype=bool)
    terminals[episode_len - 1 :: episode_len] = True
    return FrameDataset(observations=frames, actions=rng.integers(0, 4, steps), rewards=rng.random(steps, dtype=np.float32),
                        terminals=terminals, timeouts=np.zeros(steps, bool), name="synthetic", env_id="ALE/Breakout-v5")


def first_steps(name: str, steps: int):
    """The dataset's first episodes, until they hold at least ``steps`` steps."""
    from seqrl.data.formats import load_dataset

    dataset = load_dataset(name)
    keep = int(np.searchsorted(np.cumsum(dataset.episode_lengths), steps, side="left")) + 1
    return dataset.select_episodes(np.arange(keep)) if keep < dataset.num_episodes else dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", help="a made Atari dataset (Minari id or name); default: synthetic frames")
    parser.add_argument("--raw-frames", action="store_true", help="synthetic frames in one uint8 array, uncompressed")
    parser.add_argument("--steps", type=int, default=500_000)
    parser.add_argument("--episode-len", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=128)
    parser.add_argument("--context-length", type=int, default=30)
    parser.add_argument("--updates", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--output", help="also write the figures to this JSON file")
    args = parser.parse_args()

    import torch

    from seqrl import api
    from seqrl.config import load_config
    from seqrl.data.atari import bytes_per_step
    from seqrl.training.trainer import Trainer, batch_to_tensors

    torch.set_num_threads(args.threads)
    figures = {"start_rss_gib": rss_gib()}
    dataset = first_steps(args.dataset, args.steps) if args.dataset else synthetic_frames(args.steps, args.episode_len, raw=args.raw_frames)
    figures["frames"] = args.dataset or ("synthetic, raw" if args.raw_frames else "synthetic, compressed")
    figures["dataset_steps"] = dataset.num_transitions
    figures["dataset_rss_gib"], figures["dataset_peak_gib"] = rss_gib(), peak_gib()
    figures["dataset_nbytes_per_step"] = dataset.nbytes() / args.steps
    config = load_config("atari/breakout",
                         [f"train.batch_size={args.batch_size}", f"model.context_length={args.context_length}",
                          f"train.num_threads={args.threads}"])
    setup = api.build(config, dataset)
    figures["built_rss_gib"], figures["built_peak_gib"] = rss_gib(), peak_gib()
    trainer = Trainer(setup.model, config.train, progress=False)
    seconds = []
    for _ in range(args.updates):
        start = time.perf_counter()
        trainer.train_step(batch_to_tensors(setup.sampler.sample(), trainer.device))
        seconds.append(time.perf_counter() - start)
    figures.update(
        trained_rss_gib=rss_gib(),
        peak_rss_gib=peak_gib(),
        steps=args.steps,
        batch_size=args.batch_size,
        context_length=args.context_length,
        seconds_per_update=float(np.median(seconds)),
        model_parameters=setup.model.num_parameters(),
        bytes_per_step_formula=bytes_per_step(),
        device=str(trainer.device),
    )
    print(json.dumps(figures, indent=2))
    if args.output:
        Path(args.output).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
