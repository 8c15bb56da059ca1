"""The state of one ``seqrl.envs.atari.make_atari_env`` environment, captured with a learning run's
checkpoint so that a resumed run continues its episodes exactly where they were.

Four layers hold state: the emulator (``ALEState``, its RNG included), the environment's numpy
RNG (it draws the no-op count of every reset), ``AtariPreprocessing`` (the two raw screens it
max-pools, the lives it counted) and ``FrameStackObservation`` (the last 4 frames). The other
wrappers (``OrderEnforcing``, ``PassiveEnvChecker``) only need the environment to have been reset
once, so ``restore_atari_env`` takes an environment that was.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np


def _wrapper(env, name: str):
    while not type(env).__name__ == name:
        if not hasattr(env, "env"):
            raise ValueError(f"the environment has no {name} wrapper (not made by make_atari_env?)")
        env = env.env
    return env


def capture_atari_env(env) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(JSON values, uint8 arrays) that ``restore_atari_env`` puts back."""
    base = env.unwrapped
    preprocessing = _wrapper(env, "AtariPreprocessing")
    stack = _wrapper(env, "FrameStackObservation")
    values = {"np_random": base.np_random.bit_generator.state, "lives": int(preprocessing.lives),
              "game_over": bool(preprocessing.game_over)}
    arrays = {
        "ale": np.frombuffer(base.ale.cloneState(include_rng=True).serialize(), dtype=np.uint8),
        "screens": np.stack(preprocessing.obs_buffer),  # (2, 210, 160)
        "frames": np.stack(list(stack.obs_queue)),  # (4, 84, 84), oldest first
    }
    return values, arrays


def restore_atari_env(env, values: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    """Put a captured state into ``env``, an environment made with the same settings and reset once."""
    from ale_py import ALEState

    base = env.unwrapped
    preprocessing = _wrapper(env, "AtariPreprocessing")
    stack = _wrapper(env, "FrameStackObservation")
    base.ale.restoreState(ALEState(np.asarray(arrays["ale"], dtype=np.uint8).tobytes()))
    base.np_random.bit_generator.state = values["np_random"]
    preprocessing.lives = int(values["lives"])
    preprocessing.game_over = bool(values["game_over"])
    for buffer, screen in zip(preprocessing.obs_buffer, arrays["screens"]):
        buffer[...] = screen
    stack.obs_queue = deque([np.array(frame) for frame in arrays["frames"]], maxlen=stack.stack_size)
