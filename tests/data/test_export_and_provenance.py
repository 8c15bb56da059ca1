"""What a D4RL export hands to other readers (the unterminated tail), and where a Minari dataset says it came from."""

import email.message
import importlib.metadata

import h5py
import numpy as np

from seqrl._version import __version__
from seqrl.data.formats import load_dataset, package_permalink, unterminated_tail, write_minari
from tests.conftest import write_d4rl_file
from tests.test_cli import seqrl


def d4rl_style_episodes(path):
    """Episodes as D4RL-style readers split them: at terminals or timeouts, a trailing rest dropped."""
    with h5py.File(path, "r") as f:
        ends = np.flatnonzero(f["terminals"][()] | f["timeouts"][()])
    return len(ends), int(ends[-1] + 1) if len(ends) else 0


def test_export_says_what_a_reader_sees_and_can_mark_the_tail(tmp_path, hopper_arrays):
    arrays = {k: v[:1500] for k, v in hopper_arrays.items()}  # cut inside an episode: a tail with no flag
    write_d4rl_file(tmp_path / "hopper-cut.hdf5", arrays)
    dataset = load_dataset(tmp_path / "hopper-cut.hdf5")
    tail = unterminated_tail(dataset)
    assert 0 < tail == dataset.episode_lengths[-1]
    proc = seqrl("data", "export", tmp_path / "hopper-cut.hdf5", tmp_path / "plain.hdf5")
    episodes, kept = d4rl_style_episodes(tmp_path / "plain.hdf5")
    assert (episodes, kept) == (dataset.num_episodes - 1, 1500 - tail)
    assert (f"note: its last {tail} transitions (cut at the dataset's size) end with neither terminals nor timeouts set: "
            f"D4RL-style readers (CORL's among them) drop them and see {episodes} episodes of {kept} transitions") in proc.stdout
    proc = seqrl("data", "export", tmp_path / "hopper-cut.hdf5", tmp_path / "marked.hdf5", "--tail-timeout")
    assert d4rl_style_episodes(tmp_path / "marked.hdf5") == (dataset.num_episodes, 1500)
    assert "note:" not in proc.stdout and f"see all {dataset.num_episodes} episodes" in proc.stdout
    assert load_dataset(tmp_path / "marked.hdf5").num_episodes == dataset.num_episodes  # seqrl sees the same either way
    # a dataset that ends on a flag has no tail, and nothing to say
    write_d4rl_file(tmp_path / "hopper-whole.hdf5", {k: v[:kept] for k, v in arrays.items()})
    proc = seqrl("data", "export", tmp_path / "hopper-whole.hdf5", tmp_path / "whole.hdf5")
    assert proc.stdout.strip().splitlines() == [f"wrote {tmp_path / 'whole.hdf5'} ({kept} transitions, {episodes} episodes)"]


def test_export_leaves_an_existing_file_alone_unless_told_to_overwrite(tmp_path, hopper_hdf5):
    """Before: `seqrl data export hopper-medium-v5 README.md` replaced README.md with the HDF5 file."""
    existing = tmp_path / "old.hdf5"  # any file, whatever it holds
    existing.write_text("mine\n")
    proc = seqrl("data", "export", hopper_hdf5, existing, check=False)
    assert proc.returncode == 2 and existing.read_text() == "mine\n"
    assert proc.stderr == f"seqrl: error: {existing}: exists already (pass --overwrite to replace it)\n"
    proc = seqrl("data", "export", hopper_hdf5, tmp_path, check=False)
    assert proc.returncode == 2 and proc.stderr == f"seqrl: error: OUTPUT {tmp_path}: is a folder (name the .hdf5 file to write)\n"
    seqrl("data", "export", hopper_hdf5, existing, "--overwrite")
    assert load_dataset(existing).num_transitions == load_dataset(hopper_hdf5).num_transitions


def test_minari_code_permalink_names_the_package(hopper_arrays, tmp_path, monkeypatch):
    import minari

    write_d4rl_file(tmp_path / "hopper-small.hdf5", {k: v[:300] for k, v in hopper_arrays.items()})
    write_minari(load_dataset(tmp_path / "hopper-small.hdf5"), "seqrl/hopper-v5/small-v0", "Hopper-v5", algorithm_name="x")
    written = minari.load_dataset("seqrl/hopper-v5/small-v0").storage.metadata["code_permalink"]
    assert written == package_permalink() and f"seqrl {__version__}" in written and "github.com/seqrl/seqrl" not in written

    meta = email.message.Message()
    meta["Project-URL"] = "Homepage, https://example.org/seqrl"
    monkeypatch.setattr(importlib.metadata, "metadata", lambda name: meta)
    assert package_permalink() == f"https://example.org/seqrl (seqrl {__version__})"
