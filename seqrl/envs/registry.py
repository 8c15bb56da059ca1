"""Environment ids: the one check both env makers (``make`` and ``atari``) run before they build
anything, and its error, so that an unknown id fails the same way wherever it is used."""

from __future__ import annotations

import gymnasium as gym


class EnvError(ValueError):
    pass


def check_env_id(env_id: str) -> None:
    ensure_registered(env_id)
    try:
        gym.spec(env_id)
    except gym.error.Error as exc:
        raise EnvError(f"unknown environment id '{env_id}' ({exc.__class__.__name__})") from None


def ensure_registered(env_id: str) -> None:
    # ALE environments register themselves when ale_py is imported; import it only when needed
    if env_id.startswith("ALE/"):
        from seqrl.utils.extras import require

        gym.register_envs(require("ale_py", "atari", "Atari"))
