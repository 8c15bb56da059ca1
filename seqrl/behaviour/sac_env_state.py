"""The state of a SAC run's MuJoCo environment (simulator state, time limit, RNG), captured with a
checkpoint so that a resumed run continues the same episode bit for bit."""

from __future__ import annotations

from typing import Any

import numpy as np


def capture_env(env) -> dict[str, Any]:
    import mujoco

    base = env.unwrapped
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(base.model, spec), dtype=np.float64)
    mujoco.mj_getState(base.model, base.data, state, spec)
    return {
        "mujoco_state": state.tolist(),
        "elapsed_steps": int(env.get_wrapper_attr("_elapsed_steps")),
        "np_random": base.np_random.bit_generator.state,
    }


def restore_env(env, saved: dict[str, Any]) -> None:
    import mujoco

    base = env.unwrapped
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    mujoco.mj_setState(base.model, base.data, np.asarray(saved["mujoco_state"], dtype=np.float64), spec)
    mujoco.mj_forward(base.model, base.data)
    env.set_wrapper_attr("_elapsed_steps", int(saved["elapsed_steps"]))
    base.np_random.bit_generator.state = saved["np_random"]


def find_time_limit(env):
    import gymnasium as gym

    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            return env
        env = env.env
    raise ValueError("environment has no TimeLimit wrapper")
