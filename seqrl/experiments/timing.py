"""How long a run takes, read from its files, and which runs fit the time left (``--finish-by``).

A machine whose run folders may not outlive a time (a session's end, a batch allocation) loses
the run in progress then. With ``--finish-by``, ``seqrl sweep`` and ``python -m research.campaign run`` start
only runs expected to end before it while there are any, and the others after them: a run that
may resume beats an idle core. A run is expected to take the median wall time of the finished
runs of its setting (the longest finished run's where its own setting has none, of those of
its number of steps where there are any, else scaled to it), less the steps behind its
checkpoint; where its sweep has no finished run, a campaign's other specs' longest committed
run, chosen the same way; with none at all, nothing says how long it takes and it starts. Each finished
run's time is scaled by how much faster it trained than this machine trains the run's config now
(``seqrl.setup.measure_train_rate``, about two seconds once per model config): the committed runs
come from other machines, and one run took 89 minutes on one and 170 on another.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

from seqrl.config import ConfigError
from seqrl.experiments.other_envs import EXTRA_EVAL_DIR
from seqrl.experiments.spec import RunPlan
from seqrl.utils.logger import read_jsonl


def training_time(train_rows: list[dict[str, Any]]) -> tuple[float, int]:
    """The seconds a run's training took and the steps they trained: each training row's steps at
    the rate it logged, over every session a resumed run ran in (done.json's seconds are the
    last one's)."""
    seconds, step, trained = 0.0, 0, 0
    for row in train_rows:
        if row.get("steps_per_s"):
            seconds += (row["step"] - step) / row["steps_per_s"]
            trained += row["step"] - step
            step = row["step"]
    return seconds, trained


def cost_seconds(train_rows: list[dict[str, Any]], evaluations: list[dict[str, Any]]) -> float:
    """The wall time a run's training and evaluations took: ``training_time`` plus each
    evaluation's seconds."""
    return training_time(train_rows)[0] + _evaluation_seconds(evaluations)


def _evaluation_seconds(evaluations: list[dict[str, Any]]) -> float:
    return sum(e.get("seconds") or 0.0 for e in evaluations)


def run_cost(run_dir: Path) -> float:
    """``cost_seconds`` of a finished run's folder: its metrics' training and evaluation rows, and
    its evaluations in other environment versions."""
    return run_cost_and_rate(run_dir)[0]


def train_rate(run_dir: Path) -> float | None:
    """The steps/s a finished run trained at over all its training rows: its steps over their
    seconds (a run resumed with two threads after one logs two rates, and their median would
    weigh the short part as much as the long); None if they logged none."""
    return run_cost_and_rate(run_dir)[1]


def run_cost_and_rate(run_dir: Path) -> tuple[float, float | None]:
    """``run_cost`` and ``train_rate`` from one read of the run's metrics."""
    rows = read_jsonl(run_dir / "metrics.jsonl")
    train = [r for r in rows if r.get("kind") == "train"]
    elsewhere = [json.loads(path.read_text()) for path in sorted((run_dir / EXTRA_EVAL_DIR).glob("*.json"))]
    seconds, trained = training_time(train)
    evaluated = _evaluation_seconds([r for r in rows if r.get("kind") == "eval"] + elsewhere)
    return seconds + evaluated, trained / seconds if seconds else None


def step_arithmetic(config: dict[str, Any]) -> float | None:
    """The multiply-adds of one training step's transformer blocks, forward (backward about twice
    that): batch x T tokens x layers x (12 d^2 + 2 T d), with T = 3K tokens and d the embedding
    size: the blocks' projections (4 d^2 in attention, 8 d^2 in the MLP) and attention's scores and
    mixing. How a model or batch change scales a step's work on any machine (small models take
    longer than this says: their steps are not all arithmetic); None for a config without these keys."""
    model, train = config.get("model") or {}, config.get("train") or {}
    try:
        d, layers, k, batch = (int(model["embed_dim"]), int(model["n_layer"]), int(model["context_length"]),
                               int(train["batch_size"]))
    except (KeyError, TypeError, ValueError):
        return None
    tokens = 3 * k
    return float(batch * tokens * layers * (12 * d * d + 2 * tokens * d))


def progress(rows: list[dict[str, Any]], steps: int | None) -> str:
    """A running run's progress from its last training ``rows``: "at step N of M, about X min of
    training left at R steps/s". R is the median pace of those rows (one row's pace follows
    whatever else the machine ran then); its evaluations come on top."""
    step = int(rows[-1]["step"])
    rates = [row["steps_per_s"] for row in rows if row.get("steps_per_s")]
    if not steps:
        return f"at step {step}"
    if not rates or step >= steps:
        return f"at step {step} of {steps}"
    rate = statistics.median(rates)
    return f"at step {step} of {steps}, about {(steps - step) / rate / 60:.0f} min of training left at {rate:.3g} steps/s"


def rate_here(plan: RunPlan, cache: dict[str, float | None]) -> float | None:
    """``measure_train_rate`` of a DT plan's config, measured once per model and training
    settings (the seed and the number of steps aside) into ``cache``; None for other kinds of run."""
    if plan.kind != "dt":
        return None
    train = {k: v for k, v in plan.config.get("train", {}).items() if k not in ("seed", "steps")}
    key = json.dumps({"model": plan.config.get("model"), "train": train}, sort_keys=True)
    if key not in cache:
        from seqrl.experiments.spec import config_from_dict
        from seqrl.setup import measure_train_rate  # torch: not at `seqrl --help`

        cache[key] = measure_train_rate(config_from_dict(plan.kind, plan.config))
    return cache[key]


def checkpoint_step(run_dir: Path) -> int:
    """The step of a run folder's latest complete training checkpoint; 0 if it has none (or its
    pointer is corrupt, which the trainer refuses to resume from)."""
    from seqrl.training.checkpoint import CheckpointError, latest_training_checkpoint  # torch: not at `seqrl --help`

    try:
        folder = latest_training_checkpoint(run_dir / "checkpoints")
    except CheckpointError:
        return 0
    return 0 if folder is None else int(folder.name.removeprefix("step_"))


def expected_seconds(plan: RunPlan, finished: list[tuple[RunPlan, Path]],
                     elsewhere: list[tuple[RunPlan, Path]] = (), rate: float | None = None) -> float | None:
    """How long ``plan`` should take from its start: the median ``run_cost`` of the ``finished``
    runs (plan, folder) of its setting; for a setting none has finished yet, the longest of them
    all (a longer context or a bigger model takes longer: better to wait behind runs known to fit
    than to be cut off); where its sweep has none, the longest of the runs finished ``elsewhere``
    (a campaign's other specs: a study not begun yet is no shorter than the ones running); None
    where there are none at all. ``rate``: the steps/s ``plan`` trains at here; each run's cost is
    then scaled by its own ``train_rate`` over it (training and evaluation alike). The longest is
    taken over the runs of the same training steps where there are any, else over all of them,
    each scaled to ``plan``'s steps (its time times ``plan``'s steps over its own)."""
    def cost(other: RunPlan, folder: Path) -> float:
        seconds, rate_then = run_cost_and_rate(folder)
        seconds = seconds * rate_then / rate if rate and rate_then else seconds
        return seconds * plan.train_steps / other.train_steps if plan.train_steps and other.train_steps else seconds

    same_setting = [cost(other, folder) for other, folder in finished if other.setting == plan.setting]
    if same_setting:
        return statistics.median(same_setting)
    others = list(finished or elsewhere)
    # like for like where there are any: a run of the same steps also evaluates about as often
    # (the calibration's 50k-step runs evaluated ten times, and said 273 minutes for a 20k-step
    # run where the 20k-step runs beside it took 140)
    alike = [(other, folder) for other, folder in others if other.train_steps == plan.train_steps]
    return max((cost(other, folder) for other, folder in alike or others), default=None)


def finish_by_deferral(finished: Callable[[], list[tuple[RunPlan, Path]]], run_dir_of: Callable[[RunPlan], Path],
                       finish_by: datetime, now: Callable[[], datetime] = datetime.now,
                       elsewhere: Callable[[], list[tuple[RunPlan, Path]]] = list,
                       rate: Callable[[RunPlan], float | None] = lambda plan: None) -> Callable[[RunPlan], str | None]:
    """A sweep's ``defer``: why ``plan`` should wait (``expected_seconds`` of the runs ``finished()``
    and ``elsewhere()`` list at the steps/s ``rate(plan)`` says this machine trains it at, less its
    checkpoint's share of its steps, is more than the time left before ``finish_by``), or None to
    start it now."""
    def reason(plan: RunPlan) -> str | None:
        done, here = finished(), rate(plan)
        expected = expected_seconds(plan, done, () if done else elsewhere(), here)
        if expected is None:
            return None
        steps = plan.train_steps
        if steps:
            expected *= 1 - min(checkpoint_step(run_dir_of(plan)), steps) / steps
        left = (finish_by - now()).total_seconds()
        if expected <= left:
            return None
        pace = f" at the {here:.3g} steps/s it trains at here" if here else ""
        return (f"expected to take {expected / 60:.0f} min{pace}, {max(left, 0) / 60:.0f} min left before "
                f"--finish-by {finish_by:%Y-%m-%d %H:%M}: runs once nothing else fits")
    return reason


def parse_finish_by(text: str, now: datetime | None = None) -> datetime:
    """``--finish-by``: ``HH:MM`` (the next such time: today, or tomorrow if it has passed) or
    ``YYYY-MM-DDTHH:MM``, in local time."""
    now = now or datetime.now()
    try:
        if "T" in text or "-" in text:
            return datetime.fromisoformat(text)
        clock = datetime.strptime(text, "%H:%M")
    except ValueError:
        raise ConfigError(f"--finish-by {text}: not a time (HH:MM, or YYYY-MM-DDTHH:MM)") from None
    at = now.replace(hour=clock.hour, minute=clock.minute, second=0, microsecond=0)
    return at if at > now else at + timedelta(days=1)
