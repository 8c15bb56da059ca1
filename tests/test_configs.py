"""Configs ship in the package and are addressed by name from any folder; ``seqrl configs`` lists them."""

import numpy as np
import pytest

from seqrl import __version__
from seqrl.cli import main
from seqrl.config import CONFIGS_DIR, ConfigError, load_config, resolve_config, shipped_configs
from seqrl.experiments import load_spec
from seqrl.online import load_finetune_config


def test_names_resolve_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    by_path = load_config(CONFIGS_DIR / "dt" / "hopper-medium.yaml", ["train.steps=10"])
    for spec in ("dt/hopper-medium", "dt/hopper-medium.yaml", "configs/dt/hopper-medium.yaml"):
        assert load_config(spec, ["train.steps=10"]) == by_path, spec
    assert by_path.name == "dt-hopper-medium" and by_path.train.steps == 10 and by_path.model.n_layer == 3
    assert load_finetune_config("odt/hopper-medium").data.dataset == "hopper-medium-v5"
    assert load_spec("studies/layers").name == "layers"


def test_a_file_in_the_folder_wins_over_a_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "dt").mkdir()
    (tmp_path / "dt" / "hopper-medium.yaml").write_text("name: mine\n")
    assert load_config("dt/hopper-medium.yaml").name == "mine"
    assert resolve_config("dt/hopper-medium") == CONFIGS_DIR / "dt" / "hopper-medium.yaml"


def test_unknown_name_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"^dt/hoper-medium: no such config file, nor a shipped config's name "
                                          r"\(seqrl configs lists them\); did you mean 'dt/hopper-medium'\?$"):
        load_config("dt/hoper-medium")
    assert main(["train", "dt/hoper-medium"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_configs_lists_every_shipped_file(capsys):
    assert main(["configs"]) == 0
    out = capsys.readouterr().out
    names = [name for name, _ in shipped_configs()]
    assert len(names) == len(list(CONFIGS_DIR.rglob("*.yaml"))) and names == sorted(names)
    for name in ("dt/hopper-medium", "odt/hopper-medium", "atari/breakout", "studies/layers"):
        assert f"\n{name} " in f"\n{out}", name


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0 and capsys.readouterr().out == f"seqrl {__version__}\n"


@pytest.mark.parametrize("key, expected", [
    ("n_layr", "f.yaml: unknown key 'model.n_layr' (known: n_head, n_layer, embed_dim); did you mean 'model.n_layer'?"),
    ("lr", "f.yaml: unknown key 'model.lr' (known: n_head, n_layer, embed_dim)"),  # nothing close: no guess
    ("n_embd", "f.yaml: unknown key 'model.n_embd' (known: n_head, n_layer, embed_dim); did you mean 'model.embed_dim'?"),
])
def test_an_unknown_key_names_the_known_ones_and_a_close_one(key, expected):
    from seqrl.config import unknown_key_error

    assert str(unknown_key_error("f.yaml", key, ["n_head", "n_layer", "embed_dim"], "model.")) == expected


@pytest.mark.parametrize("name, known, guess", [
    ("n_layr", ["n_head", "n_layer"], "; did you mean 'n_layer'?"),  # a typo
    ("lr", ["batch_size", "learning_rate"], "; did you mean 'learning_rate'?"),  # a common short name
    ("lr", ["batch_size"], ""),  # a short name of a key that is not here
    ("xyz", ["n_head", "n_layer"], ""),  # nothing close
    ("K", ["context_length", "embed_dim"], "; did you mean 'context_length'?"),
    ("hopper-medium-v5", ["hopper-medium-v5", "hopper-medium-v4"], "; did you mean 'hopper-medium-v4'?"),  # not itself
])
def test_did_you_mean_guesses_typos_and_common_short_names(name, known, guess):
    from seqrl.utils.names import did_you_mean

    assert did_you_mean(name, known) == guess


@pytest.mark.parametrize("value", ["start", "end"])
def test_data_window_sampling_reaches_the_training_sampler(hopper_hdf5, value):
    from seqrl.setup import build

    config = load_config(None, [f"data.dataset={hopper_hdf5}", f"data.window_sampling={value}", "model.embed_dim=8"])
    sampler = build(config).sampler
    assert sampler.config.window_sampling == value
    indices, mask = sampler.sample_indices(512)
    short = mask.sum(axis=1) < mask.shape[1]  # windows cut by an episode's bounds
    first_valid = indices[short][mask[short]].reshape(-1)[np.cumsum([0, *mask[short].sum(axis=1)[:-1]])]
    starts = sampler.starts
    ends = starts + sampler.lengths
    assert short.any()
    if value == "end":  # a window holds fewer than K steps only where its episode starts
        assert np.isin(first_valid, starts).all()
    else:  # ... or only where its episode ends
        assert np.isin(indices[short, -1] + 1, ends).all() and not np.isin(first_valid, starts).all()
