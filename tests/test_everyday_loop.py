"""The everyday loop (train, watch, evaluate) as a researcher sees it: what the command line says
and when, and what TensorBoard and metrics.jsonl hold."""

import json
import time

import pytest

from seqrl.utils.logger import read_jsonl
from tests.conftest import TINY_MODEL
from tests.test_cli import seqrl

TARGETS = ["eval.target_returns=[3600,1800]", "eval.max_episode_steps=20"]


def tensorboard_scalars(run_dir):
    """{tag: [(step, value), ...]} as TensorBoard's own event reader reads the run's events."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard"))
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


@pytest.fixture
def trained(tmp_path, hopper_hdf5):
    run_dir = tmp_path / "run"
    proc = seqrl("train", f"data.dataset={hopper_hdf5}", "train.steps=20", "train.eval_every=10", "train.num_threads=1",
                 *TINY_MODEL, *TARGETS, "--run-dir", run_dir, "--no-progress")
    return run_dir, proc


def test_each_target_return_has_its_own_tensorboard_curve(trained):
    run_dir, _ = trained
    scalars = tensorboard_scalars(run_dir)
    assert "eval/return_mean" not in scalars  # the old tag held every target at the same step
    for target in (3600, 1800):
        for name in ("return_mean", "return_std", "length_mean", "normalized_mean"):
            assert [step for step, _ in scalars[f"eval/target_{target}/{name}"]] == [10, 20], (target, name)
    assert [step for step, _ in scalars["eval/seconds"]] == [10, 20]
    # the same names, and the same numbers, in metrics.jsonl and in the per-episode files
    rows = [r for r in read_jsonl(run_dir / "metrics.jsonl") if r["kind"] == "eval"]
    assert [r["step"] for r in rows] == [10, 20]
    for row in rows:
        summaries = json.loads((run_dir / "eval" / f"step_{row['step']:08d}.json").read_text())["summaries"]
        for s in summaries:
            key = f"target_{s['target_return']:g}"
            assert row[f"{key}/return_mean"] == s["return_mean"]
            assert row[f"{key}/normalized_mean"] == s["normalized_mean"]
            assert dict(scalars[f"eval/{key}/return_mean"])[row["step"]] == pytest.approx(s["return_mean"])
        assert row["seconds"] > 0 and row["env_steps"] > 0


def test_run_folder_is_printed_first_and_resume_says_its_step(trained, hopper_hdf5):
    run_dir, proc = trained
    lines = proc.stdout.splitlines()
    assert lines[0].startswith(f"run folder: {run_dir}") and f"tensorboard --logdir {run_dir / 'tensorboard'}" in lines[0]
    # each evaluation says what it did while the run goes on
    assert any(line.startswith("step 10: evaluated 4 episodes") and "target 3600: return" in line for line in lines)
    proc = seqrl("train", "--run-dir", run_dir, "--resume", "train.steps=30", check=False)
    assert proc.returncode == 2  # another config: refused, as before
    proc = seqrl("train", "--run-dir", run_dir, "--resume", "--no-progress")
    assert proc.stdout.splitlines()[:2] == [
        f"run folder: {run_dir}  (watch it: tensorboard --logdir {run_dir / 'tensorboard'})",
        f"resuming from step 20 (checkpoint in {run_dir / 'checkpoints'})",
    ]


def test_evaluation_shows_its_progress_in_episodes(tmp_path, hopper_hdf5):
    run_dir = tmp_path / "run"
    proc = seqrl("train", f"data.dataset={hopper_hdf5}", "train.steps=10", "train.num_threads=1", *TINY_MODEL,
                 *TARGETS, "--run-dir", run_dir)
    # its own bar, counting the 4 episodes (2 per target), under the training bar
    assert "eval:   0%|          | 0/4 [00:00<?, ?episode/s]" in proc.stderr, proc.stderr


def test_steps_per_s_leaves_evaluation_time_out(tmp_path, hopper_hdf5):
    from seqrl.config import TrainConfig
    from seqrl.training.trainer import Trainer
    from tests.training.test_trainer import setup

    sampler, model = setup(hopper_hdf5)
    cfg = TrainConfig(steps=20, batch_size=8, warmup_steps=5, log_every=5, eval_every=5, num_threads=1)
    trainer = Trainer(model, cfg, run_dir=tmp_path / "run", progress=False)
    trainer.fit(sampler, evaluate=lambda tr: time.sleep(1.0) or {})
    rates = [r["steps_per_s"] for r in read_jsonl(tmp_path / "run" / "metrics.jsonl") if r["kind"] == "train"]
    # with the 1 s evaluations counted, the windows after them could not pass 5 steps/s
    assert len(rates) == 4 and min(rates) > 10, rates


def test_eval_takes_overrides_and_defaults_to_the_runs_settings(trained):
    run_dir, _ = trained
    out = run_dir.parent / "e.json"
    seqrl("eval", run_dir, "--output", out, "--no-progress")
    result = json.loads(out.read_text())
    # the run's eval section: 2 episodes at each of its targets, 20 steps at most
    assert [(s["target_return"], s["episodes"]) for s in result["summaries"]] == [(3600.0, 2), (1800.0, 2)]
    assert max(e["length"] for e in result["episodes"]) <= 20
    seqrl("eval", run_dir, "eval.episodes=3", "eval.target_returns=[500]", "--output", out, "--no-progress")
    assert [(s["target_return"], s["episodes"]) for s in json.loads(out.read_text())["summaries"]] == [(500.0, 3)]
    seqrl("eval", run_dir, "eval.episodes=3", "--episodes", 1, "--output", out, "--no-progress")  # the option wins
    assert [s["episodes"] for s in json.loads(out.read_text())["summaries"]] == [1, 1]
    for bad, message in ((["eval.episodez=3"], "unknown key 'eval.episodez'"),
                         (["train.steps=3"], "seqrl eval takes eval.key=value overrides only"),
                         (["eval.episodes=0"], "eval.episodes must be >= 1")):
        proc = seqrl("eval", run_dir, *bad, check=False)
        assert proc.returncode == 2 and message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_eval_at_end_false_skips_the_final_evaluation(tmp_path, hopper_hdf5):
    run_dir = tmp_path / "run"
    proc = seqrl("train", f"data.dataset={hopper_hdf5}", "train.steps=10", "train.eval_at_end=false",
                 "train.num_threads=1", *TINY_MODEL, "--run-dir", run_dir, "--no-progress")
    assert not (run_dir / "eval").exists() and "Evaluation of" not in proc.stdout
    assert not [r for r in read_jsonl(run_dir / "metrics.jsonl") if r["kind"] == "eval"]
    assert (run_dir / "model" / "model.json").exists()


def test_eval_help_says_when_pipelined_pays_and_where_defaults_come_from():
    text = " ".join(seqrl("eval", "--help").stdout.split())
    assert "pipelined" in text and "pays only with a spare core (on one core it is slower than sync)" in text
    assert "the run's own eval section" in text and "--episodes EPISODES episodes per target return (eval.episodes; default: the run's)" in text


def test_interim_evaluations_play_fewer_episodes_than_the_final_one(tmp_path, hopper_hdf5):
    """eval.interim_episodes: a learning curve (train.eval_every) for less than the final
    evaluation's cost; the last step keeps eval.episodes. Before, every evaluation played as many."""
    from seqrl.cli import main

    run_dir = tmp_path / "run"
    assert main(["train", f"data.dataset={hopper_hdf5}", *TINY_MODEL, "train.steps=8", "train.eval_every=4",
                 "eval.episodes=3", "eval.interim_episodes=1", "eval.target_returns=[100]",
                 "eval.max_episode_steps=5", "--run-dir", str(run_dir), "--no-progress"]) == 0
    episodes = {p.name: len(json.loads(p.read_text())["episodes"]) for p in sorted((run_dir / "eval").iterdir())}
    assert episodes == {"step_00000004.json": 1, "step_00000008.json": 3}
    assert main(["train", f"data.dataset={hopper_hdf5}", *TINY_MODEL, "eval.interim_episodes=0",
                 "--run-dir", str(tmp_path / "bad"), "--no-progress"]) == 2
