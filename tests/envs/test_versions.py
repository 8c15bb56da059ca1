"""One environment version observed as another (``seqrl.envs.versions``): Ant-v4 as Ant-v5, and a
model trained on Ant-v5 evaluated in Ant-v4 by a spec's ``also_evaluate``."""

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

from seqrl.envs.make import env_factory
from seqrl.envs.registry import EnvError
from seqrl.envs.versions import DropObservationEntries


def test_dropping_entries_of_a_flat_observation():
    env = gym.make("Pendulum-v1")  # observes (cos, sin, angular velocity)
    wrapped = DropObservationEntries(env, 1, 2)
    observation, _ = wrapped.reset(seed=0)
    full = env.unwrapped._get_obs()
    assert wrapped.observation_space.shape == (2,)
    np.testing.assert_array_equal(observation, full[[0, 2]])
    np.testing.assert_array_equal(wrapped.observation_space.high, env.observation_space.high[[0, 2]])


def test_ant_v4_observed_as_v5_plays_as_ant_v5_step_by_step():
    v5 = gym.make("Ant-v5")
    v4 = env_factory("Ant-v4", max_episode_steps=1000, observe_as="Ant-v5")()
    assert v4.observation_space.shape == v5.observation_space.shape == (105,)
    np.testing.assert_array_equal(v4.reset(seed=3)[0], v5.reset(seed=3)[0])
    actions = np.random.default_rng(0).uniform(-1, 1, (120, 8)).astype(np.float32)
    largest_force = 0.0
    for action in actions:
        o4, r4, *_ = v4.step(action)
        o5, r5, *_ = v5.step(action)
        np.testing.assert_array_equal(o4, o5)
        assert r4 == r5  # the contact cost included in both
        largest_force = max(largest_force, np.abs(o5[27:]).max())
    assert largest_force > 0  # the contact forces were compared, not zeros only


def test_an_unknown_pair_is_named_when_the_factory_is_made():
    with pytest.raises(EnvError, match=r"observe_as=Hopper-v5: seqrl cannot observe Hopper-v4 as Hopper-v5 "
                                       r"\(it can: Ant-v4 as Ant-v5\)"):
        env_factory("Hopper-v4", observe_as="Hopper-v5")


def ant_v5_run(folder, env_id="Ant-v5"):
    """A run folder with an untrained Ant-v5 model whose episodes stop at 15 steps (``env_id``:
    the environment its model.json names, None for none, as an imported model's)."""
    from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
    from seqrl.training.checkpoint import save_model

    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(105,), act_dim=8, embed_dim=16, n_layer=1, n_head=1,
                                         context_length=3, dropout=0.0, timestep_table_size=50))
    info = {"env_id": env_id, "return_scale": 1000.0, "target_returns": [6000.0],
            "experiment": {"eval": {"episodes": 2, "max_episode_steps": 15}}}
    save_model(folder / "model", model, info)
    return folder


def test_a_model_trained_on_ant_v5_is_evaluated_in_ant_v4(tmp_path):
    """Before, the campaign recorded every Ant run's v4 evaluation as skipped (105 against 27)."""
    from seqrl.experiments.other_envs import ExtraEvaluation, evaluate_elsewhere
    from seqrl.offline import evaluate_checkpoint

    run = ant_v5_run(tmp_path / "run")
    own = evaluate_checkpoint(run, device="cpu", precision="fp32")
    (run / "eval").mkdir()
    (run / "eval" / "step_00000010.json").write_text(json.dumps({**own.to_dict(), "step": 10}))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert evaluate_elsewhere(ExtraEvaluation(run, "Ant-v4", None, "fp32")) is None
    # v4 is what also_evaluate asks for: Gymnasium's "out of date" notice (in ANSI colours) stays out of the run's log
    assert not [w for w in caught if "is out of date" in str(w.message)]
    v4 = json.loads((run / "eval_envs" / "Ant-v4.json").read_text())
    assert (v4["env_id"], v4["trained_env_id"], v4["env_kwargs"], v4["step"]) == ("Ant-v4", "Ant-v5", {"observe_as": "Ant-v5"}, 10)
    assert "skipped" not in v4 and len(v4["episodes"]) == 2
    # the same seeds, the same observations and rewards until an episode ends: the same returns here
    assert [e["return"] for e in v4["episodes"]] == [e["return"] for e in own.to_dict()["episodes"]]


def test_an_environment_the_model_cannot_play_is_recorded_as_skipped(tmp_path):
    from seqrl.experiments.other_envs import ExtraEvaluation, evaluate_elsewhere

    run = ant_v5_run(tmp_path / "run")
    (run / "eval").mkdir()
    (run / "eval" / "step_00000010.json").write_text(json.dumps({"env_id": "Ant-v5", "step": 10}))
    assert evaluate_elsewhere(ExtraEvaluation(run, "Hopper-v4", None, "fp32")) is None
    record = json.loads((run / "eval_envs" / "Hopper-v4.json").read_text())
    assert record == {"env_id": "Hopper-v4", "trained_env_id": "Ant-v5", "step": 10,
                      "skipped": f"--env Hopper-v4: observations have shape (11,), the model in {run / 'model'} takes (105,)"}


def test_seqrl_eval_in_ant_v4_observes_it_as_the_models_ant_v5(tmp_path, capsys):
    """Before, ``seqrl eval --env Ant-v4`` of an Ant-v5 model stopped, asking for --observe-as Ant-v5."""
    from seqrl.cli import main

    run = ant_v5_run(tmp_path / "run")
    args = ["eval", str(run), "--env", "Ant-v4", "--precision", "fp32", "--no-progress"]
    assert main([*args, "--output", str(tmp_path / "auto.json")]) == 0
    assert "Ant-v4 observed as Ant-v5, the version the model was trained on" in capsys.readouterr().out
    assert main([*args, "--observe-as", "Ant-v5", "--output", str(tmp_path / "given.json")]) == 0
    assert "observed as" not in capsys.readouterr().out
    auto, given = (json.loads((tmp_path / name).read_text()) for name in ("auto.json", "given.json"))
    assert auto["env_id"] == given["env_id"] == "Ant-v4"
    assert auto["env_kwargs"] == given["env_kwargs"] == {"observe_as": "Ant-v5"}
    assert [e["return"] for e in auto["episodes"]] == [e["return"] for e in given["episodes"]]


def test_a_model_of_unknown_version_says_how_to_observe_ant_v4(tmp_path, capsys):
    from seqrl.cli import main

    run = ant_v5_run(tmp_path / "run", env_id=None)
    args = ["eval", str(run), "--env", "Ant-v4", "--precision", "fp32", "--no-progress"]
    assert main(args) == 2
    assert "--env Ant-v4: observations have shape (27,)" in (err := capsys.readouterr().err)
    assert "(--observe-as Ant-v5 plays it observed as Ant-v5)" in err
