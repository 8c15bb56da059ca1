"""Sweep specs: expansion into runs, names, override order, and validation before anything runs."""

import subprocess
import sys

import pytest
import yaml

from seqrl.config import CONFIGS_DIR, ConfigError
from seqrl.experiments import spec as spec_module
from seqrl.experiments.spec import expand, format_value, load_spec

BASE = {"data": {"dataset": "hopper-medium-v5"}, "model": {"embed_dim": 16, "n_head": 2}, "train": {"steps": 10}}


def write_spec(folder, data, name="study.yaml"):
    path = folder / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_grid_times_seeds_gives_every_run_with_its_overrides(tmp_path):
    path = write_spec(tmp_path, {
        "base": BASE,
        "grid": {"model.n_layer": [1, 2, 3], "model.context_length": [10, 20]},
        "seeds": [0, 7],
        "evaluation": {"every": 5, "target_returns": [3600, 1800], "episodes": 4},
    })
    plans = expand(load_spec(path))
    assert len(plans) == 3 * 2 * 2
    assert plans[0].name == "n_layer=1,context_length=10/seed=0"
    assert plans[1].name == "n_layer=1,context_length=10/seed=7"
    assert plans[-1].name == "n_layer=3,context_length=20/seed=7"
    assert len({p.name for p in plans}) == len(plans)
    for plan in plans:
        layers, context = (int(part.split("=")[1]) for part in plan.setting.split(","))
        assert plan.config["model"]["n_layer"] == layers and plan.config["model"]["context_length"] == context
        assert plan.config["train"]["seed"] == plan.seed
        assert plan.config["train"]["eval_every"] == 5 and plan.config["train"]["steps"] == 10
        assert plan.config["eval"]["target_returns"] == [3600.0, 1800.0] and plan.config["eval"]["episodes"] == 4
        assert plan.config["model"]["embed_dim"] == 16  # from the base
    assert len({p.config_sha256 for p in plans}) == len(plans)


def test_settings_list_times_grid_and_the_order_overrides_apply_in(tmp_path):
    path = write_spec(tmp_path, {
        "base": BASE,
        "overrides": ["train.steps=50", "eval.episodes=3"],
        "evaluation": {"target_returns": [1.0]},
        "settings": [
            {"name": "hopper", "data.dataset": "hopper-medium-v5", "eval.target_returns": [3600, 1800]},
            {"name": "walker2d", "data.dataset": "walker2d-medium-v5"},
        ],
        "grid": {"model.context_length": [10, 30]},
        "seeds": 2,
    })
    plans = expand(load_spec(path, ["eval.episodes=9"]))
    assert [p.setting for p in plans[::2]] == ["hopper,context_length=10", "hopper,context_length=30",
                                              "walker2d,context_length=10", "walker2d,context_length=30"]
    assert [p.seed for p in plans[:2]] == [0, 1]
    hopper, walker = plans[0].config, plans[-1].config
    assert hopper["eval"]["target_returns"] == [3600.0, 1800.0]  # the setting beats the evaluation block
    assert walker["eval"]["target_returns"] == [1.0] and walker["data"]["dataset"] == "walker2d-medium-v5"
    assert hopper["train"]["steps"] == 50  # spec-wide overrides beat the base
    assert hopper["eval"]["episodes"] == 9  # command-line overrides come last
    assert plans[0].overrides == {"data.dataset": "hopper-medium-v5", "eval.target_returns": [3600, 1800],
                                  "model.context_length": 10}


def test_base_file_is_relative_to_the_spec_and_names_disambiguate(tmp_path):
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "base.yaml").write_text(yaml.safe_dump(BASE))
    path = write_spec(tmp_path / "configs", {
        "base": "base.yaml",
        "grid": {"model.context_length": [10], "eval.context_length": [5], "model.information_integration": [True]},
    }, "s.yaml")
    [plan] = expand(load_spec(path))
    assert plan.name == "model.context_length=10,eval.context_length=5,information_integration=true/seed=0"
    assert plan.config["data"]["dataset"] == "hopper-medium-v5"


def test_no_grid_is_one_base_setting(tmp_path):
    plans = expand(load_spec({"name": "one", "base": BASE, "seeds": 3}))
    assert [p.name for p in plans] == ["base/seed=0", "base/seed=1", "base/seed=2"]


def test_folder_names_of_values():
    assert format_value(1e-4) == "0.0001" and format_value(0.5) == "0.5"
    assert format_value(False) == "false"
    assert format_value([3600, 1800]) == "3600-1800"
    assert format_value("/data/d4rl/hopper-medium-v2.hdf5") == "hopper-medium-v2"
    assert format_value("seqrl/hopper-v5/medium-v0") == "seqrl-hopper-v5-medium-v0"


@pytest.mark.parametrize(
    "spec, message",
    [
        ({"grid": {"model.embd_dim": [16, 32]}}, "run 'embd_dim=16/seed=0': unknown key 'model.embd_dim'"),
        ({"grid": {"model.n_head": [3]}}, "run 'n_head=3/seed=0': model: n_head (3) must divide the embedding size (16)"),
        ({"grid": {"train.steps": ["many"]}}, "'train.steps' must be an integer"),
        ({"settings": [{"name": "x", "trian.steps": 3}]}, "run 'x/seed=0': unknown key 'trian'"),
        ({"gird": {"model.n_layer": [1]}}, "unknown key 'gird'"),
        ({"gird": {"model.n_layer": [1]}}, "; did you mean 'grid'?"),
        ({"evaluation": {"episode": 3}}, "unknown key 'evaluation.episode'"),
        ({"evaluation": {"episode": 3}}, "; did you mean 'evaluation.episodes'?"),
        ({"grid": {"model.embd_dim": [16, 32]}}, "; did you mean 'model.embed_dim'?"),
        ({"grid": {"model.n_layer": 3}}, "grid key 'model.n_layer' needs a non-empty list"),
        ({"seeds": [0, 0]}, "'seeds' lists a seed twice"),
        ({"kind": "ppo"}, "'kind' must be one of dt, odt"),
        ({"base": "missing.yaml"}, "'base': no such config file"),
        ({"settings": [{"name": "a"}, {"name": "a", "train.steps": 3}]}, "two settings are both named 'a'"),
    ],
)
def test_a_bad_spec_names_the_file_and_the_key(tmp_path, spec, message):
    path = write_spec(tmp_path, {"base": BASE, **spec})
    with pytest.raises(ConfigError) as info:
        expand(load_spec(path))
    assert str(path) in str(info.value) and message in str(info.value)


def test_odt_settings_validate_with_the_online_config(tmp_path):
    pytest.importorskip("seqrl.online")
    spec = {"base": BASE, "settings": [{"name": "dt"}, {"name": "odt", "kind": "odt", "online.rounds": 2}]}
    dt, odt = expand(load_spec(spec))
    assert (dt.kind, odt.kind) == ("dt", "odt")
    assert "online" not in dt.config and odt.config["online"]["rounds"] == 2
    assert odt.config["model"]["action_head"] == "tanh_gaussian"
    with pytest.raises(ConfigError, match="unknown key 'online.roundz'"):
        expand(load_spec({**spec, "settings": [{"name": "odt", "kind": "odt", "online.roundz": 2}]}))


def test_train_steps_are_a_dt_runs_steps_and_none_for_odt_whose_online_rounds_follow():
    pytest.importorskip("seqrl.online")
    spec = {"base": BASE, "settings": [{"name": "dt"}, {"name": "odt", "kind": "odt"}]}
    dt, odt = expand(load_spec(spec))
    assert (dt.train_steps, odt.train_steps) == (10, None)


def test_cli_dry_run_lists_runs_and_writes_nothing(tmp_path):
    path = write_spec(tmp_path, {"base": BASE, "grid": {"model.n_layer": [1, 2]}, "seeds": 2})
    proc = subprocess.run([sys.executable, "-m", "seqrl.cli", "sweep", path, "--dry-run", "--sweep-dir", tmp_path / "out"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    # the test's store is empty: the dry run says the dataset is missing and how to make it
    assert "| n_layer=2/seed=1 | no dataset | hopper-medium-v5 is missing |" in proc.stdout and "4 runs" in proc.stdout
    assert "hopper-medium-v5 (4 runs): seqrl data make hopper-medium-v5" in proc.stdout
    assert not (tmp_path / "out").exists()


def test_cli_bad_spec_is_one_line_and_exit_code_2(tmp_path):
    path = write_spec(tmp_path, {"base": BASE, "grid": {"model.embd_dim": [8]}})
    proc = subprocess.run([sys.executable, "-m", "seqrl.cli", "sweep", path, "--sweep-dir", tmp_path / "out"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"seqrl: error: {path}: run 'embd_dim=8/seed=0': unknown key 'model.embd_dim'")
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


STUDIES = CONFIGS_DIR / "studies"


@pytest.mark.parametrize("path", sorted(STUDIES.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_study_specs_expand_and_validate(path):
    spec = load_spec(path)
    plans = expand(spec)
    assert spec.budget and spec.description and len(plans) == len(spec.settings) * len(spec.seeds)


@pytest.mark.parametrize(
    "study, key, values",
    [
        ("hidden_size", "model.embed_dim", [32, 64, 128, 256, 512]),
        ("layers", "model.n_layer", [1, 2, 3, 4, 6]),
        ("heads", "model.n_head", [1, 2, 4, 8]),
        ("batch_size", "train.batch_size", [16, 32, 64, 128, 256]),
        ("token_order", "model.token_order", ["RSA", "RAS", "SRA", "SAR", "ARS", "ASR"]),
        ("information_integration", "model.information_integration", [False, True]),
        ("context_length_dt", "model.context_length", [10, 20, 30] * 3),
        ("context_length_odt", "model.context_length", [10, 20, 30] * 3),
    ],
)
def test_shipped_studies_vary_what_the_reports_vary(study, key, values):
    spec = load_spec(STUDIES / f"{study}.yaml")
    section, name = key.split(".")
    plans = expand(spec)
    assert [p.config[section][name] for p in plans if p.seed == spec.seeds[0]] == values
    assert len(spec.seeds) == 3


def test_context_length_studies_use_both_target_returns_per_environment():
    expected = {"hopper-medium-v5": [3600.0, 1800.0], "walker2d-medium-v5": [5000.0, 2500.0],
                "halfcheetah-medium-v5": [12000.0, 6000.0]}
    for study, kind in (("context_length_dt", "dt"), ("context_length_odt", "odt")):
        plans = expand(load_spec(STUDIES / f"{study}.yaml"))
        assert {p.kind for p in plans} == {kind}
        assert {p.config["data"]["dataset"]: p.config["eval"]["target_returns"] for p in plans} == expected


def test_dataset_level_study_covers_every_env_and_level():
    plans = expand(load_spec(STUDIES / "dataset_level.yaml"))
    datasets = {p.config["data"]["dataset"] for p in plans}
    assert datasets == {f"{env}-{level}-v5" for env in ("hopper", "walker2d", "halfcheetah")
                        for level in ("random", "medium", "expert")}


def test_each_kind_names_its_config_class_and_training_function():
    from seqrl.config import ExperimentConfig
    from seqrl.offline import train
    from seqrl.config import FinetuneConfig
    from seqrl.online.finetune import finetune

    assert (spec_module.kind("dt").config_class, spec_module.kind("dt").run) == (ExperimentConfig, train)
    assert (spec_module.kind("odt").config_class, spec_module.kind("odt").run) == (FinetuneConfig, finetune)
    with pytest.raises(ConfigError, match="'kind' must be one of dt, odt"):
        spec_module.kind("ppo")


def test_a_spec_based_on_a_shipped_configs_name_loads_it(tmp_path):
    """Before: "'base': no such config file <spec folder>/dt/hopper-medium" (seqrl train takes the name)."""
    from seqrl.config import load_yaml

    (plan,) = expand(load_spec(write_spec(tmp_path, {"base": "dt/hopper-medium", "overrides": {"train.steps": 7}})))
    shipped = load_yaml(CONFIGS_DIR / "dt" / "hopper-medium.yaml")
    assert plan.config["data"]["dataset"] == shipped["data"]["dataset"] == "hopper-medium-v5"
    assert plan.config["train"]["steps"] == 7
    (tmp_path / "dt").mkdir()  # a file beside the spec comes first
    (tmp_path / "dt" / "hopper-medium").write_text(yaml.safe_dump({**BASE, "data": {"dataset": "walker2d-medium-v5"}}))
    (plan,) = expand(load_spec(write_spec(tmp_path, {"base": "dt/hopper-medium"})))
    assert plan.config["data"]["dataset"] == "walker2d-medium-v5"
