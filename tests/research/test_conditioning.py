"""research/conditioning/corl_dt.py: CORL's DT run from its checkout, recorded as a seqrl run.

The conversions (what CORL logs -> seqrl's eval JSON and metrics.jsonl rows) are checked on
hand-made inputs with hand-computed results; the gym shim against Gymnasium itself; a tiny training
of CORL's own dt.py, and tiny ones stopped after a checkpoint and resumed, against the same run
uninterrupted (skipped where no CORL checkout is at $CORL_DIR or /work/ref/CORL).
"""

from __future__ import annotations

import doctest
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from research.conditioning import corl_dt

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "research" / "conditioning" / "corl_dt.py"
SEQRL_EVAL = REPO / "research" / "results" / "campaign" / "main_table" / "hopper-medium" / "seed=0" / "eval" / "step_00005000.json"
CORL_DIR = Path(os.environ.get("CORL_DIR", corl_dt.DEFAULT_CORL_DIR))

LOW, HIGH = -20.272305, 3234.3  # Hopper's D4RL references: normalized 0 and 100
MID = (LOW + HIGH) / 2  # normalized 50


def test_doctests():
    assert doctest.testmod(corl_dt).failed == 0


def test_corl_logged_by_target_reads_its_keys():
    logged = {"eval/3600.0_return_mean": 10.0, "eval/3600.0_return_std": 1.0,
              "eval/1800.0_normalized_score_mean": 2.5, "train_loss": 0.3}
    assert corl_dt.corl_logged_by_target(logged) == {
        3600.0: {"return_mean": 10.0, "return_std": 1.0}, 1800.0: {"normalized_score_mean": 2.5}}


def hand_episodes():
    return [
        {"seed": 1_000_000, "target_return": 3600.0, "return": HIGH, "length": 1000, "terminated": False},
        {"seed": 1_000_001, "target_return": 3600.0, "return": LOW, "length": 10, "terminated": True},
        {"seed": 1_000_000, "target_return": 1800.0, "return": MID, "length": 400, "terminated": True},
        {"seed": 1_000_001, "target_return": 1800.0, "return": MID, "length": 600, "terminated": True},
    ]


def test_eval_record_summarizes_as_seqrl_does():
    logged = {3600.0: {"return_mean": MID, "return_std": (HIGH - LOW) / 2, "normalized_score_mean": 50.0,
                       "normalized_score_std": 50.0},
              1800.0: {"return_mean": MID, "return_std": 0.0, "normalized_score_mean": 50.0, "normalized_score_std": 0.0}}
    record = corl_dt.eval_record("Hopper-v5", 2500, hand_episodes(), seconds=1.5, corl_logged=logged)
    assert record["env_id"] == "Hopper-v5" and record["step"] == 2500 and record["seconds"] == 1.5
    assert record["env_steps"] == 1000 + 10 + 400 + 600
    assert [e["normalized_score"] for e in record["episodes"]] == pytest.approx([100.0, 0.0, 50.0, 50.0])
    assert [(e["seed"], e["target_return"], e["terminated"]) for e in record["episodes"]] == [
        (1_000_000, 3600.0, False), (1_000_001, 3600.0, True), (1_000_000, 1800.0, True), (1_000_001, 1800.0, True)]
    high, low = record["summaries"]
    assert high["target_return"] == 3600.0 and high["episodes"] == 2
    assert high["return_mean"] == pytest.approx(MID) and high["return_std"] == pytest.approx((HIGH - LOW) / 2)
    assert high["normalized_mean"] == pytest.approx(50.0) and high["normalized_std"] == pytest.approx(50.0)
    assert high["length_mean"] == 505.0 and high["length_std"] == 495.0
    assert low["target_return"] == 1800.0 and low["normalized_mean"] == pytest.approx(50.0)
    assert low["normalized_std"] == pytest.approx(0.0) and low["length_mean"] == 500.0 and low["length_std"] == 100.0
    assert record["corl_logged"]["3600"]["normalized_score_mean"] == 50.0
    assert record["corl_logged_max_abs_diff"] < 1e-9
    # a CORL log that disagrees shows it, one without a target is infinitely off
    off = {**logged, 1800.0: {**logged[1800.0], "return_mean": MID + 2.0}}
    assert corl_dt.eval_record("Hopper-v5", 2500, hand_episodes(), corl_logged=off)["corl_logged_max_abs_diff"] == \
        pytest.approx(2.0)
    assert corl_dt.eval_record("Hopper-v5", 2500, hand_episodes(),
                               corl_logged={3600.0: logged[3600.0]})["corl_logged_max_abs_diff"] == float("inf")


@pytest.mark.skipif(not SEQRL_EVAL.exists(), reason=f"no committed seqrl evaluation at {SEQRL_EVAL}")
def test_eval_record_has_the_shape_of_seqrls_eval_json():
    seqrl = json.loads(SEQRL_EVAL.read_text())
    record = corl_dt.eval_record("Hopper-v5", 5000, hand_episodes())
    assert set(record) == set(seqrl)
    assert set(record["episodes"][0]) == set(seqrl["episodes"][0])
    assert set(record["summaries"][0]) == set(seqrl["summaries"][0])
    row = corl_dt.eval_row(record)
    assert row["kind"] == "eval" and row["step"] == 5000
    assert row["target_3600/normalized_mean"] == pytest.approx(50.0) and row["env_steps"] == 2010


def test_train_row():
    row = corl_dt.train_row(200, [0.5, 0.25, 0.75], 1e-6, 1.01e-6, 2.0)
    assert row == {"step": 200, "kind": "train", "loss": 0.75, "loss_mean": 0.5, "learning_rate": 1e-6,
                   "corl_learning_rate": 1.01e-6, "steps_per_s": 2.0}
    assert "steps_per_s" not in corl_dt.train_row(1, [0.5], 1e-8, 2e-8, None)


def test_recorder_turns_corls_calls_into_a_run_folder(tmp_path):
    """The calls CORL's train() makes, in its order, with eval_every 2 over 4 steps: the rows, the
    learning rate each update used, the evaluations at 2 and 4 only."""
    rec = corl_dt.RunRecorder(tmp_path, "Hopper-v5", steps=4, eval_every=2, targets=(3600.0, 1800.0),
                              initial_learning_rate=0.1, log_every=2, verbose=False)
    rec.open()

    def evaluation(step, returns):
        for target, rewards in zip((3600.0, 1800.0), returns):
            if rec.scheduled(rec.step):
                rec.rollout_begins(target)
                rec.env_reset(1_000_000)
                for i, r in enumerate(rewards):
                    rec.env_step(r, i == len(rewards) - 1, False)
                rec.rollout_ends(sum(rewards), len(rewards))
            rec.log({f"eval/{target}_return_mean": sum(rewards), f"eval/{target}_return_std": 0.0}, step=step)

    for step, (loss, lr) in enumerate([(1.0, 0.2), (0.5, 0.3), (0.25, 0.4), (0.125, 0.4)], start=1):
        rec.log({"train_loss": loss, "learning_rate": lr}, step=step)
        if step % 2 == 0 or step == 3:  # CORL's condition; step 3 is its extra `update_steps - 1`
            evaluation(step, [[1.0, 2.0], [3.0]] if step != 3 else [[0.0], [0.0]])
    rec.close()
    assert sorted(p.name for p in (tmp_path / "eval").iterdir()) == ["step_00000002.json", "step_00000004.json"]
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [(r["step"], r["kind"]) for r in rows] == [(2, "train"), (2, "eval"), (4, "train"), (4, "eval")]
    assert (rows[0]["loss"], rows[0]["loss_mean"], rows[0]["learning_rate"], rows[0]["corl_learning_rate"]) == \
        (0.5, 0.75, 0.2, 0.3)
    assert (rows[2]["loss"], rows[2]["loss_mean"], rows[2]["learning_rate"]) == (0.125, 0.1875, 0.4)
    record = json.loads((tmp_path / "eval" / "step_00000004.json").read_text())
    assert [(e["target_return"], e["return"], e["length"], e["terminated"]) for e in record["episodes"]] == [
        (3600.0, 3.0, 2, True), (1800.0, 3.0, 1, True)]
    assert record["corl_logged_max_abs_diff"] == 0.0


def test_gym_shim_seeds_episodes_as_seqrl_does(tmp_path, hopper_hdf5):
    import gymnasium as gym

    shim = corl_dt.make_gym_shim({"tiny": {"env_id": "Hopper-v5", "hdf5": str(hopper_hdf5), "max_episode_steps": 5}},
                                 recorder=None)
    mean, std = np.full((1, 11), 0.5), np.full((1, 11), 2.0)
    env = shim.wrappers.TransformReward(shim.wrappers.TransformObservation(shim.make("tiny"), lambda s: (s - mean) / std),
                                        lambda r: 0.001 * r)
    reference = gym.make("Hopper-v5", max_episode_steps=5)
    env.seed(1_000_000)
    for seed in (1_000_000, 1_000_001):  # one seed() then resets: seqrl's seeds, episode after episode
        expected, _ = reference.reset(seed=seed)
        np.testing.assert_allclose(env.reset(), (expected - mean) / std)
        for _ in range(5):
            obs, reward, done, info = env.step(np.zeros(3, dtype=np.float32))
            ref_obs, ref_reward, terminated, truncated, _ = reference.step(np.zeros(3, dtype=np.float32))
            np.testing.assert_allclose(obs, (ref_obs - mean) / std)
            assert reward == pytest.approx(0.001 * ref_reward) and done == (terminated or truncated)
        assert done and info.get("TimeLimit.truncated")  # the cap ends the episode, as seqrl's does
    assert env.observation_space.shape == (11,) and env.action_space.shape == (3,)
    assert env.get_normalized_score(np.array([LOW, HIGH])) == pytest.approx([0.0, 1.0])
    data = shim.make("tiny").get_dataset()
    assert data["observations"].shape == (3000, 11) and data["terminals"].dtype == bool
    assert set(data) >= {"observations", "actions", "rewards", "terminals", "timeouts"}


def test_install_shims_restores_sys_modules():
    before = {name: sys.modules.get(name) for name in corl_dt.SHIMMED}
    saved = corl_dt.install_shims({}, None)
    assert sys.modules["gym"].__doc__.startswith("seqrl's stand-in") and hasattr(sys.modules["wandb"], "log")
    corl_dt.restore_modules(saved)
    assert {name: sys.modules.get(name) for name in corl_dt.SHIMMED} == before


def test_rewind_records_puts_the_files_back_as_at_the_checkpoint(tmp_path):
    rows = [{"step": 5, "kind": "train"}, {"step": 10, "kind": "train"}, {"step": 10, "kind": "eval"}]
    kept = "".join(json.dumps(r) + "\n" for r in rows)
    (tmp_path / "metrics.jsonl").write_text(kept + json.dumps({"step": 15, "kind": "train"}) + "\n" + '{"step": 2')
    (tmp_path / "eval").mkdir()
    for step in (10, 20):
        corl_dt.eval_path(tmp_path, step).write_text("{}")
    corl_dt.rewind_records(tmp_path, 10, len(kept.encode()), eval_every=10)
    assert (tmp_path / "metrics.jsonl").read_text() == kept
    assert [p.name for p in (tmp_path / "eval").iterdir()] == ["step_00000010.json"]
    with pytest.raises(corl_dt.CheckpointError, match="shorter"):  # rows the checkpoint counts on are gone
        corl_dt.rewind_records(tmp_path, 10, len(kept.encode()) + 1, eval_every=10)
    corl_dt.eval_path(tmp_path, 10).unlink()
    with pytest.raises(corl_dt.CheckpointError, match=r"evaluations at steps \[10\] are missing"):
        corl_dt.rewind_records(tmp_path, 10, len(kept.encode()), eval_every=10)


needs_corl = pytest.mark.skipif(
    not (CORL_DIR / corl_dt.CORL_FILE).is_file() or importlib.util.find_spec("pyrallis") is None,
    reason=f"no CORL checkout at {CORL_DIR} ($CORL_DIR; research/conditioning/README.md) or pyrallis not installed",
)


@needs_corl
def test_smoke_corls_dt_on_a_tiny_dataset(tmp_path, hopper_hdf5):
    out = tmp_path / "run"
    command = [sys.executable, str(SCRIPT), "--dataset", str(hopper_hdf5), "--seed", "0", "--out", str(out),
               "--steps", "30", "--eval-every", "15", "--episodes", "1", "--log-every", "10",
               "--max-episode-steps", "50", "--hdf5", str(tmp_path / "export.hdf5"), "--corl-dir", str(CORL_DIR)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert sorted(p.name for p in (out / "eval").iterdir()) == ["step_00000015.json", "step_00000030.json"]
    for step in (15, 30):
        record = json.loads(corl_dt.eval_path(out, step).read_text())
        assert record["step"] == step and record["env_id"] == "Hopper-v5"
        assert [(e["seed"], e["target_return"]) for e in record["episodes"]] == [(1_000_000, 3600.0), (1_000_000, 1800.0)]
        assert all(1 <= e["length"] <= 50 for e in record["episodes"])
        assert record["corl_logged_max_abs_diff"] < 1e-6  # CORL's own means of the episodes recorded
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if r["kind"] == "train"] == [10, 20, 30]
    assert [r["step"] for r in rows if r["kind"] == "eval"] == [15, 30]
    train = [r for r in rows if r["kind"] == "train"]
    assert train[0]["learning_rate"] == pytest.approx(1e-4 * 10 / 10_000)  # the rate update 10 used
    assert all(np.isfinite(r["loss"]) and r["loss"] > 0 for r in train)
    run = json.loads((out / "run.json").read_text())
    assert run["program"] == "CORL dt.py" and run["corl"]["file_modified"] is False and len(run["corl"]["commit"]) == 40
    assert run["corl_config"]["embedding_dim"] == 128 and run["corl_config"]["eval_seed"] == 1_000_000
    assert run["dataset"]["episodes_corl_reads"] > 0 and run["seconds"] > 0
    assert json.loads((out / "done.json").read_text())["final_step"] == 30
    again = subprocess.run(command, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert again.returncode == 0 and "run done already" in again.stdout


# A model small enough that three short trainings take seconds: resuming is about the state, not the size
TINY_CORL = {"embedding_dim": 16, "num_layers": 1, "num_heads": 1, "seq_len": 5, "batch_size": 8, "warmup_steps": 10}
TIMING = ("steps_per_s", "seconds")  # wall-clock fields, different in every run


def untimed(value):
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if k not in TIMING}
    if isinstance(value, list):
        return [untimed(v) for v in value]
    return value


def run_records(out: Path) -> tuple[list[dict], dict[str, dict]]:
    rows = [untimed(json.loads(line)) for line in (out / "metrics.jsonl").read_text().splitlines()]
    evals = {p.name: untimed(json.loads(p.read_text())) for p in sorted((out / "eval").glob("step_*.json"))}
    return rows, evals


@needs_corl
def test_a_run_stopped_after_a_checkpoint_resumes_exactly(tmp_path, hopper_hdf5, monkeypatch):
    """A run stopped after step 25 (``stop_after``: raises there, as a kill would stop it; its newest
    checkpoint is step 20's) and started again computes what the same run uninterrupted does: the
    same metrics.jsonl rows and evaluations (timing fields aside) and the same final weights."""
    import torch
    from safetensors.torch import load_file

    for key, value in TINY_CORL.items():
        monkeypatch.setitem(corl_dt.MAIN_TABLE, key, value)
    common = {"dataset": str(hopper_hdf5), "seed": 0, "steps": 40, "eval_every": 20, "episodes": 1,
              "max_episode_steps": 50, "log_every": 5, "checkpoint_every": 10, "hdf5": hopper_hdf5,
              "corl_dir": CORL_DIR, "verbose": False, "save_weights": True}
    straight, split = tmp_path / "straight", tmp_path / "split"
    assert corl_dt.run(out=straight, **common) == straight / "done.json"

    with pytest.raises(corl_dt.Stopped, match="after step 25"):
        corl_dt.run(out=split, stop_after=25, **common)
    state = json.loads((split / "checkpoint" / "state.json").read_text())
    assert state["step"] == 20 and not (split / "done.json").exists()
    rows, evals = run_records(split)
    assert [r["step"] for r in rows if r["kind"] == "train"] == [5, 10, 15, 20, 25] and list(evals) == ["step_00000020.json"]
    # what a kill can leave besides: half a row, half a next checkpoint
    with open(split / "metrics.jsonl", "a") as f:
        f.write('{"step": 30, "kind": "tr')
    (split / ".checkpoint.tmp").mkdir()
    # a checkpoint of other settings is not resumed
    with pytest.raises(corl_dt.CheckpointError, match=r"settings\.log_every: 5 -> 10"):
        corl_dt.run(out=split, **{**common, "log_every": 10})

    assert corl_dt.run(out=split, **common) == split / "done.json"
    assert run_records(split) == run_records(straight)
    assert len(run_records(straight)[0]) == 10  # 8 training rows and 2 evaluations
    weights, expected = load_file(str(split / "model.safetensors")), load_file(str(straight / "model.safetensors"))
    assert sorted(weights) == sorted(expected) and all(torch.equal(weights[k], expected[k]) for k in expected)
    for out in (straight, split):
        assert not corl_dt.checkpoint_folders(out)  # removed once done.json is written
    assert [r["step"] for r in json.loads((split / "run.json").read_text())["resumed"]] == [20]
    assert json.loads((straight / "run.json").read_text())["resumed"] == []

