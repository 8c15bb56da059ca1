"""Pipelined evaluation: two groups of episodes, each stepping in a worker process while the model
acts for the other, give exactly what each group gives when played on its own."""

import numpy as np
import pytest
import torch

from seqrl.envs.make import env_factory
from seqrl.envs.worker import EnvSlotsWorker
from seqrl.evaluation.agent import DTAgent
from seqrl.evaluation.rollout import run_episodes
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig

MAX_LEN = 15  # longer than the context: the window slides
ENV_KWARGS = dict(terminate_when_unhealthy=False)  # every episode runs to the limit


def agent(seed=0):
    torch.manual_seed(seed)
    model = DecisionTransformer(DTConfig(observation_shape=(11,), act_dim=3, embed_dim=16, n_layer=1, context_length=4,
                                         dropout=0.0)).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.3)  # actions that vary from step to step
    return DTAgent(model, np.zeros(11, np.float32), np.ones(11, np.float32), 1000.0)


def test_pipelined_rollouts_equal_each_half_played_alone():
    env_fn = env_factory("Hopper-v5", max_episode_steps=MAX_LEN, **ENV_KWARGS)
    targets = np.array([3600.0, 1800.0, 3600.0, 1800.0, 900.0])
    seeds = [3, 4, 5, 6, 7]
    torch.set_num_threads(1)
    piped = run_episodes(agent(), env_fn, targets, seeds, MAX_LEN, vector_env="pipelined", record=True)
    first = run_episodes(agent(), env_fn, targets[:3], seeds[:3], MAX_LEN, record=True)
    second = run_episodes(agent(), env_fn, targets[3:], seeds[3:], MAX_LEN, record=True)
    np.testing.assert_array_equal(piped.returns, np.concatenate([first.returns, second.returns]))
    np.testing.assert_array_equal(piped.lengths, [MAX_LEN] * 5)
    assert piped.env_steps == 5 * MAX_LEN and piped.target_returns.tolist() == targets.tolist()
    for got, want in zip(piped.trajectories, first.trajectories + second.trajectories):
        for key in want:
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    assert len({round(r, 4) for r in piped.returns}) > 1  # not a constant policy


def test_episodes_that_end_early_leave_their_group():
    env_fn = env_factory("Hopper-v5", max_episode_steps=200)  # unhealthy hoppers terminate
    targets, seeds = np.full(4, 3600.0), [0, 1, 2, 3]
    piped = run_episodes(agent(1), env_fn, targets, seeds, 200, vector_env="pipelined")
    sync = run_episodes(agent(1), env_fn, targets[:2], seeds[:2], 200)
    np.testing.assert_array_equal(piped.lengths[:2], sync.lengths)
    assert piped.terminated.any() and piped.env_steps == piped.lengths.sum()


def test_worker_reports_the_env_error_and_closes():
    worker = EnvSlotsWorker(env_factory("Hopper-v5"), 2)
    worker.start([0, 1], [0, 1])
    with pytest.raises(RuntimeError, match="environment worker"):
        worker.step([0, 1], np.zeros((2, 5), np.float32))  # wrong action shape for Hopper
    worker.close()


def test_the_model_leaves_one_core_to_the_workers_and_gets_it_back():
    env_fn = env_factory("Hopper-v5", max_episode_steps=3, **ENV_KWARGS)
    a = agent()
    seen = []
    act = DTAgent.act

    def recording_act(self, obs, live):
        seen.append(torch.get_num_threads())
        return act(self, obs, live)

    previous = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        DTAgent.act = recording_act
        run_episodes(a, env_fn, np.full(4, 3600.0), [0, 1, 2, 3], 3, vector_env="pipelined")
        assert set(seen) == {1} and torch.get_num_threads() == 2
        seen.clear()
        run_episodes(a, env_fn, np.full(4, 3600.0), [0, 1, 2, 3], 3, vector_env="sync")
        assert set(seen) == {2}
    finally:
        DTAgent.act = act
        torch.set_num_threads(previous)


def test_the_worker_is_spawned_not_forked_from_a_threaded_parent():
    """A fork would copy the locks of torch's running threads in whatever state they are."""
    worker = EnvSlotsWorker(env_factory("Hopper-v5"), 1)
    try:
        assert type(worker._process).__name__ == "SpawnProcess"
        assert worker.single_action_space.shape == (3,)
    finally:
        worker.close()
