"""Online finetuning end to end: ``seqrl finetune`` from scratch and from an offline checkpoint on
the Hopper fixture, exact resume (stopped between rounds, and crashed inside a round), the
head conversion, the shipped configs, and one-line errors for bad input."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from seqrl.cli import main
from seqrl.config import CONFIGS_DIR
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.online import finetune, load_finetune_config
from seqrl.online.finetune import as_stochastic
from seqrl.training.checkpoint import load_model
from seqrl.training.trainer import Trainer
from seqrl.utils.logger import read_jsonl
from tests.conftest import TINY_MODEL

TINY_ONLINE = [*TINY_MODEL, "train.num_threads=1", "eval.max_episode_steps=30", "online.rounds=2",
               "online.updates_per_round=3", "online.episodes_per_round=2", "online.pretrain_updates=4",
               "online.eval_every=1"]


def seqrl(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "seqrl.cli", *map(str, args)], capture_output=True, text=True,
                          env={**os.environ}, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"seqrl {' '.join(map(str, args))} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def test_finetune_from_scratch_cli(tmp_path, hopper_hdf5):
    run = tmp_path / "odt"
    proc = seqrl("finetune", f"data.dataset={hopper_hdf5}", *TINY_ONLINE, "--run-dir", run, "--no-progress")
    assert "Before online finetuning (round 0, 0 online steps)" in proc.stdout
    assert "After online finetuning (round 2," in proc.stdout and "| 3600 | 2 |" in proc.stdout
    for name in ("config.yaml", "metrics.jsonl", "eval_table.md", "eval/round_00000.json", "eval/round_00002.json",
                 "pretrained/model.json", "model/model.safetensors", "checkpoints/latest.json"):
        assert (run / name).exists(), name
    assert (run / "return_vs_samples.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    rows = read_jsonl(run / "metrics.jsonl")
    online = [r for r in rows if r["kind"] == "online"]
    assert [r["round"] for r in online] == [1, 2]
    assert [r["step"] for r in online] == [4 + 3, 4 + 6]  # pretraining, then 3 updates per round
    assert 0 < online[0]["online_env_steps"] < online[1]["online_env_steps"] <= 2 * 2 * 30
    # the fixture's ~100 random-policy episodes all fit: the buffer grows by 2 trajectories a round
    assert online[1]["buffer_trajectories"] - online[0]["buffer_trajectories"] == 2
    assert all(r["exploration_return"] == 7200.0 for r in online)  # twice the largest target, 3600
    evals = [r for r in rows if r["kind"] == "eval"]
    assert [r["round"] for r in evals] == [0, 1, 2]  # one row per evaluation, each target under its own prefix
    per_target = {"return_mean", "return_std", "length_mean", "length_std", "normalized_mean"}
    assert {f"target_{t}/{k}" for t in (3600, 1800) for k in per_target} <= set(evals[0])
    train = [r for r in rows if r["kind"] == "train"]
    assert train[-1]["step"] == 10 and {"nll", "entropy", "temperature"} <= set(train[-1])
    model, info = load_model(run / "model")
    assert model.config.action_head == "tanh_gaussian" and info["env_id"] == "Hopper-v5"


def test_finetune_from_an_offline_checkpoint_starts_from_its_policy(tmp_path, hopper_hdf5):
    offline = tmp_path / "dt"
    seqrl("train", f"data.dataset={hopper_hdf5}", "train.steps=10", "train.num_threads=1", *TINY_MODEL,
          "eval.max_episode_steps=30", "--run-dir", offline, "--no-progress")
    run = tmp_path / "odt"
    # no dataset given: the checkpoint's; no pretraining: round 0 evaluates the offline policy itself
    seqrl("finetune", "--from", offline / "model", *TINY_ONLINE, "online.pretrain_updates=0", "--run-dir", run,
          "--no-progress")
    offline_eval = json.loads(next((offline / "eval").glob("step_*.json")).read_text())
    initial = json.loads((run / "eval" / "round_00000.json").read_text())
    assert [e["return"] for e in initial["episodes"]] == [e["return"] for e in offline_eval["episodes"]]
    config = load_finetune_config(run / "config.yaml")
    assert config.data.dataset == str(hopper_hdf5) and config.online.init_from == str(offline / "model")
    model, _ = load_model(run / "model")
    assert model.config.action_head == "tanh_gaussian" and model.config.embed_dim == 16


def test_a_deterministic_dt_converts_to_the_same_mean_policy():
    torch.manual_seed(0)
    dt = DecisionTransformer(DTConfig(observation_shape=(4,), act_dim=2, embed_dim=16, n_layer=1, n_head=2,
                                      context_length=3)).eval()
    odt = as_stochastic(dt).eval()
    inputs = (torch.randn(5, 3, 4), torch.rand(5, 3, 2) * 2 - 1, torch.randn(5, 3, 1), torch.arange(3).expand(5, 3))
    expected = dt.act(dt.predict_last_action(*inputs))
    assert torch.equal(odt.act(odt.predict_last_action(*inputs), deterministic=True), expected)
    sampled = odt.act(odt.predict_last_action(*inputs), deterministic=False, generator=torch.Generator().manual_seed(0))
    assert not torch.equal(sampled, expected) and sampled.abs().max() < 1


RESUME = [*TINY_ONLINE, "online.rounds=4", "online.updates_per_round=4", "online.pretrain_updates=6",
          "online.eval_every=2", "train.checkpoint_every=5", "train.log_every=2"]


def rows_without_timing(run):
    return [{k: v for k, v in r.items() if k not in ("steps_per_s", "seconds")} for r in read_jsonl(run / "metrics.jsonl")]


def assert_same_run(a, b):
    wa, wb = load_model(a / "model")[0].state_dict(), load_model(b / "model")[0].state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert rows_without_timing(a) == rows_without_timing(b)
    for name in ("round_00000.json", "round_00002.json", "round_00004.json"):
        ea, eb = (json.loads((r / "eval" / name).read_text())["episodes"] for r in (a, b))
        assert ea == eb
    from safetensors.numpy import load_file

    ca, cb = (load_file(str(r / "checkpoints" / "step_00000022" / "trainer.safetensors")) for r in (a, b))
    assert set(ca) == set(cb) and "source.buffer.observations" in ca
    assert all(np.array_equal(ca[k], cb[k]) for k in ca)


def test_resume_gives_identical_weights_logs_and_buffer(tmp_path, hopper_hdf5, monkeypatch):
    config = load_finetune_config(None, [f"data.dataset={hopper_hdf5}", *RESUME])
    straight = tmp_path / "straight"
    finetune(config, straight, progress=False)

    # stopped after round 2 (a checkpoint between rounds), then resumed
    stopped = tmp_path / "stopped"
    partial = finetune(config, stopped, progress=False, stop_after_rounds=2)
    assert partial.final is not None and partial.final.extra["round"] == 2
    assert json.loads((stopped / "checkpoints" / "latest.json").read_text())["step"] == 6 + 2 * 4
    finetune(config, stopped, resume=True, progress=False)
    assert_same_run(straight, stopped)

    # crashed inside round 3 (steps 14..18), after the periodic checkpoint at step 15
    crashed = tmp_path / "crashed"
    original = Trainer.train_step

    def crash_at_step_17(self, batch):
        if self.step == 16:
            raise RuntimeError("simulated crash")
        return original(self, batch)

    monkeypatch.setattr(Trainer, "train_step", crash_at_step_17)
    with pytest.raises(RuntimeError, match="simulated crash"):
        finetune(config, crashed, progress=False)
    monkeypatch.setattr(Trainer, "train_step", original)
    state = json.loads((crashed / "checkpoints" / "step_00000015" / "trainer.json").read_text())["source_state"]
    assert state["round"] == 2 and state["rollout"] is not None  # round 3's rollouts are in the buffer
    finetune(config, crashed, resume=True, progress=False)
    assert_same_run(straight, crashed)


def test_resume_refuses_another_config_and_a_fresh_start_refuses_a_used_folder(tmp_path, hopper_hdf5, capsys):
    args = ["finetune", f"data.dataset={hopper_hdf5}", *TINY_ONLINE, "online.rounds=1"]
    options = ["--run-dir", str(tmp_path / "r"), "--no-progress"]
    assert main([*args, *options]) == 0
    capsys.readouterr()
    assert main([*args, *options]) == 2
    assert "holds a run already" in capsys.readouterr().err
    assert main([*args, "online.updates_per_round=5", *options, "--resume"]) == 2
    assert "different config" in capsys.readouterr().err


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["online.roundz=3"], "unknown key 'online.roundz'"),
        (["onlin.rounds=3"], "unknown key 'onlin'"),
        (["online.updates_per_round=0"], "online.updates_per_round must be >= 1"),
        (["online.rounds=many"], "'online.rounds' must be an integer"),
        (["model.action_head=deterministic"], "model.action_head must be 'tanh_gaussian'"),
        (["--from", "no/such/run"], "no/such/run: no such checkpoint folder"),
    ],
)
def test_bad_input_gives_one_line_error_and_exit_2(tmp_path, hopper_hdf5, capsys, overrides, message):
    run = tmp_path / "r"
    code = main(["finetune", f"data.dataset={hopper_hdf5}", *overrides, "--run-dir", str(run), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("seqrl: error:") and message in err[0], err
    assert not run.exists()


@pytest.mark.parametrize("path", sorted((CONFIGS_DIR / "odt").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_configs_load(path):
    config = load_finetune_config(path)
    head = "categorical" if path.name.startswith("atari-") else "tanh_gaussian"  # Atari: discrete actions
    assert config.model.action_head == head and config.online.updates_per_round == 300
    assert config.online.buffer_size == 1000 and config.model.context_length == 20


def test_the_report_config_is_the_seed_002_setting():
    config = load_finetune_config("odt/hopper-medium-dt-architecture")
    m = config.model
    assert (m.n_layer, m.n_head, m.embed_dim, m.context_length) == (3, 1, 128, 20)
    assert config.online.exploration_return == 7200 and config.eval.target_returns == (3600.0,)
    # the report ran the ODT code: its LAMB, and its evaluation context of the last 5 steps
    assert config.train.optimizer == "lamb" and config.eval.context_length == 5 and config.train.batch_size == 8
