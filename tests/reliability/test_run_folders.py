"""A run folder is owned by one process at a time, and only folders seqrl wrote are written in.

A second ``seqrl train`` (finetune, SAC run, sweep run) in a folder another process holds stops
at once, naming the folder and the holder's pid; the kernel drops a killed holder's lock, so its
``--resume`` is never blocked. A folder that is not empty and was not written by seqrl (or holds a
finished run whose checkpoints are gone) is refused and left as it was.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import TINY_MODEL
from tests.reliability.test_input_validation import (
    RUN_ARGS,
    assert_user_error,
    digest,
    seqrl,
)

HOLDER = """
import sys, time
from seqrl.utils.runs import run_lock
with run_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(600)
"""


def start(args: list, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, *map(str, args)], env=env, cwd=Path(__file__).parents[2], **kwargs)


def wait_for(condition, proc: subprocess.Popen, seconds: float = 300) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert proc.poll() is None, f"the first process ended early (exit {proc.returncode})"
        assert time.monotonic() < deadline, "the first process did not get going"
        time.sleep(0.2)


def kill(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait()


@pytest.fixture
def holder(tmp_path):
    """A process holding the lock of ``tmp_path / "held"``, as a running command does."""
    folder = tmp_path / "held"
    proc = start(["-c", HOLDER, folder], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    yield folder, proc
    if proc.poll() is None:
        kill(proc)


def test_a_second_train_in_a_folder_being_trained_is_refused(capsys, tmp_path, hopper_hdf5):
    run_dir = tmp_path / "run"
    first = start(["-m", "seqrl.cli", "train", f"data.dataset={hopper_hdf5}", *RUN_ARGS, "train.steps=1000000",
                   "train.checkpoint_every=1000000", "--run-dir", run_dir, "--no-progress"],
                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: (run_dir / "metrics.jsonl").exists(), first)
        rows_before = (run_dir / "metrics.jsonl").read_text().count("\n")
        # a fresh run with another seed (before the first has a checkpoint) would mix both runs' rows
        assert_user_error(capsys, ["train", f"data.dataset={hopper_hdf5}", *RUN_ARGS, "train.seed=5",
                                   "--run-dir", run_dir, "--no-progress"],
                          f"{run_dir}: in use by another seqrl process (pid {first.pid})")
        rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
        assert len(rows) >= rows_before and [r["step"] for r in rows] == sorted(r["step"] for r in rows)
        assert first.poll() is None  # the first run trains on
    finally:
        kill(first)


def test_a_killed_holder_does_not_block_resume(capsys, run_copy, tmp_path):
    dataset, run_dir = run_copy
    proc = start(["-c", HOLDER, run_dir], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    args = ["train", f"data.dataset={dataset}", *RUN_ARGS, "--run-dir", run_dir, "--resume", "--no-progress"]
    assert_user_error(capsys, args, f"{run_dir}: in use by another seqrl process (pid {proc.pid})")
    kill(proc)
    code, err = seqrl(capsys, *args)
    assert code == 0, err


def test_finetune_sac_and_sweep_runs_are_refused_in_a_held_folder(capsys, holder, hopper_hdf5, monkeypatch):
    from seqrl.experiments.runner import execute_run

    folder, proc = holder
    busy = f"{folder}: in use by another seqrl process (pid {proc.pid})"
    assert_user_error(capsys, ["finetune", f"data.dataset={hopper_hdf5}", *TINY_MODEL, "online.rounds=1",
                               "--run-dir", folder, "--no-progress"], busy)
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    assert_user_error(capsys, ["sac", "train", "Hopper-v5", "--run-dir", folder, "--steps", 20_000, "--no-progress"],
                      busy)
    # a sweep's worker passes over a run another process holds, and writes nothing in its folder
    outcome = execute_run({"name": "a/seed=0", "run_dir": str(folder), "config_sha256": "abc"})
    assert outcome["status"] == "busy" and outcome["error"] == "run by another seqrl sweep in this folder"
    assert sorted(p.name for p in folder.iterdir()) == [".seqrl.lock"]


# ----------------------------------------------------------------------------------------------
# Folders seqrl did not write, and finished runs without checkpoints


def test_a_users_own_folder_is_refused_and_left_alone(capsys, tmp_path, hopper_hdf5):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "config.yaml").write_text("my: own settings\n")
    (folder / "notes.txt").write_text("do not lose\n")
    before = digest(folder)
    for extra in ([], ["--resume"]):
        assert_user_error(capsys, ["train", f"data.dataset={hopper_hdf5}", *RUN_ARGS, "--run-dir", folder,
                                   "--no-progress", *extra], f"{folder}: not empty and not a seqrl run folder "
                                                             f"(holds 'notes.txt')")
    (folder / "notes.txt").unlink()
    before = digest(folder)
    assert_user_error(capsys, ["train", f"data.dataset={hopper_hdf5}", *RUN_ARGS, "--run-dir", folder,
                               "--no-progress"], f"{folder}: holds a run already; pass --resume")
    assert digest(folder) == before


def test_a_finished_run_whose_checkpoints_were_pruned_is_not_overwritten(capsys, run_copy):
    dataset, run_dir = run_copy
    shutil.rmtree(run_dir / "checkpoints")
    before = digest(run_dir)
    args = ["train", f"data.dataset={dataset}", *RUN_ARGS, "--run-dir", run_dir, "--no-progress"]
    assert_user_error(capsys, args, f"{run_dir}: holds a run already")
    assert_user_error(capsys, [*args, "--resume"],
                      f"{run_dir}: holds a finished run (model) whose checkpoints are gone")
    assert digest(run_dir) == before


def test_a_status_probe_at_the_moment_a_run_starts_does_not_make_it_busy(tmp_path):
    """``probe_lock`` (a sweep or `campaign run --dry-run` looking at the folder) holds a shared
    lock for an instant; a run taking its folder then waits it out instead of calling it busy
    (before, it failed as "in use by another seqrl process", and a shared sweep passed it over)."""
    import fcntl
    import threading

    from seqrl.utils.runs import LOCK_NAME, RunFolderBusy, run_lock

    folder = tmp_path / "run"
    folder.mkdir()
    probe = open(folder / LOCK_NAME, "a")
    fcntl.flock(probe, fcntl.LOCK_SH)
    threading.Timer(0.2, probe.close).start()
    with run_lock(folder):
        pass
    with open(folder / LOCK_NAME, "a") as holder:  # held for longer: busy, as before
        fcntl.flock(holder, fcntl.LOCK_SH)
        with pytest.raises(RunFolderBusy, match="in use by another seqrl process"):
            with run_lock(folder):
                pass
