"""A write interrupted mid-way leaves the previous good file (or folder, or dataset) in place.

Interruptions are simulated by making the writer fail after it has written part of its bytes;
one test kills a real process mid-write instead (``os._exit`` runs no cleanup, like SIGKILL).
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import torch

from seqrl.data.formats import load_d4rl_hdf5, load_dataset, load_minari, write_d4rl_hdf5, write_minari
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.training.checkpoint import load_model, save_model
from seqrl.utils import io as io_utils
from seqrl.utils.io import atomic_write_json, replace_dir


class Interrupted(Exception):
    pass


def half_then_fail(real_write):
    """A ``write_bytes``-like function that writes half of the data, then fails."""

    def write(path, data):
        real_write(path, data[: len(data) // 2])
        raise Interrupted(str(path))

    return write


@pytest.fixture
def out(tmp_path):
    """An empty folder of the test's own (tmp_path also holds the test's Minari store)."""
    folder = tmp_path / "out"
    folder.mkdir()
    return folder


def visible_files(folder: pathlib.Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if not p.name.startswith("."))


def test_atomic_write_json_interrupted_keeps_the_previous_file(out, monkeypatch):
    path = out / "result.json"
    atomic_write_json(path, {"score": 1.0})
    with monkeypatch.context() as patch, pytest.raises(Interrupted):
        patch.setattr(pathlib.Path, "write_bytes", half_then_fail(pathlib.Path.write_bytes))
        atomic_write_json(path, {"score": 2.0, "padding": "x" * 1000})
    assert json.loads(path.read_text()) == {"score": 1.0}
    assert [p.name for p in out.iterdir()] == ["result.json"]  # the temporary file is gone


def test_a_process_killed_mid_write_leaves_the_previous_file(out):
    path = out / "result.json"
    atomic_write_json(path, {"score": 1.0})
    script = f"""
import os, pathlib
from seqrl.utils.io import atomic_write_json
def write_half_then_die(self, data):
    with open(self, "wb") as f:
        f.write(data[: len(data) // 2])
        f.flush()
    os._exit(9)  # no finally blocks, no cleanup: what SIGKILL leaves
pathlib.Path.write_bytes = write_half_then_die
atomic_write_json({str(path)!r}, {{"score": 2.0, "padding": "x" * 100000}})
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 9, proc.stderr
    assert json.loads(path.read_text()) == {"score": 1.0}
    leftovers = [p.name for p in out.iterdir() if p.name != "result.json"]
    assert len(leftovers) == 1 and leftovers[0].startswith(".result.json.") and leftovers[0].endswith(".tmp")
    atomic_write_json(path, {"score": 3.0})  # the next write is not disturbed by the leftover
    assert json.loads(path.read_text()) == {"score": 3.0}


def tiny_model(seed: int) -> DecisionTransformer:
    torch.manual_seed(seed)
    return DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, n_head=2, context_length=3))


@pytest.mark.parametrize("failing", ["weights", "config"])
def test_save_model_interrupted_keeps_the_previous_model_folder(out, monkeypatch, failing):
    folder = out / "model"
    old, new = tiny_model(0), tiny_model(1)
    save_model(folder, old, {"return_scale": 1000.0})
    before = {name: (folder / name).read_bytes() for name in ("model.safetensors", "model.json")}
    real_write, broken_write = pathlib.Path.write_bytes, half_then_fail(pathlib.Path.write_bytes)
    target = {"weights": "model.safetensors", "config": "model.json"}[failing]

    def write(path, data):  # the temporary file of ``target`` is written half, then the save fails
        return (broken_write if f".{target}." in path.name else real_write)(path, data)

    with monkeypatch.context() as patch, pytest.raises(Interrupted):
        patch.setattr(pathlib.Path, "write_bytes", write)
        save_model(folder, new, {"return_scale": 2000.0})
    assert {name: (folder / name).read_bytes() for name in before} == before
    loaded, info = load_model(folder)
    assert info["return_scale"] == 1000.0
    assert all(torch.equal(p, q) for p, q in zip(loaded.state_dict().values(), old.state_dict().values()))
    save_model(folder, new, {"return_scale": 2000.0})  # a later save replaces it whole
    assert load_model(folder)[1]["return_scale"] == 2000.0
    assert visible_files(out) == ["model", "model/model.json", "model/model.safetensors"]


@pytest.mark.parametrize("exchange", [True, False])
def test_replace_dir_swaps_folders_whole(out, monkeypatch, exchange):
    if not exchange:  # the two-rename fallback, for systems without renameat2(RENAME_EXCHANGE)
        monkeypatch.setattr(io_utils, "_exchange", lambda a, b: False)
    old, new = out / "data", out / ".data.tmp"
    for folder, text in ((old, "old"), (new, "new")):
        folder.mkdir()
        (folder / "a.txt").write_text(text)
    (old / "only-old.txt").write_text("old")
    replace_dir(new, old)
    assert sorted(p.name for p in out.iterdir()) == ["data"]
    assert sorted(p.name for p in old.iterdir()) == ["a.txt"] and (old / "a.txt").read_text() == "new"


def test_write_d4rl_hdf5_interrupted_keeps_the_previous_file(out, hopper_hdf5, monkeypatch):
    import h5py

    dataset = load_dataset(hopper_hdf5)
    path = out / "export.hdf5"
    write_d4rl_hdf5(dataset.select_episodes(np.arange(3)), path)
    before = path.read_bytes()
    calls = []
    real_create = h5py.Group.create_dataset

    def create_then_fail(self, name, *args, **kwargs):
        calls.append(name)
        if len(calls) == 3:  # observations and actions are written, rewards are not
            raise Interrupted(name)
        return real_create(self, name, *args, **kwargs)

    with monkeypatch.context() as patch, pytest.raises(Interrupted):
        patch.setattr(h5py.Group, "create_dataset", create_then_fail)
        write_d4rl_hdf5(dataset, path)
    assert path.read_bytes() == before
    assert load_d4rl_hdf5(path).num_episodes == 3
    assert [p.name for p in out.iterdir()] == ["export.hdf5"]


def test_write_minari_interrupted_keeps_the_previous_dataset(hopper_hdf5, minari_store, monkeypatch):
    import minari

    dataset = load_dataset(hopper_hdf5)
    small = dataset.select_episodes(np.arange(4))
    write_minari(small, "seqrl/test/tiny-v0", "Hopper-v5", algorithm_name="random")
    real_create = minari.create_dataset_from_buffers

    def create_part_then_fail(dataset_id, buffer, **kwargs):
        real_create(dataset_id=dataset_id, buffer=buffer[:2], **kwargs)  # a dataset of 2 episodes...
        raise Interrupted(dataset_id)  # ...then the interruption, before it is moved into place

    with monkeypatch.context() as patch, pytest.raises(Interrupted):
        patch.setattr(minari, "create_dataset_from_buffers", create_part_then_fail)
        write_minari(dataset, "seqrl/test/tiny-v0", "Hopper-v5", algorithm_name="random", overwrite=True)
    back = load_minari("seqrl/test/tiny-v0")
    assert back.num_episodes == 4 and np.array_equal(back.actions, small.actions)
    assert list(minari.list_local_datasets()) == ["seqrl/test/tiny-v0"]
    assert not [p for p in minari_store.iterdir() if p.name.startswith(".")]  # no scratch folder left
    write_minari(dataset, "seqrl/test/tiny-v0", "Hopper-v5", algorithm_name="random", overwrite=True)
    assert load_minari("seqrl/test/tiny-v0").num_episodes == dataset.num_episodes


def test_a_writer_killed_mid_minari_write_leaves_nothing_usable(hopper_hdf5, minari_store):
    """SIGKILL runs no cleanup: the scratch folder stays, but it is hidden from Minari and seqrl."""
    import shutil

    import minari

    from seqrl.data.dataset import DatasetError

    dataset = load_dataset(hopper_hdf5).select_episodes(np.arange(2))
    write_minari(dataset, "seqrl/test/done-v0", "Hopper-v5", algorithm_name="random")
    # what a writer killed just before its final rename leaves: a complete dataset in a scratch folder
    scratch = minari_store / ".seqrl-writing-killed" / "seqrl" / "test" / "half-v0"
    shutil.copytree(minari_store / "seqrl" / "test" / "done-v0", scratch)
    assert list(minari.list_local_datasets()) == ["seqrl/test/done-v0"]
    with pytest.raises(DatasetError, match="half-v0: no such dataset"):
        load_dataset("seqrl/test/half-v0")
    write_minari(dataset, "seqrl/test/half-v0", "Hopper-v5", algorithm_name="random")  # can be written anew
    assert load_minari("seqrl/test/half-v0").num_episodes == 2


def test_eval_result_save_interrupted_keeps_the_previous_file(out, monkeypatch):
    from seqrl.evaluation.rollout import load_eval_result
    from seqrl.evaluation.rollout import EvalResult

    summary = {"target_return": 3600.0, "episodes": 1, "return_mean": 10.0, "return_std": 0.0, "length_mean": 5.0,
               "length_std": 0.0, "normalized_mean": None, "normalized_std": None}
    path = out / "eval" / "step_00000010.json"
    EvalResult("Hopper-v5", [summary], [], 5, 0.1, {"step": 10}).save(path)
    with monkeypatch.context() as patch, pytest.raises(Interrupted):
        patch.setattr(pathlib.Path, "write_bytes", half_then_fail(pathlib.Path.write_bytes))
        EvalResult("Hopper-v5", [{**summary, "return_mean": 99.0}], [], 5, 0.1, {"step": 10}).save(path)
    assert load_eval_result(path).summaries[0]["return_mean"] == 10.0
    assert [p.name for p in path.parent.iterdir()] == [path.name]


def test_make_dataset_interrupted_during_collection_writes_nothing(out, minari_store, monkeypatch):
    from seqrl.data.formats import minari_store_root

    import gymnasium as gym
    import minari

    from seqrl.collection.datasets import make_dataset

    hdf5 = out / "hopper-random.hdf5"
    real_step = gym.vector.SyncVectorEnv.step
    steps = []

    def step_then_fail(self, actions):
        steps.append(1)
        if len(steps) == 40:
            raise Interrupted("collector")
        return real_step(self, actions)

    with monkeypatch.context() as patch, pytest.raises(Interrupted):
        patch.setattr(gym.vector.SyncVectorEnv, "step", step_then_fail)
        make_dataset("hopper-random-v5", transitions=200, num_envs=2, hdf5_path=hdf5, progress=False)
    assert len(steps) == 40  # it was stopped half way through (200 steps = 100 vector steps)
    assert not minari.list_local_datasets() and not hdf5.exists()
    assert [p.name for p in minari_store.iterdir()] == [".seqrl-locks"]  # the makers' lock files, no partial dataset
    # nothing to clean up by hand: the same command simply runs again (in the test's own store)
    assert minari_store_root() == minari_store
    make_dataset("hopper-random-v5", transitions=200, num_envs=2, hdf5_path=hdf5, progress=False)
    assert load_dataset("hopper-random-v5").num_transitions == 200 == load_dataset(hdf5).num_transitions


def test_collecting_a_run_interrupted_keeps_the_collected_files_whole(out, monkeypatch):
    """`campaign collect` (and run --collect) writes into the repository: a copy cut short by a
    lost machine must not leave a cut file there to be committed."""
    import shutil

    from research.campaign.run import copy_results

    run, dest = out / "run", out / "results"
    (run / "eval").mkdir(parents=True)
    (run / "config.yaml").write_text("train: {steps: 20}\n")
    (run / "eval" / "step_00000020.json").write_text(json.dumps({"step": 20, "episodes": [1.0] * 500}))
    copy_results(run, dest)
    before = (dest / "eval" / "step_00000020.json").read_bytes()
    (run / "eval" / "step_00000020.json").write_text(json.dumps({"step": 20, "episodes": [2.0] * 500}))

    def copy_half_then_fail(source, target, **kwargs):  # whichever way the bytes are written
        pathlib.Path(target).write_bytes(pathlib.Path(source).read_bytes()[:100])
        raise Interrupted(str(target))

    with monkeypatch.context() as patch, pytest.raises(Interrupted):
        patch.setattr(pathlib.Path, "write_bytes", half_then_fail(pathlib.Path.write_bytes))
        patch.setattr(shutil, "copyfile", copy_half_then_fail)
        copy_results(run, dest)
    assert (dest / "eval" / "step_00000020.json").read_bytes() == before
    assert visible_files(dest) == ["config.yaml", "eval", "eval/step_00000020.json"]


@pytest.mark.parametrize("where", ["a_file/out.json", "/proc/out.json"])
def test_a_file_that_cannot_be_made_is_named_not_its_temporary_file(out, where):
    """Before: "[Errno 2] No such file or directory: '/proc/.out.json.yfbpood1.tmp'"."""
    from seqrl.cli import _error_line

    (out / "a_file").write_text("")
    target = out / where if not where.startswith("/") else pathlib.Path(where)
    with pytest.raises(OSError) as caught:
        atomic_write_json(target, {"a": 1})
    assert _error_line(caught.value).startswith(f"{target}: cannot write a file there (")
    assert ".tmp" not in _error_line(caught.value)
