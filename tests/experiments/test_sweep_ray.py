"""The Ray backend on a local Ray instance: the same sweep, placed by Ray's scheduler."""

import json

import pytest

from seqrl.experiments import run_sweep
from tests.conftest import TINY_MODEL, write_d4rl_file

ray = pytest.importorskip("ray")


@pytest.fixture
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_two_runs_as_ray_tasks_then_skipped(tmp_path, hopper_arrays, local_ray, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative paths in the spec resolve against the caller's folder
    write_d4rl_file(tmp_path / "hopper-random-tiny.hdf5", hopper_arrays)
    spec = {
        "name": "ray-tiny",
        "base": {"data": {"dataset": "hopper-random-tiny.hdf5"}},
        "overrides": [*TINY_MODEL, "train.steps=10", "train.num_threads=1"],
        "evaluation": {"target_returns": [500], "episodes": 2},
        "seeds": [0, 1],
        "resources": {"cpus": 1},
    }
    result = run_sweep(spec, "sweep", backend="ray", log=None)
    assert [o.status for o in result.outcomes] == ["done", "done"], result.table()
    for seed in (0, 1):
        run_dir = tmp_path / "sweep" / "runs" / "base" / f"seed={seed}"
        assert json.loads((run_dir / "done.json").read_text())["final_step"] == 10
        assert (run_dir / "eval" / "step_00000010.json").exists()
    assert ray.is_initialized()  # a Ray instance the caller started is left running
    again = run_sweep(spec, "sweep", backend="ray", log=None)
    assert [o.status for o in again.outcomes] == ["skipped", "skipped"]
    # a run another sweep holds (its done.json gone: not skipped up front) is that sweep's: the
    # task says so and writes nothing in its folder
    import fcntl

    from seqrl.utils.runs import LOCK_NAME

    held = tmp_path / "sweep" / "runs" / "base" / "seed=1"
    (held / "done.json").unlink()
    before = sorted(p.name for p in held.iterdir())
    with open(held / LOCK_NAME, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        third = run_sweep(spec, "sweep", backend="ray", log=None)
    assert [o.status for o in third.outcomes] == ["skipped", "busy"] and third.failed == []
    assert sorted(p.name for p in held.iterdir()) == before
