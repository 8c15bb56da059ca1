"""Initialising a run from another run's model (train.init_from, seqrl.training.transfer)."""

import dataclasses
import json
import shutil

import pytest
import torch

from seqrl import setup as run_setup
from seqrl.config import ConfigError, load_config
from seqrl.models.decision_transformer import ENV_LAYERS
from seqrl.offline import train
from seqrl.training.checkpoint import load_model
from seqrl.training.optim import learning_rate_at
from seqrl.training.trainer import Trainer, batch_to_tensors
from seqrl.utils.io import file_sha256
from tests.conftest import TINY_MODEL, write_d4rl_file

QUIET = [*TINY_MODEL, "train.num_threads=1", "train.eval_at_end=false"]


def config(dataset, *overrides):
    return load_config(None, [f"data.dataset={dataset}", *QUIET, *overrides])


@pytest.fixture(scope="module")
def source(tmp_path_factory, hopper_arrays):
    """A finished Hopper run (seed 1: not the targets' seed 0) of 10 steps."""
    folder = tmp_path_factory.mktemp("source")
    write_d4rl_file(folder / "hopper-random-tiny.hdf5", hopper_arrays)
    train(config(folder / "hopper-random-tiny.hdf5", "train.steps=10", "train.seed=1"), run_dir=folder / "run",
          progress=False)
    return folder / "run"


def source_tensors(source):
    model, _ = load_model(source / "model")
    return model.state_dict()


def is_env_layer(name):
    return name.split(".")[0] in ENV_LAYERS


# ----------------------------------------------------------------------------------------------
# What is carried over


def test_matching_shapes_copy_every_tensor_bit_for_bit(source, hopper_hdf5):
    setup = run_setup.build(config(hopper_hdf5, f"train.init_from={source}"))
    theirs = source_tensors(source)
    ours = setup.model.state_dict()
    assert ours.keys() == theirs.keys()
    assert all(torch.equal(ours[name], theirs[name]) for name in ours)
    assert setup.carry_over.note() == f"init from {source / 'model'}: all {len(ours)} tensors carried over"


def test_another_task_takes_the_body_and_fresh_state_and_action_layers(source, walker_hdf5):
    setup = run_setup.build(config(walker_hdf5, f"train.init_from={source}"))
    fresh = run_setup.build(config(walker_hdf5)).model.state_dict()  # the same seed, no init_from
    theirs, ours = source_tensors(source), setup.model.state_dict()
    body = [name for name in ours if not is_env_layer(name)]
    new = [name for name in ours if is_env_layer(name)]
    assert body and all(torch.equal(ours[name], theirs[name]) for name in body)
    assert new and all(torch.equal(ours[name], fresh[name]) for name in new)
    assert not any(ours[name].shape == theirs[name].shape and torch.equal(ours[name], theirs[name]) for name in new)
    assert setup.carry_over.new == tuple(new) and setup.carry_over.body == tuple(body)
    assert setup.carry_over.note() == (f"init from {source / 'model'}: {len(body)} tensors carried over; "
                                       f"new: embed_state, embed_action, action_head")


@pytest.mark.parametrize("given, model", [("", "model"), ("model", "model"),
                                           ("checkpoints/step_00000010", "checkpoints/step_00000010")])
def test_a_run_a_model_or_a_checkpoint_folder_is_a_source(source, hopper_hdf5, given, model):
    setup = run_setup.build(config(hopper_hdf5, f"train.init_from={source / given}"))
    assert setup.carry_over.source == str(source / model)


def test_another_action_head_is_new_and_the_sources_is_left_out(source, hopper_hdf5):
    setup = run_setup.build(config(hopper_hdf5, f"train.init_from={source}", "model.action_head=tanh_gaussian"))
    assert setup.carry_over.note().endswith("; new: action_head; left out: action_head")
    assert "action_head.linear.weight" in setup.carry_over.left_out


@pytest.mark.parametrize("override, message", [
    ("model.embed_dim=32", "'embed_timestep.weight' is (1000, 32) in this run's model, (1000, 16) in the source"),
    ("model.n_layer=2", "'gpt.blocks.1.ln_1.weight' is (16,) in this run's model, absent in the source"),
    ("model.n_head=1", "model.n_head is 1 in this run's model, 2 in the source"),
])
def test_a_body_that_differs_is_a_one_line_error(source, walker_hdf5, override, message):
    with pytest.raises(ConfigError) as error:
        run_setup.build(config(walker_hdf5, f"train.init_from={source}", override))
    text = str(error.value)
    assert text.startswith(f"train.init_from (--init-from) {source / 'model'}: the transformer body differs: ")
    assert message in text and "\n" not in text


def test_a_missing_or_unreadable_source_is_a_one_line_error_and_nothing_is_written(source, hopper_hdf5, tmp_path):
    with pytest.raises(ConfigError, match=r"^train.init_from \(--init-from\) .*/nope: no such run or model folder$"):
        train(config(hopper_hdf5), run_dir=tmp_path / "run", init_from=tmp_path / "nope", progress=False)
    broken = tmp_path / "broken"
    shutil.copytree(source / "model", broken)
    (broken / "model.safetensors").write_bytes(b"not weights")
    with pytest.raises(ConfigError, match=r"^train.init_from \(--init-from\) .*/broken: .*model.safetensors"):
        train(config(hopper_hdf5), run_dir=tmp_path / "run", init_from=broken, progress=False)
    assert not (tmp_path / "run").exists()


def test_the_run_records_its_source_and_its_digest(source, walker_hdf5, tmp_path):
    lines = []
    train(config(walker_hdf5, "train.steps=2"), run_dir=tmp_path / "run", init_from=source, progress=False,
          log=lines.append)
    assert lines[1].startswith(f"init from {source / 'model'}: 19 tensors carried over; new: embed_state")
    assert f"init_from: {source}" in (tmp_path / "run" / "config.yaml").read_text()
    record = json.loads((tmp_path / "run" / "model" / "model.json").read_text())["initialised_from"]
    assert record["model"] == str(source / "model")
    assert record["sha256"] == file_sha256(source / "model" / "model.safetensors")


# ----------------------------------------------------------------------------------------------
# Training the carried-over parameters


def trainer_for(cfg):
    setup = run_setup.build(cfg)
    return setup, Trainer(setup.model, cfg.train, objective=setup.objective, progress=False,
                          carry_over=setup.carry_over)


@pytest.mark.parametrize("optimizer", ["adamw", "lamb"])
def test_the_frozen_body_is_unchanged_for_its_steps_and_moves_after(source, walker_hdf5, optimizer):
    cfg = config(walker_hdf5, f"train.init_from={source}", "train.freeze_body_steps=3", "train.weight_decay=0.1",
                 f"train.optimizer={optimizer}", "train.learning_rate=0.01")
    setup, trainer = trainer_for(cfg)
    theirs = source_tensors(source)
    params = dict(trainer.model.named_parameters())
    body, new = setup.carry_over.body, setup.carry_over.new
    before = {name: p.detach().clone() for name, p in params.items()}
    for step in range(1, 5):
        trainer.train_step(batch_to_tensors(setup.sampler.sample(), trainer.device))
        body_unchanged = [torch.equal(params[name], theirs[name]) for name in body]
        assert all(body_unchanged) if step <= 3 else not any(body_unchanged), step
        assert not any(torch.equal(params[name], before[name]) for name in new if name.endswith("weight"))
        if step <= 3:  # nor any optimiser state that would move it later
            assert not any(trainer.optimizer.state.get(params[name]) for name in body)


def test_matching_shapes_freeze_the_body_and_train_the_environments_layers(source, hopper_hdf5):
    setup, trainer = trainer_for(config(hopper_hdf5, f"train.init_from={source}", "train.freeze_body_steps=2"))
    theirs = source_tensors(source)
    trainer.train_step(batch_to_tensors(setup.sampler.sample(), trainer.device))
    params = dict(trainer.model.named_parameters())
    assert all(torch.equal(params[name], theirs[name]) for name in setup.carry_over.body)
    assert not torch.equal(params["embed_state.weight"], theirs["embed_state.weight"])


def test_carried_over_parameters_learn_at_their_own_rate_through_the_warm_up(source, walker_hdf5):
    cfg = config(walker_hdf5, f"train.init_from={source}", "train.carried_lr_scale=0.1", "train.warmup_steps=4")
    setup, trainer = trainer_for(cfg)
    names = {id(p): name for name, p in trainer.model.named_parameters()}
    groups = trainer.optimizer.param_groups
    for group in groups:
        carried = {names[id(p)] in setup.carry_over.carried for p in group["params"]}
        assert carried == {group["lr_scale"] == 0.1}  # each group one kind
    assert sum(len(g["params"]) for g in groups) == len(names)
    for step in range(3):
        trainer.train_step(batch_to_tensors(setup.sampler.sample(), trainer.device))
        base = learning_rate_at(step, cfg.train)
        assert sorted({g["lr"] for g in groups}) == [pytest.approx(0.1 * base), pytest.approx(base)]


def test_without_init_from_the_optimiser_groups_are_as_before(hopper_hdf5):
    _, trainer = trainer_for(config(hopper_hdf5))
    groups = trainer.optimizer.param_groups  # (checkpoints of earlier runs hold these two)
    assert len(groups) == 2 and not any("lr_scale" in g for g in groups)


# ----------------------------------------------------------------------------------------------
# Resuming


def test_resume_continues_from_the_runs_checkpoint_not_the_source(source, walker_hdf5, tmp_path):
    overrides = ["train.steps=10", "train.checkpoint_every=5", "train.keep_checkpoints=0",
                 "train.freeze_body_steps=7", "train.carried_lr_scale=0.5"]
    moved = tmp_path / "source"
    shutil.copytree(source, moved)
    cfg = config(walker_hdf5, f"train.init_from={moved}", *overrides)
    straight = train(cfg, run_dir=tmp_path / "straight", progress=False)
    # the same run killed after its step-5 checkpoint
    killed = tmp_path / "killed"
    shutil.copytree(straight.run_dir, killed)
    shutil.rmtree(killed / "model")
    shutil.rmtree(killed / "checkpoints" / "step_00000010")
    (killed / "checkpoints" / "latest.json").write_text(json.dumps({"step": 5, "folder": "step_00000005"}))
    shutil.rmtree(moved)  # reading the source again would now fail
    lines = []
    train(cfg, run_dir=killed, resume=True, progress=False, log=lines.append)
    assert lines[1].startswith("resuming from step 5") and not any(line.startswith("init from") for line in lines)
    a, b = load_model(straight.run_dir / "model")[0].state_dict(), load_model(killed / "model")[0].state_dict()
    assert all(torch.equal(a[name], b[name]) for name in a)
    record = [json.loads((run / "model" / "model.json").read_text())["initialised_from"]
              for run in (straight.run_dir, killed)]
    assert record[0] == record[1]


def test_a_resume_without_a_checkpoint_starts_from_the_source(source, walker_hdf5, tmp_path):
    lines = []
    train(config(walker_hdf5, "train.steps=2"), run_dir=tmp_path / "run", resume=True, init_from=source,
          progress=False, log=lines.append)
    assert lines[1].startswith("no checkpoint in") and lines[2].startswith(f"init from {source / 'model'}")


# ----------------------------------------------------------------------------------------------
# The settings


@pytest.mark.parametrize("override, message", [
    ("train.freeze_body_steps=-1", "train.freeze_body_steps must be >= 0"),
    ("train.carried_lr_scale=0", "train.carried_lr_scale must be > 0"),
    ("train.init_from=", "train.init_from must name a run or model folder"),
])
def test_bad_settings_are_one_line_errors(hopper_hdf5, override, message):
    with pytest.raises(ConfigError, match=message):
        config(hopper_hdf5, override)


@pytest.mark.parametrize("override", ["train.freeze_body_steps=5", "train.carried_lr_scale=0.5"])
def test_the_carried_over_options_need_init_from(hopper_hdf5, override):
    key = override.split("=")[0]
    with pytest.raises(ConfigError, match=f"^{key} applies to the parameters carried over from train.init_from"):
        run_setup.build(config(hopper_hdf5, override))


def test_a_sweep_sets_init_from_and_finetune_refuses_it():
    from seqrl.experiments.spec import expand, load_spec
    from seqrl.config import load_finetune_config

    [plan] = expand(load_spec({"name": "s", "kind": "dt", "seeds": [0],
                               "settings": [{"name": "a", "train.init_from": "runs/src", "train.freeze_body_steps": 9}]}))
    assert plan.config["train"]["init_from"] == "runs/src" and plan.config["train"]["freeze_body_steps"] == 9
    with pytest.raises(ConfigError, match="train.init_from is seqrl train's; seqrl finetune starts from online.init_from"):
        load_finetune_config(None, ["train.init_from=runs/src"])


def test_the_api_argument_sets_the_config_key(source, hopper_hdf5, tmp_path):
    cfg = config(hopper_hdf5, "train.steps=1")
    result = train(cfg, run_dir=tmp_path / "run", init_from=source, progress=False)
    saved = load_config(result.run_dir / "config.yaml")
    assert saved.train.init_from == str(source) and dataclasses.replace(saved.train, init_from=None) == cfg.train
