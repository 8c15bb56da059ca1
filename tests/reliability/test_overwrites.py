"""Nothing is replaced without being asked: ``data make --hdf5`` needs ``--overwrite`` for an
existing file, and ``sac ship`` writes into the package only with ``--into-package``, and only
policies that reach their levels (unless ``--force``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.reliability.test_input_validation import assert_user_error, digest, seqrl


def test_data_make_does_not_replace_an_hdf5_file_without_overwrite(capsys, tmp_path):
    target = tmp_path / "mine.hdf5"
    target.write_bytes(b"the user's own file")
    assert_user_error(capsys, ["data", "make", "hopper-random-v5", "--transitions", 200, "--num-envs", 2,
                               "--hdf5", target, "--no-progress"], f"--hdf5 {target}: exists already (pass --overwrite")
    assert target.read_bytes() == b"the user's own file"
    code, err = seqrl(capsys, "data", "make", "hopper-random-v5", "--transitions", 200, "--num-envs", 2,
                      "--hdf5", target, "--overwrite", "--no-progress")
    assert code == 0, err
    assert target.read_bytes()[:8] == b"\x89HDF\r\n\x1a\n"


@pytest.fixture
def weak_sac_run(tmp_path):
    """A SAC run folder whose snapshots are untrained actors (returns far below Hopper's medium level)."""
    from seqrl.behaviour.sac import SACConfig
    from seqrl.behaviour.sac_learner import save_actor

    run_dir = tmp_path / "sac"
    (run_dir / "snapshots").mkdir(parents=True)
    config = SACConfig(env_id="Hopper-v5", total_steps=2000, learning_starts=500)
    (run_dir / "config.json").write_text(json.dumps(config.to_dict()))
    rng = np.random.default_rng(0)
    meta = {"env_id": "Hopper-v5", "obs_dim": 11, "act_dim": 3, "log_std_min": -5.0, "log_std_max": 2.0,
            "action_scale": [1.0] * 3, "action_bias": [0.0] * 3}
    rows = []
    for step in (1000, 2000):
        actor = [(rng.normal(0, 0.1, (11, 16)), np.zeros(16)), (rng.normal(0, 0.1, (16, 6)), np.zeros(6))]
        save_actor(run_dir / "snapshots" / f"actor_{step:08d}.safetensors", actor, {**meta, "step": step})
        rows.append({"kind": "eval", "step": step, "return_mean": 30.0, "return_std": 1.0, "length_mean": 20.0})
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return run_dir


def test_sac_ship_writes_into_the_package_only_when_told(capsys, weak_sac_run):
    from seqrl.behaviour.shipped import shipped_policy_dir

    package = shipped_policy_dir("Hopper-v5")
    before = digest(package)
    assert_user_error(capsys, ["sac", "ship", weak_sac_run, "--episodes", 2, "--no-progress"],
                      "pass --out DIR, or --into-package")
    assert digest(package) == before


def test_sac_ship_refuses_picks_that_miss_their_level_unless_forced(capsys, weak_sac_run, tmp_path):
    out = tmp_path / "policies"
    args = ["sac", "ship", weak_sac_run, "--out", out, "--episodes", 2, "--no-progress"]
    assert_user_error(capsys, args, "medium pick (step", "its target is 1422 ± 25%: train longer, or pass --force")
    assert not out.exists()
    code, err = seqrl(capsys, *args, "--force")
    assert code == 0, err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["medium"]["return_mean"] < 0.75 * manifest["medium"]["target_return"]
    assert (out / "medium.safetensors").exists() and (out / "expert.safetensors").exists()


def test_data_make_if_missing_leaves_a_stored_dataset_alone(capsys):
    from research.campaign.datasets import dataset_folder, files_fingerprint

    make = ["data", "make", "hopper-random-v5", "--transitions", 200, "--num-envs", 2, "--no-progress"]
    code, err = seqrl(capsys, *make, "--if-missing")  # not there yet: made
    assert code == 0, err
    folder = dataset_folder("hopper-random-v5")[1]
    before = files_fingerprint(folder)
    code, err = seqrl(capsys, *make[:3], "--transitions", 300, "--no-progress", "--if-missing")
    assert code == 0, err
    assert files_fingerprint(folder) == before  # not remade at the other size
    assert_user_error(capsys, [*make, "--if-missing", "--overwrite"], "--if-missing and --overwrite: pass one of them")
    assert files_fingerprint(folder) == before
