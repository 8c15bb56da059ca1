"""``seqrl.load_policy``: a checkpoint as a plain one-environment policy, native or imported.

Its actions, stepped by hand in one Gymnasium env, equal those of the batched evaluator
(``run_episodes``, every episode in one vector env) for the same seeds.
"""

import numpy as np
import pytest
import torch

import seqrl
from seqrl.envs.make import env_factory
from seqrl.evaluation.rollout import run_episodes
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.policy import load_policy
from seqrl.training.checkpoint import save_model

MAX_LEN = 25
SEEDS = [11, 12]
TARGET = 3600.0
STATS = {"state_mean": np.linspace(-0.5, 0.5, 11).astype(np.float32), "state_std": np.full(11, 1.5, np.float32)}


@pytest.fixture(autouse=True)
def one_thread():
    torch.set_num_threads(1)


def native_checkpoint(folder, **info):
    torch.manual_seed(0)
    config = DTConfig(observation_shape=(11,), act_dim=3, embed_dim=16, n_layer=1, n_head=2, context_length=4,
                      dropout=0.0, timestep_table_size=100)
    model = DecisionTransformer(config)
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.5)  # actions that vary from step to step, not ~0 everywhere
    return save_model(folder, model, {"env_id": "Hopper-v5", "return_scale": 1000.0, "target_returns": [TARGET], **STATS, **info})


def imported_checkpoint(folder):
    pytest.importorskip("transformers")
    from transformers import DecisionTransformerConfig, DecisionTransformerModel

    torch.manual_seed(1)
    hf = DecisionTransformerModel(DecisionTransformerConfig(
        state_dim=11, act_dim=3, hidden_size=16, n_layer=1, n_head=2, max_ep_len=100,
        resid_pdrop=0.0, embd_pdrop=0.0, attn_pdrop=0.0))
    with torch.no_grad():
        for p in hf.parameters():
            p.normal_(0.0, 0.5)
    hf.save_pretrained(str(folder / "hf"))
    return seqrl.import_hf_checkpoint(folder / "hf", folder / "imported", env_id="Hopper-v5", context_length=4,
                                      state_mean=STATS["state_mean"], state_std=STATS["state_std"])


def play_with_policy(policy, seed):
    env = env_factory("Hopper-v5", max_episode_steps=MAX_LEN)()
    obs, _ = env.reset(seed=seed)
    policy.reset(target_return=TARGET)
    actions, reward = [], None
    for _ in range(MAX_LEN):
        action = policy.act(obs, reward)
        actions.append(action)
        obs, reward, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    env.close()
    return np.asarray(actions)


@pytest.mark.parametrize("make_checkpoint", [native_checkpoint, imported_checkpoint])
def test_policy_acts_like_the_batched_evaluator(tmp_path, make_checkpoint):
    path = make_checkpoint(tmp_path)
    policy = load_policy(path)
    assert policy.env_id == "Hopper-v5"
    rollouts = run_episodes(policy.agent, env_factory("Hopper-v5", max_episode_steps=MAX_LEN), np.full(len(SEEDS), TARGET),
                            SEEDS, MAX_LEN, record=True)
    for seed, trajectory in zip(SEEDS, rollouts.trajectories):
        actions = play_with_policy(policy, seed)
        assert actions.shape == trajectory["actions"].shape
        assert len(actions) > 4  # longer than the context: the history window slides
        assert np.abs(actions).max() > 0.05  # the model really acts: not all zeros
        np.testing.assert_allclose(actions, trajectory["actions"], atol=1e-5)


def test_policy_needs_the_reward_after_the_first_step(tmp_path):
    policy = load_policy(native_checkpoint(tmp_path / "m"))
    policy.reset()  # the checkpoint's own target return
    obs = np.zeros(11, np.float32)
    policy.act(obs)
    with pytest.raises(ValueError, match="pass the reward"):
        policy.act(obs)


def test_a_replaced_action_is_the_one_the_next_step_sees(tmp_path):
    path = native_checkpoint(tmp_path / "m")
    obs = np.linspace(-1, 1, 11).astype(np.float32)

    def second_action(replace_with=None):
        policy = load_policy(path)
        policy.reset(TARGET)
        with pytest.raises(ValueError, match="call act"):
            policy.replace_action(np.zeros(3))
        first = policy.act(obs)
        if replace_with is not None:
            policy.replace_action(replace_with)
        return first, policy.act(obs * 0.5, 1.0)

    first, kept = second_action()
    _, same = second_action(first)  # replaced by itself: nothing changes
    _, other = second_action(-np.sign(first))
    np.testing.assert_allclose(same, kept, atol=1e-6)
    assert np.abs(other - kept).max() > 1e-4


@pytest.mark.parametrize("saved_eval, asked, window", [({"context_length": 2}, None, 2), ({"context_length": 2}, 3, 3),
                                                        ({}, None, 4)])
def test_policy_conditions_on_the_runs_evaluation_context(tmp_path, saved_eval, asked, window):
    """A run evaluated with eval.context_length L < K: load_policy acts on the last L timesteps, as
    seqrl eval does, unless told otherwise; with none saved, on the model's K (4)."""
    path = native_checkpoint(tmp_path / "m", experiment={"eval": saved_eval})
    assert load_policy(path, context_length=asked).agent.window == window


@pytest.mark.parametrize("trained", ["fp32", "bf16"])
def test_policy_plays_the_episode_seqrl_eval_scores(tmp_path, trained):
    """Before, load_policy always acted in fp32, while seqrl eval picks bf16 under
    eval.precision=auto where the CPU computes bf16 natively (for a bf16-trained model, and for an
    fp32-trained one with vector observations): other actions, another episode."""
    import gymnasium as gym

    from seqrl.models.precision import native_bf16
    from seqrl.offline import evaluate_checkpoint

    path = native_checkpoint(tmp_path / "m", experiment={"train": {"precision": trained},
                                                         "eval": {"episodes": 2, "max_episode_steps": 30}})
    scored = evaluate_checkpoint(path, device="cpu", vector_env="sync").episodes
    policy = load_policy(path)
    assert policy.agent.precision == ("bf16" if native_bf16(torch.device("cpu")) else "fp32")
    for episode in scored:
        env = gym.make("Hopper-v5", max_episode_steps=30)
        obs, _ = env.reset(seed=episode["seed"])
        policy.reset(target_return=episode["target_return"])
        total, reward, done = 0.0, None, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy.act(obs, reward))
            total += reward
            done = terminated or truncated
        assert total == episode["return"]
