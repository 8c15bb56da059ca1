"""research/odt_ablation_table.py: the ODT ablation's committed files and the table made from them."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("odt_ablation_table", ROOT / "research" / "odt_ablation_table.py")
table_script = importlib.util.module_from_spec(spec)
spec.loader.exec_module(table_script)


def evaluation(returns):
    return {"env_id": "Hopper-v5", "episodes": [{"return": r, "length": 10 * (i + 1), "seed": 1000000 + i,
                                                 "target_return": 3600.0} for i, r in enumerate(returns)]}


def online_row(round_, ret):
    return {"kind": "online", "step": 300 * round_, "round": round_, "return_mean": ret, "temperature": 0.05,
            "policy_entropy": -1.5, "buffer_return_median": 2000.0}


def finished_run(folder, evals, sampled, finished=True):
    """A run folder as `seqrl finetune` leaves it, heavy files included."""
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text("train:\n  optimizer: lamb\n")
    rows = [{"kind": "train", "step": s, "loss": 1.0} for s in (500, 1000, 1500, 2000)]
    rows += [online_row(r, 100.0 * r) for r in (1, 2, 3)]
    rows += [{"kind": "eval", "step": 300 * r, "round": r, "target_3600/return_mean": float(np.mean(returns))}
             for r, returns in enumerate(evals)]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    for kind, series in (("eval", evals), ("eval_sampled", sampled)):
        (folder / kind).mkdir()
        for i, returns in enumerate(series):
            (folder / kind / f"round_{i:05d}.json").write_text(json.dumps(evaluation(returns), indent=2))
    for heavy in ("checkpoints/step_00000900/trainer.pt", "pretrained/model.safetensors", "tensorboard/events"):
        (folder / heavy).parent.mkdir(parents=True, exist_ok=True)
        (folder / heavy).write_bytes(b"\0" * 64)
    if finished:
        (folder / "model").mkdir()
        (folder / "model" / "model.json").write_text("{}")


def test_thin_metrics_keeps_every_round_and_every_kth_training_row():
    rows = [{"kind": "train", "step": 500}, {"kind": "train", "step": 1000}, {"kind": "online", "step": 1100},
            {"kind": "eval", "step": 1100}, {"kind": "train", "step": 1500}, {"kind": "train", "step": 2000}]
    assert [r["step"] for r in table_script.thin_metrics(rows, every=1000)] == [1000, 1100, 1100, 2000]


@pytest.fixture
def collected(tmp_path):
    runs = tmp_path / "runs" / "hopper"
    # before 100, 300 (mean 200, std 100) -> after 250, 250 (std 0): better and steadier
    finished_run(runs / "lamb_seed0", [[100.0, 300.0], [0.0, 0.0], [250.0, 250.0]], [[50.0, 50.0], [70.0, 90.0]])
    # before 200, 200 -> after 100, 300: same mean, higher spread
    finished_run(runs / "adamw_seed1", [[200.0, 200.0], [100.0, 300.0]], [[1.0, 1.0], [2.0, 2.0]])
    finished_run(runs / "adamw_seed2", [[1.0, 1.0], [1.0, 1.0]], [[1.0, 1.0], [1.0, 1.0]], finished=False)
    results = tmp_path / "results"
    names = table_script.collect(runs, results)
    return names, runs, results


def test_collect_copies_only_finished_runs_small_files(collected):
    names, _, results = collected
    assert names == ["adamw_seed1", "lamb_seed0"]  # adamw_seed2 has no model yet
    run = results / "hopper" / "lamb_seed0"
    assert sorted(str(p.relative_to(run)) for p in run.rglob("*") if p.is_file()) == [
        "config.yaml", "eval/round_00000.json", "eval/round_00002.json", "eval_sampled/round_00000.json",
        "eval_sampled/round_00001.json", "metrics.jsonl"]
    assert [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()] == [
        1000, 2000, 300, 600, 900, 0, 300, 600]
    assert json.loads((run / "eval" / "round_00002.json").read_text()) == evaluation([250.0, 250.0])


def test_collect_again_replaces_a_run_and_leaves_no_partial_folder(collected):
    names, runs, results = collected
    (runs / "lamb_seed0" / "eval" / "round_00003.json").write_text(json.dumps(evaluation([400.0, 400.0])))
    assert table_script.collect(runs, results) == names
    assert sorted(p.name for p in (results / "hopper" / "lamb_seed0" / "eval").iterdir()) == [
        "round_00000.json", "round_00003.json"]
    assert not list((results / "hopper").glob("*.partial"))


def test_the_same_run_again_keeps_the_collected_files(collected):
    """A run trained again from scratch (a wiped machine) differs only in its timing: not rewritten."""
    names, runs, results = collected
    run, kept = runs / "adamw_seed1", results / "hopper" / "adamw_seed1"
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    (run / "metrics.jsonl").write_text("".join(json.dumps({**r, "steps_per_s": 7.5}) + "\n" for r in rows))
    for path in (run / "eval").glob("*.json"):
        path.write_text(json.dumps({**json.loads(path.read_text()), "seconds": 99.0}))
    before = {p: p.read_bytes() for p in kept.rglob("*") if p.is_file()}
    table_script.collect(runs, results)
    assert {p: p.read_bytes() for p in kept.rglob("*") if p.is_file()} == before
    assert not list((results / "hopper").glob("*.partial"))


def test_table_rows_and_the_acceptance_verdict(collected):
    _, _, results = collected
    lines = table_script.table(results).splitlines()
    assert lines[0] == "**hopper-medium-v5** (100 rounds unless the round column says otherwise):"
    # sorted by arm then seed; exploration: mean of the last 10 rounds' returns (100, 200, 300)
    # lengths 10, 20: 15 ± 5; by round: each evaluation row's mean
    assert lines[4] == ("| `adamw` | 1 | 3 | 200 ± 0 → 200 ± 100 | no | 15 ± 5 | 200 (0), 200 (1) | 1 ± 0 → 2 ± 0 "
                        "| 0.05 | -1.50 | 2000 | 200 |")
    assert lines[5] == ("| `lamb` | 0 | 3 | 200 ± 100 → 250 ± 0 | yes | 15 ± 5 | 200 (0), 0 (1), 250 (2) | 50 ± 0 → 80 ± 10 "
                        "| 0.05 | -1.50 | 2000 | 200 |")
    # a diagnostics folder beside the tasks (evaluations of an arm's model) is not a task
    diagnostic = results / "timestep-shift" / "adamw_seed0"
    diagnostic.mkdir(parents=True)
    (diagnostic / "shift_0.json").write_text(json.dumps(evaluation([1.0])))
    with_diagnostic = table_script.table(results).splitlines()
    assert with_diagnostic[:len(lines)] == lines
    assert with_diagnostic[-1] == "| `timestep-shift/adamw_seed0/shift_0` | 1 | 1 ± 0 | 10 ± 0 |"


def test_an_arm_with_two_finished_seeds_gets_a_pooled_row(collected):
    _, runs, results = collected
    # seed 1: before 50, 150 -> after 400, 400; with seed 0 (100, 300 -> 250, 250):
    # before 100, 300, 50, 150: 150 ± sqrt(8750) = 94; after 250, 250, 400, 400: 325 ± 75;
    # seed means 200, 100 -> 250, 400
    finished_run(runs / "lamb_seed1", [[50.0, 150.0], [400.0, 400.0]], [[1.0, 1.0], [1.0, 1.0]])
    table_script.collect(runs, results)
    lines = table_script.table(results).splitlines()
    assert lines[5:8] == [
        "| `lamb` | 0 | 3 | 200 ± 100 → 250 ± 0 | yes | 15 ± 5 | 200 (0), 0 (1), 250 (2) | 50 ± 0 → 80 ± 10 "
        "| 0.05 | -1.50 | 2000 | 200 |",
        "| `lamb` | 1 | 3 | 100 ± 50 → 400 ± 0 | yes | 15 ± 5 | 100 (0), 400 (1) | 1 ± 0 → 1 ± 0 | 0.05 | -1.50 | 2000 | 200 |",
        "| `lamb` | all (0, 1) | | 150 ± 94 → 325 ± 75 (150 ± 50 → 325 ± 75) | yes | | | | | | | |"]
    assert not any(line.startswith("| `adamw` | all") for line in lines)  # one finished seed only


def test_the_shipped_arm_gets_a_plot_of_its_rounds(collected, tmp_path):
    _, runs, results = collected
    assert table_script.plot_rounds(results / "hopper", tmp_path / "none.png") is None  # no PLOT_ARMS run yet
    finished_run(runs / "lamb_untimed_seed0", [[1.0, 1.0], [2.0, 2.0]], [[1.0, 1.0], [3.0, 3.0]])
    table_script.collect(runs, results)
    png = table_script.plot_rounds(results / "hopper", tmp_path / "images" / "hopper.png")
    assert png.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert "![hopper: ODT returns by online round](../images/odt-ablation/hopper.png)" in table_script.table(results)


def test_collect_of_a_missing_folder_is_one_line(tmp_path):
    with pytest.raises(SystemExit, match="no such folder"):
        table_script.collect(tmp_path / "nothing", tmp_path / "results")


def test_docs_block_is_in_step_with_the_committed_results():
    assert table_script.main(["--check"]) == 0, "run `python research/odt_ablation_table.py` and commit"


def ablation_commands(tmp_path, seeds, **env):
    """What ``DRY=1 research/odt_finetune_ablation.sh hopper SEEDS lamb_untimed`` would run, run folder by run folder."""
    import os
    import subprocess

    result = subprocess.run(["bash", str(ROOT / "research" / "odt_finetune_ablation.sh"), "hopper", seeds, "lamb_untimed"],
                            env={**os.environ, "DRY": "1", "COMMITTED_RESULTS": str(tmp_path / "committed"), **env},
                            cwd=tmp_path, capture_output=True, text=True, check=True)
    return [line.split("--run-dir ")[1].split()[0] if "--run-dir" in line else "collect"
            for line in result.stdout.splitlines() if "--run-dir" in line or "odt_ablation_table.py collect" in line]


def test_the_ablation_script_does_not_run_again_what_is_collected(tmp_path):
    collected = tmp_path / "committed" / "hopper" / "lamb_untimed_seed0"
    collected.mkdir(parents=True)
    (collected / "config.yaml").write_text("train:\n  optimizer: lamb\n")
    root = "runs/odt_ablation/hopper"
    # each finished arm is collected at once
    assert ablation_commands(tmp_path, "0 1") == [f"{root}/pretrain_lamb_untimed_seed1", f"{root}/lamb_untimed_seed1", "collect"]
    assert ablation_commands(tmp_path, "0") == []
    # a smoke run or another ROOT is never the collected run, nor collected
    assert ablation_commands(tmp_path, "0", SMOKE="1") == [f"{root}/pretrain_lamb_untimed_seed0", f"{root}/lamb_untimed_seed0"]
    assert ablation_commands(tmp_path, "0", ROOT="elsewhere") == ["elsewhere/hopper/pretrain_lamb_untimed_seed0",
                                                                  "elsewhere/hopper/lamb_untimed_seed0"]


def test_failures_are_the_episodes_under_half_the_median_before():
    # before: median 400, so under 200 fails (10 does, 200 does not); after: 150 and 10 fail
    before, after = np.array([10.0, 200.0, 400.0, 400.0, 500.0]), np.array([10.0, 150.0, 420.0, 430.0, 440.0])
    assert table_script.failures(before, after) == (400.0, 420.0, 1, 2)


def test_each_seed_gets_its_median_and_failures_row(collected):
    _, _, results = collected
    lines = table_script.table(results).splitlines()
    at = lines.index("| arm | seed | median return | failed episodes |")
    # adamw seed 1: 200, 200 -> 100, 300 (100 is not under 100); lamb seed 0: 100, 300 -> 250, 250
    assert lines[at + 2:at + 4] == ["| `adamw` | 1 | 200 → 200 | 0 → 0 |", "| `lamb` | 0 | 200 → 250 | 0 → 0 |"]
