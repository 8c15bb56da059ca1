"""The versions of the libraries a result depends on, for the records that results are read from.

MuJoCo's releases change the simulation bitwise (a seeded Hopper-v5 rollout differs between 4.0.1
and 4.1.0), so a dataset made from a shipped policy with the same seed is the same dataset only
under the same MuJoCo; datasets and finished runs record these versions for that reason.
"""

from __future__ import annotations

import importlib.metadata
import platform

LIBRARIES = ("seqrl", "torch", "numpy", "gymnasium", "mujoco", "minari")


def library_versions() -> dict[str, str | None]:
    """Installed version of each of ``LIBRARIES`` (None where one is not installed), and Python's."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions
