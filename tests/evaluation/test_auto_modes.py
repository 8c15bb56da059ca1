"""eval.vector_env=auto and eval.precision=auto are decided from fixed facts (the device, the CPU's
instruction set, the observations' shape, the training precision; auto vector env is always sync),
never from the machine's load: bf16 and fp32 give different numerics, and an evaluation's results
must not depend on how busy the machine is."""

import os

import pytest
import torch

from seqrl.evaluation import agent as agent_module
from seqrl.evaluation.agent import evaluation_precision, resolve_precision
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
    monkeypatch.setattr(agent_module, "_cpu_has_fast_bf16", lambda: fast)
    assert resolve_precision("auto", CPU, (11,)) == ("bf16" if fast else "fp32")
    assert resolve_precision("auto", CPU, (4, 84, 84)) == "fp32"  # frames: bf16 not validated
    assert resolve_precision("fp32", CPU, (11,)) == "fp32" and resolve_precision("bf16", CPU, (4, 84, 84)) == "bf16"


def test_auto_precision_is_bf16_for_a_bf16_trained_model_and_an_explicit_one_wins():
    assert evaluation_precision("bf16", "auto") == "bf16"
    assert evaluation_precision("fp32", "auto") == "auto"  # resolve_precision decides from the hardware
    assert evaluation_precision("bf16", "fp32") == "fp32"
    assert evaluation_precision("fp32", "bf16") == "bf16"
