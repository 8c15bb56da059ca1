"""eval.vector_env=auto and eval.precision=auto are decided from fixed facts (the device, the CPU's
instruction set, the observations' shape, the training precision; auto vector env is always sync),
never from the machine's load: bf16 and fp32 give different numerics, and an evaluation's results
must not depend on how busy the machine is."""

import os

import pytest
import torch

from seqrl.evaluation.agent import evaluation_precision, resolve_precision
from seqrl.models import precision as precision_module
from seqrl.models.precision import resolve_train_precision
from seqrl.evaluation.rollout import resolve_vector_env

CPU = torch.device("cpu")


@pytest.fixture
def threads():
    before = torch.get_num_threads()
    yield torch.set_num_threads
    torch.set_num_threads(before)


@pytest.mark.parametrize("load", [0.0, 50.0])
def test_auto_vector_env_is_sync_whatever_the_thread_count_and_the_load(monkeypatch, threads, load):
    monkeypatch.setattr(os, "getloadavg", lambda: (load, load, load))
    threads(1)
    assert resolve_vector_env("auto") == "sync"
    threads(2)
    assert resolve_vector_env("auto") == "sync"
    assert resolve_vector_env("pipelined") == "pipelined"
    assert resolve_vector_env("sync") == "sync" and resolve_vector_env("async") == "async"


@pytest.mark.parametrize("fast", [True, False])
def test_auto_precision_is_bf16_for_vector_observations_on_a_cpu_with_native_bf16(monkeypatch, fast):
    monkeypatch.setattr(precision_module, "_cpu_has_native_bf16", lambda: fast)
    assert resolve_precision("auto", CPU, (11,)) == ("bf16" if fast else "fp32")
    assert resolve_precision("auto", CPU, (4, 84, 84)) == "fp32"  # frames: bf16 not validated
    assert resolve_precision("fp32", CPU, (11,)) == "fp32" and resolve_precision("bf16", CPU, (4, 84, 84)) == "bf16"


@pytest.mark.parametrize("native", [True, False])
def test_auto_precision_is_bf16_for_a_bf16_trained_model_where_native_and_an_explicit_one_wins(monkeypatch, native):
    monkeypatch.setattr(precision_module, "_cpu_has_native_bf16", lambda: native)
    # emulated bf16 is several times slower than fp32: a bf16-trained model then evaluates in fp32
    assert evaluation_precision("bf16", "auto", CPU) == ("bf16" if native else "fp32")
    assert evaluation_precision("fp32", "auto", CPU) == "auto"  # resolve_precision decides from the hardware
    assert evaluation_precision("bf16", "fp32", CPU) == "fp32"
    assert evaluation_precision("fp32", "bf16", CPU) == "bf16"


@pytest.mark.parametrize("native", [True, False])
def test_auto_train_precision_is_bf16_only_where_native(monkeypatch, native):
    monkeypatch.setattr(precision_module, "_cpu_has_native_bf16", lambda: native)
    assert resolve_train_precision("auto", CPU) == ("bf16" if native else "fp32")
    assert resolve_train_precision("bf16", CPU) == "bf16" and resolve_train_precision("fp32", CPU) == "fp32"


def test_bf16_training_where_it_is_emulated_warns_and_auto_trains_in_fp32(monkeypatch):
    from seqrl.config import TrainConfig
    from seqrl.models.config import DTConfig
    from seqrl.models.decision_transformer import DecisionTransformer
    from seqrl.training.trainer import Trainer

    tiny_dt = DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, context_length=2))
    monkeypatch.setattr(precision_module, "_cpu_has_native_bf16", lambda: False)
    with pytest.warns(UserWarning, match="train.precision=bf16 on a cpu without native bf16 .* train.precision=auto picks fp32"):
        assert Trainer(tiny_dt, TrainConfig(precision="bf16", device="cpu"), progress=False).precision == "bf16"
    assert Trainer(tiny_dt, TrainConfig(precision="auto", device="cpu"), progress=False).precision == "fp32"


def test_auto_train_precision_is_recorded_in_the_runs_config(monkeypatch):
    import dataclasses

    from seqrl.config import ExperimentConfig, TrainConfig
    from seqrl.setup import with_train_precision

    monkeypatch.setattr(precision_module, "_cpu_has_native_bf16", lambda: False)
    config = ExperimentConfig(train=TrainConfig(precision="auto", device="cpu"))
    assert with_train_precision(config) == dataclasses.replace(config, train=TrainConfig(precision="fp32", device="cpu"))
    monkeypatch.setattr(precision_module, "_cpu_has_native_bf16", lambda: True)
    assert with_train_precision(config).train.precision == "bf16"
