"""Atari environments through Gymnasium's wrappers, and the DT paper's gamer-normalized score."""

import numpy as np
import pytest

from seqrl.envs import scores
from seqrl.envs.atari import atari_env_id, make_atari_env
from seqrl.envs.scores import normalized_score
from seqrl.envs.make import EnvError, env_factory


def wrapper_chain(env):
    """(name, wrapper) pairs from the outermost wrapper inwards."""
    while hasattr(env, "env"):
        yield type(env).__name__, env
        env = env.env


def test_preprocessing_gives_four_stacked_84x84_uint8_frames():
    env = make_atari_env("breakout", max_episode_steps=10)
    names = [name for name, _ in wrapper_chain(env)]
    assert names[0] == "FrameStackObservation" and "AtariPreprocessing" in names and "TimeLimit" in names
    # the ALE must not skip frames itself: AtariPreprocessing does (4 frames, max-pooled)
    assert env.unwrapped._frameskip == 1
    assert env.observation_space.shape == (4, 84, 84) and env.observation_space.dtype == np.uint8
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    # reset padding: the stack starts as four copies of the first frame
    assert all(np.array_equal(obs[0], obs[i]) for i in range(4))
    steps = 0
    while True:
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
        if terminated or truncated:
            break
    # the time limit counts agent steps (above the frame skip), not emulator frames
    assert steps == 10 and truncated
    env.close()


def test_zero_padding_sticky_actions_and_life_loss_options():
    env = make_atari_env("pong", stack_padding="zero", repeat_action_probability=0.25, terminal_on_life_loss=True)
    obs, _ = env.reset(seed=0)
    assert not obs[:3].any() and obs[3].any()  # black frames before the first one
    assert env.unwrapped.ale.getFloat("repeat_action_probability") == pytest.approx(0.25)
    preprocessing = next(e for name, e in wrapper_chain(env) if name == "AtariPreprocessing")
    assert preprocessing.terminal_on_life_loss and preprocessing.noop_max == 30 and preprocessing.frame_skip == 4
    env.close()
    default = make_atari_env("pong")
    assert default.unwrapped.ale.getFloat("repeat_action_probability") == 0.0  # the DT paper's setting
    assert default.action_space.n == 6  # minimal action set
    default.close()


def test_env_factory_routes_ale_ids_through_the_preprocessing():
    env = env_factory("ALE/Breakout-v5", max_episode_steps=5, stack_padding="zero")()
    assert env.observation_space.shape == (4, 84, 84)
    obs, _ = env.reset(seed=1)
    assert not obs[0].any()
    env.close()


def test_bad_options_are_env_errors():
    with pytest.raises(EnvError, match="stack_padding must be one of"):
        make_atari_env("breakout", stack_padding="mirror")
    with pytest.raises(EnvError, match="unknown environment id 'ALE/Nosuchgame-v5'"):
        make_atari_env("nosuchgame")


def test_gamer_normalized_score_by_hand():
    # 100 * (score - random) / (gamer - random), DQN Zoo random / gamer scores
    assert normalized_score("breakout", 1.7) == 0.0
    assert normalized_score("breakout", 30.5) == 100.0
    assert normalized_score("breakout", 16.1) == pytest.approx(50.0)
    assert normalized_score("ALE/Pong-v5", -20.7) == 0.0
    assert normalized_score("Pong", 14.6) == pytest.approx(100.0)
    assert normalized_score("qbert", 163.9 + 0.25 * (13455 - 163.9)) == pytest.approx(25.0)
    assert normalized_score("seaquest", 42054.7) == pytest.approx(100.0)
    # the DT paper's Breakout 267.5 is a raw return of about 78.7
    assert normalized_score("breakout", 1.7 + 2.675 * 28.8) == pytest.approx(267.5)
    np.testing.assert_allclose(normalized_score("pong", np.array([-20.7, 14.6])), [0.0, 100.0])
    assert normalized_score("montezumarevenge", 0.0) is None  # no random/gamer scores


def test_score_table_knows_atari_games():
    """Evaluation results show the gamer-normalized score; targets and return scales come from the table."""
    assert scores.normalized_score("ALE/Breakout-v5", 16.1) == pytest.approx(50.0)
    assert scores.env_info("ALE/Pong-v5").target_returns == (20.0,)
    assert scores.env_info("ALE/Qbert-v5").target_returns == (14000.0,)
    assert scores.env_info("ALE/Seaquest-v5").target_returns == (1150.0,)
    assert scores.normalized_score("Hopper-v5", 3234.3) == pytest.approx(100.0)  # MuJoCo unchanged
    assert atari_env_id("qbert") == "ALE/Qbert-v5" and atari_env_id("ALE/Pong-v5") == "ALE/Pong-v5"
