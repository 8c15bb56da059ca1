"""research/learning_gap_table.py: the learning-gap table in docs/results/learning-gap.md is made from the run records."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("learning_gap_table", ROOT / "research" / "learning_gap_table.py")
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
    machine = table_script.table([dict(record("A", 0, 1.0, 1.0), machine="amd")]).splitlines()[2]
    assert machine.startswith("| A, an arm, amd machine | 0 |")  # another machine's runs: their own group


def test_docs_table_is_in_step_with_the_committed_records():
    assert table_script.main(["--check"]) == 0, "run `python research/learning_gap_table.py` and commit"


def test_exact_tests_on_hand_counted_cases():
    # {1, 2} against {3, 4}: of the 6 ways to split {1, 2, 3, 4} in two pairs, 2 are 2 apart
    assert table_script.permutation_p([1.0, 2.0], [3.0, 4.0]) == 2 / 6
    assert table_script.permutation_p([1.0, 4.0], [2.0, 3.0]) == 1.0  # no difference at all
    # 3 of 3 failed against 0 of 3: P = 1/20 for that table and for its mirror image
    assert abs(table_script.fisher_p(3, 3, 0, 3) - 0.1) < 1e-12
    assert abs(table_script.fisher_p(1, 3, 1, 3) - 1.0) < 1e-12


def test_comparison_takes_the_default_on_every_machine_and_both_reference_programs():
    runs = [dict(record("seqrl DT", 0, 20.0, 20.0), arm="default (N(0, 0.02))"),
            dict(record("seqrl DT", 0, 60.0, 40.0), arm="default (N(0, 0.02))", machine="amd"),
            dict(record("seqrl DT", 1, 99.0, 99.0), arm="default (N(0, 0.02)) with model.activation=gelu"),
            dict(record("CORL's dt.py, as published", 0, 50.0, 40.0)),
            dict(record("reference DT", 0, 54.0, 44.0))]
    lines = table_script.comparison(runs).splitlines()
    assert lines[0].startswith("- target 3600: seqrl's default 40.0 (std 28.3 across 2 runs, 1 below 30), "
                               "the reference programs 52.0 (std 2.8 across 2 runs, 0 below 30)")
    assert "permutation test p = 1.00" in lines[0]  # every split of {20, 60, 50, 54} in pairs is 12 or more apart
    assert "Fisher's exact test p = 1.00" in lines[0]
