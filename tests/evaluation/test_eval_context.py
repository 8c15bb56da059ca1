"""``eval.context_length``: an agent with L < K conditions each action on the last L timesteps
only, as the ODT code evaluates (its last 5 steps, left-padded to K = 20 under the mask)."""

import numpy as np
import pytest
import torch

from seqrl.config import ConfigError, EvalConfig
from seqrl.evaluation.agent import DTAgent
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig

K, L, OBS, ACT, STEPS = 5, 2, 3, 2, 7


def test_short_context_equals_the_last_steps_left_padded_to_k():
    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(OBS,), act_dim=ACT, embed_dim=16, n_layer=2, n_head=2,
                                         context_length=K, action_head="tanh_gaussian", timestep_table_size=50)).eval()
    short, full = DTAgent(model, None, None, 1.0, context_length=L), DTAgent(model, None, None, 1.0)
    rng = np.random.default_rng(0)
    for agent in (short, full):
        agent.reset(np.array([5.0]))
    states, actions, rtg = [], [], [5.0]
    for t in range(STEPS):
        obs = rng.normal(size=(1, OBS)).astype(np.float32)
        states.append(obs[0])
        a_short, a_full = short.act(obs, np.array([0])), full.act(obs, np.array([0]))
        n = min(t + 1, L)  # the reference's window: the last L steps, zeros and mask 0 before them
        s = np.zeros((1, K, OBS), np.float32)
        s[0, K - n:] = states[-n:]
        a = np.zeros((1, K, ACT), np.float32)
        a[0, K - n:K - 1] = np.reshape(actions[len(actions) - n + 1:], (n - 1, ACT))  # the actions before step t
        r = np.zeros((1, K, 1), np.float32)
        r[0, K - n:, 0] = rtg[-n:]
        ts = np.zeros((1, K), np.int64)
        ts[0, K - n:] = np.arange(t - n + 1, t + 1)
        mask = np.zeros((1, K), bool)
        mask[0, K - n:] = True
        with torch.no_grad():
            mean, _ = model.predict_last_action(*map(torch.from_numpy, (s, a, r, ts)), mask=torch.from_numpy(mask))
        np.testing.assert_allclose(a_short[0], torch.tanh(mean)[0].numpy(), atol=1e-5)
        if t >= L:  # with more history than L the two agents see different windows
            assert not np.allclose(a_short, a_full, atol=1e-4)
        actions.append(a_short[0])
        reward = float(rng.uniform(0, 1))
        for agent in (short, full):
            agent.observe(np.array([reward]), np.array([0]))
        rtg.append(rtg[-1] - reward)
        # the full agent acted on its own actions: keep both histories identical
        full.tokens[:, t % K, model.config.token_order.index("A")] = short.tokens[:, t % K, model.config.token_order.index("A")]


def test_context_longer_than_k_and_bad_config_are_refused():
    model = DecisionTransformer(DTConfig(observation_shape=(OBS,), act_dim=ACT, embed_dim=16, n_layer=1, n_head=1,
                                         context_length=K, action_head="tanh_gaussian"))
    with pytest.raises(ValueError, match="context_length must be in 1..5"):
        DTAgent(model, None, None, 1.0, context_length=K + 1)
    with pytest.raises(ConfigError, match="eval.context_length must be >= 1"):
        EvalConfig(context_length=0)


def test_finetune_refuses_a_context_longer_than_k_in_one_line(tmp_path, hopper_hdf5, capsys):
    from seqrl.cli import main
    from tests.conftest import TINY_MODEL

    code = main(["finetune", f"data.dataset={hopper_hdf5}", *TINY_MODEL, "eval.context_length=50",
                 "--run-dir", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "eval.context_length (50) must be at most" in err[0], err


def test_eval_takes_the_run_s_context_length_and_refuses_one_longer_than_k(tmp_path):
    from seqrl.api import evaluate_checkpoint
    from seqrl.training.checkpoint import save_model

    model = DecisionTransformer(DTConfig(observation_shape=(11,), act_dim=3, embed_dim=16, n_layer=1, n_head=1,
                                         context_length=K, action_head="tanh_gaussian", timestep_table_size=50))
    info = {"env_id": "Hopper-v5", "return_scale": 1000.0, "experiment": {"eval": {"context_length": L}}}
    folder = save_model(tmp_path / "model", model, info)
    args = dict(target_returns=(3600.0,), episodes=1, max_episode_steps=5, device="cpu")
    saved, full = evaluate_checkpoint(folder, **args), evaluate_checkpoint(folder, context_length=K, **args)
    override = evaluate_checkpoint(folder, overrides=[f"eval.context_length={K}"], **args)
    returns = [[e["return"] for e in r.episodes] for r in (saved, full, override)]
    assert returns[1] == returns[2] != returns[0]  # the run's L = 2 unless told otherwise
    with pytest.raises(ConfigError, match=r"eval.context_length \(50\) must be at most"):
        evaluate_checkpoint(folder, overrides=["eval.context_length=50"], **args)
