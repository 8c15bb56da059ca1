"""A Decision Transformer trained on datasets of several environments at once (data.datasets,
seqrl.multi_env): one body, each environment's own state and action layers."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from seqrl import multi_env
from seqrl import setup as run_setup
from seqrl.cli import main
from seqrl.config import ConfigError, load_config
from seqrl.data.sampling import batch_shares
from seqrl.models.config import DTConfig
from seqrl.models.decision_transformer import ENV_LAYERS
from seqrl.models.multi_env import MultiEnvConfig, MultiEnvDecisionTransformer
from seqrl.offline import evaluate_checkpoint, train
from seqrl.training.checkpoint import load_model
from seqrl.training.losses import masked_mean
from seqrl.training.trainer import batch_to_tensors
from tests.conftest import TINY_MODEL

QUIET = [*TINY_MODEL, "train.num_threads=1", "eval.episodes=1", "eval.max_episode_steps=20"]


def config(hopper, walker, *overrides):
    return load_config(None, [f"data.datasets=[{hopper},{walker}]", *QUIET, *overrides])


def tiny_model(**settings) -> MultiEnvDecisionTransformer:
    base = DTConfig(embed_dim=16, n_layer=2, n_head=2, context_length=4, dropout=0.0, **settings)
    torch.manual_seed(0)
    return MultiEnvDecisionTransformer(MultiEnvConfig({
        "hop": dataclasses.replace(base, observation_shape=(11,), act_dim=3),
        "walk": dataclasses.replace(base, observation_shape=(17,), act_dim=6),
    }))


# ----------------------------------------------------------------------------------------------
# Batches


def test_batch_shares_follow_the_weights_by_largest_remainder():
    assert batch_shares(64, [1, 1, 1]) == [22, 21, 21]
    assert batch_shares(64, [1, 3]) == [16, 48]
    assert batch_shares(7, [1, 1]) == [4, 3]  # a tie goes to the earlier dataset
    with pytest.raises(ValueError, match="leaves dataset 2 without a window"):
        batch_shares(4, [10, 1])


def test_a_mixed_batch_holds_each_datasets_own_windows(hopper_hdf5, walker_hdf5):
    setup = multi_env.build(config(hopper_hdf5, walker_hdf5, "data.mix=[1,3]"))
    names = list(setup.members)
    assert names == ["hopper-random-tiny", "walker2d-random-tiny"]
    state = setup.sampler.get_state()
    batch = setup.sampler.sample()
    assert batch[f"states/{names[0]}"].shape == (2, 5, 11) and batch[f"actions/{names[0]}"].shape == (2, 5, 3)
    assert batch[f"states/{names[1]}"].shape == (6, 5, 17) and batch[f"actions/{names[1]}"].shape == (6, 5, 6)
    assert batch["mask"].shape == batch["timesteps"].shape == (8, 5) and batch["returns_to_go"].shape == (8, 5, 1)
    # each dataset's windows are what its own sampler draws, from the state the mixed one restores
    setup.sampler.set_state(state)
    hopper = setup.members[names[0]].sampler.sample(2)
    walker = setup.members[names[1]].sampler.sample(6)
    assert np.array_equal(batch[f"states/{names[0]}"], hopper["states"])
    assert np.array_equal(batch[f"actions/{names[1]}"], walker["actions"])
    assert np.array_equal(batch["returns_to_go"], np.concatenate([hopper["returns_to_go"], walker["returns_to_go"]]))
    # and each dataset draws from a stream of its own
    assert not np.array_equal(hopper["timesteps"], setup.members[names[1]].sampler.sample(2)["timesteps"])


# ----------------------------------------------------------------------------------------------
# The model


def test_the_members_share_one_body_and_keep_their_own_layers():
    model = tiny_model()
    hop, walk = model.member("hop"), model.member("walk")
    shared = [key for key, _ in hop.named_children() if key not in ENV_LAYERS]
    assert shared and all(getattr(hop, key) is getattr(walk, key) for key in shared)
    assert all(getattr(hop, key) is not getattr(walk, key) for key in ENV_LAYERS if hasattr(hop, key))
    # every parameter once: the body, then each environment's layers
    body = sum(p.numel() for name, p in hop.named_parameters() if name.split(".")[0] not in ENV_LAYERS)
    layers = sum(p.numel() for member in (hop, walk) for name, p in member.named_parameters()
                 if name.split(".")[0] in ENV_LAYERS)
    assert model.num_parameters() == body + layers
    assert set(hop.state_dict()) == {name.replace("env_layers.hop.", "") for name in model.state_dict()
                                     if not name.startswith("env_layers.walk.")}


def test_the_joint_forward_is_each_members_forward_on_its_windows():
    model = tiny_model().eval()
    rng = torch.Generator().manual_seed(1)
    B = {"hop": 3, "walk": 2}
    states = {"hop": torch.randn(3, 4, 11, generator=rng), "walk": torch.randn(2, 4, 17, generator=rng)}
    actions = {"hop": torch.rand(3, 4, 3, generator=rng), "walk": torch.rand(2, 4, 6, generator=rng)}
    returns = torch.randn(5, 4, 1, generator=rng)
    timesteps = torch.randint(0, 100, (5, 4), generator=rng)
    mask = torch.ones(5, 4, dtype=torch.bool)
    mask[0, :2] = mask[4, :1] = False  # left padding in one window of each environment
    joint = model(states, actions, returns, timesteps, mask)
    at = {"hop": slice(0, 3), "walk": slice(3, 5)}
    for name in B:
        alone = model.member(name)(states[name], actions[name], returns[at[name]], timesteps[at[name]],
                                   mask[at[name]])["action"]
        real = mask[at[name]]
        torch.testing.assert_close(joint[name][real], alone[real], rtol=1e-5, atol=1e-6)


def test_the_loss_averages_each_real_step_over_its_action_dimensions(hopper_hdf5, walker_hdf5):
    setup = multi_env.build(config(hopper_hdf5, walker_hdf5, "model.dropout=0"))
    model = setup.model.eval()
    batch = batch_to_tensors(setup.sampler.sample(), torch.device("cpu"))
    loss, metrics = setup.objective(model, batch)
    names = model.names
    out = model({n: batch[f"states/{n}"] for n in names}, {n: batch[f"actions/{n}"] for n in names},
                batch["returns_to_go"], batch["timesteps"], batch["mask"])
    masks = batch["mask"].split([batch[f"states/{n}"].shape[0] for n in names])
    per_step = torch.cat([((out[n] - batch[f"actions/{n}"]) ** 2).mean(-1)[m] for n, m in zip(names, masks)])
    torch.testing.assert_close(loss, per_step.mean())
    for n, m in zip(names, masks):
        torch.testing.assert_close(metrics[f"action_loss/{n}"], masked_mean((out[n] - batch[f"actions/{n}"]) ** 2, m))


# ----------------------------------------------------------------------------------------------
# A run


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 10-step run on tiny Hopper and Walker2d datasets, with a checkpoint every 5 steps."""
    from tests.conftest import random_env_arrays, write_d4rl_file

    folder = tmp_path_factory.mktemp("multi")
    write_d4rl_file(folder / "hopper-random-tiny.hdf5", random_env_arrays("Hopper-v5", 1000))
    write_d4rl_file(folder / "walker2d-random-tiny.hdf5", random_env_arrays("Walker2d-v5", 1000, seed=1))
    cfg = config(folder / "hopper-random-tiny.hdf5", folder / "walker2d-random-tiny.hdf5", "train.steps=10",
                 "train.checkpoint_every=5", "train.keep_checkpoints=0", "train.eval_every=5")
    lines = []
    result = train(cfg, run_dir=folder / "run", progress=False, log=lines.append)
    return folder, cfg, result, lines


def test_a_run_evaluates_each_environment_and_saves_each_members_model(finished):
    folder, cfg, result, lines = finished
    run = result.run_dir
    names = ["hopper-random-tiny", "walker2d-random-tiny"]
    assert list(result.finals) == names and result.final is None
    for name, env_id in zip(names, ("Hopper-v5", "Walker2d-v5")):
        for step in (5, 10):
            saved = json.loads((run / "eval" / name / f"step_{step:08d}.json").read_text())
            assert saved["env_id"] == env_id and saved["step"] == step
        assert any(line.startswith(f"step 10: {name}: evaluated") for line in lines)
        model, info = load_model(run / "models" / name)
        assert info["env_id"] == env_id and model.config == load_model(run / "model")[0].member(name).config
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    train_row = next(r for r in rows if r["kind"] == "train")
    assert {f"action_loss/{n}" for n in names} <= set(train_row)
    assert any(f"{names[1]}/target_5000/return_mean" in r for r in rows if r["kind"] == "eval")
    # the members' models hold the one trained body
    whole = load_model(run / "model")[0]
    hopper, walker = (load_model(run / "models" / n)[0].state_dict() for n in names)
    assert torch.equal(hopper["gpt.blocks.0.attn.qkv.weight"], walker["gpt.blocks.0.attn.qkv.weight"])
    assert torch.equal(whole.state_dict()["gpt.blocks.0.attn.qkv.weight"], hopper["gpt.blocks.0.attn.qkv.weight"])


def test_a_killed_run_resumes_to_the_uninterrupted_runs_weights(finished, tmp_path):
    folder, cfg, result, _ = finished
    killed = tmp_path / "killed"
    shutil.copytree(result.run_dir, killed)
    for name in ("model", "models", "checkpoints/step_00000010", "eval_table.md"):
        path = killed / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    (killed / "checkpoints" / "latest.json").write_text(json.dumps({"step": 5, "folder": "step_00000005"}))
    lines = []
    train(cfg, run_dir=killed, resume=True, progress=False, log=lines.append)
    assert lines[1].startswith("resuming from step 5")
    a, b = load_model(result.run_dir / "model")[0].state_dict(), load_model(killed / "model")[0].state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    losses = [[json.loads(line).get("loss") for line in (run / "metrics.jsonl").read_text().splitlines()]
              for run in (result.run_dir, killed)]
    assert losses[0] == losses[1]


def test_a_member_is_a_model_folder_for_eval_and_init_from(finished, hopper_hdf5):
    folder, _, result, _ = finished
    member = result.run_dir / "models" / "hopper-random-tiny"
    played = evaluate_checkpoint(member, episodes=1, max_episode_steps=10)
    assert played.env_id == "Hopper-v5"
    setup = run_setup.build(load_config(None, [f"data.dataset={hopper_hdf5}", *QUIET, f"train.init_from={member}"]))
    assert setup.carry_over.note().startswith(f"init from {member}: all ")


def test_the_whole_model_names_its_members_where_one_is_needed(finished, hopper_hdf5, capsys):
    folder, _, result, _ = finished
    run = result.run_dir
    with pytest.raises(ConfigError, match=r"^train.init_from \(--init-from\) .*/run: a model of several environments; "
                                          r"name one of its members \(.*/run/models/hopper-random-tiny, "):
        run_setup.build(load_config(None, [f"data.dataset={hopper_hdf5}", *QUIET, f"train.init_from={run}"]))
    assert main(["eval", str(run), "--episodes", "1"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a model of several environments; seqrl eval takes one of its members" in err[0]


@pytest.mark.parametrize("overrides, message", [
    (["data.mix=[1,2,3]"], "data.mix has 3 shares for the 2 datasets of data.datasets"),
    (["data.mix=[1,0]"], "data.mix: every share must be > 0"),
    (["data.mix=[20,1]", "train.batch_size=8"], "data.mix: a batch of 8 windows in shares [20.0, 1.0] leaves dataset 2"),
    (["eval.env_id=Hopper-v5"], "eval.env_id (Hopper-v5): a run on data.datasets evaluates each dataset"),
    (["eval.target_returns=[100]"], "eval.target_returns: a run on data.datasets"),
    (["data.datasets=[a/hopper.hdf5,b/hopper.hdf5]"], "data.datasets: two datasets have the name 'hopper' in the run"),
])
def test_settings_that_do_not_fit_several_datasets_are_one_line_errors(overrides, message, tmp_path):
    # checked before any dataset is read: these files need not exist
    with pytest.raises(ConfigError) as error:
        train(config("hopper-x.hdf5", "walker2d-x.hdf5", *overrides), run_dir=tmp_path / "run", progress=False)
    assert message in str(error.value) and "\n" not in str(error.value)
    assert not (tmp_path / "run").exists()


def test_one_dataset_in_data_datasets_is_refused():
    with pytest.raises(ConfigError, match="data.datasets needs two or more datasets"):
        load_config(None, ["data.datasets=[hopper-medium-v5]"])


def test_a_sweep_checks_and_makes_every_dataset_of_a_run():
    from seqrl.experiments.runner import config_datasets

    assert config_datasets({"data": {"dataset": "a", "datasets": ["b", "c"]}}) == ["b", "c"]
    assert config_datasets({"data": {"dataset": "a", "datasets": []}}) == ["a"]


def test_the_shipped_three_task_config_names_three_datasets():
    config = load_config("dt/three-medium", [])
    assert config.data.datasets == ("hopper-medium-v5", "halfcheetah-medium-v5", "walker2d-medium-v5")
    assert multi_env.member_names(config.data.datasets) == list(config.data.datasets)
