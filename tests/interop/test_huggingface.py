"""Hugging Face transformers Decision Transformer checkpoints: import, export, and the CLI.

Every test builds its own tiny randomly initialised ``transformers.DecisionTransformerModel``
(nothing is downloaded). Predictions are compared on real (unpadded) timesteps; they agree to
float rounding (atol 1e-5; in practice they are bitwise equal on CPU).
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

transformers = pytest.importorskip("transformers")

from seqrl.interop import export_hf_checkpoint, import_hf_checkpoint  # noqa: E402
from seqrl.interop.huggingface import model_from_hf  # noqa: E402
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig  # noqa: E402
from seqrl.training.checkpoint import CheckpointError, load_model, save_model  # noqa: E402

ATOL = 1e-5
STATE_DIM, ACT_DIM, MAX_EP_LEN = 11, 3, 100


@pytest.fixture(autouse=True)
def one_thread():
    torch.set_num_threads(1)


def make_hf_model(activation="relu", layer_norm_epsilon=1e-5, seed=0):
    from transformers import DecisionTransformerConfig, DecisionTransformerModel

    torch.manual_seed(seed)
    config = DecisionTransformerConfig(
        state_dim=STATE_DIM, act_dim=ACT_DIM, hidden_size=32, n_layer=2, n_head=2, max_ep_len=MAX_EP_LEN,
        resid_pdrop=0.0, embd_pdrop=0.0, attn_pdrop=0.0, activation_function=activation,
        layer_norm_epsilon=layer_norm_epsilon,
    )
    model = DecisionTransformerModel(config).eval()
    # GPT-2 starts LayerNorms at (1, 0) and the position table near 0: randomise every tensor so
    # that a swapped or dropped weight (ln_1 for ln_2, wpe[0], ...) changes the predictions
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.3)
    return model


def random_inputs(B=4, K=7, seed=1):
    g = torch.Generator().manual_seed(seed)
    mask = torch.ones(B, K, dtype=torch.bool)
    mask[1, :2] = False  # left padding, as the published evaluation code pads short histories
    mask[2, : K - 1] = False  # a single real timestep
    return {
        "states": torch.randn(B, K, STATE_DIM, generator=g),
        "actions": torch.rand(B, K, ACT_DIM, generator=g) * 2 - 1,
        "returns_to_go": torch.randn(B, K, 1, generator=g),
        "timesteps": torch.randint(0, MAX_EP_LEN, (B, K), generator=g),
        "mask": mask,
    }


@torch.no_grad()
def hf_predictions(model, x):
    state, action, ret = model(states=x["states"], actions=x["actions"], returns_to_go=x["returns_to_go"],
                               timesteps=x["timesteps"], attention_mask=x["mask"].long(), return_dict=False)
    return {"state": state, "action": action, "return": ret}


@torch.no_grad()
def seqrl_predictions(model, x, heads=("action", "state", "return")):
    return model(x["states"], x["actions"], x["returns_to_go"], x["timesteps"], x["mask"], heads=heads)


def assert_same_predictions(a, b, mask, keys=("action", "state", "return")):
    for key in keys:
        diff = (a[key] - b[key])[mask].abs().max().item()
        assert diff <= ATOL, f"{key} predictions differ by {diff}"


def save_hf(model, folder, weights="safetensors", extra_tensors=None):
    if weights == "safetensors":
        model.save_pretrained(str(folder))
    else:  # the pre-safetensors layout of the published checkpoints
        model.config.save_pretrained(str(folder))
        torch.save({**model.state_dict(), **(extra_tensors or {})}, folder / "pytorch_model.bin")
    return folder


# ----------------------------------------------------------------------------------------------
# import


@pytest.mark.parametrize("activation, eps", [("relu", 1e-5), ("gelu_new", 1e-6), ("gelu", 1e-5)])
@pytest.mark.parametrize("weights", ["safetensors", "bin"])
def test_imported_model_predicts_like_transformers(tmp_path, activation, eps, weights):
    hf_model = make_hf_model(activation, eps)
    save_hf(hf_model, tmp_path / "hf", weights)
    model, _, _ = model_from_hf(tmp_path / "hf")
    assert model.config.position_embedding == "constant" and model.config.layer_norm_eps == eps
    assert model.config.timestep_table_size == MAX_EP_LEN and model.config.context_length == 20
    x = random_inputs()
    assert_same_predictions(seqrl_predictions(model, x), hf_predictions(hf_model, x), x["mask"])
    # the one vector GPT-2 adds to every token matters: without it the predictions change
    with torch.no_grad():
        model.position.zero_()
    moved = (seqrl_predictions(model, x)["action"] - hf_predictions(hf_model, x)["action"])[x["mask"]].abs().max()
    assert moved > 1e-3


def test_every_weight_is_mapped(tmp_path):
    hf_model = make_hf_model()
    save_hf(hf_model, tmp_path / "hf")
    model, _, _ = model_from_hf(tmp_path / "hf")
    hf_numel = sum(v.numel() for k, v in hf_model.state_dict().items() if not k.startswith("encoder.w"))
    # all of transformers' weights except wte (never read) and wpe beyond row 0 (never read)
    assert model.num_parameters() == hf_numel + 32
    hf_state = hf_model.state_dict()
    assert torch.equal(model.gpt.blocks[1].attn.qkv.weight, hf_state["encoder.h.1.attn.c_attn.weight"].t())
    assert torch.equal(model.gpt.blocks[0].mlp.proj.weight, hf_state["encoder.h.0.mlp.c_proj.weight"].t())
    assert torch.equal(model.action_head.linear.bias, hf_state["predict_action.0.bias"])


def test_legacy_attention_buffers_are_ignored(tmp_path):
    hf_model = make_hf_model()
    legacy = {f"encoder.h.{i}.attn.bias": torch.ones(1, 1, 8, 8).tril() for i in range(2)}
    legacy |= {f"encoder.h.{i}.attn.masked_bias": torch.tensor(-1e4) for i in range(2)}
    save_hf(hf_model, tmp_path / "hf", "bin", legacy)
    model, _, _ = model_from_hf(tmp_path / "hf")
    x = random_inputs()
    assert_same_predictions(seqrl_predictions(model, x), hf_predictions(hf_model, x), x["mask"])


class NotATensor:
    pass


def test_pickled_objects_are_refused(tmp_path):
    folder = tmp_path / "hf"
    make_hf_model().config.save_pretrained(str(folder))
    torch.save({"embed_ln.weight": NotATensor()}, folder / "pytorch_model.bin")
    with pytest.raises(CheckpointError, match="weights_only=True"):
        model_from_hf(folder)


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("action_tanh", False, "'action_tanh': False is not supported"),
        ("n_inner", 64, "'n_inner': 64 is not supported"),
        ("activation_function", "silu", "'activation_function': 'silu' is not supported"),
        ("model_type", "gpt2", "model_type is 'gpt2'"),
        ("hidden_size", None, "'hidden_size' must be an integer"),
    ],
)
def test_unsupported_configs_are_named(tmp_path, key, value, message):
    folder = save_hf(make_hf_model(), tmp_path / "hf")
    config = json.loads((folder / "config.json").read_text())
    config[key] = value
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match=message):
        model_from_hf(folder)


def test_missing_tensor_is_named(tmp_path):
    hf_model = make_hf_model()
    folder = tmp_path / "hf"
    hf_model.config.save_pretrained(str(folder))
    state = {k: v for k, v in hf_model.state_dict().items() if k != "encoder.h.1.ln_2.bias"}
    torch.save(state, folder / "pytorch_model.bin")
    with pytest.raises(CheckpointError, match="missing tensor 'encoder.h.1.ln_2.bias'"):
        model_from_hf(folder)


# ----------------------------------------------------------------------------------------------
# export


def test_import_then_export_loads_in_transformers_with_the_same_predictions(tmp_path):
    from transformers import DecisionTransformerModel

    hf_model = make_hf_model("gelu_new", 1e-6)
    save_hf(hf_model, tmp_path / "hf")
    imported = import_hf_checkpoint(tmp_path / "hf", tmp_path / "seqrl", env_id="Hopper-v5")
    exported = export_hf_checkpoint(imported, tmp_path / "hf_again")
    reloaded = DecisionTransformerModel.from_pretrained(str(exported)).eval()
    assert reloaded.config.activation_function == "gelu_new" and reloaded.config.layer_norm_epsilon == 1e-6
    x = random_inputs(seed=5)
    assert_same_predictions(hf_predictions(reloaded, x), hf_predictions(hf_model, x), x["mask"])
    # the same tensors, bit for bit, apart from the two never read
    original, again = hf_model.state_dict(), reloaded.state_dict()
    for name in original:
        if name not in ("encoder.wte.weight", "encoder.wpe.weight"):
            assert torch.equal(original[name], again[name]), name
    assert torch.equal(original["encoder.wpe.weight"][0], again["encoder.wpe.weight"][0])


def native_model(**overrides):
    torch.manual_seed(3)
    config = DTConfig(observation_shape=(STATE_DIM,), act_dim=ACT_DIM, embed_dim=16, n_layer=1, n_head=2,
                      context_length=5, dropout=0.0, timestep_table_size=MAX_EP_LEN, activation="gelu", **overrides)
    model = DecisionTransformer(config).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.3)
    return model


INFO = {"env_id": "Hopper-v5", "return_scale": 1000.0, "target_returns": [3600.0, 1800.0], "dataset": "tiny",
        "state_mean": np.linspace(-1, 1, STATE_DIM).astype(np.float32), "state_std": np.full(STATE_DIM, 2.0, np.float32)}


@pytest.mark.parametrize("position_embedding", ["none", "constant"])
def test_native_checkpoint_round_trip_is_exact(tmp_path, position_embedding):
    from transformers import DecisionTransformerModel

    model = native_model(position_embedding=position_embedding, predict_return=True)
    save_model(tmp_path / "native", model, INFO)
    exported = export_hf_checkpoint(tmp_path / "native", tmp_path / "hf")
    assert "state_mean" in (exported / "README.md").read_text()
    hf_model = DecisionTransformerModel.from_pretrained(str(exported)).eval()
    x = random_inputs(seed=2)
    ours = seqrl_predictions(model, x, heads=("action", "return"))
    assert_same_predictions(hf_predictions(hf_model, x), ours, x["mask"], keys=("action", "return"))
    assert torch.count_nonzero(hf_predictions(hf_model, x)["state"]) == 0  # no state head: zeros

    back_dir = import_hf_checkpoint(exported, tmp_path / "back")
    back, info = load_model(back_dir)
    assert back.config == model.config
    assert back.state_dict().keys() == model.state_dict().keys()
    for name, value in model.state_dict().items():
        assert torch.equal(back.state_dict()[name], value), name
    original = json.loads((tmp_path / "native" / "model.json").read_text())
    again = json.loads((back_dir / "model.json").read_text())
    assert {k: v for k, v in again.items() if k != "hf_source"} == original


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"token_order": "SAR"}, "token_order 'SAR'"),
        ({"information_integration": True}, "information_integration"),
        ({"action_head": "tanh_gaussian"}, "action_head 'tanh_gaussian'"),
        ({"position_embedding": "learned"}, "position_embedding 'learned'"),
        ({"timestep_embedding": False}, "timestep_embedding false"),
        ({"observation_shape": (4, 84, 84), "action_head": "categorical"}, "action_head 'categorical'"),
        ({"observation_shape": (4, 84, 84)}, "image observations"),
    ],
)
def test_unsupported_models_are_refused_on_export(tmp_path, overrides, message):
    config = DTConfig(**{"observation_shape": (STATE_DIM,), "act_dim": ACT_DIM, "embed_dim": 16, "n_layer": 1,
                         "context_length": 3, "timestep_table_size": 10, **overrides})
    save_model(tmp_path / "native", DecisionTransformer(config), {"env_id": "Hopper-v5"})
    with pytest.raises(CheckpointError, match=f"cannot export to the transformers format: {message}"):
        export_hf_checkpoint(tmp_path / "native", tmp_path / "hf")
    assert not (tmp_path / "hf").exists()


# ----------------------------------------------------------------------------------------------
# command line


def seqrl(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "seqrl.cli", *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"seqrl {' '.join(map(str, args))} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def test_cli_import_eval_export(tmp_path):
    from transformers import DecisionTransformerModel

    hf_model = make_hf_model()
    save_hf(hf_model, tmp_path / "hf", "bin")
    stats = tmp_path / "stats.json"
    stats.write_text(json.dumps({"state_mean": INFO["state_mean"].tolist(), "state_std": INFO["state_std"].tolist()}))
    proc = seqrl("import-hf", tmp_path / "hf", tmp_path / "seqrl", "--env", "Hopper-v5", "--state-stats", stats,
                 "--return-scale", 1000)
    assert "Hopper-v5" in proc.stdout
    _, info = load_model(tmp_path / "seqrl")
    assert np.array_equal(info["state_mean"], INFO["state_mean"]) and info["target_returns"] == [3600.0, 1800.0]
    assert info["return_scale"] == 1000.0

    result_file = tmp_path / "eval.json"
    proc = seqrl("eval", tmp_path / "seqrl", "--episodes", 2, "--max-episode-steps", 15, "--output", result_file,
                 "--no-progress")
    assert "| 3600 | 2 |" in proc.stdout and "| 1800 | 2 |" in proc.stdout  # Hopper's default targets
    episodes = json.loads(result_file.read_text())["episodes"]
    assert len(episodes) == 4 and all(1 <= e["length"] <= 15 for e in episodes)

    seqrl("export-hf", tmp_path / "seqrl", tmp_path / "hf_again")
    reloaded = DecisionTransformerModel.from_pretrained(str(tmp_path / "hf_again")).eval()
    x = random_inputs(seed=7)
    assert_same_predictions(hf_predictions(reloaded, x), hf_predictions(hf_model, x), x["mask"])


@pytest.mark.parametrize(
    "setup, args, message",
    [
        ("none", ["import-hf", "HF", "OUT"], "config.json: missing"),
        ("hf", ["import-hf", "HF", "OUT", "--env", "Walker2d-v5"], "Walker2d-v5 has observations (17,)"),
        ("hf", ["import-hf", "HF", "OUT", "--env", "Hopper-v99"], "unknown environment id 'Hopper-v99'"),
        ("hf", ["import-hf", "HF", "OUT", "--state-stats", "STATS5"], "'state_mean' has shape (5,)"),
        ("hf_and_out", ["import-hf", "HF", "OUT"], "exists and is not empty"),
        ("native_sar", ["export-hf", "OUT", "HF2"], "token_order 'SAR'"),
    ],
)
def test_cli_bad_input_one_line_exit_2(tmp_path, capsys, setup, args, message):
    paths = {"HF": tmp_path / "hf", "OUT": tmp_path / "out", "HF2": tmp_path / "hf2", "STATS5": tmp_path / "s.json"}
    paths["HF"].mkdir()
    if setup in ("hf", "hf_and_out"):
        save_hf(make_hf_model(), paths["HF"])
    if setup == "hf_and_out":
        paths["OUT"].mkdir()
        (paths["OUT"] / "precious.txt").write_text("keep me")
    if setup == "native_sar":
        config = DTConfig(observation_shape=(STATE_DIM,), act_dim=ACT_DIM, embed_dim=16, n_layer=1, token_order="SAR")
        save_model(paths["OUT"], DecisionTransformer(config), {"env_id": "Hopper-v5"})
    paths["STATS5"].write_text(json.dumps({"state_mean": [0.0] * 5, "state_std": [1.0] * 5}))
    # in process (the same main() the console script runs): a subprocess per case is slow
    from seqrl.cli import main

    capsys.readouterr()  # drop transformers' progress bars from saving the test's model
    assert main([str(paths.get(a, a)) for a in args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("seqrl: error:") and message in lines[0], lines
    if setup == "hf_and_out":
        assert (paths["OUT"] / "precious.txt").read_text() == "keep me"
    assert not paths["HF2"].exists()


def test_public_api_names():
    import seqrl

    assert seqrl.import_hf_checkpoint is import_hf_checkpoint and seqrl.export_hf_checkpoint is export_hf_checkpoint


def test_cli_state_statistics_from_a_dataset(tmp_path, hopper_hdf5):
    from seqrl.cli import main
    from seqrl.data.formats import load_dataset
    from seqrl.data.transforms import state_statistics

    save_hf(make_hf_model(), tmp_path / "hf")
    assert main(["import-hf", str(tmp_path / "hf"), str(tmp_path / "out"), "--dataset", str(hopper_hdf5),
                 "--targets", "1000", "--context-length", "8"]) == 0
    model, info = load_model(tmp_path / "out")
    mean, std = state_statistics(load_dataset(hopper_hdf5).observations)
    assert np.array_equal(info["state_mean"], mean) and np.array_equal(info["state_std"], std)
    assert info["target_returns"] == [1000.0] and model.config.context_length == 8 and info["env_id"] is None
