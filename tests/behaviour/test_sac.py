"""The SAC trainer for behaviour policies: learning signal, resume, what a pack keeps."""

import json
import subprocess
import sys

import numpy as np
import pytest

SCRIPT = """
import os, sys
os.environ["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
from seqrl.behaviour.sac import SACConfig, SACRun
cfg = SACConfig(env_id="InvertedPendulum-v5", total_steps=int(sys.argv[2]), learning_starts=200, batch_size=64,
                hidden_sizes=(32, 32), eval_every=300, eval_episodes=2, snapshot_every=300,
                checkpoint_every=300, log_every=100, max_episode_steps=200)
SACRun(cfg, sys.argv[1]).train(progress=False)
"""


def run(run_dir, total):
    subprocess.run([sys.executable, "-c", SCRIPT, str(run_dir), str(total)], check=True, timeout=600)


def test_pack_keeps_the_record_not_the_learner(tmp_path):
    from seqrl.behaviour.sac import SACConfig, SACRun
    from seqrl.behaviour.sac_pack import pack_run
    from seqrl.behaviour.sac_plots import read_metrics
    from seqrl.config import ConfigError

    run(tmp_path / "run", 600)
    assert (tmp_path / "run" / "checkpoint").exists()
    (tmp_path / "pack" / "checkpoint" / "step_00000300").mkdir(parents=True)  # an older pack's checkpoint
    pack = pack_run(tmp_path / "run", tmp_path / "pack")
    files = {p.relative_to(pack).as_posix() for p in pack.rglob("*") if p.is_file()}
    assert files == {"config.json", "metrics.jsonl", "eval_return.png", "pack.json", "actor_final.safetensors",
                     "snapshots/actor_00000300.safetensors", "snapshots/actor_00000600.safetensors"}
    assert json.loads((pack / "pack.json").read_text())["checkpoint_step"] == 600
    # the same snapshots packed again elsewhere are the same bytes (git stores them once)
    again = pack_run(tmp_path / "run", tmp_path / "again")
    for name in ("actor_00000300", "actor_00000600"):
        path = f"snapshots/{name}.safetensors"
        assert (pack / path).read_bytes() == (again / path).read_bytes()
    cfg = SACConfig.from_dict(json.loads((pack / "config.json").read_text()))
    with pytest.raises(ConfigError, match="a pack .* holds no learner checkpoint"):
        SACRun(cfg, pack).train(progress=False)

    # the run itself continues from its checkpoint, even one moved without its replay buffer
    # (refilled with the current policy first)
    for replay in (tmp_path / "run" / "checkpoint").glob("*/replay.npz"):
        replay.unlink()
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    config["total_steps"] = 900
    (tmp_path / "run" / "config.json").write_text(json.dumps(config))
    run(tmp_path / "run", 900)
    rows = read_metrics(tmp_path / "run")
    assert max(r["step"] for r in rows) == 900
    assert [r["step"] for r in rows if r["kind"] == "eval"] == [300, 600, 900]
    evals = [r["return_mean"] for r in rows if r["kind"] == "eval"]
    assert all(np.isfinite(evals))
