"""How long a run takes, from its files, and which runs fit the time left (--finish-by)."""

import dataclasses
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


def test_expected_time_scales_each_run_by_its_rate_over_the_rate_here(tmp_path):
    """The committed main-table runs trained at about 4.6 steps/s and took about 89
    minutes; this machine trained at 2.5, and --finish-by still expected 89 minutes."""
    a0, a1, b0 = plans_of(["a", "b"], [0, 1])[:3]
    finished = [(a0, finished_run(tmp_path / "a0", [1.0], [200.0])),  # 1000 s training at 1 step/s, 200 s evaluation
                (a1, finished_run(tmp_path / "a1", [2.0, 2.0], [0.0]))]  # 1000 s at 2 steps/s
    assert timing.train_rate(tmp_path / "a0") == 1.0 and timing.train_rate(tmp_path / "a1") == 2.0
    # at 0.5 steps/s here: a0 takes (1000 + 200) * 1 / 0.5 = 2400 s, a1 1000 * 2 / 0.5 = 4000 s
    assert timing.expected_seconds(a1, finished, rate=0.5) == 3200.0
    assert timing.expected_seconds(b0, finished, rate=4.0) == 500.0  # no b yet: the longer, a1's 1000 s at twice its pace
    assert timing.expected_seconds(a1, finished, rate=None) == 1100.0  # nothing measured here: as they took
    (tmp_path / "a1" / "metrics.jsonl").write_text(json.dumps({"kind": "eval", "step": 0, "seconds": 50.0}) + "\n")
    assert timing.train_rate(tmp_path / "a1") is None
    assert timing.expected_seconds(a1, [finished[1]], rate=0.5) == 50.0  # no rate logged: nothing to scale by


def test_a_run_that_fits_at_the_committed_pace_waits_on_a_slower_machine(tmp_path):
    a0, a1 = plans_of(["a"], [0, 1])
    finished = [(a0, finished_run(tmp_path / "a0", [1000 / 3600], [0.0]))]  # an hour at 0.278 steps/s
    at = datetime(2026, 12, 23, 22, 0)

    def reason(rate_here):
        return timing.finish_by_deferral(lambda: finished, lambda plan: tmp_path / "runs" / plan.name, at,
                                         now=lambda: at - timedelta(minutes=90), rate=lambda plan: rate_here)(a1)

    assert reason(None) is None and reason(1000 / 3600) is None
    assert reason(1000 / 7200) == ("expected to take 120 min at the 0.139 steps/s it trains at here, 90 min left "
                                   "before --finish-by 2026-12-23 22:00: runs once nothing else fits")


def test_the_rate_here_is_measured_once_per_model_and_training_settings(monkeypatch):
    import seqrl.setup

    measured = []
    monkeypatch.setattr(seqrl.setup, "measure_train_rate", lambda config: measured.append(config.model.embed_dim) or 3.0)
    a0, a1 = plans_of(["a"], [0, 1])
    wide = expand(load_spec({"name": "s", "settings": [{"name": "w", "model.embed_dim": 256}], "seeds": [0]}))[0]
    cache = {}
    assert [timing.rate_here(p, cache) for p in (a0, a1, wide, a0)] == [3.0, 3.0, 3.0, 3.0]
    assert measured == [128, 256]  # the seeds share one measurement
    odt = dataclasses.replace(a0, kind="odt")
    assert timing.rate_here(odt, {}) is None and measured == [128, 256]


def test_finish_by_takes_a_clock_time_or_a_date_and_names_a_bad_one():
    now = datetime(2026, 12, 22, 11, 0, 30)
    assert timing.parse_finish_by("12:30", now) == datetime(2026, 12, 22, 12, 30)
    assert timing.parse_finish_by("09:15", now) == datetime(2026, 12, 23, 9, 15)  # passed today: tomorrow's
    assert timing.parse_finish_by("2026-12-24T08:00", now) == datetime(2026, 12, 24, 8, 0)
    for bad in ("25:61", "noon", "2026-13-01T00:00"):
        with pytest.raises(ConfigError, match=rf"^--finish-by {bad}: not a time \(HH:MM, or YYYY-MM-DDTHH:MM\)$"):
            timing.parse_finish_by(bad, now)


def test_the_rate_here_trains_the_configs_model_and_batch_and_keeps_the_thread_count(monkeypatch):
    import torch

    from seqrl.config import load_config
    from seqrl.setup import measure_train_rate
    from seqrl.training.trainer import Trainer

    config = load_config(None, ["model.embed_dim=16", "model.n_layer=1", "model.context_length=5",
                                "train.batch_size=4", "train.num_threads=1", "train.device=cpu"])
    shapes = []
    real_step = Trainer.train_step
    monkeypatch.setattr(Trainer, "train_step", lambda self, batch: shapes.append(tuple(batch["states"].shape))
                        or real_step(self, batch))
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        rate = measure_train_rate(config, steps=3, warmup=1, min_seconds=0.0)
        assert torch.get_num_threads() == 2  # the run's train.num_threads=1 was for the measurement only
    finally:
        torch.set_num_threads(threads)
    assert rate > 0 and shapes == [(4, 5, 11)] * 4  # 1 warm-up and 3 timed steps of the config's batch and K
    shapes.clear()
    measure_train_rate(config, steps=1, warmup=0, min_seconds=0.5)
    assert len(shapes) > 1  # steps of milliseconds: timed for half a second
    categorical = load_config(None, ["model.action_head=categorical"])
    assert measure_train_rate(categorical) is None


def test_the_longest_run_is_taken_among_runs_of_the_same_steps_else_scaled_by_steps(tmp_path):
    """The architecture study had no finished run, and the longest committed run
    elsewhere was a 50k-step calibration run that evaluated ten times: it said 683 minutes for a
    20k-step run that the 20k-step runs beside it put at about 140."""
    c0 = plans_of(["c"], [0], steps=20)[0]
    short = plans_of(["s"], [0], steps=20)[0]
    long = plans_of(["l"], [0], steps=50)[0]
    elsewhere = [(short, finished_run(tmp_path / "s", [1.0], [0.0])),  # 1000 s for its 20 steps
                 (long, finished_run(tmp_path / "l", [0.2], [4000.0]))]  # 5000 + 4000 s for its 50 steps
    assert timing.expected_seconds(c0, [], elsewhere) == 1000.0  # the run of its 20 steps, not the 50-step one
    # none of its steps: the longest of them scaled to its steps, 9000 s * 20 / 50
    assert timing.expected_seconds(c0, [], elsewhere[1:]) == 3600.0
    a0, a1 = plans_of(["a"], [0, 1], steps=40)
    assert timing.expected_seconds(a1, [(a0, finished_run(tmp_path / "a0", [1.0], [0.0]))]) == 1000.0  # its own setting


def test_a_resumed_runs_rate_weighs_each_part_by_its_time(tmp_path):
    """ant-random trained 12000 steps on one thread, then 8000 on two: the median of its rows'
    rates said two threads' pace, and scaling its time by it overstated the next Ant run."""
    folder = finished_run(tmp_path / "run", [1.0, 4.0, 4.0], [0.0])  # 1000 s, then 250 + 250 s
    assert timing.train_rate(folder) == 3000 / 1500
    a0, a1 = plans_of(["a"], [0, 1])
    assert timing.expected_seconds(a1, [(a0, folder)], rate=1.0) == 3000.0  # its 3000 steps at 1 step/s
