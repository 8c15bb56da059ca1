"""MuJoCo's one known-harmless warning, dropped; every other warning is shown as before.

MuJoCo 4.2 deprecates the ``settotalmass`` compiler attribute, which Gymnasium's HalfCheetah model
file still uses: every HalfCheetah environment made prints a four-line warning (an evaluation of
50 episodes: 50 of them) while the model compiles as before (its fingerprint rollout is the same as
under 4.1.0, tests/collection/test_simulator_fingerprint.py).
"""

from __future__ import annotations

import os
import sys

HARMLESS = ("compiler attribute 'settotalmass' is deprecated",)
_installed = False


def drop_harmless_warnings() -> None:
    """Put a filter in front of MuJoCo's warning handler (once per process)."""
    global _installed
    if _installed:
        return
    try:
        import mujoco
    except RuntimeError as exc:  # MuJoCo refuses at import a MUJOCO_GL it does not know
        if "MUJOCO_GL" not in str(exc):
            raise
        from seqrl.envs.registry import EnvError

        raise EnvError(f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}: not a rendering backend MuJoCo knows (on Linux: "
                       f"egl, osmesa, glfw); unset it or set one of those") from None

    previous = mujoco.get_mju_user_warning()

    def handler(message: str) -> None:
        if message.startswith(HARMLESS):
            return
        if previous is not None:
            previous(message)
        else:
            print(f"WARNING: {message}", file=sys.stderr, flush=True)

    mujoco.set_mju_user_warning(handler)
    _installed = True
