"""Where the package's behaviour policies are, and their manifests (torch-free, so that
``seqrl data list`` answers without importing torch; the policies themselves:
``seqrl.behaviour.policies``)."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any


# environments that play another's shipped policies: Hopper, HalfCheetah and Walker2d observe and
# act in v4 as in v5 (Ant does not: its v5 observations add the contact forces), so their v5
# policies make the v4 datasets of every level (the same behaviour in the other simulator version)
PLAYS_POLICIES_OF = {"hopper-v4": "hopper-v5", "halfcheetah-v4": "halfcheetah-v5", "walker2d-v4": "walker2d-v5"}


def own_policy_dir(env_id: str) -> Path:
    """``seqrl/policies/<env-id lowercased>/`` inside the installed package: where the policies
    trained in ``env_id`` are shipped."""
    return Path(str(resources.files("seqrl"))) / "policies" / env_id.lower()


def shipped_policy_dir(env_id: str) -> Path:
    """``seqrl/policies/<env-id lowercased>/`` inside the installed package (for an environment of
    ``PLAYS_POLICIES_OF``, the folder of the one whose policies it plays)."""
    name = env_id.lower()
    return own_policy_dir(PLAYS_POLICIES_OF.get(name, name))


def shipped_manifest(env_id: str) -> dict[str, Any] | None:
    path = shipped_policy_dir(env_id) / "manifest.json"
    return json.loads(path.read_text()) if path.exists() else None
