"""ODT on Atari: a replay buffer of single frames whose rebuilt stacks are the stacks the agent saw,
and ``seqrl finetune`` end to end on a tiny Breakout dataset made here."""

import json
import math

import numpy as np
import pytest
import torch

from seqrl.data.atari import FrameDataset
from seqrl.data.sampling import SamplerConfig
from seqrl.envs.atari import atari_env_factory
from seqrl.evaluation.agent import DTAgent
from seqrl.evaluation.rollout import run_episodes
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.online.replay import TrajectoryReplay, relabel
from seqrl.utils.logger import read_jsonl
from tests.atari.test_cli import TINY_CNN_DT
from tests.test_cli import seqrl

CONFIG = "odt/atari-breakout"


def hand_stacks(frames, padding, depth=4):
    """Stacks by a plain loop: stack t holds frames t-3 .. t; before the first, its copies or zeros."""
    blank = np.zeros_like(frames[0])
    return np.stack([
        np.stack([frames[max(j, 0)] if j >= 0 or padding == "reset" else blank for j in range(t - depth + 1, t + 1)])
        for t in range(len(frames))
    ])


def frame_trajectory(tag, length, padding):
    """Tiny 2x3 frames; frame t of trajectory ``tag`` is filled with 10 * tag + t + 1."""
    frames = np.repeat((10 * tag + np.arange(length, dtype=np.uint8) + 1)[:, None, None], 2, 1).repeat(3, 2)
    return relabel({"observations": hand_stacks(frames, padding), "actions": np.arange(length) % 4,
                    "rewards": np.ones(length, np.float32)})


def frame_buffer(padding, K=3, seed=0):
    config = SamplerConfig(context_length=K, batch_size=8, return_scale=1.0, timestep_limit=100)
    return TrajectoryReplay(10, config, None, None, seed=seed, frame_stack=4, stack_padding=padding)


@pytest.mark.parametrize("padding", ["reset", "zero"])
def test_frame_buffer_stores_single_frames_and_rebuilds_the_stacks(padding):
    buf = frame_buffer(padding)
    trajectories = {tag: frame_trajectory(tag, n, padding) for tag, n in ((1, 5), (2, 2))}
    buf.add(list(trajectories.values()))
    stored = buf.trajectories[0]["observations"]
    assert stored.shape == (5, 2, 3) and stored.dtype == np.uint8  # the newest frame of each stack only
    assert buf.trajectories[0]["actions"].dtype == np.int64

    batch = buf.sample(200)
    assert batch["states"].shape == (200, 3, 4, 2, 3) and batch["states"].dtype == np.uint8
    assert batch["actions"].dtype == np.int64 and batch["actions"].shape == (200, 3)
    mask = batch["mask"]
    assert (batch["states"][~mask] == 0).all()
    newest = batch["states"][..., -1, 0, 0].astype(int)  # 10 * tag + t + 1 at real slots
    for b, k in zip(*np.nonzero(mask)):
        tag, t = divmod(newest[b, k] - 1, 10)
        assert t == batch["timesteps"][b, k]
        np.testing.assert_array_equal(batch["states"][b, k], trajectories[tag]["observations"][t])
    # every step is held once: the trajectories are views into the arrays batches are drawn from
    assert np.shares_memory(buf.trajectories[1]["observations"], buf._flatten()["states"])


def test_frame_buffer_state_round_trip():
    a = frame_buffer("zero", seed=1)
    a.add([frame_trajectory(tag, n, "zero") for tag, n in ((1, 4), (2, 6), (3, 1))])
    a.sample(5)
    b = frame_buffer("zero", seed=7)
    b.set_state(a.get_state())
    for x, y in zip(a.sample(32).values(), b.sample(32).values()):
        np.testing.assert_array_equal(x, y)


def test_frame_buffer_from_a_frame_dataset_keeps_its_stacking():
    frames = np.repeat((np.arange(7, dtype=np.uint8) + 1)[:, None, None], 2, 1).repeat(2, 2)
    terminals = np.zeros(7, bool)
    terminals[[2, 6]] = True
    dataset = FrameDataset(observations=frames, actions=np.arange(7) % 3, rewards=np.array([1, 1, 1, 5, 0, 0, 0], np.float32),
                           terminals=terminals, timeouts=np.zeros(7, bool), stack_padding="zero", frame_stack=2)
    config = SamplerConfig(context_length=2, batch_size=4, return_scale=1.0)
    buf = TrajectoryReplay.from_dataset(dataset, 1, config, None, None)
    assert (buf.frame_stack, buf.stack_padding) == (2, "zero")
    assert buf.returns().tolist() == [5.0]  # the better episode: steps 3..6
    batch = buf.sample(50)
    step = batch["timesteps"][:, -1] + 3  # the last slot is real
    np.testing.assert_array_equal(batch["states"][:, -1], dataset.stacked_observations(step))


def test_recorded_breakout_rollouts_rebuild_to_the_observed_stacks():
    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(4, 84, 84), act_dim=4, embed_dim=16, n_layer=1, n_head=2,
                                         context_length=3, action_head="categorical"))
    agent = DTAgent(model, None, None, 30.0, deterministic=False, generator=torch.Generator().manual_seed(0))
    rollouts = run_episodes(agent, atari_env_factory("breakout", max_episode_steps=9), np.array([90.0, 90.0]), [3, 4],
                            max_episode_steps=9, record=True)
    buf = TrajectoryReplay(5, SamplerConfig(context_length=1, batch_size=4, return_scale=30.0), None, None,
                           frame_stack=4, stack_padding="reset")
    buf.add([relabel(t) for t in rollouts.trajectories])
    assert buf.num_transitions == 18
    assert buf.trajectories[0]["observations"].shape == (9, 84, 84)
    batch = buf.sample(300)
    found = set()
    for b in range(300):  # each rebuilt stack is the stack recorded at its step, in one of the episodes
        t = batch["timesteps"][b, 0]
        matches = [i for i in (0, 1) if np.array_equal(batch["states"][b, 0], rollouts.trajectories[i]["observations"][t])]
        assert matches, f"window {b}: the rebuilt stack is none of the recorded stacks of step {t}"
        found.add(int(t))
    assert found == set(range(9))  # windows ending at every step were checked


@pytest.fixture
def tiny_breakout(minari_store):
    env = {"MINARI_DATASETS_PATH": str(minari_store)}
    seqrl("data", "make", "breakout-random-v5", "--transitions", 120, "--num-envs", 2, "--no-progress", env=env)
    return env


def test_finetune_on_a_tiny_breakout_dataset(tmp_path, tiny_breakout):
    run = tmp_path / "odt"
    tiny = [o for o in TINY_CNN_DT if not o.startswith(("train.steps", "eval.max_episode_steps"))]
    proc = seqrl("finetune", CONFIG, "data.dataset=breakout-random-v5", *tiny, "eval.max_episode_steps=15",
                 "online.rounds=2", "online.updates_per_round=2", "online.episodes_per_round=2",
                 "online.pretrain_updates=2", "online.eval_every=1", "--run-dir", run, "--no-progress", env=tiny_breakout)
    assert "Before online finetuning (round 0, 0 online steps)" in proc.stdout and "| 90 | 2 |" in proc.stdout

    rows = read_jsonl(run / "metrics.jsonl")
    online = [r for r in rows if r["kind"] == "online"]
    assert [r["round"] for r in online] == [1, 2] and [r["step"] for r in online] == [4, 6]
    assert online[1]["buffer_trajectories"] - online[0]["buffer_trajectories"] == 2  # 2 rollouts a round
    assert 0 < online[0]["online_env_steps"] < online[1]["online_env_steps"] <= 2 * 2 * 15
    assert all(r["exploration_return"] == 180.0 for r in online)  # the config's exploration RTG
    assert [r["round"] for r in rows if r["kind"] == "eval"] == [0, 1, 2]
    train = [r for r in rows if r["kind"] == "train"]
    assert {"nll", "entropy", "temperature", "temperature_loss"} <= set(train[-1])
    # the entropy of a categorical over 4 actions lies in [0, log 4]
    assert all(0.0 <= r["entropy"] <= math.log(4) + 1e-6 for r in train)

    info = json.loads((run / "model" / "model.json").read_text())
    assert info["model"]["action_head"] == "categorical" and info["model"]["observation_shape"] == [4, 84, 84]
    assert info["env_kwargs"] == {"frame_stack": 4, "stack_padding": "reset"}
    latest = json.loads((run / "checkpoints" / "latest.json").read_text())
    state = json.loads((run / "checkpoints" / latest["folder"] / "trainer.json").read_text())
    assert state["objective"]["target_entropy"] == pytest.approx(0.5 * math.log(4))
