"""The SAC behaviour-policy trainer, killed with SIGKILL at a random step and resumed, ends with
the actor, snapshots and logs of an uninterrupted run. Slow (each process compiles its JAX step)."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path


from tests.reliability.resume_checks import assert_same_tensors
from tests.reliability.test_kill_resume import kill_when_logged

# a tiny run: updates start at 500, a checkpoint every 500 steps, evaluations at 1000 and 2000
SCRIPT = """
import sys
from seqrl.behaviour.sac import SACConfig, SACRun
cfg = SACConfig(env_id="Hopper-v5", seed=3, total_steps=2000, learning_starts=500, batch_size=32, buffer_size=2000,
                hidden_sizes=(32, 32), eval_every=1000, eval_episodes=1, snapshot_every=1000, checkpoint_every=500,
                log_every=100, max_episode_steps=200)
SACRun(cfg, sys.argv[1]).train(progress=False)
"""
# one XLA thread: the same floating-point reductions in every process
ENV = {**os.environ, "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}


def sac(run_dir: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", SCRIPT, str(run_dir)], env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def rows(run_dir: Path) -> list[dict]:
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k != "steps_per_s"} for line in lines]


def test_sac_sigkill_then_resume_is_bitwise_identical(tmp_path):
    kill_step = random.Random(5).randrange(600, 2000)  # fixed seed; past the first updates
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    reference = sac(straight)
    killed = sac(interrupted)
    kill_when_logged(killed, interrupted / "metrics.jsonl", kill_step, timeout=600)
    assert not (interrupted / "actor_final.safetensors").exists()
    resumed = sac(interrupted)
    assert resumed.wait(timeout=600) == 0, resumed.stderr.read()
    assert reference.wait(timeout=600) == 0, reference.stderr.read()

    assert_same_tensors(straight / "actor_final.safetensors", interrupted / "actor_final.safetensors")
    for snapshot in sorted((straight / "snapshots").glob("*.safetensors")):
        assert_same_tensors(snapshot, interrupted / "snapshots" / snapshot.name)
    assert_same_tensors(straight / "checkpoint" / "step_00002000" / "learner.safetensors",
                        interrupted / "checkpoint" / "step_00002000" / "learner.safetensors")
    assert rows(straight) == rows(interrupted)
    assert [r["kind"] for r in rows(straight)].count("eval") == 2
