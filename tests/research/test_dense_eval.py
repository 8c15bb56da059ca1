"""research/conditioning/dense_eval.py: the weight average it evaluates, and its table's check of
the run's own evaluations."""

import json

import torch

from research.conditioning import dense_eval
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.training.checkpoint import load_model, save_model


def test_the_average_of_checkpoints_is_the_mean_of_their_weights(tmp_path):
    config = DTConfig(embed_dim=8, n_layer=1, n_head=1, context_length=3)
    folders = []
    for seed in range(3):
        torch.manual_seed(seed)
        folders.append(save_model(tmp_path / f"step_{seed}", DecisionTransformer(config), {"env_id": "Hopper-v5", "seed": seed}))
    out = dense_eval.averaged(folders, tmp_path / "mean")
    mean, info = load_model(out)
    states = [load_model(f)[0].state_dict() for f in folders]
    for name, value in mean.state_dict().items():
        torch.testing.assert_close(value, (states[0][name] + states[1][name] + states[2][name]) / 3)
    assert info["seed"] == 2  # the last checkpoint's settings


def episode(seed, target, ret, length):
    return {"seed": seed, "target_return": target, "return": ret, "length": length, "terminated": length < 1000}


def test_the_table_checks_the_runs_own_evaluation_episode_by_episode(tmp_path):
    summaries = [{"target_return": 3600.0, "normalized_mean": 50.0, "return_mean": 1600.0},
                 {"target_return": 1800.0, "normalized_mean": 40.0, "return_mean": 1300.0}]
    mine = [episode(1, 3600.0, 1600.0, 500), episode(1, 1800.0, 1300.0, 400)]
    (tmp_path / "own.json").write_text(json.dumps({"step": 5, "summaries": summaries, "episodes": mine}))
    point = dense_eval.summary(tmp_path / "own.json")
    assert point["targets"][3600.0] == (50.0, 1600.0, 1, 1)
    assert dense_eval.own_check("seqrl-bf16-seed=0", tmp_path / "own.json", point, [3600.0, 1800.0]) == "same episodes"
    point["episodes"] = [episode(1, 3600.0, 1600.5, 500), mine[1]]
    assert dense_eval.own_check("seqrl-bf16-seed=0", tmp_path / "own.json", point, [3600.0, 1800.0]) == "**differs**"
    assert dense_eval.own_check("corl-seed=0", tmp_path / "own.json", point, [3600.0, 1800.0]) == "CORL's own: 50.0 / 40.0"
