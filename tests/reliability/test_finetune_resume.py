"""Kill ``seqrl finetune`` with SIGKILL at a random moment, resume it, and get the uninterrupted run.

The moment is "once metrics.jsonl holds N rows" for a random N: the rows come from pretraining,
online updates, exploration rounds and evaluations, so the kill can land in any of them (or in the
checkpoint, rollout or evaluation that follows a row).
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from tests.conftest import TINY_MODEL
from tests.reliability.resume_checks import (assert_same_run, cli_command, final_checkpoint, interrupted_and_straight,
                                             kill_after_rows, tensors)

PRETRAIN, ROUNDS, UPDATES_PER_ROUND, EVAL_EVERY = 4, 4, 4, 2
FINETUNE_ARGS = [
    *TINY_MODEL,
    "model.context_length=4",
    "train.warmup_steps=2",
    "train.num_threads=1",
    "train.log_every=1",
    "train.checkpoint_every=3",  # checkpoints inside rounds as well as after each one
    f"online.pretrain_updates={PRETRAIN}",
    f"online.rounds={ROUNDS}",
    f"online.updates_per_round={UPDATES_PER_ROUND}",
    "online.episodes_per_round=2",
    f"online.eval_every={EVAL_EVERY}",
    "online.checkpoint_every=1",
    "eval.episodes=1",
    "eval.max_episode_steps=20",  # also the length of the exploration episodes
    "eval.target_returns=[3600]",
]
UPDATES = PRETRAIN + ROUNDS * UPDATES_PER_ROUND
# one train row per update, one online row per round, two rows per evaluation (round 0 and every EVAL_EVERY):
# mean actions ("eval") and sampled ones ("eval_sampled")
ROWS = UPDATES + ROUNDS + 2 * (1 + ROUNDS // EVAL_EVERY)


def finetune_command(dataset: Path, run_dir: Path, resume: bool = False) -> list[str]:
    return cli_command("finetune", dataset, FINETUNE_ARGS, run_dir, resume)


@pytest.mark.parametrize("kills", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_finetune_killed_at_random_moments_then_resumed_is_bitwise_identical(tmp_path, hopper_hdf5, kills):
    rng = random.Random(8)  # fixed: the kill moments are random but the same on every run of the test
    kill_rows = sorted(rng.sample(range(1, ROWS), kills))
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"

    def killed_before_the_end():
        assert not (interrupted / "model").exists()

    interrupted_and_straight(lambda run_dir, resume: finetune_command(hopper_hdf5, run_dir, resume), straight, interrupted,
                             kill_rows, lambda proc, rows: kill_after_rows(proc, interrupted / "metrics.jsonl", rows),
                             before_resume=killed_before_the_end)

    assert len((straight / "metrics.jsonl").read_text().splitlines()) == ROWS  # the kills fell inside the run
    assert_same_run(straight, interrupted, models=("model", "pretrained"))
    # the final checkpoint compared above holds the replay buffer, with the online trajectories last
    checkpoint = final_checkpoint(interrupted)
    state = tensors(checkpoint / "trainer.safetensors")
    assert {"source.buffer.observations", "source.buffer.actions", "source.buffer.returns_to_go"} <= state.keys()
    env_steps = json.loads((checkpoint / "trainer.json").read_text())["source_state"]["env_steps"]
    assert 0 < env_steps == int(state["source.buffer.lengths"][-ROUNDS * 2:].sum())
    assert sorted(p.name for p in (interrupted / "eval").glob("*.json")) == [
        "round_00000.json", "round_00002.json", "round_00004.json"]
