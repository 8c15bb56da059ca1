"""Kill a training run with SIGKILL at a random moment, resume it, and get the uninterrupted run.

The subprocess test kills real ``seqrl train`` processes. The crash-point test walks every file
operation of one checkpoint and of the end of a run: at each it copies the run folder as a
killed process would have left it (the file being written cut in half, a folder being deleted
half gone) and resumes from that copy.
"""

from __future__ import annotations

import os
import random
import shutil
from pathlib import Path

import pytest

from tests.conftest import TINY_MODEL
from tests.reliability.resume_checks import assert_same_run, cli_command, interrupted_and_straight, kill_when_logged

STEPS = 60
TRAIN_ARGS = [
    *TINY_MODEL,
    f"train.steps={STEPS}",
    "train.num_threads=1",
    "train.log_every=1",
    "train.checkpoint_every=3",
    "train.eval_every=30",
    "eval.episodes=1",
    "eval.max_episode_steps=30",
    "eval.target_returns=[3600]",
]


def train_command(dataset: Path, run_dir: Path, resume: bool = False) -> list[str]:
    return cli_command("train", dataset, TRAIN_ARGS, run_dir, resume)


@pytest.mark.parametrize("kills", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_sigkill_at_random_steps_then_resume_is_bitwise_identical(tmp_path, hopper_hdf5, kills):
    rng = random.Random(1)  # fixed: the kill steps are random but the same on every run of the test
    kill_steps = sorted(rng.sample(range(1, STEPS + 1), kills))
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    interrupted_and_straight(lambda run_dir, resume: train_command(hopper_hdf5, run_dir, resume), straight, interrupted,
                             kill_steps, lambda proc, step: kill_when_logged(proc, interrupted / "metrics.jsonl", step))
    assert_same_run(straight, interrupted)


# ----------------------------------------------------------------------------------------------
# Every crash point of a checkpoint write and of the end of a run, in process


class Killed(BaseException):
    """Ends the run at a crash point (a BaseException, so that no except clause swallows it)."""


class CrashPoints:
    """Counts the operations that change what a reader sees (renames, folder deletions).

    At operation number ``crash_at`` it copies the run folder into ``snapshot`` in the state a
    SIGKILL just before that operation would leave (with the file about to be renamed cut in
    half, or the folder about to be deleted half deleted) and raises ``Killed``.
    """

    def __init__(self, run_dir: Path, snapshot: Path | None = None, crash_at: int | None = None):
        self.run_dir, self.snapshot, self.crash_at = run_dir, snapshot, crash_at
        self.labels: list[str] = []

    def install(self, monkeypatch) -> None:
        import seqrl.utils.io as io_utils

        real_replace, real_rmtree, real_exchange = os.replace, shutil.rmtree, io_utils._exchange

        def replace(src, dst, *args, **kwargs):
            self.event(f"rename {Path(src).name} -> {Path(dst).name}", Path(src), cut_in_half)
            return real_replace(src, dst, *args, **kwargs)

        def rmtree(path, *args, **kwargs):
            if Path(path).exists():
                self.event(f"delete {Path(path).name}", Path(path), delete_half)
            return real_rmtree(path, *args, **kwargs)

        def exchange(a, b):
            self.event(f"swap {Path(a).name} <-> {Path(b).name}", Path(a), lambda path: None)
            return real_exchange(a, b)

        monkeypatch.setattr(os, "replace", replace)
        monkeypatch.setattr(shutil, "rmtree", rmtree)
        monkeypatch.setattr(io_utils, "_exchange", exchange)

    def event(self, label: str, path: Path, damage) -> None:
        index = len(self.labels)
        self.labels.append(label)
        if index == self.crash_at:
            shutil.copytree(self.run_dir, self.snapshot, symlinks=True)
            damage(self.snapshot / path.resolve().relative_to(self.run_dir.resolve()))
            raise Killed(label)


def cut_in_half(path: Path) -> None:
    """The file about to be renamed was complete; a kill a moment earlier finds it half written."""
    if path.is_file():
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])


def delete_half(path: Path) -> None:
    if path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.is_file())
        for p in files[: max(1, len(files) // 2)]:
            p.unlink()


def tiny_config(dataset: Path):
    from seqrl.config import load_config

    overrides = [f"data.dataset={dataset}", *TINY_MODEL, "train.steps=6", "train.num_threads=1", "train.log_every=1",
                 "train.checkpoint_every=2", "eval.episodes=1", "eval.max_episode_steps=20", "eval.target_returns=[3600]"]
    return load_config(None, overrides)


def test_a_crash_at_any_file_operation_resumes_to_the_same_run(tmp_path, hopper_hdf5, monkeypatch):
    from seqrl import api
    from seqrl.data.formats import load_dataset
    from seqrl.utils import logger

    monkeypatch.setattr(logger.RunLogger, "_tb", lambda self: None)  # TensorBoard is for viewing, not compared
    config, dataset = tiny_config(hopper_hdf5), load_dataset(hopper_hdf5)

    straight = tmp_path / "straight"
    counter = CrashPoints(straight)
    with monkeypatch.context() as patch:
        counter.install(patch)
        api.train(config, straight, progress=False, dataset=dataset)
    labels = counter.labels
    # crash points: the whole checkpoint at step 4 (the one after the first), then from the final
    # evaluation to the end (the checkpoint at step 6, the model folder, the table)
    first_at_4 = labels.index("rename .step_00000004.tmp -> step_00000004") - 2
    first_at_end = next(i for i, label in enumerate(labels) if label.startswith("rename .step_00000006.json"))
    points = [0, *range(first_at_4, first_at_4 + 7), *range(first_at_end, len(labels))]
    assert any(label.startswith("delete step_00000002") for label in (labels[i] for i in points))

    for crash_at in points:
        run_dir, snapshot = tmp_path / f"run{crash_at}", tmp_path / f"killed{crash_at}"
        crash = CrashPoints(run_dir, snapshot, crash_at)
        with monkeypatch.context() as patch:
            crash.install(patch)
            with pytest.raises(Killed):
                api.train(config, run_dir, progress=False, dataset=dataset)
        shutil.rmtree(run_dir)
        api.train(config, snapshot, resume=True, progress=False, dataset=dataset)
        try:
            assert_same_run(straight, snapshot)
        except AssertionError as exc:
            raise AssertionError(f"killed before '{labels[crash_at]}': {exc}") from None
        shutil.rmtree(snapshot)


def test_a_log_row_cut_short_by_a_kill_is_dropped_on_resume(tmp_path, hopper_hdf5):
    import torch

    from seqrl.config import TrainConfig
    from seqrl.data.formats import load_dataset
    from seqrl.data.sampling import SamplerConfig, WindowSampler
    from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
    from seqrl.training.trainer import Trainer
    from tests.reliability.resume_checks import assert_same_tensors, metrics_rows

    dataset = load_dataset(hopper_hdf5)
    cfg = TrainConfig(steps=6, batch_size=8, warmup_steps=2, log_every=1, checkpoint_every=2, num_threads=1)

    def trainer(run_dir):
        sampler = WindowSampler(dataset, SamplerConfig(context_length=3, batch_size=8), seed=0)
        torch.manual_seed(0)
        model = DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, n_head=2, context_length=3))
        return Trainer(model, cfg, run_dir=run_dir, progress=False), sampler

    straight, cut = tmp_path / "straight", tmp_path / "cut"
    tr, sampler = trainer(straight)
    tr.fit(sampler)
    tr, sampler = trainer(cut)
    tr.fit(sampler, steps=4)
    tr.logger.close()
    with open(cut / "metrics.jsonl", "a") as f:  # the kill came while row 5 was being written
        f.write('{"step": 5, "kind": "train", "lo')
    tr, sampler = trainer(cut)
    tr.fit(sampler, resume=True)
    assert metrics_rows(cut) == metrics_rows(straight)
    assert_same_tensors(straight / "checkpoints" / "step_00000006" / "model.safetensors",
                        cut / "checkpoints" / "step_00000006" / "model.safetensors")


def test_how_often_a_run_checkpoints_changes_nothing_it_computes(tmp_path, hopper_hdf5):
    """``train.checkpoint_every`` is an execution key (``seqrl.config.EXECUTION_KEYS``): a run
    killed and resumed with another value, say a campaign spec that checkpoints more often since,
    ends as the run that never checkpointed before its end."""
    from tests.reliability.resume_checks import (assert_same_tensors, eval_files, metrics_rows, run_to_end)

    def command(every: int, run_dir: Path, resume: bool = False) -> list[str]:
        args = [a for a in TRAIN_ARGS if not a.startswith("train.checkpoint_every=")]
        return cli_command("train", hopper_hdf5, [*args, f"train.checkpoint_every={every}"], run_dir, resume)

    rare, resumed = tmp_path / "rare", tmp_path / "resumed"
    run_to_end(command(1000, rare))
    interrupted_and_straight(lambda run_dir, resume: command(7 if resume else 3, run_dir, resume), tmp_path / "often",
                             resumed, [20], lambda proc, step: kill_when_logged(proc, resumed / "metrics.jsonl", step))
    for run in (tmp_path / "often", resumed):
        assert_same_tensors(rare / "model/model.safetensors", run / "model/model.safetensors")
        assert metrics_rows(rare) == metrics_rows(run) and eval_files(rare) == eval_files(run)
