"""What an ODT run logs per round: exploration return, temperature, the policy's
entropy on a fixed-seed buffer batch, the buffer's return distribution, and evaluations with both
the mean and sampled actions; and what the buffer holds after a scripted round."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from seqrl.data.sampling import SamplerConfig
from seqrl.evaluation.agent import DTAgent
from seqrl.evaluation.rollout import run_episodes
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.online import finetune, load_finetune_config
from seqrl.training.odt_objective import ODTObjective
from seqrl.online.replay import TrajectoryReplay, relabel
from seqrl.utils.logger import read_jsonl
from tests.conftest import TINY_MODEL

TINY = [*TINY_MODEL, "train.num_threads=1", "eval.max_episode_steps=30", "eval.episodes=2", "eval.target_returns=[3600]",
        "online.rounds=3", "online.updates_per_round=2", "online.episodes_per_round=2", "online.pretrain_updates=2",
        "online.eval_every=3", "online.buffer_size=1000"]


def test_round_rows_and_both_evaluations(tmp_path, hopper_hdf5):
    config = load_finetune_config(None, [f"data.dataset={hopper_hdf5}", *TINY, "train.log_every=1",
                                         "train.warmup_steps=4"])
    run = tmp_path / "run"
    finetune(config, run, progress=False)
    rows = read_jsonl(run / "metrics.jsonl")
    online = [r for r in rows if r["kind"] == "online"]
    assert [r["buffer_online_trajectories"] for r in online] == [2, 4, 6]  # all held: the fixture has ~100 episodes
    # the online part of the buffer is exactly the rollouts: its mean is the mean of the rounds' means
    for i, row in enumerate(online):
        assert row["buffer_online_return_mean"] == pytest.approx(np.mean([r["return_mean"] for r in online[:i + 1]]))
        assert row["buffer_return_min"] <= row["buffer_return_p25"] <= row["buffer_return_median"] \
            <= row["buffer_return_p75"] <= row["buffer_return_max"]
        assert row["target_entropy"] == -3.0
        assert math.isfinite(row["policy_entropy"]) and row["policy_std"] > 0 and row["policy_mean_action_gap"] >= 0
    # the temperature at the round's end is the one the next update trains with
    train = {r["step"]: r for r in rows if r["kind"] == "train"}
    # one warm-up over pretraining (2 updates) and finetuning together, as the ODT code's scheduler
    assert [train[s]["learning_rate"] for s in range(1, 9)] == pytest.approx([1e-4 * min(s / 4, 1) for s in range(1, 9)])
    assert [r["temperature"] for r in online[:-1]] == [train[r["step"] + 1]["temperature"] for r in online[:-1]]
    assert len({r["temperature"] for r in online}) == 3
    for kind, actions in (("eval", "mean"), ("eval_sampled", "sampled")):
        evals = [r for r in rows if r["kind"] == kind]
        assert [(r["round"], r["actions"]) for r in evals] == [(0, actions), (3, actions)]
        assert {"target_3600/return_mean", "target_3600/return_std", "online_env_steps"} <= set(evals[0])  # as "eval"
        assert (run / kind / "round_00003.json").exists()
    assert (run / "online_rounds.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_policy_stats_by_hand_and_without_touching_training_randomness():
    objective = ODTObjective(act_dim=1)
    B, K = 64, 8
    mean, narrow = torch.full((B, K, 1), 1.0), torch.full((B, K, 1), -10.0)
    gen = torch.Generator().manual_seed(0)
    sharp = objective.distribution_stats((mean, narrow), torch.full((B, K, 1), math.tanh(1.0)), gen)
    assert float(sharp["mean_action_gap"].max()) < 1e-4  # sigma ~ 0: the samples are the mean action
    assert float(sharp["std"].mean()) == pytest.approx(math.exp(-10.0))
    wide = objective.distribution_stats((mean, torch.zeros((B, K, 1))), torch.zeros((B, K, 1)), gen)
    # |tanh(1) - E[tanh(1 + eps)]|, eps ~ N(0, 1), by quadrature
    u = np.linspace(-8, 8, 20001)
    expected = abs(math.tanh(1.0) - np.trapezoid(np.tanh(1 + u) * np.exp(-u**2 / 2) / math.sqrt(2 * math.pi), u))
    assert float(wide["mean_action_gap"].mean()) == pytest.approx(expected, abs=0.01)
    assert expected > 0.1  # the evaluated mean action is not the mean of the sampled actions

    torch.manual_seed(5)
    model = DecisionTransformer(DTConfig(observation_shape=(2,), act_dim=1, embed_dim=16, n_layer=1, n_head=1,
                                         context_length=3, action_head="tanh_gaussian"))
    buf = replay_of([[1.0, 2.0, 3.0], [1.0]])
    rng_state = buf.rng.bit_generator.state
    batch = {k: torch.as_tensor(v) for k, v in buf.sample(16, rng=np.random.default_rng(0)).items()}
    before = torch.get_rng_state()
    stats = objective.policy_stats(model, {**batch, "states": batch["states"].float()}, torch.Generator().manual_seed(1))
    assert set(stats) == {"nll", "entropy", "std", "mean_action_gap"}
    assert torch.equal(torch.get_rng_state(), before) and buf.rng.bit_generator.state == rng_state


def replay_of(reward_lists, capacity=3):
    config = SamplerConfig(context_length=3, batch_size=4, return_scale=1.0, timestep_limit=1000)
    buf = TrajectoryReplay(capacity, config, np.zeros(2, np.float32), np.ones(2, np.float32))
    buf.add([relabel({"observations": np.zeros((len(r), 2), np.float32), "actions": np.zeros((len(r), 1), np.float32),
                      "rewards": np.asarray(r, np.float32)}) for r in reward_lists])
    return buf


class Scripted(gym.Env):
    """Observation (t, 10 t), reward t + 1, ends after 3 steps; records the actions it receives."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    received: list = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0, 0.0]), {}

    def step(self, action):
        Scripted.received.append(float(action[0]))
        reward, self.t = self.t + 1.0, self.t + 1
        return np.array([self.t, 10.0 * self.t]), reward, self.t == 3, False, {}


def test_buffer_after_a_scripted_round():
    # offline: returns 2 < 4 < 6 (capacity 3, weakest first); one exploration episode replaces the weakest
    buf = replay_of([[2.0], [4.0], [6.0]])
    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(2,), act_dim=1, embed_dim=16, n_layer=1, n_head=1,
                                         context_length=3, action_head="tanh_gaussian"))
    agent = DTAgent(model, np.zeros(2, np.float32), np.ones(2, np.float32), 1.0, deterministic=False,
                    generator=torch.Generator().manual_seed(0))
    Scripted.received = []
    rollouts = run_episodes(agent, Scripted, np.array([100.0]), [0], max_episode_steps=10, record=True)
    buf.add([relabel(t) for t in rollouts.trajectories])
    assert buf.returns().tolist() == [4.0, 6.0, 6.0]  # 2 went; the episode's rewards 1 + 2 + 3
    online = buf.trajectories[-1]
    assert online["observations"].tolist() == [[0, 0], [1, 10], [2, 20]]  # the state each action was taken in
    assert online["actions"][:, 0].tolist() == pytest.approx(Scripted.received)  # what the env received
    assert online["returns_to_go"].tolist() == [6.0, 5.0, 3.0]  # what it obtained, not the 100 it was asked for
    windows = buf.sample(200, rng=np.random.default_rng(0))
    first = (windows["states"][:, -3:, 1] == [0, 10, 20]).all(1) & windows["mask"].all(1)
    assert first.any() and windows["returns_to_go"][first][0, :, 0].tolist() == [6.0, 5.0, 3.0]


def test_online_states_are_normalised_with_the_offline_statistics(tmp_path, hopper_hdf5):
    # the ODT code normalises with the whole offline dataset's mean/std, fixed, in every phase
    from seqrl.data.formats import load_dataset
    from seqrl.data.transforms import state_statistics
    from seqrl.online.finetune import _OnlineRun, prepare

    config = load_finetune_config(None, [f"data.dataset={hopper_hdf5}", *TINY, "data.top_fraction=0.5"])
    setup = prepare(config)
    run = _OnlineRun(config, tmp_path / "run", setup, progress=False)
    mean, std = state_statistics(load_dataset(str(hopper_hdf5)).observations)  # all episodes, not the top half
    agent = run._agent(False, torch.Generator())
    for m, s in ((run.state.sampler.state_mean, run.state.sampler.state_std),
                 (run.state.buffer.state_mean, run.state.buffer.state_std), (agent.state_mean, agent.state_std)):
        np.testing.assert_array_equal(m, mean)
        np.testing.assert_array_equal(s, std)
