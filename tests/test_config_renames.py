"""Renamed settings: configs written with the old names still load, with a one-line warning."""

import dataclasses
import json

import numpy as np
import pytest

from seqrl.config import ConfigError, load_config
from seqrl.data.dataset import TrajectoryDataset
from seqrl.data.sampling import SamplerConfig, WindowSampler
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.training.checkpoint import load_model, save_model
from seqrl.training.trainer import Trainer
from seqrl.config import TrainConfig

OLD_CONFIG = """\
data:
  max_episode_len: 500
model:
  max_episode_len: 600
eval:
  max_episode_len: 700
"""


def test_old_key_names_load_under_the_new_ones_with_a_warning(tmp_path, capsys):
    path = tmp_path / "old.yaml"
    path.write_text(OLD_CONFIG)
    config = load_config(path)
    assert (config.data.timestep_limit, config.model.timestep_table_size, config.eval.max_episode_steps) == (500, 600, 700)
    warnings = capsys.readouterr().err.strip().splitlines()
    assert warnings == [f"seqrl: warning: {path}: 'data.max_episode_len' is deprecated, it is now 'data.timestep_limit'",
                        f"seqrl: warning: {path}: 'model.max_episode_len' is deprecated, it is now 'model.timestep_table_size'",
                        f"seqrl: warning: {path}: 'eval.max_episode_len' is deprecated, it is now 'eval.max_episode_steps'"]


def test_an_old_override_on_a_new_config_and_a_new_override_on_an_old_one(tmp_path):
    assert load_config("dt/hopper-medium", ["eval.max_episode_len=20"]).eval.max_episode_steps == 20
    path = tmp_path / "old.yaml"
    path.write_text(OLD_CONFIG)
    assert load_config(path, ["eval.max_episode_steps=20"]).eval.max_episode_steps == 20


def test_both_names_in_one_file_are_refused(tmp_path):
    path = tmp_path / "both.yaml"
    path.write_text("eval:\n  max_episode_len: 5\n  max_episode_steps: 6\n")
    with pytest.raises(ConfigError, match="'eval.max_episode_len' is the old name of 'eval.max_episode_steps'"):
        load_config(path)


def test_a_checkpoint_written_with_the_old_name_loads_silently(tmp_path, capsys):
    save_model(tmp_path / "model", DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, timestep_table_size=77)),
               {"env_id": "Hopper-v5", "return_scale": 1000.0})
    meta_path = tmp_path / "model" / "model.json"
    meta = json.loads(meta_path.read_text())
    meta["model"]["max_episode_len"] = meta["model"].pop("timestep_table_size")
    meta_path.write_text(json.dumps(meta))
    model, _ = load_model(tmp_path / "model")
    assert model.config.timestep_table_size == 77 and capsys.readouterr().err == ""


def test_the_sampler_takes_k_from_the_model_and_a_mismatch_is_an_error():
    rng = np.random.default_rng(0)
    n = 40
    dataset = TrajectoryDataset(observations=rng.normal(size=(n, 11)).astype(np.float32),
                                actions=rng.uniform(-1, 1, (n, 3)).astype(np.float32),
                                rewards=np.ones(n, np.float32), terminals=np.eye(1, n, n - 1, dtype=bool)[0],
                                timeouts=np.zeros(n, bool))
    model_config = DTConfig(embed_dim=16, n_layer=1, context_length=4)
    assert SamplerConfig.for_model(model_config, batch_size=8).context_length == 4
    config = TrainConfig(steps=1, batch_size=8, warmup_steps=0, device="cpu")
    trainer = Trainer(DecisionTransformer(model_config), config, progress=False)
    trainer.fit(WindowSampler(dataset, SamplerConfig.for_model(model_config, batch_size=8)))
    other = WindowSampler(dataset, SamplerConfig.for_model(dataclasses.replace(model_config, context_length=3)))
    with pytest.raises(ConfigError, match="windows of K = 3 steps, the model's context length is K = 4"):
        Trainer(DecisionTransformer(model_config), config, progress=False).fit(other)


def test_a_sweep_run_finished_before_a_rename_is_still_done(tmp_path, capsys):
    """Its done.json holds the hash of the old names; the config.yaml it wrote, renamed, is the plan."""
    import yaml

    from seqrl.experiments.runner import run_state
    from seqrl.experiments.spec import expand, load_spec

    [plan] = expand(load_spec({"name": "s", "kind": "dt", "settings": [{"name": "a", "eval.episodes": 3}],
                                       "seeds": [0]}))
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    written = json.loads(json.dumps(plan.config))
    written["eval"]["max_episode_len"] = written["eval"].pop("max_episode_steps")  # as written before the rename
    (run_dir / "config.yaml").write_text(yaml.safe_dump(written))
    (run_dir / "done.json").write_text(json.dumps({"config_sha256": "hash of the old names"}))
    assert run_state(run_dir, plan) == "done"
    assert "deprecated" not in capsys.readouterr().err  # a file seqrl wrote: no warning

    written["eval"]["episodes"] = 4  # another value: another run
    (run_dir / "config.yaml").write_text(yaml.safe_dump(written))
    assert run_state(run_dir, plan) == "changed"
    written["eval"]["episodes"] = 3
    del written["eval"]["deterministic"]  # a setting it does not name (a newer one): not assumed
    (run_dir / "config.yaml").write_text(yaml.safe_dump(written))
    assert run_state(run_dir, plan) == "changed"


@pytest.mark.parametrize("dotted, earlier, other", [("model.timestep_embedding", True, False),
                                                     ("data.window_sampling", "start", "end")])
def test_a_sweep_run_finished_before_a_setting_was_added_is_still_done(tmp_path, dotted, earlier, other):
    """Settings that came after finished campaign runs: those ran as the setting's earlier value
    (model.timestep_embedding: a table; data.window_sampling: windows from a drawn start step)."""
    import yaml

    from seqrl.experiments.runner import run_state
    from seqrl.experiments.spec import expand, load_spec

    plans = {}
    for value in (earlier, other):
        [plans[value]] = expand(load_spec({"name": "s", "kind": "dt", "seeds": [0],
                                           "settings": [{"name": "a", dotted: value}]}))
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    written = json.loads(json.dumps(plans[earlier].config))
    section, key = dotted.split(".")
    del written[section][key]  # as written before the setting existed
    (run_dir / "config.yaml").write_text(yaml.safe_dump(written))
    (run_dir / "done.json").write_text(json.dumps({"config_sha256": "hash before the setting"}))
    assert run_state(run_dir, plans[earlier]) == "done"
    assert run_state(run_dir, plans[other]) == "changed"


def test_an_old_shipped_config_name_loads_its_renamed_config_with_a_note(capsys):
    from seqrl.config import RENAMED_CONFIGS, resolve_config
    from seqrl.config import load_finetune_config

    for new in RENAMED_CONFIGS.values():
        assert resolve_config(new).is_file(), new
    old_name = next(name for name, new in RENAMED_CONFIGS.items() if new == "odt/hopper-medium-dt-architecture")
    old = load_finetune_config(old_name)
    note = capsys.readouterr().err
    assert note == f"seqrl: note: the config '{old_name}' is now named 'odt/hopper-medium-dt-architecture'\n"
    assert old == load_finetune_config("odt/hopper-medium-dt-architecture")
    assert capsys.readouterr().err == ""
