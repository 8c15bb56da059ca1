"""Reference scores and default target returns: one table, read by everything that needs them.

D4RL normalisation (d4rl/infos.py; v1 and v2 datasets reuse the v0 values):
``normalized = 100 * (return - random) / (expert - random)``.
Target returns are the DT paper's (hopper 3600/1800, halfcheetah 12000/6000, walker2d 5000/2500;
ant from the ODT code). Atari games (``seqrl.envs.atari.GAMES``) join the table with their random
and human-gamer scores as references, so their normalized score is the DT paper's gamer-normalized one.
"""

from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class EnvInfo:
    family: str
    ref_min_score: float  # D4RL "random" reference return
    ref_max_score: float  # D4RL "expert" reference return
    target_returns: tuple[float, ...]
    return_scale: float = 1000.0


ENV_INFO = {
    "hopper": EnvInfo("hopper", -20.272305, 3234.3, (3600.0, 1800.0)),
    "halfcheetah": EnvInfo("halfcheetah", -280.178953, 12135.0, (12000.0, 6000.0)),
    "walker2d": EnvInfo("walker2d", 1.629008, 4592.3, (5000.0, 2500.0)),
    "ant": EnvInfo("ant", -325.6, 3879.7, (6000.0, 3600.0)),
}

def _atari_entries() -> dict[str, EnvInfo]:
    from seqrl.envs.atari import GAMES

    return {key: EnvInfo(key, g.random_score, g.gamer_score, (g.target_return,), g.return_scale) for key, g in GAMES.items()}


ENV_INFO.update(_atari_entries())

SUPPORTED_MUJOCO = {
    "hopper": "Hopper",
    "halfcheetah": "HalfCheetah",
    "walker2d": "Walker2d",
    "ant": "Ant",
}


def env_family(env_id: str) -> str | None:
    """'Hopper-v5' -> 'hopper'; None for environments without D4RL references."""
    name = re.sub(r"-v\d+$", "", env_id.split("/")[-1]).lower()
    return name if name in ENV_INFO else None


def env_info(env_id: str) -> EnvInfo | None:
    family = env_family(env_id)
    return ENV_INFO.get(family) if family else None


def normalized_score(env_id: str, episode_return):
    """D4RL-normalized score (0 = random, 100 = expert), or None without references."""
    info = env_info(env_id)
    if info is None:
        return None
    return 100.0 * (episode_return - info.ref_min_score) / (info.ref_max_score - info.ref_min_score)


def score_name(env_id: str) -> str:
    """What an environment's normalized score is called in tables: 'gamer-normalized' (Atari: 0 =
    random, 100 = human gamer), 'D4RL-normalized' (MuJoCo: 0 = random, 100 = expert) or 'normalized'."""
    from seqrl.envs.atari import GAMES

    family = env_family(env_id)
    return "gamer-normalized" if family in GAMES else "D4RL-normalized" if family else "normalized"


def gym_env_id(family: str, version: int = 5) -> str:
    """'hopper', 5 -> 'Hopper-v5'."""
    if family not in SUPPORTED_MUJOCO:
        raise ValueError(f"unknown MuJoCo environment '{family}' (supported: {', '.join(SUPPORTED_MUJOCO)})")
    return f"{SUPPORTED_MUJOCO[family]}-v{version}"
