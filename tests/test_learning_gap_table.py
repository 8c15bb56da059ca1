"""scripts/learning_gap_table.py: the learning-gap table in docs/results.md is made from the run records."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("learning_gap_table", ROOT / "scripts" / "learning_gap_table.py")
table_script = importlib.util.module_from_spec(spec)
spec.loader.exec_module(table_script)


def record(program, seed, high, low, **more):
    return {"program": program, "arm": "an arm", "seed": seed, "loss": 0.05,
            "targets": {"3600": {"normalized": high, **more}, "1800": {"normalized": low, **more}}}


def test_rows_per_run_and_a_mean_row_per_arm_of_several_seeds():
    runs = [record("A", 1, 30.0, 20.0), record("A", 0, 50.0, 40.0),
            record("B", 0, 10.0, 5.0, return_mean=330.0, return_std=12.4, length=99.6)]
    lines = table_script.table(runs).splitlines()
    assert lines[2] == "| A, an arm | 0 | 50.0 | 40.0 | 0.0500 |"  # sorted by seed within an arm
    assert lines[4] == "| **A, an arm: mean of 2** | | **40.0** | **30.0** | |"
    assert lines[5] == "| B, an arm | 0 | 330 ± 12 (10.0), 100 steps | 330 ± 12 (5.0), 100 steps | 0.0500 |"
    assert len(lines) == 6  # no mean row for a single seed


def test_docs_table_is_in_step_with_the_committed_records():
    assert table_script.main(["--check"]) == 0, "run `python scripts/learning_gap_table.py` and commit"
