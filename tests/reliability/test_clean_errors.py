"""Mistakes found before anything is written, and one-line errors (exit 2) where there were
tracebacks: late config errors, unreadable or odd files, a full disk, eval options, and bounds."""

from __future__ import annotations

import errno
import json
import os

import h5py
import numpy as np
import pytest

from tests.conftest import write_d4rl_file
from tests.reliability.test_input_validation import (
    RUN_ARGS,
    assert_user_error,
    digest,
    latest_checkpoint,
    seqrl,
    small_arrays,
)


@pytest.mark.parametrize("override, message", [
    ("train.state_loss_weight=1.0", "train.state_loss_weight is 1.0, but the model has no state head"),
    ("train.return_loss_weight=0.5", "train.return_loss_weight is 0.5, but the model has no return head"),
    ("train.steps=.inf", "'train.steps' must be an integer, got inf"),
    ("model.context_length=-.inf", "'model.context_length' must be an integer"),
    ("eval.seed=-1", "eval.seed must be in [0, 4294967295], got -1"),
    ("train.seed=4294967296", "train.seed must be in [0, 4294967295]"),
    ("train.device=cuda:7", "train.device: 'cuda:7' is not present on this machine"),
    ("train.batch_size=100000000", "train.batch_size=100000000: one batch needs about"),
])
def test_config_mistakes_are_found_before_anything_is_written(capsys, tmp_path, hopper_hdf5, override, message):
    run_dir = tmp_path / "r"
    assert_user_error(capsys, ["train", f"data.dataset={hopper_hdf5}", *RUN_ARGS, override, "--run-dir", run_dir,
                               "--no-progress"], message)
    assert not run_dir.exists()


# ----------------------------------------------------------------------------------------------
# Files


def test_a_truncated_minari_file_is_named(capsys, hopper_hdf5, minari_store):
    from seqrl.data.formats import load_dataset, write_minari

    folder = write_minari(load_dataset(hopper_hdf5), "test/hopper-v5/tiny-v0", "Hopper-v5", algorithm_name="random")
    data = folder / "data" / "main_data.hdf5"
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    assert_user_error(capsys, ["data", "stats", "test/hopper-v5/tiny-v0"],
                      "test/hopper-v5/tiny-v0: unreadable Minari dataset (OSError")


def test_an_hdf5_group_where_a_dataset_belongs_is_named(capsys, tmp_path, hopper_arrays):
    path = tmp_path / "group.hdf5"
    arrays = small_arrays(hopper_arrays)
    del arrays["rewards"]
    write_d4rl_file(path, arrays)
    with h5py.File(path, "a") as f:
        f.create_group("rewards")["values"] = np.zeros(60, np.float32)
    assert_user_error(capsys, ["data", "stats", path], f"{path}: 'rewards' is an HDF5 group, expected a dataset")


def full_disk_at_step_4(monkeypatch) -> str:
    """Every fsync of a step-4 file fails as on a full disk (an OSError naming no file); the
    evaluation at step 4 is the first such write."""
    real_fsync = os.fsync

    def fsync(fd):
        if "step_00000004" in os.readlink(f"/proc/self/fd/{fd}"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return "eval/step_00000004.json"


# (seqrl serialises safetensors files to bytes and writes them itself: safetensors never meets the disk)
@pytest.mark.parametrize("fill", [full_disk_at_step_4])
def test_a_full_disk_names_the_file_and_keeps_the_last_checkpoint(capsys, tmp_path, hopper_hdf5, monkeypatch, fill):
    from seqrl.training.checkpoint import load_model

    run_dir = tmp_path / "run"
    args = ["train", f"data.dataset={hopper_hdf5}", *RUN_ARGS, "--run-dir", run_dir, "--no-progress"]
    with monkeypatch.context() as patch:
        unwritten = fill(patch)
        assert_user_error(capsys, args, f"{run_dir}/{unwritten}: No space left on device")
    assert latest_checkpoint(run_dir).name == "step_00000002"
    load_model(latest_checkpoint(run_dir))
    code, err = seqrl(capsys, *args, "--resume")
    assert code == 0, err


def test_a_run_dir_that_is_a_file_is_named(capsys, tmp_path, hopper_hdf5):
    path = tmp_path / "a-file"
    path.write_text("mine\n")
    assert_user_error(capsys, ["train", f"data.dataset={hopper_hdf5}", *RUN_ARGS, "--run-dir", path],
                      f"{path}: is a file, not a run folder")
    assert path.read_text() == "mine\n"


@pytest.mark.parametrize("make, message", [
    (lambda p: p.mkdir(), "is a folder, not a config file"),
    (lambda p: p.write_bytes(bytes(range(256)) * 4), "not a text file"),
    (lambda p: (p.write_text("base: b.yaml\n"), p.with_name("b.yaml").write_text("base: bad.yaml\n")),
     "'base:' chain comes back to this file (bad.yaml -> b.yaml -> bad.yaml)"),
])
def test_config_paths_that_are_not_config_files_are_named(capsys, tmp_path, make, message):
    path = tmp_path / "bad.yaml"
    make(path)
    assert_user_error(capsys, ["train", path, "--run-dir", tmp_path / "r"], f"{path}: {message}")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("tamper, message", [
    (lambda r: (r / "checkpoints" / "latest.json").write_text("[]"), "latest.json: corrupt checkpoint pointer"),
    (lambda r: (r / "checkpoints" / "latest.json").write_text('{"folder": "../../elsewhere"}'),
     "latest.json: corrupt checkpoint pointer ('folder' must name a step_* folder"),
    (lambda r: (latest_checkpoint(r) / "trainer.json").write_text("[1, 2]"), "trainer.json: must hold a JSON object"),
    (lambda r: (r / "metrics.jsonl").write_text("[1]\n" + (r / "metrics.jsonl").read_text()),
     "metrics.jsonl: line 1 is not a metrics row"),
])
def test_malformed_bookkeeping_files_are_named(capsys, run_copy, tamper, message):
    dataset, run_dir = run_copy
    tamper(run_dir)
    before = digest(run_dir)
    assert_user_error(capsys, ["train", f"data.dataset={dataset}", *RUN_ARGS, "--run-dir", run_dir, "--resume",
                               "--no-progress"], message)
    assert digest(run_dir) == before


@pytest.mark.parametrize("args, message", [
    (["--env", "Walker2d-v5"], "--env Walker2d-v5: observations have shape (17,), the model in"),
    (["--episodes", 0], "--episodes must be >= 1, got 0"),
    (["--seed", -3], "--seed must be in [0, 4294967295], got -3"),
])
def test_eval_options_that_cannot_work_are_named(capsys, finished_run, tmp_path, args, message):
    _, run_dir = finished_run
    output = tmp_path / "out.json"
    assert_user_error(capsys, ["eval", run_dir, "--max-episode-steps", 5, "--output", output, *args], message)
    assert not output.exists()


# ----------------------------------------------------------------------------------------------
# Bounds


def test_sac_steps_below_the_learning_start_are_refused(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    run_dir = tmp_path / "sac"
    assert_user_error(capsys, ["sac", "train", "Hopper-v5", "--run-dir", run_dir, "--steps", 5000, "--no-progress"],
                      "total_steps (--steps 5000) must be more than learning_starts (10000)")
    assert not run_dir.exists()


def test_the_batch_estimate_refuses_only_what_cannot_fit():
    """The DT paper's gym and Atari settings fit a laptop (under 256 MiB and 4 GiB); 10^8 windows fit nowhere."""
    import dataclasses

    from seqrl.setup import batch_memory_bytes
    from seqrl.config import ExperimentConfig, TrainConfig
    from seqrl.models.decision_transformer import DTConfig

    gym = ExperimentConfig()
    atari = ExperimentConfig(train=TrainConfig(batch_size=128))
    atari_model = DTConfig(observation_shape=(4, 84, 84), act_dim=4, context_length=30, n_layer=6, n_head=8)
    assert batch_memory_bytes(gym, gym.model) < 2**28
    assert batch_memory_bytes(atari, atari_model) < 2**32
    huge = dataclasses.replace(gym, train=TrainConfig(batch_size=100_000_000))
    assert batch_memory_bytes(huge, huge.model) > 2**40


def test_a_malformed_sac_checkpoint_pointer_is_named(capsys, tmp_path, monkeypatch):
    from seqrl.behaviour.sac import SACConfig

    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    run_dir = tmp_path / "sac"
    (run_dir / "checkpoint").mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps(SACConfig(total_steps=20_000).to_dict()))
    (run_dir / "checkpoint" / "latest.json").write_text('{"step": 3}')
    before = digest(run_dir)
    assert_user_error(capsys, ["sac", "train", "Hopper-v5", "--run-dir", run_dir, "--steps", 20_000, "--no-progress"],
                      "checkpoint/latest.json: corrupt checkpoint pointer (KeyError")
    assert digest(run_dir) == before


def test_a_mujoco_gl_that_mujoco_does_not_know_is_named(tmp_path, hopper_hdf5):
    """Before: a traceback from ``import mujoco`` (RuntimeError: invalid value for MUJOCO_GL)."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "MUJOCO_GL": "nope"}
    done = subprocess.run([sys.executable, "-m", "seqrl.cli", "train", f"data.dataset={hopper_hdf5}", "train.steps=2",
                           "--run-dir", str(tmp_path / "run"), "--no-progress"],
                          capture_output=True, text=True, env=env, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines()[-1] == ("seqrl: error: MUJOCO_GL=nope: not a rendering backend MuJoCo "
                                                    "knows (on Linux: egl, osmesa, glfw); unset it or set one of those")
    assert "Traceback" not in done.stderr


@pytest.mark.parametrize("command", [["train", "dt/hopper-medium"], ["finetune", "odt/hopper-medium-dt-architecture"]])
def test_a_run_whose_dataset_fails_announces_no_run_folder(capsys, tmp_path, command):
    """Before: "run folder: runs/... (watch it: tensorboard ...)", then the error, and no folder."""
    from seqrl.cli import main

    assert main([*command, f"data.dataset={tmp_path / 'nope.hdf5'}", "--run-dir", str(tmp_path / "run")]) == 2
    captured = capsys.readouterr()
    assert "run folder" not in captured.out and f"{tmp_path / 'nope.hdf5'}: no such file" in captured.err
    assert not (tmp_path / "run").exists()
