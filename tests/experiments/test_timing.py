"""How long a run takes, from its files, and which runs fit the time left (--finish-by)."""

import json
from datetime import datetime, timedelta

import pytest

from seqrl.config import ConfigError
from seqrl.experiments import timing
from seqrl.experiments.spec import expand, load_spec


def finished_run(folder, rates, eval_seconds, elsewhere_seconds=()):
    """A finished run's files: 1000 steps per training row at each rate, its evaluations' seconds."""
    folder.mkdir(parents=True)
    rows = [{"kind": "train", "step": 1000 * (i + 1), "steps_per_s": rate} for i, rate in enumerate(rates)]
    rows += [{"kind": "eval", "step": 1000 * len(rates), "seconds": s} for s in eval_seconds]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    for i, seconds in enumerate(elsewhere_seconds):
        (folder / "eval_envs").mkdir(exist_ok=True)
        (folder / "eval_envs" / f"Env{i}-v4.json").write_text(json.dumps({"seconds": seconds}))
    return folder


def test_a_runs_cost_counts_every_session_it_ran_in(tmp_path):
    # 1000 steps at 1 step/s, then 1000 at 0.5 (a resumed run's rows: another session's rate),
    # evaluations of 60 and 540 s, one in another version of 1000 s: 1000 + 2000 + 600 + 1000 s
    assert timing.run_cost(finished_run(tmp_path / "run", [1.0, 0.5], [60.0, 540.0], [1000.0])) == 4600.0


def plans_of(settings, seeds, steps=20):
    return expand(load_spec({"name": "s", "settings": [{"name": n} for n in settings], "seeds": seeds,
                             "base": {"train": {"steps": steps}}}))


def write_checkpoint(run_dir, step):
    folder = run_dir / "checkpoints" / f"step_{step:08d}"
    folder.mkdir(parents=True)
    for name in ("model.safetensors", "model.json", "trainer.safetensors", "trainer.json"):
        (folder / name).write_text("{}")
    (folder.parent / "latest.json").write_text(json.dumps({"step": step, "folder": folder.name}))


def test_expected_time_is_the_median_of_its_settings_finished_runs_else_the_longest_run(tmp_path):
    """The longest, not the median of all: hopper's K = 30 context-length runs had none finished
    and took 50 minutes, where the median of the finished K = 10 and 20 runs said 20."""
    a0, a1, a2, b0, b1 = plans_of(["a", "b"], [0, 1, 2])[:5]
    assert timing.expected_seconds(a2, []) is None
    finished = [(a0, finished_run(tmp_path / "a0", [1.0], [0.0])),  # 1000 s
                (a1, finished_run(tmp_path / "a1", [0.5], [0.0])),  # 2000 s
                (b0, finished_run(tmp_path / "b0", [0.1], [0.0]))]  # 10000 s
    assert timing.expected_seconds(a2, finished) == 1500.0  # a's own: the median of 1000 and 2000
    assert timing.expected_seconds(b1, finished) == 10000.0
    c0 = plans_of(["c"], [0])[0]
    assert timing.expected_seconds(c0, finished) == 10000.0  # no c yet: the longest
    elsewhere = [(b0, tmp_path / "b0"), (b1, finished_run(tmp_path / "b1", [0.05], [0.0]))]  # 10000 and 20000 s
    assert timing.expected_seconds(c0, [], elsewhere) == 20000.0  # none of its sweep: the longest elsewhere
    assert timing.expected_seconds(a2, finished, elsewhere) == 1500.0  # its own sweep's runs first
    assert timing.expected_seconds(c0, finished, elsewhere) == 10000.0


def test_a_run_waits_when_it_would_end_after_finish_by(tmp_path):
    """A run of an hour waits with 30 minutes left and starts with 60; one half-way (its
    checkpoint at half its steps) needs half the time; with nothing finished, every run starts."""
    a0, a1 = plans_of(["a"], [0, 1])
    finished = [(a0, finished_run(tmp_path / "a0", [1000 / 3599], [1.0]))]  # 3599 + 1 s
    at = datetime(2026, 12, 22, 12, 30)

    def reason(minutes_left, done=finished):
        return timing.finish_by_deferral(lambda: done, lambda plan: tmp_path / "runs" / plan.name, at,
                                         now=lambda: at - timedelta(minutes=minutes_left))(a1)

    assert reason(30) == "expected to take 60 min, 30 min left before --finish-by 2026-12-22 12:30: runs once nothing else fits"
    assert reason(-5).startswith("expected to take 60 min, 0 min left")  # past it: the same, never a negative time
    assert reason(60) is None and reason(90) is None
    assert reason(30, done=[]) is None
    write_checkpoint(tmp_path / "runs" / a1.name, 10)  # 10 of its 20 steps done
    assert reason(30) is None and reason(29) is not None


def test_finish_by_takes_a_clock_time_or_a_date_and_names_a_bad_one():
    now = datetime(2026, 12, 22, 11, 0, 30)
    assert timing.parse_finish_by("12:30", now) == datetime(2026, 12, 22, 12, 30)
    assert timing.parse_finish_by("09:15", now) == datetime(2026, 12, 23, 9, 15)  # passed today: tomorrow's
    assert timing.parse_finish_by("2026-12-24T08:00", now) == datetime(2026, 12, 24, 8, 0)
    for bad in ("25:61", "noon", "2026-13-01T00:00"):
        with pytest.raises(ConfigError, match=rf"^--finish-by {bad}: not a time \(HH:MM, or YYYY-MM-DDTHH:MM\)$"):
            timing.parse_finish_by(bad, now)
