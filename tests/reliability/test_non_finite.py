"""No silent NaN: non-finite config values, data that overflow float32, one bad element in a row,
a loss that goes non-finite, and weights that are corrupt or non-finite."""

from __future__ import annotations

import json
import struct

import warnings

import numpy as np
import pytest

from tests.conftest import write_d4rl_file
from tests.reliability.test_input_validation import (
    RUN_ARGS,
    assert_user_error,
    digest,
    latest_checkpoint,
    record_checksum,
    small_arrays,
    with_change,
)


@pytest.mark.parametrize("override", [
    "train.learning_rate=.nan", "train.grad_clip=.inf", "data.return_scale=.nan", "model.layer_norm_eps=.nan",
    "train.state_loss_weight=.nan", "eval.target_returns=[.inf]",
])
def test_non_finite_config_values_are_refused_before_anything_is_written(capsys, tmp_path, hopper_hdf5, override):
    key = override.split("=")[0]
    assert_user_error(capsys, ["train", f"data.dataset={hopper_hdf5}", *RUN_ARGS, override, "--run-dir", tmp_path / "r",
                               "--no-progress"], f"'{key}' must be a finite number")
    assert not (tmp_path / "r").exists()


def test_python_configs_refuse_non_finite_values_too():
    from seqrl.config import ConfigError, TrainConfig

    with pytest.raises(ConfigError, match="train.learning_rate must be finite"):
        TrainConfig(learning_rate=float("nan"))


def element_at(row: int, column: int, value: float):
    def change(array):
        array = array.astype(np.float32)
        array[row, column] = value
        return array
    return change


@pytest.mark.parametrize("key, change, message", [
    ("observations", element_at(13, 2, np.nan), "'observations' holds NaN or inf (first at row 13)"),
    ("actions", element_at(11, 1, np.inf), "'actions' holds NaN or inf (first at row 11)"),
    ("next_observations", element_at(4, 0, -np.inf), "'next_observations' holds NaN or inf (first at row 4)"),
])
def test_one_bad_element_in_a_row_is_a_one_line_error(capsys, tmp_path, hopper_arrays, key, change, message):
    path = tmp_path / "one-bad.hdf5"
    write_d4rl_file(path, with_change(small_arrays(hopper_arrays), key, change))
    assert_user_error(capsys, ["data", "stats", path], f"{path}: {message}")


@pytest.mark.parametrize("change, message", [
    (lambda r: np.where(np.arange(60) == 5, 1e30, r), "'rewards' holds 1e+30 at row 5"),
    (lambda r: np.full(60, 1e18), "'rewards' of episode 0 (from row 0) sum to"),
])
def test_rewards_that_overflow_float32_in_training_are_refused(capsys, tmp_path, hopper_arrays, change, message):
    path = tmp_path / "huge.hdf5"
    arrays = with_change(small_arrays(hopper_arrays), "rewards", change)
    arrays["terminals"][:] = arrays["timeouts"][:] = False
    write_d4rl_file(path, arrays)
    assert_user_error(capsys, ["data", "stats", path], f"{path}: {message}")


def test_a_float64_value_beyond_float32s_range_is_one_line_without_numpys_warning(capsys, tmp_path, hopper_arrays):
    path = tmp_path / "float64.hdf5"
    arrays = small_arrays(hopper_arrays)
    arrays["rewards"] = np.where(np.arange(len(arrays["rewards"])) == 5, 1e300, arrays["rewards"]).astype(np.float64)
    write_d4rl_file(path, arrays, dtype=np.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # numpy's "overflow encountered in cast" fails the test
        assert_user_error(capsys, ["data", "stats", path], f"{path}: 'rewards' holds 1e+300 at row 5: beyond float32's range")


def test_a_loss_that_goes_nan_stops_the_run_and_keeps_the_last_good_checkpoint(capsys, tmp_path, hopper_hdf5,
                                                                               monkeypatch):
    from seqrl.training import losses
    from seqrl.training.checkpoint import load_model

    calls = {"n": 0}
    original = losses.DTObjective.__call__

    def nan_at_step_7(self, model, batch):
        loss, metrics = original(self, model, batch)
        calls["n"] += 1
        return (loss * float("nan") if calls["n"] == 7 else loss), metrics

    monkeypatch.setattr(losses.DTObjective, "__call__", nan_at_step_7)
    run_dir = tmp_path / "run"
    assert_user_error(capsys, ["train", f"data.dataset={hopper_hdf5}", *RUN_ARGS, "train.steps=10",
                               "--run-dir", run_dir, "--no-progress"],
                      "training stopped at step 7: the loss is nan", "step_00000006, is kept")
    assert latest_checkpoint(run_dir).name == "step_00000006"
    model, _ = load_model(latest_checkpoint(run_dir))  # complete, and finite
    assert all(bool(p.isfinite().all()) for p in model.parameters())
    assert not (run_dir / "model").exists()
    assert max(json.loads(line)["step"] for line in (run_dir / "metrics.jsonl").read_text().splitlines()) < 7


# ----------------------------------------------------------------------------------------------
# Weights


def flip_tensor_bytes(path):
    data = bytearray(path.read_bytes())
    header = struct.unpack("<Q", data[:8])[0]
    start = 8 + header + (len(data) - 8 - header) // 2  # inside the tensor data; the header stays intact
    data[start:start + 4] = bytes(b ^ 0x5A for b in data[start:start + 4])
    path.write_bytes(bytes(data))


def write_nan_weight(path):
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(path))
    name = min(tensors)
    tensors[name] = tensors[name].clone()
    tensors[name].view(-1)[0] = float("nan")
    save_file(tensors, str(path))
    record_checksum(path)  # a consistent file whose values are not finite


@pytest.mark.parametrize("tamper, message", [
    (flip_tensor_bytes, "model.safetensors: checksum mismatch with model.json"),
    (write_nan_weight, "holds NaN or inf"),
])
def test_corrupt_or_non_finite_weights_are_refused(capsys, run_copy, tamper, message):
    _, run_dir = run_copy
    tamper(run_dir / "model" / "model.safetensors")
    assert_user_error(capsys, ["eval", run_dir, "--episodes", 1, "--max-episode-steps", 5], message)


def test_corrupt_trainer_state_is_refused_on_resume(capsys, run_copy):
    dataset, run_dir = run_copy
    flip_tensor_bytes(latest_checkpoint(run_dir) / "trainer.safetensors")
    before = digest(run_dir)
    assert_user_error(capsys, ["train", f"data.dataset={dataset}", *RUN_ARGS, "--run-dir", run_dir, "--resume",
                               "--no-progress"], "trainer.safetensors: checksum mismatch with trainer.json")
    assert digest(run_dir) == before


def test_a_corrupt_sac_checkpoint_is_refused(capsys, tmp_path, monkeypatch):
    from seqrl.behaviour.sac import SACConfig

    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    run_dir = tmp_path / "sac"
    folder = run_dir / "checkpoint" / "step_00001000"
    folder.mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps(SACConfig(total_steps=20_000).to_dict()))
    (run_dir / "checkpoint" / "latest.json").write_text('{"step": 1000, "dir": "step_00001000"}')
    (folder / "learner.safetensors").write_bytes(b"bytes that changed after the digest was taken")
    (folder / "state.json").write_text(json.dumps({"step": 1000, "sha256": {"learner.safetensors": "0" * 64}}))
    before = digest(run_dir)
    assert_user_error(capsys, ["sac", "train", "Hopper-v5", "--run-dir", run_dir, "--steps", 20_000, "--no-progress"],
                      "learner.safetensors: checksum mismatch with state.json")
    assert digest(run_dir) == before
