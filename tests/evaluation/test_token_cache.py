"""DTAgent keeps each timestep's tokens from step to step: for vector states (every token order,
position embedding and action head) and frame stacks, its head outputs equal the model's on the
whole window recomputed from the raw inputs, and each step embeds only its new observations (for
frames: one CNN pass over them)."""

import numpy as np
import pytest
import torch

from seqrl.evaluation.agent import MIN_ROWS, DTAgent
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig

K, N, STEPS, SCALE, OBS, ACT = 3, 3, 8, 10.0, 4, 2


def record(model):
    """Lists the rows each state-encoder call sees, and the head outputs the agent acts on."""
    embedded, head_outputs = [], []
    model.embed_state.register_forward_hook(lambda module, args, out: embedded.append(args[0].shape[0]))
    act = model.act
    model.act = lambda params, **kw: head_outputs.append(params) or act(params, **kw)
    return embedded, head_outputs


def window_inputs(states, actions, rtg, live, t):
    window = range(max(0, t - K + 1), t + 1)
    s = torch.tensor(np.stack([[states[u][i] for u in window] for i in live]), dtype=torch.float32)
    a = torch.tensor(np.stack([[actions[u][i] if u < t else np.zeros(ACT) for u in window] for i in live]),
                     dtype=torch.float32)
    r = torch.tensor(np.stack([[rtg[u][i] for u in window] for i in live]), dtype=torch.float32)[..., None]
    return s, a, r, torch.tensor(list(window)).expand(len(live), -1)


@pytest.mark.parametrize("token_order,position,head,timestep_embedding", [
    ("RSA", "none", "deterministic", True),
    ("SAR", "learned", "deterministic", True),
    ("ASR", "constant", "tanh_gaussian", True),  # a begin token
    ("RAS", "learned", "tanh_gaussian", True),
    ("RSA", "none", "tanh_gaussian", False),  # the ODT code's model: no timestep embedding
])
def test_kept_tokens_give_the_recomputed_window(token_order, position, head, timestep_embedding):
    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(OBS,), act_dim=ACT, embed_dim=16, n_layer=2, n_head=2,
                                         context_length=K, token_order=token_order, position_embedding=position,
                                         action_head=head, timestep_table_size=50,
                                         timestep_embedding=timestep_embedding)).eval()
    with torch.no_grad():  # non-zero begin token and positions, so that forgetting them shows
        for name, p in model.named_parameters():
            if name in ("position", "begin_token"):
                p.normal_()
    embedded, head_outputs = record(model)

    rng = np.random.default_rng(1)
    mean, std = rng.normal(size=OBS).astype(np.float32), rng.uniform(0.5, 2, OBS).astype(np.float32)
    agent = DTAgent(model, mean, std, SCALE, deterministic=True)
    targets = np.array([90.0, 60.0, 30.0])
    agent.reset(targets)
    states, actions, rtg = [], [], []
    current = targets / SCALE
    for t in range(STEPS):  # longer than K: the oldest steps leave the window
        live = np.arange(N) if t < 5 else np.array([0, 2])  # episode 1 ends after 5 steps
        obs = rng.normal(size=(len(live), OBS)).astype(np.float32)
        states.append({i: (o - mean) / std for i, o in zip(live, obs)})
        rtg.append({i: current[i] for i in live})
        embedded.clear()
        action = agent.act(obs, live)
        assert embedded == [max(len(live), MIN_ROWS)]  # only this step's states (padded to MIN_ROWS rows)
        actions.append(dict(zip(live, action)))

        expected = model.predict_last_action(*window_inputs(states, actions, rtg, live, t))
        got = head_outputs[-1]
        for g, e in zip(got if isinstance(got, tuple) else (got,), expected if isinstance(expected, tuple) else (expected,)):
            torch.testing.assert_close(g, e, atol=1e-5, rtol=0)

        rewards = rng.uniform(0, 3, len(live))
        agent.observe(rewards, live)
        current[live] -= rewards / SCALE


def test_tokens_stand_in_for_the_window_inputs():
    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(OBS,), act_dim=ACT, embed_dim=16, n_layer=1,
                                         context_length=K, token_order="ASR")).eval()
    s, a, r = torch.randn(2, K, OBS), torch.rand(2, K, ACT), torch.rand(2, K, 1)
    ts = torch.tensor([[4, 5, 6], [10, 11, 12]])
    tokens = torch.stack([model.embed_tokens(m, {"R": r, "S": s, "A": a}[m], ts) for m in "ASR"], dim=2)
    torch.testing.assert_close(model.predict_last_action(None, None, None, None, tokens=tokens),
                               model.predict_last_action(s, a, r, ts), atol=1e-6, rtol=0)
    # the tokens after the last action's query are never read
    tokens[:, -1] = 123.0
    torch.testing.assert_close(model.predict_last_action(None, None, None, None, tokens=tokens),
                               model.predict_last_action(s, a, r, ts), atol=1e-6, rtol=0)


def tiny_cnn_dt():
    torch.manual_seed(0)
    return DecisionTransformer(DTConfig(observation_shape=(4, 84, 84), act_dim=4, embed_dim=16, n_layer=1, n_head=2,
                                        context_length=K, action_head="categorical", timestep_table_size=50)).eval()


def recomputed_logits(model, obs, actions, rtg, live, t):
    """The window of the last K steps, encoded from the stacks."""
    window = range(max(0, t - K + 1), t + 1)
    states = torch.from_numpy(np.stack([[obs[s][i] for s in window] for i in live]))  # (L, k, 4, 84, 84) uint8
    past = np.stack([[actions[s][i] if s < t else 0 for s in window] for i in live])
    returns = np.stack([[rtg[s][i] for s in window] for i in live]).astype(np.float32)[..., None]
    timesteps = torch.tensor(list(window)).expand(len(live), -1)
    return model.predict_last_action(states, torch.from_numpy(past), torch.from_numpy(returns), timesteps)


def test_frame_stacks_are_encoded_once_and_give_the_recomputed_actions():
    model = tiny_cnn_dt()
    rng = np.random.default_rng(0)
    encoded, head_outputs = record(model)
    agent = DTAgent(model, None, None, SCALE, deterministic=True)
    targets = np.array([90.0, 60.0, 30.0])
    agent.reset(targets)
    obs, actions, rtg = [], [], []
    current = targets / SCALE
    for t in range(STEPS):
        live = np.arange(N) if t < 5 else np.array([0, 2])
        obs.append({i: rng.integers(0, 256, (4, 84, 84), dtype=np.uint8) for i in live})
        rtg.append({i: current[i] for i in live})
        encoded.clear()
        action = agent.act(np.stack([obs[t][i] for i in live]), live)
        assert encoded == [max(len(live), MIN_ROWS)]  # only this step's observations went through the CNN
        actions.append(dict(zip(live, action)))

        expected = recomputed_logits(model, obs, actions, rtg, live, t)
        torch.testing.assert_close(head_outputs[-1], expected, atol=1e-6, rtol=0)
        np.testing.assert_array_equal(action, expected.argmax(-1).numpy())

        rewards = rng.integers(0, 3, len(live)).astype(np.float64)
        agent.observe(rewards, live)
        current[live] -= rewards / SCALE


@pytest.mark.parametrize("head", ["deterministic", "categorical"])
def test_replaced_actions_are_the_ones_later_windows_hold(head):
    """``replace_actions``: the episodes took other actions than the agent chose (vector actions
    and discrete ones); each later step acts on the window recomputed with the actions taken."""
    torch.manual_seed(0)
    act_dim = ACT if head == "deterministic" else 4
    model = DecisionTransformer(DTConfig(observation_shape=(OBS,), act_dim=act_dim, embed_dim=16, n_layer=2, n_head=2,
                                         context_length=K, action_head=head, timestep_table_size=50)).eval()
    _, head_outputs = record(model)
    rng = np.random.default_rng(2)
    agent = DTAgent(model, None, None, SCALE, deterministic=True)
    targets = np.array([90.0, 60.0, 30.0])
    agent.reset(targets)
    states, taken, rtg = [], [], []
    current = targets / SCALE
    for t in range(STEPS):
        live = np.arange(N) if t < 5 else np.array([0, 2])
        obs = rng.normal(size=(len(live), OBS)).astype(np.float32)
        states.append(dict(zip(live, obs)))
        rtg.append({i: current[i] for i in live})
        chosen = agent.act(obs, live)
        window = range(max(0, t - K + 1), t + 1)
        s = torch.tensor(np.stack([[states[u][i] for u in window] for i in live]))
        r = torch.tensor(np.stack([[rtg[u][i] for u in window] for i in live]), dtype=torch.float32)[..., None]
        ts = torch.tensor(list(window)).expand(len(live), -1)
        if head == "deterministic":
            other = rng.uniform(-1, 1, chosen.shape).astype(np.float32)
            a = torch.tensor(np.stack([[taken[u][i] if u < t else np.zeros(ACT) for u in window] for i in live]),
                             dtype=torch.float32)
        else:
            other = (chosen + 1) % act_dim
            a = torch.tensor(np.stack([[taken[u][i] if u < t else 0 for u in window] for i in live]))
        torch.testing.assert_close(head_outputs[-1], model.predict_last_action(s, a, r, ts), atol=1e-5, rtol=0)
        agent.replace_actions(other, live)
        taken.append(dict(zip(live, other)))
        rewards = rng.uniform(0, 3, len(live))
        agent.observe(rewards, live)
        current[live] -= rewards / SCALE
