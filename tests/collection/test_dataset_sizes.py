"""A dataset made at another size than its level's standard says so wherever it is loaded."""

from seqrl.collection.datasets import size_note, standard_transitions
from seqrl.behaviour.shipped import shipped_manifest
from tests.conftest import TINY_MODEL
from tests.test_cli import seqrl

NOTE = "seqrl: note: hopper-random-v5 holds 300 transitions, not the standard 1,000,000 (made with --transitions 300)"


def test_standard_sizes():
    assert standard_transitions("hopper-medium-v5") == 1_000_000
    replay = shipped_manifest("Hopper-v5")["replay"]
    assert standard_transitions("hopper-medium-replay-v5") == sum(p["to_step"] - p["from_step"] for p in replay)
    assert standard_transitions("pong-dqn-replay-v5") is None and standard_transitions("my/own-v0") is None
    assert size_note("seqrl/hopper-v5/medium-v0", 1_000_000) is None
    assert size_note("seqrl/hopper-v5/medium-v0", 20_000).startswith("note: hopper-medium-v5 holds 20,000 transitions")
    assert size_note("someone/hopper-v5/medium-v0", 20_000) is None  # not a dataset seqrl made


def test_every_load_of_a_small_dataset_says_its_size(tmp_path):
    seqrl("data", "make", "hopper-random-v5", "--transitions", 300, "--num-envs", 2, "--no-progress")
    listing = seqrl("data", "list").stdout
    assert "  seqrl/hopper-v5/random-v0  300 transitions, " in listing and "(not the standard 1,000,000)" in listing
    stats = seqrl("data", "stats", "hopper-random-v5")
    assert stats.stderr.strip().splitlines() == [NOTE + "; results on it are not comparable to the standard dataset's"]
    train = seqrl("train", "data.dataset=hopper-random-v5", "train.steps=5", "train.eval_at_end=false", *TINY_MODEL,
                  "--run-dir", tmp_path / "run", "--no-progress")
    assert NOTE in train.stderr
    export = seqrl("data", "export", "hopper-random-v5", tmp_path / "h.hdf5")
    assert NOTE in export.stderr
