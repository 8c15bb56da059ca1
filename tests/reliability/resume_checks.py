"""Killing a job at a chosen moment, and what must be identical between an interrupted-and-resumed
run and an uninterrupted one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from collections.abc import Callable

import pytest
import torch

# fields that measure time, not training
TIMING_KEYS = ("steps_per_s", "seconds")


# ----------------------------------------------------------------------------------------------
# Killing a job


def logged_rows(metrics: Path) -> list[dict]:
    """The complete rows of a metrics.jsonl being written (a row cut short is left out)."""
    if not metrics.exists():
        return []
    return [json.loads(line) for line in metrics.read_text().splitlines() if line.endswith("}")]


def last_logged_step(metrics: Path) -> int:
    return max((row["step"] for row in logged_rows(metrics)), default=-1)


def kill_when(proc: subprocess.Popen, ready: Callable[[], bool], what: str, timeout: float = 300.0,
              group: bool = False) -> None:
    """SIGKILL ``proc`` as soon as ``ready()``; with ``group``, its whole process group (the process
    must have been started with ``start_new_session=True``), so that its children die with it."""
    def kill() -> None:
        if group:
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            proc.send_signal(signal.SIGKILL)
        proc.wait()

    deadline = time.monotonic() + timeout
    while not ready():
        if proc.poll() is not None:
            pytest.fail(f"the job ended (code {proc.returncode}) before {what}: {proc.stderr.read()}")
        if time.monotonic() > deadline:
            kill()
            pytest.fail(f"no {what} within {timeout} s")
        time.sleep(0.002)
    kill()
    assert proc.returncode == -signal.SIGKILL


def kill_when_logged(proc: subprocess.Popen, metrics: Path, step: int, timeout: float = 300.0) -> None:
    """SIGKILL ``proc`` as soon as metrics.jsonl has a row for ``step`` (or later)."""
    kill_when(proc, lambda: last_logged_step(metrics) >= step, f"row for step {step}", timeout)


def kill_after_rows(proc: subprocess.Popen, metrics: Path, rows: int, timeout: float = 300.0,
                    group: bool = False) -> None:
    """SIGKILL ``proc`` (see ``kill_when``) as soon as metrics.jsonl holds ``rows`` complete rows: a
    moment anywhere in a job whose rows come from training, rollouts and evaluations alike."""
    kill_when(proc, lambda: len(logged_rows(metrics)) >= rows, f"{rows} rows in {metrics}", timeout, group)


def run_to_end(cmd: list[str]) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc


def cli_command(subcommand: str, dataset: Path, args: list[str], run_dir: Path, resume: bool = False) -> list[str]:
    """``python -m seqrl.cli SUBCOMMAND data.dataset=DATASET ARGS --run-dir RUN_DIR [--resume]``."""
    cmd = [sys.executable, "-m", "seqrl.cli", subcommand, f"data.dataset={dataset}", *args,
           "--run-dir", str(run_dir), "--no-progress"]
    return cmd + (["--resume"] if resume else [])


def interrupted_and_straight(command: Callable[[Path, bool], list[str]], straight: Path, interrupted: Path,
                             kill_points: list[int], kill: Callable[[subprocess.Popen, int], None],
                             before_resume: Callable[[], None] = lambda: None) -> None:
    """Run ``command(straight, False)`` uninterrupted alongside ``command(interrupted, ...)``, which
    is SIGKILLed by ``kill(proc, point)`` at each of ``kill_points``, resumed after each kill, and
    finally resumed to the end (after ``before_resume()``). Both must end with exit code 0."""
    reference = subprocess.Popen(command(straight, False), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    for number, point in enumerate(kill_points):
        proc = subprocess.Popen(command(interrupted, number > 0), stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        kill(proc, point)
    before_resume()
    run_to_end(command(interrupted, True))
    assert reference.wait(timeout=600) == 0, reference.stderr.read()


# ----------------------------------------------------------------------------------------------
# Comparing finished runs


def metrics_rows(run_dir: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return [{k: v for k, v in row.items() if k not in TIMING_KEYS} for row in rows]


def eval_files(run_dir: Path) -> dict[str, dict]:
    out = {}
    for path in sorted((run_dir / "eval").glob("*.json")):
        out[path.name] = {k: v for k, v in json.loads(path.read_text()).items() if k not in TIMING_KEYS}
    return out


def tensors(path: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    return load_file(str(path))


def assert_same_tensors(a: Path, b: Path) -> None:
    ta, tb = tensors(a), tensors(b)
    assert ta.keys() == tb.keys(), f"{a.name}: tensor names differ"
    for name in ta:
        assert torch.equal(ta[name], tb[name]), f"{a.name}: tensor '{name}' differs"


def final_checkpoint(run_dir: Path) -> Path:
    root = run_dir / "checkpoints"
    return root / json.loads((root / "latest.json").read_text())["folder"]


def assert_same_run(expected: Path, actual: Path, models: tuple[str, ...] = ("model",)) -> None:
    """Weights, optimiser and batch-source state (e.g. a replay buffer), logs, evaluations and tables
    of two finished runs agree exactly; ``models`` are the run's model folders."""
    for model in models:
        assert_same_tensors(expected / model / "model.safetensors", actual / model / "model.safetensors")
        assert (expected / model / "model.json").read_text() == (actual / model / "model.json").read_text()
    ckpt_a, ckpt_b = final_checkpoint(expected), final_checkpoint(actual)
    assert ckpt_a.name == ckpt_b.name
    assert_same_tensors(ckpt_a / "trainer.safetensors", ckpt_b / "trainer.safetensors")
    assert json.loads((ckpt_a / "trainer.json").read_text()) == json.loads((ckpt_b / "trainer.json").read_text())
    expected_rows, actual_rows = metrics_rows(expected), metrics_rows(actual)
    assert len(expected_rows) == len(actual_rows), "metrics.jsonl: different number of rows"
    for i, (row_a, row_b) in enumerate(zip(expected_rows, actual_rows)):
        assert row_a == row_b, f"metrics.jsonl row {i} differs:\n{row_a}\n{row_b}"
    assert eval_files(expected) == eval_files(actual)
    assert (expected / "eval_table.md").read_text() == (actual / "eval_table.md").read_text()
