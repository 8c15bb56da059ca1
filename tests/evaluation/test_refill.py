"""Keeping the batch full: with fewer slots than episodes, each episode that ends makes room for
the next, which starts with its own seed and window, and plays bit for bit as it does alone: the
same actions, observations, return and length, whatever the slots, the mode (sync or pipelined)
and the number of torch threads. (A batched matrix product gives a row other last bits with 1 to
11 rows than with more; DTAgent runs every forward pass on at least MIN_ROWS rows.)"""

import numpy as np
import pytest
import torch

from seqrl.envs.make import env_factory, make_vector_env
from seqrl.evaluation.agent import DTAgent
from seqrl.evaluation.rollout import run_episodes
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig

MAX_LEN = 40
TARGETS = np.array([3600.0, 1800.0] * 5)
SEEDS = [11, 12, 13, 14, 15, 16, 17, 18, 19, 20]


def agent(context_length=None):
    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(11,), act_dim=3, embed_dim=16, n_layer=2, context_length=4,
                                         dropout=0.0)).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.3)  # actions that vary, hoppers that fall at different steps
    return DTAgent(model, np.zeros(11, np.float32), np.ones(11, np.float32), 1000.0, context_length=context_length)


@pytest.fixture(scope="module")
def alone():
    torch.set_num_threads(1)
    env_fn = env_factory("Hopper-v5", max_episode_steps=MAX_LEN)
    return [run_episodes(agent(), env_fn, TARGETS[i : i + 1], SEEDS[i : i + 1], MAX_LEN, record=True) for i in range(len(SEEDS))]


def assert_each_as_alone(rollouts, alone):
    np.testing.assert_array_equal(rollouts.returns, [a.returns[0] for a in alone])
    np.testing.assert_array_equal(rollouts.lengths, [a.lengths[0] for a in alone])
    np.testing.assert_array_equal(rollouts.terminated, [a.terminated[0] for a in alone])
    assert rollouts.env_steps == sum(a.env_steps for a in alone) and rollouts.seeds == SEEDS
    for got, want in zip(rollouts.trajectories, [a.trajectories[0] for a in alone]):
        for key in want:
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)


@pytest.mark.parametrize("vector_env,slots,threads", [("sync", 3, 1), ("sync", None, 1), ("pipelined", 4, 1),
                                                     ("sync", None, 2), ("pipelined", None, 2)])
def test_refilled_episodes_equal_each_episode_played_alone(alone, vector_env, slots, threads):
    torch.set_num_threads(threads)
    env_fn = env_factory("Hopper-v5", max_episode_steps=MAX_LEN)
    rollouts = run_episodes(agent(), env_fn, TARGETS, SEEDS, MAX_LEN, vector_env=vector_env, record=True, slots=slots)
    assert_each_as_alone(rollouts, alone)
    assert rollouts.terminated.any() and len(set(rollouts.lengths.tolist())) > 1  # episodes end early, at different steps


def test_a_callers_vector_env_refills_its_copies_with_each_episodes_seed(alone):
    torch.set_num_threads(1)
    env_fn = env_factory("Hopper-v5", max_episode_steps=MAX_LEN)
    envs = make_vector_env(env_fn, 3)
    try:
        rollouts = run_episodes(agent(), env_fn, TARGETS, SEEDS, MAX_LEN, record=True, envs=envs)
    finally:
        envs.close()
    assert_each_as_alone(rollouts, alone)


def test_with_a_short_eval_context_refilled_episodes_equal_each_played_alone():
    torch.set_num_threads(1)  # eval.context_length 2 of K = 4: windows are full, and cohorts start, sooner
    env_fn = env_factory("Hopper-v5", max_episode_steps=MAX_LEN)
    alone = [run_episodes(agent(2), env_fn, TARGETS[i : i + 1], SEEDS[i : i + 1], MAX_LEN, record=True)
             for i in range(len(SEEDS))]
    assert_each_as_alone(run_episodes(agent(2), env_fn, TARGETS, SEEDS, MAX_LEN, record=True, slots=3), alone)


def test_a_row_started_later_acts_as_a_row_started_first():
    a, b = agent(), agent()
    a.slots(2)
    b.slots(1)
    obs = np.random.default_rng(0).normal(size=(6, 11)).astype(np.float32)
    a.start(np.array([0]), [3600.0])
    for step in range(6):  # row 1 of a starts two steps after row 0, beside it
        if step == 2:
            a.start(np.array([1]), [1800.0])
        live = np.array([0]) if step < 2 else np.array([0, 1])
        got = a.act(np.stack([obs[step], obs[step - 2]])[: live.size], live)
        a.observe(np.ones(live.size), live)
        if step == 0:
            b.start(np.array([0]), [1800.0])
        if step >= 2:
            want = b.act(obs[step - 2][None], np.array([0]))
            b.observe(np.ones(1), np.array([0]))
            np.testing.assert_array_equal(got[1], want[0])


def test_an_evaluation_is_bitwise_repeatable():
    torch.set_num_threads(1)
    env_fn = env_factory("Hopper-v5", max_episode_steps=MAX_LEN)
    first, again = (run_episodes(agent(), env_fn, TARGETS, SEEDS, MAX_LEN, record=True, slots=3) for _ in range(2))
    np.testing.assert_array_equal(first.returns, again.returns)
    for got, want in zip(first.trajectories, again.trajectories):
        for key in want:
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
