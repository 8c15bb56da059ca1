"""An Atari learning run's mixed and expert datasets: from its log, or remade from its stages on a
machine without the log."""

import numpy as np
import pytest

from seqrl.collection.atari_mixed import expert_from_stage, mixed_from_log, mixed_from_stages, stage_shares
from seqrl.behaviour.atari_stages import read_stage
from seqrl.data.dataset import DatasetError

pytest.importorskip("stable_baselines3")

from tests.atari.test_stages import learning_run  # noqa: E402


@pytest.fixture(scope="module")
def two_days(tmp_path_factory):
    """A run of two days, 512 and 256 steps, and the stage at the end of each."""
    root = tmp_path_factory.mktemp("two_days")
    quiet = dict(progress=False, log=lambda line: None)
    learning_run(root / "day1").train(stop_after_shards=4, **quiet)
    first = learning_run(root / "day1").write_stage(root / "stages")
    learning_run(root / "day2", continue_from=first).train(stop_after_shards=2, **quiet)
    learning_run(root / "day2").write_stage(root / "stages")
    return root


def test_each_point_of_the_run_stands_for_half_the_spans_beside_it():
    assert stage_shares([0, 512, 768], 900).tolist() == [300, 450, 150]  # weights 256, 384, 128
    assert stage_shares([0, 10], 7).tolist() == [4, 3]  # 3.5 each: the rounding keeps the sum
    assert stage_shares([0, 1, 2, 3], 10).sum() == 10
    for bad in ([0], [5, 10], [0, 10, 10]):
        with pytest.raises(DatasetError, match="stage steps must start at 0 and rise"):
            stage_shares(bad, 10)


def test_mixed_from_stages_plays_each_stage_for_its_share_in_whole_episodes(two_days):
    dataset = mixed_from_stages("breakout", two_days / "stages", 900, seed=3, num_envs=2, progress=False)
    played = dataset.metadata["stages"]
    assert [p["stage"] for p in played] == ["random", "stage_0000000512.safetensors", "stage_0000000768.safetensors"]
    assert [p["share"] for p in played] == [300, 450, 150]
    assert played[1]["sha256"] == read_stage(two_days / "stages" / "stage_0000000512.safetensors").sha256
    assert all(p["transitions"] >= p["share"] for p in played)
    assert dataset.num_transitions == sum(p["transitions"] for p in played)
    assert dataset.num_episodes == sum(p["episodes"] for p in played)
    ends = np.flatnonzero(dataset.terminals | dataset.timeouts)
    assert len(ends) == dataset.num_episodes and dataset.terminals[ends].all()  # only finished games, none cut
    assert dataset.metadata["learner_steps"] == 768 and dataset.frame_stack == 4
    # the same seed plays the same episodes
    again = mixed_from_stages("breakout", two_days / "stages", 900, seed=3, num_envs=2, progress=False)
    assert np.array_equal(again.actions, dataset.actions) and np.array_equal(again.rewards, dataset.rewards)


def test_mixed_from_the_log_draws_whole_episodes_of_the_run(two_days):
    dataset = mixed_from_log(two_days / "day1", 300, seed=0)
    assert dataset.metadata["source"] == "atari-learning-log" and dataset.metadata["learner_steps"] == 512
    assert dataset.num_transitions >= 300 and dataset.terminals.sum() + dataset.timeouts.sum() == dataset.num_episodes


def test_expert_plays_the_last_stage_greedily_for_at_least_its_episodes(two_days):
    dataset = expert_from_stage(two_days / "stages" / "stage_0000000768.safetensors", 50, seed=0, min_episodes=3,
                                num_envs=2, progress=False)
    assert dataset.num_episodes >= 3 and dataset.metadata["episodes"] == dataset.num_episodes
    assert dataset.metadata["epsilon"] == 0.01 and dataset.metadata["learner_steps"] == 768


def test_data_make_remakes_a_mixed_dataset_from_the_stages_and_says_how_without_them(two_days, minari_store, tmp_path):
    from seqrl.data.formats import load_dataset
    from tests.test_cli import seqrl

    proc = seqrl("data", "make", "breakout-mixed-v5", "--source", two_days / "stages", "--transitions", 300,
                 "--num-envs", 2, "--no-progress")
    assert "wrote" in proc.stdout
    dataset = load_dataset("breakout-mixed-v5")
    assert dataset.num_transitions >= 300 and dataset.metadata["source"] == "atari-learning-stages"
    missing = seqrl("data", "make", "breakout-expert-v5", "--source", tmp_path, check=False)
    lines = missing.stderr.strip().splitlines()
    assert missing.returncode == 2 and len(lines) == 1, missing.stderr
    assert "holds neither its log nor its stages: pass --source RUN_DIR" in lines[0]
