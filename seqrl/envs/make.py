"""Creating Gymnasium environments, single and vectorised, with clear errors for unknown ids."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym

from seqrl.envs.mujoco_warnings import drop_harmless_warnings
from seqrl.envs.registry import EnvError, check_env_id, ensure_registered

__all__ = ["EnvError", "check_env_id", "env_factory", "make_vector_env"]


def env_factory(env_id: str, max_episode_steps: int | None = None, observe_as: str | None = None,
                **kwargs) -> Callable[[], gym.Env]:
    """A function making ``env_id`` (kwargs go to ``gym.make``). ``observe_as``: another version
    whose observations the env gives (``seqrl.envs.versions``, e.g. Ant-v4 as Ant-v5)."""
    check_env_id(env_id)
    if env_id.startswith("ALE/"):
        # Atari ids get the DT paper's preprocessing and frame stacking; kwargs go to make_atari_env
        from seqrl.envs.atari import atari_env_factory

        return atari_env_factory(env_id, max_episode_steps=max_episode_steps, **kwargs)
    if observe_as is not None:
        from seqrl.envs.versions import check_observed_as

        check_observed_as(env_id, observe_as)  # here, not in an env worker

    def make() -> gym.Env:
        ensure_registered(env_id)
        drop_harmless_warnings()
        if observe_as is not None:
            from seqrl.envs.versions import make_observed_as

            return make_observed_as(env_id, observe_as, max_episode_steps=max_episode_steps, **kwargs)
        return gym.make(env_id, max_episode_steps=max_episode_steps, **kwargs)

    return make


def make_vector_env(
    factory: Callable[[], gym.Env],
    num_envs: int,
    mode: str = "sync",
    autoreset: gym.vector.AutoresetMode = gym.vector.AutoresetMode.SAME_STEP,
) -> gym.vector.VectorEnv:
    """``num_envs`` copies of ``factory()``.

    Same-step autoreset: a copy whose episode ends starts a new one in the same call (its final
    observation is in ``info["final_obs"]``). Callers that play one episode per copy ignore the
    copies that are done; Gymnasium's vector envs cannot step a subset of their copies.
    """
    fns = [factory] * num_envs
    if mode == "async":
        envs = gym.vector.AsyncVectorEnv(fns, autoreset_mode=autoreset, shared_memory=True)
    elif mode in ("sync", "auto", "pipelined"):  # an eval.vector_env: the pipelined workers are the evaluator's own
        envs = gym.vector.SyncVectorEnv(fns, autoreset_mode=autoreset)
    else:
        raise EnvError(f"vector env mode must be 'sync' or 'async', got '{mode}'")
    assert envs.metadata["autoreset_mode"] == autoreset
    return envs
