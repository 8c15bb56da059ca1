"""End to end on the command line: make a tiny Breakout dataset, train a tiny CNN-DT, evaluate it."""

import json

import pytest

from seqrl.envs.scores import normalized_score
from tests.test_cli import seqrl

CONFIG = "atari/breakout"
TINY_CNN_DT = [
    "model.embed_dim=16",
    "model.n_layer=1",
    "model.n_head=2",
    "model.context_length=4",
    "train.batch_size=4",
    "train.steps=6",
    "train.warmup_steps=2",
    "train.log_every=3",
    "train.num_threads=1",
    "eval.episodes=2",
    "eval.max_episode_steps=12",
]


@pytest.fixture
def tiny_breakout(minari_store):
    env = {"MINARI_DATASETS_PATH": str(minari_store)}
    proc = seqrl("data", "make", "breakout-random-v5", "--transitions", 200, "--num-envs", 2, "--no-progress", env=env)
    assert "seqrl/breakout-v5/random-v0" in proc.stdout
    return env


def test_make_train_eval_on_a_tiny_breakout_dataset(tmp_path, tiny_breakout):
    env = tiny_breakout
    stats = json.loads(seqrl("data", "stats", "breakout-random-v5", "--json", env=env).stdout)["breakout-random-v5"]
    assert stats["transitions"] == 200

    run_dir = tmp_path / "run"
    proc = seqrl("train", CONFIG, "data.dataset=breakout-random-v5", *TINY_CNN_DT, "--run-dir", run_dir, "--no-progress",
                 env=env)
    assert "ALE/Breakout-v5" in proc.stdout and "| 90 | 2 |" in proc.stdout
    info = json.loads((run_dir / "model" / "model.json").read_text())
    assert info["model"]["observation_shape"] == [4, 84, 84] and info["model"]["action_head"] == "categorical"
    assert info["env_kwargs"] == {"frame_stack": 4, "stack_padding": "reset"} and info["state_mean"] is None
    assert info["return_scale"] == 30.0  # the game's table entry

    out = tmp_path / "eval.json"
    proc = seqrl("eval", run_dir, "--episodes", 2, "--max-episode-steps", 10, "--targets", 5, "--output", out,
                 "--no-progress", env=env)
    assert "| 5 | 2 |" in proc.stdout
    result = json.loads(out.read_text())
    assert [e["length"] for e in result["episodes"]] == [10, 10]
    for episode in result["episodes"]:
        assert episode["normalized_score"] == pytest.approx(normalized_score("breakout", episode["return"]))


def test_continuous_head_on_atari_data_is_a_config_error():
    from seqrl import api
    from seqrl.collection.atari import record_policy
    from seqrl.config import ConfigError, load_config

    dataset = record_policy("breakout", None, 16, num_envs=2, progress=False)
    config = load_config(CONFIG, ["model.action_head=deterministic", *TINY_CNN_DT])
    with pytest.raises(ConfigError, match="'deterministic' does not fit .* discrete actions .use categorical"):
        api.build(config, dataset)
    setup = api.build(load_config(CONFIG, TINY_CNN_DT), dataset)
    batch = setup.sampler.sample()
    assert batch["states"].shape == (4, 4, 4, 84, 84) and setup.model_info["env_kwargs"]["stack_padding"] == "reset"
