import numpy as np
import pytest

from seqrl.data.dataset import DatasetError
from seqrl.data.formats import load_dataset, load_d4rl_hdf5, load_minari, write_d4rl_hdf5, write_minari
from tests.conftest import write_d4rl_file


def independent_stats(arrays):
    """Episode returns computed with a plain loop over the flat arrays."""
    returns, current = [], 0.0
    n = len(arrays["rewards"])
    for t in range(n):
        current += float(arrays["rewards"][t])
        if arrays["terminals"][t] or arrays["timeouts"][t] or t == n - 1:
            returns.append(current)
            current = 0.0
    return np.array(returns)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_d4rl_hdf5_load_matches_independent_computation(tmp_path, hopper_arrays, dtype):
    path = tmp_path / "hopper.hdf5"
    write_d4rl_file(path, hopper_arrays, dtype=dtype)
    dataset = load_dataset(path)
    stats = dataset.statistics()
    expected = independent_stats(hopper_arrays)
    assert stats["episodes"] == len(expected)
    assert stats["transitions"] == len(hopper_arrays["rewards"])
    assert stats["return_mean"] == pytest.approx(expected.mean(), rel=1e-5)
    assert stats["return_std"] == pytest.approx(expected.std(), rel=1e-4)
    assert stats["return_min"] == pytest.approx(expected.min(), rel=1e-5)
    assert stats["return_max"] == pytest.approx(expected.max(), rel=1e-5)
    assert dataset.observations.dtype == np.float32


def test_missing_key_is_named(tmp_path, hopper_arrays):
    path = tmp_path / "broken.hdf5"
    write_d4rl_file(path, {k: v for k, v in hopper_arrays.items() if k != "actions"})
    with pytest.raises(DatasetError, match=r"broken.hdf5: missing key 'actions'"):
        load_dataset(path)


def test_mismatched_lengths_are_named(tmp_path, hopper_arrays):
    arrays = dict(hopper_arrays)
    arrays["actions"] = arrays["actions"][:-3]
    path = tmp_path / "short.hdf5"
    write_d4rl_file(path, arrays)
    with pytest.raises(DatasetError, match=r"short.hdf5: 'actions' has \d+ rows but 'rewards' has"):
        load_dataset(path)


@pytest.mark.parametrize("key", ["rewards", "observations"])
def test_nan_and_inf_are_rejected(tmp_path, hopper_arrays, key):
    arrays = {k: v.copy() for k, v in hopper_arrays.items()}
    arrays[key][7] = np.nan if key == "rewards" else np.inf
    path = tmp_path / "nan.hdf5"
    write_d4rl_file(path, arrays)
    with pytest.raises(DatasetError, match=rf"'{key}' holds NaN or inf \(first at row 7\)"):
        load_dataset(path)


def test_truncated_hdf5_is_reported(tmp_path, hopper_hdf5):
    data = hopper_hdf5.read_bytes()
    broken = tmp_path / "truncated.hdf5"
    broken.write_bytes(data[: len(data) // 3])
    with pytest.raises(DatasetError, match="truncated.hdf5"):
        load_dataset(broken)


def test_unknown_dataset_id_is_reported():
    with pytest.raises(DatasetError, match="no-such-dataset-v0: no such dataset"):
        load_dataset("no-such-dataset-v0")


def test_a_missing_dataset_names_a_stored_one_it_looks_like_and_the_command_that_makes_it(minari_store):
    def message(name):
        with pytest.raises(DatasetError) as error:
            load_dataset(name)
        return str(error.value)

    store = f"no such dataset file, folder or Minari id in {minari_store}"
    assert message("hopper-mediun-v5") == f"hopper-mediun-v5: {store} (make it with: seqrl data make hopper-mediun-v5)"
    (minari_store / "seqrl" / "hopper-v5" / "medium-v0" / "data").mkdir(parents=True)  # a stored dataset's layout
    assert message("hopper-mediun-v5") == (f"hopper-mediun-v5: {store}; did you mean 'hopper-medium-v5'? "
                                           "(or make it with: seqrl data make hopper-mediun-v5)")
    assert message("seqrl/hopper-v5/medum-v0") == f"seqrl/hopper-v5/medum-v0: {store}; did you mean 'seqrl/hopper-v5/medium-v0'?"
    assert message("walker2d-expert-v5").endswith(f"{store} (make it with: seqrl data make walker2d-expert-v5)")


def test_minari_round_trip_identical_arrays(hopper_hdf5):
    import minari

    dataset = load_dataset(hopper_hdf5)
    write_minari(dataset, "seqrl/test/hopper-random-v0", "Hopper-v5", algorithm_name="uniform random",
                 ref_min_score=-20.272305, ref_max_score=3234.3)
    via_minari = minari.load_dataset("seqrl/test/hopper-random-v0")
    assert via_minari.total_steps == dataset.num_transitions
    assert via_minari.total_episodes == dataset.num_episodes
    episodes = list(via_minari.iterate_episodes())
    assert np.array_equal(np.concatenate([e.actions for e in episodes]), dataset.actions)
    assert np.array_equal(np.concatenate([e.observations[:-1] for e in episodes]).astype(np.float32), dataset.observations)
    assert np.array_equal(np.concatenate([e.rewards for e in episodes]).astype(np.float32), dataset.rewards)
    back = load_minari("seqrl/test/hopper-random-v0")
    for key in ("observations", "actions", "rewards", "terminals", "timeouts", "next_observations"):
        assert np.array_equal(getattr(back, key), getattr(dataset, key)), key
    assert back.env_id == "Hopper-v5"
    assert via_minari.storage.metadata["ref_max_score"] == pytest.approx(3234.3)
    assert "seqrl/test/hopper-random-v0" in minari.list_local_datasets()


def test_minari_refuses_to_overwrite(hopper_hdf5):
    dataset = load_dataset(hopper_hdf5)
    write_minari(dataset, "seqrl/test/x-v0", "Hopper-v5", algorithm_name="random")
    with pytest.raises(DatasetError, match="already exists"):
        write_minari(dataset, "seqrl/test/x-v0", "Hopper-v5", algorithm_name="random")


def test_d4rl_export_round_trip(tmp_path, hopper_hdf5):
    dataset = load_dataset(hopper_hdf5)
    out = write_d4rl_hdf5(dataset, tmp_path / "export.hdf5")
    back = load_d4rl_hdf5(out)
    for key in ("observations", "actions", "rewards", "terminals", "timeouts", "next_observations"):
        assert np.array_equal(getattr(back, key), getattr(dataset, key)), key
