"""research/conditioning/table.py: the seqrl-vs-CORL tables, on hand-made run records."""

import json
import math
from pathlib import Path

from research.conditioning import table


def write_run(folder: Path, step: int, per_target: dict[float, list[tuple[float, int, bool]]]) -> None:
    """A finished run with one evaluation: per target, (return, length, terminated) per episode;
    the normalized score is the return / 10 here."""
    episodes, summaries = [], []
    for target, eps in per_target.items():
        for i, (ret, length, terminated) in enumerate(eps):
            episodes.append({"target_return": target, "seed": 1_000_000 + i, "return": ret, "normalized_score": ret / 10,
                             "length": length, "terminated": terminated})
        returns = [r for r, _, _ in eps]
        summaries.append({"target_return": target, "episodes": len(eps), "return_mean": sum(returns) / len(eps),
                          "normalized_mean": sum(returns) / len(eps) / 10,
                          "length_mean": sum(n for _, n, _ in eps) / len(eps)})
    (folder / "eval").mkdir(parents=True)
    (folder / "eval" / f"step_{step:08d}.json").write_text(json.dumps(
        {"env_id": "Hopper-v5", "summaries": summaries, "episodes": episodes, "env_steps": 0, "seconds": 0.0}))
    (folder / "done.json").write_text("{}")


def test_an_evaluation_has_the_gap_and_the_falls_per_target(tmp_path):
    write_run(tmp_path / "run", 5000, {1800.0: [(500.0, 200, True), (700.0, 1000, False)],
                                       3600.0: [(1500.0, 1000, False), (1100.0, 400, True)]})
    e = table.evaluation("seqrl fp32", 0, tmp_path / "run" / "eval" / "step_00005000.json")
    assert (e.step, e.targets, e.falls, e.episodes) == (5000, (3600.0, 1800.0), (1, 1), 2)
    assert e.scores == (130.0, 60.0) and e.lengths == (700.0, 600.0)
    assert e.gap == 1300.0 - 600.0


def test_mean_and_standard_error():
    assert table.mean_se([4.0]) == (4.0, 0.0)
    mean, se = table.mean_se([1.0, 2.0, 3.0])
    assert mean == 2.0 and math.isclose(se, 1.0 / math.sqrt(3))


def test_the_summary_holds_within_two_standard_errors_and_not_beyond(tmp_path):
    campaign, corl = tmp_path / "campaign", tmp_path / "corl"
    seqrl_runs = campaign / "conditioning_hopper" / "hopper-medium-fp32"
    # seqrl: high-target returns 1000 and 1200 (scores 100, 120), low 1000 each: gaps 0 and 200
    write_run(seqrl_runs / "seed=0", 5000, {3600.0: [(1000.0, 300, True)], 1800.0: [(1000.0, 300, True)]})
    write_run(seqrl_runs / "seed=1", 5000, {3600.0: [(1200.0, 300, True)], 1800.0: [(1000.0, 300, True)]})
    # CORL: scores 110 and 130, gaps 500 and 700
    write_run(corl / "hopper-medium-v5" / "seed=0", 5000, {3600.0: [(1100.0, 900, False)], 1800.0: [(600.0, 300, True)]})
    write_run(corl / "hopper-medium-v5" / "seed=1", 5000, {3600.0: [(1300.0, 900, False)], 1800.0: [(600.0, 300, True)]})
    evals = table.load("hopper-medium-v5", campaign, corl)
    assert sorted((e.program, e.seed) for e in evals) == [("CORL", 0), ("CORL", 1), ("seqrl fp32", 0), ("seqrl fp32", 1)]
    [_, _, row] = table.summary_rows(evals)
    # scores: 110 ± 10 against 120 ± 10, difference -10 within 2 * sqrt(200) = 28.3: held;
    # gaps: 100 ± 100 against 600 ± 100, difference -500 beyond 2 * sqrt(2) * 100 = 282.8: not held
    assert row == ("| 5000 | 110.0 ± 10.0 (2) | 100 ± 100 | 120.0 ± 10.0 (2) | 600 ± 100 | yes | **no** (-500.0, 2 SE 282.8) |")
    assert "| seqrl fp32 | 1 | 5000 | 120.0, 300, 1/1 | 100.0, 300, 1/1 | 200 |" in table.run_rows(evals)


def test_an_unfinished_run_is_left_out(tmp_path):
    folder = tmp_path / "corl" / "hopper-medium-v5" / "seed=0"
    write_run(folder, 2500, {3600.0: [(1000.0, 300, True)], 1800.0: [(1000.0, 300, True)]})
    (folder / "done.json").unlink()
    assert table.load("hopper-medium-v5", tmp_path / "campaign", tmp_path / "corl") == []


def test_the_committed_page_matches_the_committed_records():
    assert table.main(["--check"]) == 0, "run `python research/conditioning/table.py` and commit"
