"""``online.start_from``: ablation arms share one pretraining. An arm that starts from another
run's end-of-pretraining checkpoint with the same settings ends exactly where an uninterrupted run
ends; one that changes an online setting starts from the same weights; a mismatch is one line."""

import pytest
import torch

from seqrl.cli import main
from seqrl.online import finetune, load_finetune_config
from seqrl.training.checkpoint import load_model
from seqrl.utils.logger import read_jsonl
from tests.conftest import TINY_MODEL
from tests.reliability.resume_checks import TIMING_KEYS

TINY = [*TINY_MODEL, "train.num_threads=1", "eval.max_episode_steps=20", "eval.episodes=2", "eval.target_returns=[3600]",
        "online.updates_per_round=3", "online.episodes_per_round=1", "online.pretrain_updates=4", "online.eval_every=2"]


def run(tmp_path, hopper_hdf5, name, *overrides):
    config = load_finetune_config(None, [f"data.dataset={hopper_hdf5}", *TINY, *overrides])
    finetune(config, tmp_path / name, progress=False)
    return tmp_path / name


def weights(folder):
    return load_model(folder)[0].state_dict()


def round_rows(run_dir):
    """The online and evaluation rows, wall-time figures left out."""
    return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in read_jsonl(run_dir / "metrics.jsonl")
            if r["kind"] in ("online", "eval", "eval_sampled")]


def test_an_arm_from_a_shared_pretraining_matches_the_uninterrupted_run(tmp_path, hopper_hdf5):
    pretrain = run(tmp_path, hopper_hdf5, "pretrain", "online.rounds=0")
    whole = run(tmp_path, hopper_hdf5, "whole", "online.rounds=2")
    arm = run(tmp_path, hopper_hdf5, "arm", "online.rounds=2", f"online.start_from={pretrain}")
    for key, value in weights(whole / "model").items():
        assert torch.equal(value, weights(arm / "model")[key]), key
    assert round_rows(whole) == round_rows(arm)
    short = run(tmp_path, hopper_hdf5, "short", "online.rounds=1", "eval.context_length=2",
                f"online.start_from={pretrain / 'checkpoints' / 'step_00000004'}")
    for key, value in weights(pretrain / "pretrained").items():
        assert torch.equal(value, weights(short / "pretrained")[key]), key  # the same starting weights


@pytest.mark.parametrize("overrides,message", [
    (["train.optimizer=lamb"], "does not fit this run, e.g. another model or train.optimizer"),
    (["online.pretrain_updates=5"], "no training checkpoint there"),
])
def test_a_checkpoint_that_does_not_fit_is_one_line(tmp_path, hopper_hdf5, capsys, overrides, message):
    pretrain = run(tmp_path, hopper_hdf5, "pretrain", "online.rounds=0")
    capsys.readouterr()
    code = main(["finetune", f"data.dataset={hopper_hdf5}", *TINY, "online.rounds=1", f"online.start_from={pretrain}",
                 *overrides, "--run-dir", str(tmp_path / "arm"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "online.start_from" in err[0] and message in err[0], err
