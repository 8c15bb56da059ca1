"""What every benchmark shares: sizes, the machine description, timing, and synthetic data."""

from __future__ import annotations

import dataclasses
import os
import platform
import statistics
import time
from dataclasses import dataclass, field
from typing import Any
from collections.abc import Callable

import numpy as np

SIZES = ("smoke", "quick", "full")  # smoke: seconds, for the test suite; quick: minutes; full: the real figures

# the DT paper's gym model and optimiser (reference-facts.md, "Hyperparameters")
PAPER_MODEL = dict(embed_dim=128, n_layer=3, n_head=1, context_length=20, dropout=0.1, timestep_table_size=1000)
TINY_MODEL = dict(embed_dim=16, n_layer=1, n_head=1, context_length=5, dropout=0.1, timestep_table_size=1000)
HOPPER_OBS, HOPPER_ACT = 11, 3
# Hopper never terminates early, so every episode has eval.max_episode_steps steps: both sides of an
# evaluation comparison then step exactly the same number of environment steps
FULL_LENGTH_EPISODES = {"terminate_when_unhealthy": False}


@dataclass
class Row:
    """One measured line of a benchmark's table."""

    label: str
    value: float
    unit: str
    ratio: float | None = None  # against the benchmark's baseline row (higher is better)
    note: str = ""


@dataclass
class Goal:
    """One line of the summary table: a goal of the issue and what this run measured for it."""

    figure: str
    goal: str
    measured: str
    met: bool | None  # None: not measured at a size that can tell


@dataclass
class Result:
    name: str
    title: str
    size: str
    rows: list[Row] = field(default_factory=list)
    goals: list[Goal] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    machine: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Result:
        d = dict(d)
        d["rows"] = [Row(**r) for r in d.get("rows", [])]
        d["goals"] = [Goal(**g) for g in d.get("goals", [])]
        return cls(**d)


# ----------------------------------------------------------------------------------------------
# The machine


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def cpu_flags() -> list[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return sorted(flags & {"avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile"})
    except OSError:
        pass
    return []


def load_average() -> float | None:
    try:
        return float(open("/proc/loadavg").read().split()[0])
    except OSError:
        return None


class ForeignLoad:
    """CPU time other processes used while a benchmark ran, in cores (0.0 = a quiet machine).

    The load average cannot tell: it counts the benchmark's own threads. This takes the machine's
    busy time (``/proc/stat``) and subtracts what this process and its waited-for children used.
    """

    def __init__(self) -> None:
        self.start = self._sample()

    @staticmethod
    def _busy_seconds() -> float | None:
        try:
            fields = open("/proc/stat").readline().split()[1:]
        except OSError:
            return None
        user, nice, system, idle, iowait, irq, softirq, steal = (int(v) for v in fields[:8])
        return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")

    @staticmethod
    def _sample() -> tuple[float | None, float, float]:
        t = os.times()
        return ForeignLoad._busy_seconds(), t.user + t.system + t.children_user + t.children_system, time.monotonic()

    def cores(self) -> float | None:
        busy, own, wall = self._sample()
        if busy is None or self.start[0] is None or wall <= self.start[2]:
            return None
        return max(0.0, (busy - self.start[0]) - (own - self.start[1])) / (wall - self.start[2])


def machine_info(threads: int) -> dict[str, Any]:
    import gymnasium
    import torch

    info = {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "cpu_flags": cpu_flags(),
        "threads": threads,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "load_average_start": load_average(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }
    # set on some processors; they slow numpy's BLAS (see the environment notes in BENCHMARKS.md)
    for key in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):
        if os.environ.get(key):
            info[key] = os.environ[key]
    return info


# ----------------------------------------------------------------------------------------------
# Timing


def interleaved_rates(
    variants: dict[str, Callable[[], Any]],
    units_per_call: dict[str, float] | float = 1.0,
    calls: int = 5,
    repeats: int = 3,
    warmup: int = 1,
) -> dict[str, float]:
    """Units per second of each variant: the median over ``repeats`` blocks of ``calls`` calls.

    The blocks of the variants alternate, so that a change of load on a shared machine affects
    every variant alike and the ratios between them stay meaningful.
    """
    per_call = units_per_call if isinstance(units_per_call, dict) else {k: units_per_call for k in variants}
    for fn in variants.values():
        for _ in range(warmup):
            fn()
    samples: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(repeats):
        for name, fn in variants.items():
            start = time.perf_counter()
            for _ in range(calls):
                fn()
            samples[name].append(calls * per_call[name] / (time.perf_counter() - start))
    return {k: statistics.median(v) for k, v in samples.items()}


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def ratio(value: float, baseline: float) -> float | None:
    return value / baseline if baseline > 0 else None


# ----------------------------------------------------------------------------------------------
# Data


def synthetic_hopper(transitions: int, seed: int = 0, min_len: int = 100, max_len: int = 1000):
    """A TrajectoryDataset with Hopper's shapes and episodes of 100..1000 steps.

    Speed and memory do not depend on the values, only on the shapes and the episode lengths
    (windows cut at an episode end are padded): random values keep the benchmarks free of any
    download or dataset-making step.
    """
    from seqrl.data.dataset import TrajectoryDataset

    rng = np.random.default_rng(seed)
    lengths = []
    while sum(lengths) < transitions:
        lengths.append(int(rng.integers(min_len, max_len + 1)))
    lengths[-1] -= sum(lengths) - transitions
    ends = np.cumsum(lengths) - 1
    terminals = np.zeros(transitions, dtype=bool)
    timeouts = np.zeros(transitions, dtype=bool)
    full = np.asarray(lengths) >= max_len
    terminals[ends[~full]] = True
    timeouts[ends[full]] = True
    observations = rng.standard_normal((transitions, HOPPER_OBS), dtype=np.float32)
    return TrajectoryDataset(
        observations=observations,
        actions=rng.uniform(-1, 1, (transitions, HOPPER_ACT)).astype(np.float32),
        rewards=rng.uniform(0, 4, transitions).astype(np.float32),
        terminals=terminals,
        timeouts=timeouts,
        next_observations=np.roll(observations, -1, axis=0),
        name="synthetic-hopper",
        env_id="Hopper-v5",
    )


def hopper_model(size: str, seed: int = 0, **overrides):
    """The DT paper's gym model for Hopper (a tiny one at the smoke size)."""
    import torch

    from seqrl.models.decision_transformer import DecisionTransformer, DTConfig

    shape = TINY_MODEL if size == "smoke" else PAPER_MODEL
    torch.manual_seed(seed)
    return DecisionTransformer(DTConfig(observation_shape=(HOPPER_OBS,), act_dim=HOPPER_ACT, **{**shape, **overrides}))


def state_stats(dataset) -> tuple[np.ndarray, np.ndarray]:
    from seqrl.data import transforms

    return transforms.state_statistics(dataset.observations)
