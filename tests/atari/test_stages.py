"""Stages of an Atari learning run: a run's checkpoint as a small file, and a run on another machine
that goes on from it with the step, the updates, the policy and the history of the first."""

import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from seqrl.behaviour.atari_learn_config import AtariLearnConfig
from seqrl.behaviour.atari_log import check_log, episode_table, read_manifest, read_shard
from seqrl.behaviour.atari_stages import StageError, join_histories, read_stage, write_stage
from seqrl.config import ConfigError

pytest.importorskip("stable_baselines3")

# 2 copies x 64 steps a rollout, a shard (and a checkpoint) every rollout: 128 rows; Breakout's
# random episodes end within 256 steps, so the first day's four shards hold some
TINY = dict(num_envs=2, n_steps=64, batch_size=64, shard_rollouts=1, snapshot_every=512, record_every_shards=2)
STEPS = 1024
CFG = AtariLearnConfig("breakout", seed=1, total_steps=STEPS, **TINY)


def learning_run(run_dir, cfg=CFG, **kwargs):
    from seqrl.behaviour.atari_learning import AtariLearningRun

    return AtariLearningRun(cfg, run_dir, **kwargs)


@pytest.fixture(scope="module")
def first_day(tmp_path_factory):
    """A run stopped after four shards (512 steps), and its stage."""
    root = tmp_path_factory.mktemp("first_day")
    learning_run(root / "run").train(progress=False, log=lambda line: None, stop_after_shards=4)
    stage = learning_run(root / "run").write_stage(root / "stages")
    return root, stage


def test_a_stage_holds_the_checkpoint_policy_in_float16_and_every_episode_so_far(first_day):
    import torch
    from safetensors.torch import load_file

    root, path = first_day
    assert path.name == "stage_0000000512.safetensors"
    stage = read_stage(path)
    state = json.loads((root / "run" / "checkpoint" / "step_0000000512" / "state.json").read_text())
    assert (stage.step, stage.n_updates, stage.game, stage.seed) == (512, state["n_updates"], "breakout", 1)
    assert stage.n_updates == 4 * 4  # four rollouts, four epochs each
    assert stage.cpu_seconds == state["cpu_seconds"] and stage.config == CFG.to_dict()
    learner = load_file(str(root / "run" / "checkpoint" / "step_0000000512" / "learner.safetensors"))
    policy = {k[len("policy."):]: v for k, v in learner.items() if k.startswith("policy.")}
    assert policy.keys() == stage.policy.keys()
    for name, weights in policy.items():
        assert torch.equal(stage.policy[name], weights.to(torch.float16).to(torch.float32))
    table = episode_table(root / "run" / "log")
    assert len(table["ep_id"]) > 0
    assert np.array_equal(stage.history["step"], table["ep_end_step"])
    assert np.array_equal(stage.history["return"], table["ep_return"])
    assert np.array_equal(stage.history["length"], table["ep_length"])


def test_a_run_continued_from_a_stage_goes_on_from_its_step_with_its_history(first_day, tmp_path):
    root, path = first_day
    stage = read_stage(path)
    run_dir = tmp_path / "second_day"
    lines = []
    record = learning_run(run_dir, continue_from=path).train(progress=False, log=lines.append, stop_after_shards=2)
    assert lines[0].startswith(f"continued {run_dir} from stage 512 ({len(stage.history['step'])} episodes before it")
    # its log: the rows it took, numbered from the stage's step on
    counts = check_log(run_dir / "log")
    manifest = read_manifest(run_dir / "log")
    assert manifest["first_learner_step"] == 512 and counts["rows"] == 256
    assert read_shard(run_dir / "log", 0, ("learner_step",))["learner_step"][:4].tolist() == [512, 512, 514, 514]
    state = json.loads((run_dir / "checkpoint" / "latest.json").read_text())
    assert state["step"] == 768
    ckpt = json.loads((run_dir / "checkpoint" / "step_0000000768" / "state.json").read_text())
    assert ckpt["n_updates"] == stage.n_updates + 2 * 4  # two more rollouts, four epochs each
    assert ckpt["cpu_seconds"] > stage.cpu_seconds
    # its curve: the first day's episodes, then its own
    own = episode_table(run_dir / "log")
    assert record["steps"] == 768 and record["log_rows"] == 256
    assert record["episodes"] == len(stage.history["step"]) + len(own["ep_id"])
    assert record["continued_from"]["sha256"] == stage.sha256 and record["continued_from"]["step"] == 512
    assert own["ep_end_step"].min(initial=768) >= 512
    # a stage of the continued run carries both days' episodes
    second = read_stage(learning_run(run_dir).write_stage(tmp_path / "stages"))
    assert second.step == 768 and second.n_updates == ckpt["n_updates"]
    expected = join_histories(stage.history, {"step": own["ep_end_step"], "return": own["ep_return"],
                                              "length": own["ep_length"]})
    assert all(np.array_equal(second.history[f], expected[f]) for f in expected)


def test_a_continued_run_resumes_from_its_own_checkpoint_and_keeps_its_step_numbering(first_day, tmp_path):
    _, path = first_day
    run_dir = tmp_path / "second_day"
    learning_run(run_dir, continue_from=path).train(progress=False, log=lambda line: None, stop_after_shards=1)
    lines = []
    record = learning_run(run_dir, continue_from=path).train(progress=False, log=lines.append)  # same stage: accepted
    assert lines[0] == f"resumed {run_dir} at step 640 (1 shards, 128 rows)"
    assert record["steps"] == STEPS and check_log(run_dir / "log")["rows"] == STEPS - 512


def test_a_stage_is_refused_where_it_does_not_fit(first_day, tmp_path):
    root, path = first_day
    other = AtariLearnConfig("breakout", seed=2, total_steps=STEPS, **TINY)
    with pytest.raises(ConfigError, match=r"--continue-from .*: a stage of a run with other settings \(GAME breakout, --seed 1"):
        learning_run(tmp_path / "a", other, continue_from=path).train(progress=False, log=lambda line: None)
    with pytest.raises(ConfigError, match="holds a run of its own"):
        learning_run(root / "run", continue_from=path).train(progress=False, log=lambda line: None)
    garbage = tmp_path / "stage_0000000001.safetensors"
    garbage.write_bytes(b"not a stage")
    with pytest.raises(StageError, match=f"{garbage}: not a readable stage file"):
        read_stage(garbage)
    foreign = tmp_path / "foreign"
    write_stage(foreign, {}, join_histories(), game="breakout", seed=1, step=64, n_updates=4, cpu_seconds=1.0,
                wall_seconds=1.0, config=CFG.to_dict())
    continued = tmp_path / "continued"
    learning_run(continued, continue_from=foreign / "stage_0000000064.safetensors")._start_from_stage()
    with pytest.raises(ConfigError, match="continues another stage"):
        learning_run(continued, continue_from=path)._start_from_stage()


def test_stage_and_continue_on_the_command_line(tmp_path):
    from tests.test_cli import seqrl

    run_dir = tmp_path / "run"
    args = ("atari", "learn", "pong", "--steps", 2048, "--shard-rollouts", 1, "--no-progress")
    seqrl(*args[:3], "--run-dir", run_dir, "--steps", 1024, "--shard-rollouts", 1, "--no-progress",
          env={"OMP_NUM_THREADS": "1"})
    staged = seqrl("atari", "stage", run_dir, "--out", tmp_path / "stages")
    assert "stage_0000001024.safetensors" in staged.stdout
    # a stage made from a run of --steps 1024 does not continue a run of --steps 2048
    wrong = seqrl(*args, "--run-dir", tmp_path / "next", "--continue-from", tmp_path / "stages" /
                  "stage_0000001024.safetensors", check=False)
    lines = wrong.stderr.strip().splitlines()
    assert wrong.returncode == 2 and len(lines) == 1 and "a stage of a run with other settings" in lines[0]
    missing = seqrl("atari", "stage", tmp_path / "nothing", "--out", tmp_path / "stages", check=False)
    assert missing.returncode == 2 and "not an Atari learning run (no config.json)" in missing.stderr


def test_the_launcher_continues_from_the_latest_committed_stage_when_the_run_folder_has_no_checkpoint(tmp_path):
    repo = Path(__file__).resolve().parents[2]
    stages = tmp_path / "records" / "pong_seed0" / "stages"
    stages.mkdir(parents=True)
    for step in (1024, 4096):
        (stages / f"stage_{step:010d}.safetensors").write_bytes(b"")
    env = {**os.environ, "ATARI_ROOT": str(tmp_path), "ATARI_RECORDS": str(tmp_path / "records"), "PYTHON": "echo"}
    done = subprocess.run(["bash", str(repo / "scripts/atari_learn.sh"), "pong"], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert f"the run continues {stages}/stage_0000004096.safetensors" in done.stdout
    for _ in range(100):
        if "atari learn" in (tmp_path / "pong_seed0.log").read_text():
            break
        time.sleep(0.05)
    assert f"--continue-from {stages}/stage_0000004096.safetensors" in (tmp_path / "pong_seed0.log").read_text()
