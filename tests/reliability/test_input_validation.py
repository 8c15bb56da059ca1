"""Bad input at the boundary: one line naming the file, key or option, exit code 2, nothing damaged.

Complements tests/test_cli.py (missing files, unknown keys, wrong types, n_head, K < 1, unknown
environment, observation mismatch, truncated weights) and tests/data/test_formats.py (missing keys,
mismatched lengths, NaN rewards/observations, truncated HDF5). The command line runs in process
(``seqrl.cli.main``): the same code path as the ``seqrl`` command, without a new interpreter each time.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from seqrl import cli
from tests.conftest import TINY_MODEL, write_d4rl_file

RUN_ARGS = [*TINY_MODEL, "train.steps=4", "train.num_threads=1", "train.checkpoint_every=2", "eval.episodes=1",
            "eval.max_episode_steps=10", "eval.target_returns=[3600]"]


def seqrl(capsys, *args) -> tuple[int, str]:
    """Run the command line in process; returns (exit code, what it wrote to stderr)."""
    capsys.readouterr()
    code = cli.main([str(a) for a in args])
    return code, capsys.readouterr().err.strip()


def assert_user_error(capsys, args, *fragments) -> None:
    code, line = seqrl(capsys, *args)
    assert code == 2, line
    assert line.startswith("seqrl: error:") and "\n" not in line, line
    for fragment in fragments:
        assert fragment in line, line


def digest(folder: Path) -> dict[str, str]:
    """Every file's hash, except the run folder's lock file (it names the pid of its last owner)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".seqrl.lock"}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, hopper_arrays):
    root = tmp_path_factory.mktemp("finished")
    dataset = root / "hopper.hdf5"
    write_d4rl_file(dataset, hopper_arrays)
    run_dir = root / "run"
    assert cli.main(["train", f"data.dataset={dataset}", *RUN_ARGS, "--run-dir", str(run_dir), "--no-progress"]) == 0
    return dataset, run_dir


@pytest.fixture
def run_copy(finished_run, tmp_path):
    dataset, run_dir = finished_run
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    return dataset, copy


# ----------------------------------------------------------------------------------------------
# Datasets


def small_arrays(hopper_arrays, n=60):
    return {k: v[:n].copy() for k, v in hopper_arrays.items()}


def with_change(arrays, key, value):
    arrays = dict(arrays)
    arrays[key] = value(arrays[key]) if callable(value) else value
    return arrays


def nan_at(row):
    def change(array):
        array = array.astype(np.float32)
        array[row] = np.nan
        return array
    return change


BAD_DATASETS = {
    "empty": (lambda a: {k: v[:0] for k, v in a.items()}, "dataset has no transitions"),
    "text-observations": (lambda a: with_change(a, "observations", np.array([b"x"] * 60)),
                          "'observations' has dtype |S1, expected numbers"),
    "flat-observations": (lambda a: with_change(a, "observations", lambda x: x[:, 0]),
                          "'observations' has shape (60,), expected (N, observation size)"),
    "3d-actions": (lambda a: with_change(a, "actions", lambda x: np.stack([x, x], axis=2)),
                   "'actions' has shape (60, 3, 2)"),
    "two-reward-columns": (lambda a: with_change(a, "rewards", lambda x: np.stack([x, x], axis=1)),
                           "'rewards' has shape (60, 2), expected one value per step (60,)"),
    "terminal-flag-2": (lambda a: with_change(a, "terminals", lambda x: np.where(np.arange(60) == 7, 2.0, 0.0)),
                        "'terminals' must hold 0/1 flags, row 7 holds 2.0"),
    "timeout-flag-half": (lambda a: with_change(a, "timeouts", lambda x: np.where(np.arange(60) == 9, 0.5, 0.0)),
                          "'timeouts' must hold 0/1 flags, row 9 holds 0.5"),
    "nan-actions": (lambda a: with_change(a, "actions", nan_at(11)), "'actions' holds NaN or inf (first at row 11)"),
    "nan-next-observations": (lambda a: with_change(a, "next_observations", nan_at(12)),
                              "'next_observations' holds NaN or inf (first at row 12)"),
    "negative-discrete-actions": (lambda a: with_change(a, "actions", -np.ones(60, np.int64)),
                                  "'actions' holds a negative discrete action (first at row 0)"),
    "scalar-rewards": (lambda a: with_change(a, "rewards", np.float32(1.0)), "'rewards' is a scalar"),
}


@pytest.mark.parametrize("case", sorted(BAD_DATASETS))
def test_bad_dataset_files_are_named(capsys, tmp_path, hopper_arrays, case):
    make, message = BAD_DATASETS[case]
    path = tmp_path / f"{case}.hdf5"
    write_d4rl_file(path, make(small_arrays(hopper_arrays)))
    assert_user_error(capsys, ["data", "stats", path], f"{path}: ", message)


def test_a_step_both_terminal_and_timeout_ends_one_episode(tmp_path, hopper_arrays):
    from seqrl.data.formats import load_dataset

    arrays = small_arrays(hopper_arrays)
    arrays["terminals"][:] = arrays["timeouts"][:] = False
    arrays["terminals"][19] = arrays["timeouts"][19] = True  # Gymnasium allows both at once
    path = tmp_path / "both.hdf5"
    write_d4rl_file(path, arrays)
    dataset = load_dataset(path)
    assert dataset.episode_lengths.tolist() == [20, 40]


def test_export_of_a_bad_dataset_leaves_the_existing_output(capsys, tmp_path, hopper_arrays):
    good, bad, out = tmp_path / "good.hdf5", tmp_path / "bad.hdf5", tmp_path / "out.hdf5"
    write_d4rl_file(good, small_arrays(hopper_arrays))
    write_d4rl_file(bad, with_change(small_arrays(hopper_arrays), "rewards", nan_at(3)))
    assert seqrl(capsys, "data", "export", good, out)[0] == 0
    before = out.read_bytes()
    assert_user_error(capsys, ["data", "export", bad, out, "--overwrite"], "bad.hdf5: 'rewards' holds NaN")
    assert out.read_bytes() == before


# ----------------------------------------------------------------------------------------------
# Environment vs. dataset


@pytest.mark.parametrize("actions, message", [
    (lambda a: np.concatenate([a, a[:, :1]], axis=1), "actions have 4 dimensions, environment Hopper-v5 takes 3"),
    (lambda a: np.zeros(a.shape[0], np.int64), "discrete actions, environment Hopper-v5 takes continuous actions"),
])
def test_dataset_actions_that_do_not_fit_the_environment(capsys, tmp_path, hopper_arrays, actions, message):
    path = tmp_path / "odd-actions.hdf5"
    write_d4rl_file(path, with_change(small_arrays(hopper_arrays), "actions", actions))
    assert_user_error(capsys, ["train", f"data.dataset={path}", "eval.env_id=Hopper-v5", *RUN_ARGS,
                               "--run-dir", tmp_path / "r"], "odd-actions: ", message)
    assert not (tmp_path / "r").exists()


# ----------------------------------------------------------------------------------------------
# Configs


@pytest.mark.parametrize("override, message", [
    ("model.embed_dim=0", "embed_dim must be >= 1"),
    ("model.n_layer=0", "n_layer must be >= 1"),
    ("model.n_head=0", "n_head must be >= 1"),
    ("model.dropout=1.5", "dropout must be in [0, 1)"),
    ("train.grad_clip=0", "train.grad_clip must be > 0"),
    ("train.betas=[0.9,1.2]", "train.betas must be in [0, 1)"),
    ("train.weight_decay=-0.1", "train.weight_decay must be >= 0"),
    ("train.num_threads=0", "train.num_threads must be >= 1"),
    ("train.device=tpu", "train.device must be 'auto', 'cpu', 'cuda' or 'cuda:N'"),
    ("data.timestep_limit=0", "data.timestep_limit must be >= 1"),
    ("data.window_sampling=middle", "data.window_sampling must be one of start, end, got 'middle'"),
    ("eval.max_episode_steps=0", "eval.max_episode_steps must be >= 1"),
])
def test_impossible_config_values_are_named(capsys, finished_run, override, message):
    dataset, run_dir = finished_run
    before = digest(run_dir)
    # even aimed at a finished run with --resume, a bad value stops everything before any write
    assert_user_error(capsys, ["train", f"data.dataset={dataset}", *RUN_ARGS, override, "--run-dir", run_dir,
                               "--resume"], message)
    assert digest(run_dir) == before


@pytest.mark.parametrize("text, message", [
    ("train:\n  stepz: 3\n", "unknown key 'train.stepz'"),
    ("model:\n  embed_dim: big\n", "'model.embed_dim' must be an integer, got 'big'"),
    ("train: [1, 2\n", "not valid YAML"),
    ("base: missing.yaml\n", "missing.yaml: no such config file"),
    ("- just\n- a list\n", "top level must be a mapping"),
])
def test_bad_config_files_are_named(capsys, tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    code, line = seqrl(capsys, "train", path, "--run-dir", tmp_path / "r")
    assert code == 2 and message in line and ("bad.yaml" in line or "missing.yaml" in line), line
    assert not (tmp_path / "r").exists()


# ----------------------------------------------------------------------------------------------
# Checkpoints


def edit_json(path: Path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def record_checksum(weights: Path) -> None:
    """Re-record a rewritten weights file's digest, as a tool that writes whole checkpoints would:
    the checkpoint is then consistent, and what is tested is whether it fits."""
    from seqrl.training.checkpoint import file_sha256

    meta = weights.with_name(f"{weights.stem}.json")  # model.json, trainer.json
    edit_json(meta, lambda d: d["sha256"].update({weights.name: file_sha256(weights)}))


def drop_tensor(path: Path, name: str) -> None:
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(path))
    del tensors[name]
    save_file(tensors, str(path))
    record_checksum(path)


TAMPERED_MODELS = {
    "embed-dim-changed": (lambda m: edit_json(m / "model.json", lambda d: d["model"].update(embed_dim=32)),
                          ["model.safetensors: tensor '", "has shape", "the config in model.json needs"]),
    "missing-tensor": (lambda m: drop_tensor(m / "model.safetensors", "embed_return.weight"),
                       ["model.safetensors: missing tensor 'embed_return.weight'"]),
    "unknown-key": (lambda m: edit_json(m / "model.json", lambda d: d["model"].update(n_experts=4)),
                    ["model.json: unknown key 'model.n_experts'"]),
    "heads-do-not-divide": (lambda m: edit_json(m / "model.json", lambda d: d["model"].update(n_head=3)),
                            ["model.json", "n_head (3) must divide the embedding size (16)"]),
    "not-json": (lambda m: (m / "model.json").write_text("{\"model\": "), ["model.json: not valid JSON"]),
    "no-weights": (lambda m: (m / "model.safetensors").unlink(), ["model.safetensors: missing"]),
}


@pytest.mark.parametrize("case", sorted(TAMPERED_MODELS))
def test_tampered_model_folders_are_named_and_nothing_is_overwritten(capsys, run_copy, tmp_path, case):
    _, run_dir = run_copy
    tamper, fragments = TAMPERED_MODELS[case]
    tamper(run_dir / "model")
    output = tmp_path / "eval.json"
    output.write_text('{"kept": true}\n')
    assert_user_error(capsys, ["eval", run_dir, "--episodes", 1, "--max-episode-steps", 5, "--output", output],
                      *fragments)
    assert output.read_text() == '{"kept": true}\n'


def latest_checkpoint(run_dir: Path) -> Path:
    root = run_dir / "checkpoints"
    return root / json.loads((root / "latest.json").read_text())["folder"]


def shrink_moment(folder: Path) -> None:
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(folder / "trainer.safetensors"))
    name = next(k for k in sorted(tensors) if k.endswith("exp_avg") and tensors[k].ndim == 2)
    tensors[name] = tensors[name][:1].contiguous()
    save_file(tensors, str(folder / "trainer.safetensors"))
    record_checksum(folder / "trainer.safetensors")


TAMPERED_RUNS = {
    "rng-state-missing": (lambda r: drop_tensor(latest_checkpoint(r) / "trainer.safetensors", "rng.torch"),
                          ["does not fit this run (KeyError: 'rng.torch')"]),
    "optimizer-moment-reshaped": (lambda r: shrink_moment(latest_checkpoint(r)), ["does not fit this run", "exp_avg"]),
    "checkpoint-config-changed": (
        lambda r: edit_json(latest_checkpoint(r) / "model.json", lambda d: d["model"].update(embed_dim=32)),
        ["model.safetensors: tensor '", "the config in model.json needs"]),
    "pointer-to-nowhere": (lambda r: (r / "checkpoints" / "latest.json").write_text('{"step": 8, "folder": "step_00000008"}'),
                           ["step_00000008/model.safetensors: missing from the latest checkpoint"]),
    "pointer-not-json": (lambda r: (r / "checkpoints" / "latest.json").write_text('{"step": 4, "fol'),
                         ["latest.json: corrupt checkpoint pointer"]),
    "run-config-changed": (lambda r: (r / "config.yaml").write_text((r / "config.yaml").read_text().replace(
                           "steps: 4", "steps: 5")), ["config.yaml: the run was started with a different config"]),
}


@pytest.mark.parametrize("case", sorted(TAMPERED_RUNS))
def test_resuming_a_tampered_run_is_refused_and_changes_nothing(capsys, run_copy, case):
    dataset, run_dir = run_copy
    tamper, fragments = TAMPERED_RUNS[case]
    tamper(run_dir)
    before = digest(run_dir)
    assert_user_error(capsys, ["train", f"data.dataset={dataset}", *RUN_ARGS, "--run-dir", run_dir, "--resume",
                               "--no-progress"], *fragments)
    assert digest(run_dir) == before


def test_a_run_resumes_with_another_precision_thread_count_or_device_but_not_another_config(tmp_path):
    import dataclasses

    from seqrl.config import ConfigError, ExperimentConfig, TrainConfig
    from seqrl.setup import check_run_folder

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    started = ExperimentConfig(train=TrainConfig(precision="bf16", num_threads=1))
    (run_dir / "config.yaml").write_text(started.to_yaml())
    # another machine: fp32 where bf16 would be emulated, its cores, its device
    elsewhere = dataclasses.replace(started, train=TrainConfig(precision="fp32", num_threads=2, device="cpu"))
    check_run_folder(elsewhere, run_dir, resume=True)
    longer = dataclasses.replace(started, train=TrainConfig(precision="bf16", num_threads=1, steps=5))
    with pytest.raises(ConfigError, match="config.yaml: the run was started with a different config"):
        check_run_folder(longer, run_dir, resume=True)


@pytest.mark.parametrize("saved, message", [
    ({"env_id": "Hopper-v5", "seed": 0, "total_steps": 15_000},
     "config.json: the run was started with a different config"),
    ({"env_id": "Hopper-v5", "sed": 0}, "config.json: not a SAC config (unknown SAC config key(s): sed)"),
])
def test_sac_resume_with_another_config_is_refused(capsys, tmp_path, monkeypatch, saved, message):
    from seqrl.behaviour.sac import SACConfig

    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    run_dir = tmp_path / "sac"
    run_dir.mkdir()
    fields = SACConfig().to_dict() if "sed" not in saved else {}
    (run_dir / "config.json").write_text(json.dumps({**fields, **saved}))
    before = digest(run_dir)
    assert_user_error(capsys, ["sac", "train", "Hopper-v5", "--run-dir", run_dir, "--steps", 20_000], message)
    assert digest(run_dir) == before


@pytest.mark.parametrize("command", ["train", "finetune"])
def test_resume_without_a_run_folder_is_refused(capsys, tmp_path, monkeypatch, command):
    """Before: `seqrl train --resume` started a new 100k-step run in a new timestamped folder."""
    monkeypatch.chdir(tmp_path)
    assert_user_error(capsys, [command, "--resume"], "--resume needs the run folder to continue: pass --run-dir")
    assert not (tmp_path / "runs").exists()  # the default output_dir


def test_sac_run_with_another_config_is_refused_through_the_api_too(tmp_path, monkeypatch):
    """Before: a ValueError traceback from SACRun (only the CLI checked first)."""
    from seqrl.behaviour.sac import SACConfig, SACRun
    from seqrl.config import ConfigError

    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    run_dir = tmp_path / "sac"
    run_dir.mkdir()
    (run_dir / "config.json").write_text(json.dumps(SACConfig(total_steps=15_000).to_dict()))
    before = digest(run_dir)
    with pytest.raises(ConfigError, match="config.json: the run was started with a different config"):
        SACRun(SACConfig(total_steps=20_000), run_dir).train(progress=False)
    assert digest(run_dir) == before


@pytest.mark.parametrize("env_id, message", [
    ("Nope-v5", "unknown environment id 'Nope-v5'"),
    ("CartPole-v1", "CartPole-v1: SAC needs continuous actions (a 1-d Box), CartPole-v1 has Discrete(2)"),
])
def test_sac_in_an_environment_it_cannot_learn_is_refused_before_anything_is_written(capsys, tmp_path, env_id, message):
    """Before: a gymnasium NameNotFound traceback, and an IndexError after config.json was written."""
    assert_user_error(capsys, ["sac", "train", env_id, "--run-dir", tmp_path / "sac", "--steps", 20_000], message)
    assert not (tmp_path / "sac").exists()
