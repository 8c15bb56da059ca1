"""Where the package's behaviour policies are, and their manifests (torch-free, so that
``seqrl data list`` answers without importing torch; the policies themselves:
``seqrl.behaviour.policies``)."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any


def shipped_policy_dir(env_id: str) -> Path:
    """``seqrl/policies/<env-id lowercased>/`` inside the installed package."""
    return Path(str(resources.files("seqrl"))) / "policies" / env_id.lower()


def shipped_manifest(env_id: str) -> dict[str, Any] | None:
    path = shipped_policy_dir(env_id) / "manifest.json"
    return json.loads(path.read_text()) if path.exists() else None
