"""Atari environments as the Decision Transformer paper plays them, built from Gymnasium's own wrappers.

    env = make_atari_env("breakout")      # (4, 84, 84) uint8 observations, 4 minimal-set actions

The ALE v5 environment is created with ``frameskip=1`` and Gymnasium's ``AtariPreprocessing``
does the skipping (4 frames, max-pooled over the last two), the 84x84 grayscale resize and up to
30 no-op starts (Machado et al. 2018 guidelines); ``FrameStackObservation`` stacks the last 4
preprocessed frames. The time limit, when asked for, counts agent steps (it sits above the frame
skip). Defaults follow the DT paper's evaluation (``atari/mingpt/trainer_atari.py`` of
kzl/decision-transformer): no sticky actions (``repeat_action_probability=0``; ALE v5's own
default is 0.25), no termination on life loss, the minimal action set.

One difference to the DT code, kept on purpose: at reset Gymnasium pads the stack with copies of
the first frame (``stack_padding="reset"``), the DT code pads with black frames. DQN Replay data
(dopamine's replay buffer) pads with zeros too, so a model trained on it is evaluated with
``stack_padding="zero"``; datasets record their padding and the evaluator uses the same.

Scores: the DT paper's gamer-normalized score ``100 * (score - random) / (gamer - random)``, with
the random and human-gamer scores of DQN Zoo (deepmind/dqn_zoo ``atari_data.py``) that the DT
paper's Table 1 uses (Breakout is also quoted as 2 / 30 elsewhere).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING
from collections.abc import Callable

if TYPE_CHECKING:
    import gymnasium as gym

STACK_PADDINGS = ("reset", "zero")


@dataclass(frozen=True)
class AtariGame:
    name: str  # ALE's capitalisation: "Breakout"
    random_score: float  # DQN Zoo random-policy score
    gamer_score: float  # DQN Zoo human-gamer score
    target_return: float  # DT paper's conditioning return (kzl/decision-transformer run_dt_atari.py)
    # seqrl's choice, not the DT code's: the DT code feeds raw returns through Linear + tanh; seqrl's
    # linear return embedding (followed by LayerNorm) wants inputs of order 1, so returns are
    # divided by a round number that puts the DT target near 2-3, as 3600 / 1000 does for Hopper
    return_scale: float


GAMES = {
    "breakout": AtariGame("Breakout", 1.7, 30.5, 90.0, 30.0),
    "pong": AtariGame("Pong", -20.7, 14.6, 20.0, 10.0),
    "qbert": AtariGame("Qbert", 163.9, 13455.0, 14000.0, 5000.0),
    "seaquest": AtariGame("Seaquest", 68.4, 42054.7, 1150.0, 500.0),
}


# ----------------------------------------------------------------------------------------------
# Names


def is_atari_env(env_id: str) -> bool:
    return env_id.startswith("ALE/")


def game_key(game_or_env_id: str) -> str:
    """'ALE/Breakout-v5', 'Breakout' or 'breakout' -> 'breakout'."""
    return re.sub(r"-v\d+$", "", game_or_env_id.split("/")[-1]).lower()


def atari_env_id(game_or_env_id: str) -> str:
    """'breakout' -> 'ALE/Breakout-v5'; ALE ids pass through."""
    if is_atari_env(game_or_env_id):
        return game_or_env_id
    key = game_key(game_or_env_id)
    name = GAMES[key].name if key in GAMES else game_or_env_id[:1].upper() + game_or_env_id[1:]
    return f"ALE/{name}-v5"


def game_info(game_or_env_id: str) -> AtariGame | None:
    return GAMES.get(game_key(game_or_env_id))


# ----------------------------------------------------------------------------------------------
# Environments


def make_atari_env(
    game_or_env_id: str,
    *,
    frame_stack: int = 4,
    stack_padding: str = "reset",
    frame_skip: int = 4,
    noop_max: int = 30,
    terminal_on_life_loss: bool = False,
    repeat_action_probability: float = 0.0,
    screen_size: int = 84,
    max_episode_steps: int | None = None,
    full_action_space: bool = False,
    stack: bool = True,
    render_mode: str | None = None,
) -> gym.Env:
    """An ALE environment with the DT paper's preprocessing; ``stack=False`` leaves single frames."""
    import gymnasium as gym
    from gymnasium.wrappers import AtariPreprocessing, FrameStackObservation, TimeLimit

    from seqrl.envs.registry import EnvError, check_env_id
    from seqrl.utils.extras import require

    if stack_padding not in STACK_PADDINGS:
        raise EnvError(f"stack_padding must be one of {STACK_PADDINGS}, got '{stack_padding}'")
    if frame_stack < 1 or frame_skip < 1:
        raise EnvError(f"frame_stack and frame_skip must be >= 1, got {frame_stack} and {frame_skip}")
    if not 0.0 <= repeat_action_probability <= 1.0:
        raise EnvError(f"repeat_action_probability must be in [0, 1], got {repeat_action_probability}")
    env_id = atari_env_id(game_or_env_id)
    check_env_id(env_id)  # registers ale_py's environments
    require("cv2", "atari", "Atari")  # AtariPreprocessing resizes with OpenCV
    # AtariPreprocessing does the frame skipping, so the ALE itself must not skip
    env = gym.make(env_id, frameskip=1, repeat_action_probability=repeat_action_probability,
                   full_action_space=full_action_space, render_mode=render_mode)
    env = AtariPreprocessing(env, noop_max=noop_max, frame_skip=frame_skip, screen_size=screen_size,
                             terminal_on_life_loss=terminal_on_life_loss)
    if max_episode_steps is not None:
        env = TimeLimit(env, max_episode_steps)
    if stack:
        env = FrameStackObservation(env, frame_stack, padding_type=stack_padding)
    return env


def atari_env_factory(game_or_env_id: str, **kwargs) -> Callable[[], gym.Env]:
    """A zero-argument constructor of ``make_atari_env(...)``, for ``evaluate(env_fn=...)`` and vector envs."""
    make_atari_env(game_or_env_id, **kwargs).close()  # fail here, with a clear error, not in a worker

    def make():
        return make_atari_env(game_or_env_id, **kwargs)

    return make
