"""research/start_probe.py: episodes whose first actions come from a guide policy, and the block in
docs/results/walker2d-medium-expert-start.md made from the committed probe records."""

import argparse
import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("start_probe", ROOT / "research" / "start_probe.py")
probe = importlib.util.module_from_spec(spec)
spec.loader.exec_module(probe)


class FakePolicy:
    """Acts +0.5 everywhere; records what it was told."""

    def __init__(self):
        self.replaced, self.targets = [], []

    def reset(self, target):
        self.targets.append(target)

    def act(self, obs, reward=None):
        return np.full(3, 0.5, np.float32)

    def replace_action(self, action):
        self.replaced.append(action)


class FakeGuide:
    def act(self, obs, deterministic=False):
        assert deterministic and obs.shape == (1, 11)
        return np.full((1, 3), -0.25)


def test_the_first_f_actions_are_the_guides_and_the_policy_is_told():
    policy = FakePolicy()
    episodes = probe.play(policy, "Hopper-v5", 3600.0, FakeGuide(), 2, [7, 8])
    assert policy.targets == [3600.0, 3600.0]
    assert len(policy.replaced) == 4 and all((a == -0.25).all() for a in policy.replaced)
    assert [e["seed"] for e in episodes] == [7, 8]
    assert all(1 <= e["length"] <= 1000 and np.isfinite(e["normalized"]) for e in episodes)
    own = probe.play(FakePolicy(), "Hopper-v5", 3600.0, FakeGuide(), 0, [7])
    assert own[0] != episodes[0]  # other first actions, another episode


def test_block_from_a_record():
    record = {"run": "w-me", "env_id": "Walker2d-v5", "step": 20000, "arms": [
        {"guide": "expert", "first": 0, "target": 5000.0, "episodes": [
            {"length": 10, "return": 1.0, "normalized": 0.0}, {"length": 1000, "return": 3.0, "normalized": 2.0}]},
        {"guide": "expert", "first": 5, "target": 5000.0, "episodes": [
            {"length": 1000, "return": 4600.0, "normalized": 100.0}]}],
        "first_actions": [{"group": "return ≥ 4000", "episodes": 3, "dt": [0.123, -1.0], "data": [1.0, 0.5]}]}
    lines = probe.block([record]).splitlines()
    assert lines[0] == "**w-me** (Walker2d-v5, the model after 20000 updates; episode seeds as its evaluation's):"
    assert lines[4] == "| 5000 | the DT (as evaluated) | 2 | 2 ± 1 | 1.0 | 1 |"
    assert lines[5] == "| 5000 | the expert policy, first 5 | 1 | 4600 ± 0 | 100.0 | 1 |"
    assert lines[-1] == "| return ≥ 4000 | 3 | (0.12, -1.00) | (1.00, 0.50) |"


def test_an_arm_is_target_level_count():
    assert probe.arm("5000:expert:5") == (5000.0, "expert", 5)
    with pytest.raises(argparse.ArgumentTypeError, match="--arm 5000:expert: expected TARGET:LEVEL:F"):
        probe.arm("5000:expert")


def test_docs_block_is_in_step_with_the_committed_records():
    assert probe.main(["--check"]) == 0, "run `python research/start_probe.py` and commit"
