"""Optional dependencies, imported where they are used.

``pip install seqrl`` runs the MuJoCo path (datasets, DT training, evaluation); the rest needs an
extra. ``require`` imports a module of an extra, or raises ``MissingExtra`` whose message is the
one line the CLI prints (exit 2): what needed it and the pip command that installs it.
"""

from __future__ import annotations

import importlib
from types import ModuleType

# the modules seqrl imports from each extra (tests block them to check the base install)
EXTRAS: dict[str, tuple[str, ...]] = {
    "atari": ("ale_py", "cv2", "lz4", "stable_baselines3"),
    "sac": ("jax", "jaxlib", "optax"),
    "interop": ("transformers",),
    "ray": ("ray",),
}


class MissingExtra(RuntimeError):
    """An optional dependency is not installed; the message names the extra that installs it."""

    def __init__(self, what: str, extra: str):
        super().__init__(f"{what} needs the '{extra}' extra: pip install 'seqrl[{extra}]'")
        self.extra = extra


def require(module: str, extra: str, what: str) -> ModuleType:
    """``import module``, or ``MissingExtra`` naming ``extra`` when the module is not installed."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        # a missing dependency of the module itself is missing from the extra just the same
        raise MissingExtra(what, extra) from exc
