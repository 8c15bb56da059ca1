"""Kill a sweep (the runner and its worker, the whole process group) with SIGKILL while its second
run trains, start it again, and get the sweep run without interruption.

The re-run skips the finished run, resumes the interrupted one from its checkpoint (its rows up
to the checkpoint are the killed worker's own, timing fields and all), takes over the lock the
killed runner left, and marks no run done or failed wrongly.

Every run is a fresh interpreter that imports torch, which is most of these tests' time: the
default test runs the killed runner as a fork of pytest and the re-run in process; the slow one
runs ``seqrl sweep`` itself each time.
"""

from __future__ import annotations

import io
import json
import multiprocessing as mp
import os
import random
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from tests.conftest import TINY_MODEL
from tests.reliability.resume_checks import assert_same_run, final_checkpoint, kill_after_rows, run_to_end

STEPS, EVAL_EVERY = 24, 12
RUN_ARGS = [*TINY_MODEL, f"train.steps={STEPS}", "train.num_threads=1", "train.log_every=1",
            "train.checkpoint_every=3", "eval.episodes=1", "eval.max_episode_steps=20"]
ROWS = STEPS + STEPS // EVAL_EVERY  # of one run: a train row per step, an eval row per evaluation (one target)
FIRST, SECOND = "context_length=4/seed=0", "context_length=5/seed=0"
KILL_AT = random.Random(8).randrange(1, ROWS)  # rows of the second run; fixed so every test run is the same


def write_spec(path: Path, dataset: Path) -> Path:
    spec = {
        "name": "killed",
        "base": {"data": {"dataset": str(dataset)}},
        "overrides": RUN_ARGS,
        "grid": {"model.context_length": [4, 5]},
        "seeds": [0],
        "evaluation": {"every": EVAL_EVERY, "target_returns": [3600], "episodes": 1},
    }
    path.write_text(yaml.safe_dump(spec))
    return path


def markers(sweep_dir: Path, run: str) -> set[str]:
    return {name for name in ("done.json", "failed.json") if (sweep_dir / "runs" / run / name).exists()}


@dataclass
class Killed:
    """What the killed sweep left, to hold the re-run to."""

    first_done: str  # the finished run's done.json
    rows_before: list[str]  # the interrupted run's metrics.jsonl lines up to its checkpoint


def kill_during_second_run(runner, killed: Path) -> Killed:
    """SIGKILL the runner's process group once the second run has logged ``KILL_AT`` rows."""
    kill_after_rows(runner, killed / "runs" / SECOND / "metrics.jsonl", KILL_AT, group=True)
    holders = json.loads((killed / ".lock").read_text())["holders"]
    assert [h["pid"] for h in holders] == [runner.pid]  # left behind by the killed runner
    assert markers(killed, FIRST) == {"done.json"} and markers(killed, SECOND) == set()
    second = killed / "runs" / SECOND
    checkpoint = json.loads((second / "checkpoints" / "latest.json").read_text())["step"]
    rows_before = [line for line in (second / "metrics.jsonl").read_text().splitlines()
                   if line.endswith("}") and json.loads(line)["step"] <= checkpoint]
    return Killed((killed / "runs" / FIRST / "done.json").read_text(), rows_before)


def assert_rerun_finished_the_sweep(killed: Path, straight: Path, left: Killed) -> None:
    assert not (killed / ".lock").exists()
    assert (killed / "runs" / FIRST / "done.json").read_text() == left.first_done  # skipped, not run again
    for run in (FIRST, SECOND):
        assert markers(killed, run) == {"done.json"}
    second = killed / "runs" / SECOND
    assert_same_run(straight / "runs" / SECOND, second)
    # resumed, not started over: the rows up to the checkpoint are the killed worker's, steps_per_s included
    assert (second / "metrics.jsonl").read_text().splitlines()[:len(left.rows_before)] == left.rows_before
    assert final_checkpoint(second).name == f"step_{STEPS:08d}"


# ----------------------------------------------------------------------------------------------
# The runner forked from pytest, re-run in process


def _sweep_in_own_group(spec: str, sweep_dir: str) -> None:
    os.setsid()
    from seqrl.experiments import run_sweep

    run_sweep(spec, sweep_dir, workers=1, log=None)


class ForkedRunner:
    """``run_sweep`` in a fork of this process that leads its own process group (torch is imported
    already), with what ``kill_when(..., group=True)`` uses of ``subprocess.Popen``."""

    def __init__(self, spec: Path, sweep_dir: Path):
        self.process = mp.get_context("fork").Process(target=_sweep_in_own_group, args=(str(spec), str(sweep_dir)))
        self.process.start()
        self.pid = self.process.pid
        self.stderr = io.StringIO("(see the runs' log.txt)")

    @property
    def returncode(self) -> int | None:
        return self.process.exitcode

    def poll(self) -> int | None:
        return self.process.exitcode

    def wait(self) -> int | None:
        self.process.join()
        return self.process.exitcode


def test_sweep_killed_mid_run_then_rerun_skips_done_runs_and_resumes_the_interrupted_one(tmp_path, hopper_hdf5):
    from seqrl.experiments import run_sweep
    from seqrl.experiments.runner import execute_run, payload_for
    from seqrl.experiments.spec import expand, load_spec

    spec = write_spec(tmp_path / "spec.yaml", hopper_hdf5)
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    runner = ForkedRunner(spec, killed)
    # meanwhile, the second run uninterrupted, as a sweep's worker runs it
    plan = next(p for p in expand(load_spec(spec)) if p.name == SECOND)
    assert execute_run(payload_for(straight, plan, threads=1))["status"] == "done"
    left = kill_during_second_run(runner, killed)

    result = run_sweep(spec, killed, workers=1, log=None)
    assert [(o.name, o.status) for o in result.outcomes] == [(FIRST, "skipped"), (SECOND, "done")]
    assert_rerun_finished_the_sweep(killed, straight, left)


# ----------------------------------------------------------------------------------------------
# seqrl sweep, every time


def sweep_command(spec: Path, sweep_dir: Path) -> list[str]:
    return [sys.executable, "-m", "seqrl.cli", "sweep", str(spec), "--sweep-dir", str(sweep_dir), "--workers", "1"]


@pytest.mark.slow
def test_seqrl_sweep_killed_mid_run_then_rerun_finishes_it_as_if_uninterrupted(tmp_path, hopper_hdf5):
    spec = write_spec(tmp_path / "spec.yaml", hopper_hdf5)
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    reference = subprocess.Popen(sweep_command(spec, straight), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                 text=True)
    runner = subprocess.Popen(sweep_command(spec, killed), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              start_new_session=True)  # its own process group: the worker dies with it
    left = kill_during_second_run(runner, killed)

    output = run_to_end(sweep_command(spec, killed)).stdout
    assert "2 runs, 1 already finished or blocked, 1 to run" in output
    assert reference.wait(timeout=600) == 0, reference.stderr.read()
    assert_rerun_finished_the_sweep(killed, straight, left)
    assert markers(straight, FIRST) == {"done.json"}
    assert_same_run(straight / "runs" / FIRST, killed / "runs" / FIRST)
