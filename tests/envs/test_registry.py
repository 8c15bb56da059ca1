"""An unknown environment id's error: the versions the environment has, or the id that was meant."""

import pytest

from seqrl.envs.registry import EnvError, check_env_id


@pytest.mark.parametrize("env_id, ending", [
    ("Hopper-v99", "(VersionNotFound); Hopper has v2, v3, v4, v5"),
    ("Hoper-v5", "(NameNotFound); did you mean 'Hopper-v5'?"),  # a typo
    ("halfcheetah-v5", "(NameNotFound); did you mean 'HalfCheetah-v5'?"),  # case
    ("Walker2D-v5", "(NameNotFound); did you mean 'Walker2d-v5'?"),
    ("ant-v9", "(NameNotFound); did you mean 'Ant-v5'?"),  # no such version either: the newest
    ("hopper", "(NameNotFound); did you mean 'Hopper-v5'?"),  # no version
    ("Nope-v5", "(NameNotFound)"),  # nothing close: no guess
])
def test_an_unknown_env_id_names_what_there_is(env_id, ending):
    with pytest.raises(EnvError) as error:
        check_env_id(env_id)
    assert str(error.value) == f"unknown environment id '{env_id}' {ending}"
