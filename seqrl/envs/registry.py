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
        raise EnvError(f"unknown environment id '{env_id}' ({exc.__class__.__name__}){env_id_guess(env_id)}") from None


def env_id_guess(env_id: str) -> str:
    """The versions an environment has (``Hopper-v99``: "; Hopper has v2, v3, v4, v5"), or the
    registered environment whose name is close, case aside (``hoper-v5``: "; did you mean 'Hopper-v5'?")."""
    from seqrl.utils.names import closest

    name, _, version = env_id.rpartition("-v")
    versions: dict[str, list[int]] = {}
    for other in gym.registry:
        other_name, _, other_version = other.rpartition("-v")
        if other_name and other_version.isdigit():
            versions.setdefault(other_name, []).append(int(other_version))
    if name in versions:
        return f"; {name} has " + ", ".join(f"v{v}" for v in sorted(versions[name]))
    by_lower = {other.lower(): other for other in versions}
    lowered = (name or env_id).lower()
    match = lowered if lowered in by_lower else closest(lowered, by_lower)
    if match is None:
        return ""
    match = by_lower[match]
    guess = f"{match}-v{version}" if version.isdigit() and int(version) in versions[match] else f"{match}-v{max(versions[match])}"
    return f"; did you mean '{guess}'?"


def ensure_registered(env_id: str) -> None:
    # ALE environments register themselves when ale_py is imported; import it only when needed
    if env_id.startswith("ALE/"):
        from seqrl.utils.extras import require

        gym.register_envs(require("ale_py", "atari", "Atari"))
