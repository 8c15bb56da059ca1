"""MuJoCo's settotalmass deprecation (Gymnasium's HalfCheetah) is dropped; other warnings are not."""

import mujoco

from seqrl.envs.make import env_factory
from seqrl.envs.mujoco_warnings import drop_harmless_warnings


def test_halfcheetah_is_made_without_the_deprecation_and_other_warnings_still_show(capfd):
    env_factory("HalfCheetah-v5")().close()
    assert "settotalmass" not in "".join(capfd.readouterr())
    drop_harmless_warnings()  # again: still one filter
    handler = mujoco.get_mju_user_warning()
    handler("compiler attribute 'settotalmass' is deprecated and will be removed")
    handler("Nan, Inf or huge value in QACC at DOF 0. The simulation is unstable.")
    out, err = capfd.readouterr()
    assert "settotalmass" not in out + err
    assert "WARNING: Nan, Inf or huge value in QACC" in err
