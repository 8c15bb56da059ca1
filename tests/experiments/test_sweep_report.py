"""The report's aggregation on hand-made evaluation files, with the expected numbers worked out by hand."""

import json

import matplotlib.image
import numpy as np
import pytest

from seqrl.config import ConfigError
from seqrl.evaluation.rollout import Rollouts, summarize
from seqrl.experiments import make_report
from seqrl.experiments.report import aggregate, distinct_names, eval_curves, load_runs, load_study, loss_curves, loss_keys
from seqrl.experiments.runner import prepare_sweep_dir, run_folder
from seqrl.experiments.spec import expand, load_spec
from seqrl.utils.runs import RunFolderError

HOPPER_RANGE = 3234.3 + 20.272305  # D4RL reference max - min


def write_eval(run_dir, step, by_target, env_id="Hopper-v5", path=None):
    """``by_target``: {target: (returns, lengths)} -> run_dir/eval/step_XXXXXXXX.json as seqrl.api.train writes it
    (or ``path``)."""
    targets = [t for t, (r, _) in by_target.items() for _ in r]
    returns = np.concatenate([np.asarray(r, float) for r, _ in by_target.values()])
    lengths = np.concatenate([np.asarray(n) for _, n in by_target.values()])
    rollouts = Rollouts(returns, lengths, np.zeros(len(returns), bool), np.asarray(targets, float),
                        list(range(len(returns))), int(lengths.sum()), 1.0)
    result = summarize(env_id, rollouts)
    result.extra["step"] = step
    result.save(path or run_dir / "eval" / f"step_{step:08d}.json")


def write_losses(run_dir, losses):
    with open(run_dir / "metrics.jsonl", "w") as f:
        for step, loss in losses.items():
            f.write(json.dumps({"step": step, "kind": "train", "loss": loss, "action_loss": loss}) + "\n")
            f.write(json.dumps({"step": step, "kind": "eval", "return_mean": 0.0}) + "\n")


@pytest.fixture
def synthetic_sweep(tmp_path):
    """Setting A: 3 seeds, evaluated at steps 5 and 10. Setting B: seeds 0 and 1; seed 2 failed before evaluating."""
    spec = load_spec({"name": "synthetic", "description": "Hand-made results.", "budget": "none",
                      "base": {"data": {"dataset": "x.hdf5"}}, "settings": [{"name": "A"}, {"name": "B"}], "seeds": 3})
    plans = expand(spec)
    prepare_sweep_dir(spec, plans, tmp_path)
    runs = {plan.name: run_folder(tmp_path, plan) for plan in plans}
    a_final = [([90, 110], [100, 200]), ([190, 210], [300, 300]), ([300, 300], [450, 450])]
    for seed, (returns, lengths) in enumerate(a_final):
        run_dir = runs[f"A/seed={seed}"]
        write_eval(run_dir, 5, {3600: ([10.0 * (seed + 1)] * 2, [10, 10]), 1800: ([5, 5], [10, 10])})
        write_eval(run_dir, 10, {3600: (returns, lengths), 1800: ([50, 50], [20, 20])})
        write_losses(run_dir, {5: [1.0, 3.0, 2.0][seed], 10: [0.5, 1.5, 1.0][seed]})
        (run_dir / "done.json").write_text("{}")
    for seed, value in enumerate([1000, 2000]):
        write_eval(runs[f"B/seed={seed}"], 10, {3600: ([value, value], [1000, 1000]), 1800: ([value / 2] * 2, [1000, 1000])})
        (runs[f"B/seed={seed}"] / "done.json").write_text("{}")
    (runs["B/seed=2"] / "failed.json").write_text(json.dumps({"error": "RuntimeError: out of memory"}))
    return tmp_path


def test_final_rows_are_mean_and_std_across_seeds(synthetic_sweep):
    rows = aggregate(load_study(synthetic_sweep))
    assert [(r.setting, r.target) for r in rows] == [("A", 3600.0), ("A", 1800.0), ("B", 3600.0), ("B", 1800.0)]
    a = rows[0]
    # seed means 100, 200, 300: mean 200, population std sqrt((100^2 + 0 + 100^2) / 3)
    assert (a.seeds, a.episodes, a.steps) == (3, 6, (10,))
    assert a.return_mean == pytest.approx(200.0) and a.return_std == pytest.approx(81.6496581)
    # seed mean lengths 150, 300, 450
    assert a.length_mean == pytest.approx(300.0) and a.length_std == pytest.approx(122.4744871)
    # the normalized score is linear in the return
    assert a.normalized_mean == pytest.approx(100 * (200 + 20.272305) / HOPPER_RANGE)
    assert a.normalized_std == pytest.approx(100 * 81.6496581 / HOPPER_RANGE)
    # pooled episodes 90 110 190 210 300 300: mean 200, std sqrt(40400 / 6)
    assert a.episode_std == pytest.approx(82.0568908) and a.cv == pytest.approx(82.0568908 / 200)
    assert (rows[1].return_mean, rows[1].return_std, rows[1].cv) == (50.0, 0.0, 0.0)
    b = rows[2]  # the failed seed has no evaluation and does not count
    assert (b.seeds, b.episodes, b.return_mean, b.return_std) == (2, 4, 1500.0, 500.0)


def test_curves_over_steps_and_losses(synthetic_sweep):
    study = load_study(synthetic_sweep)
    curve = eval_curves(study)[("Hopper-v5", 3600.0)]["A"]
    assert curve.steps.tolist() == [5, 10] and curve.seeds.tolist() == [3, 3]
    assert curve.mean == pytest.approx([20.0, 200.0]) and curve.std == pytest.approx([8.1649658, 81.6496581])
    assert list(eval_curves(study)[("Hopper-v5", 3600.0)]) == ["A", "B"]
    loss = loss_curves(study)["A"]
    assert loss.steps.tolist() == [5, 10]
    assert loss.mean == pytest.approx([2.0, 1.0]) and loss.std == pytest.approx([0.8164966, 0.4082483])
    assert "B" not in loss_curves(study) and loss_keys(study) == ["loss"]


def test_markdown_tables_and_plots(synthetic_sweep):
    report = make_report(synthetic_sweep)
    md = report.markdown
    assert md.startswith("# Study: synthetic\n\nHand-made results.")
    assert "| A | Hopper-v5 | 3600 | 10 | 3 | 6 | 200.0 ± 81.6 | 300.0 ± 122.5 | 6.8 ± 2.5 |" in md
    assert "| B | Hopper-v5 | 1800 | 10 | 2 | 4 | 750.0 ± 250.0 | 1000.0 ± 0.0 |" in md
    assert "| A | Hopper-v5 | 3600 | 6 | 200.0 | 82.1 | 0.410 | 90.0 | 200.0 | 300.0 |" in md
    assert "Runs: 6 (5 done, 1 failed)" in md and "- `B/seed=2`: RuntimeError: out of memory" in md
    assert report.path == synthetic_sweep / "report" / "report.md" and report.path.read_text() == md
    assert len(report.plots) == 4
    for plot in report.plots:
        assert f"]({plot.name})" in md
        assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert matplotlib.image.imread(plot).ndim == 3


def test_a_sweep_without_results_reports_so(tmp_path):
    spec = load_spec({"name": "empty", "base": {"data": {"dataset": "x.hdf5"}}})
    prepare_sweep_dir(spec, expand(spec), tmp_path)
    report = make_report(tmp_path)
    assert report.rows == [] and report.plots == [] and "No run has an evaluation yet." in report.markdown


def test_not_a_sweep_folder(tmp_path):
    with pytest.raises(ConfigError, match="not a sweep folder"):
        load_study(tmp_path)
    with pytest.raises(ConfigError, match=f"^{tmp_path}: neither a sweep folder .* nor a run folder"):
        make_report(tmp_path)


def write_run(run_dir, seed, finals, finished):
    """A run folder as seqrl train writes it: config, losses, evaluations at steps 5 and 10."""
    run_dir.mkdir(parents=True)
    (run_dir / "config.yaml").write_text(f"data:\n  dataset: x.hdf5\ntrain:\n  seed: {seed}\n  steps: 10\n")
    write_losses(run_dir, {5: 2.0, 10: 1.0})
    write_eval(run_dir, 5, {3600: ([1.0, 3.0], [10, 10])})
    write_eval(run_dir, 10, {3600: (finals, [20, 40])})
    if finished:
        (run_dir / "model").mkdir()
        (run_dir / "model" / "model.json").write_text("{}")
    return run_dir


def test_run_folders_are_each_a_setting(tmp_path):
    a = write_run(tmp_path / "a" / "seed=0", 3, [100.0, 300.0], finished=True)
    b = write_run(tmp_path / "b" / "seed=0", 0, [50.0, 50.0], finished=False)
    with open(b / "metrics.jsonl", "a") as f:
        f.write('{"step": 15, "kind": "tr')  # a row being written by the running training
    study = load_runs([a, b])
    assert study.settings == ["a/seed=0", "b/seed=0"] and [r.seed for r in study.runs] == [3, 0]
    assert [r.status for r in study.runs] == ["done", "incomplete"]
    assert [row["step"] for row in study.runs[1].train_rows] == [5, 10]
    report = make_report([a, b], tmp_path / "report")
    md = report.markdown
    # one seed each: the mean alone (no spread across seeds), the episodes' spread in the variance table
    assert "| a/seed=0 | Hopper-v5 | 3600 | 10 | 1 | 2 | 200.0 | 30.0 |" in md
    assert "| b/seed=0 | Hopper-v5 | 3600 | 10 | 1 | 2 | 50.0 | 30.0 |" in md
    assert "| a/seed=0 | Hopper-v5 | 3600 | 2 | 200.0 | 100.0 | 0.500 |" in md
    assert "Runs: 2 (1 done, 1 incomplete)" in md and len(report.plots) == 4
    assert eval_curves(study)[("Hopper-v5", 3600.0)]["a/seed=0"].mean == pytest.approx([2.0, 200.0])


def test_one_run_folder_is_reported_into_it(tmp_path):
    from seqrl.utils.runs import DT_RUN_NAMES, check_run_dir

    run = write_run(tmp_path / "run", 0, [10.0, 20.0], finished=False)
    report = make_report(run)
    assert report.path == run / "report" / "report.md" and report.study.settings == ["run"]
    check_run_dir(run, DT_RUN_NAMES, resume=True, markers=("config.yaml",))  # the report leaves it resumable


def test_run_folder_report_errors(tmp_path):
    a = write_run(tmp_path / "a", 0, [1.0, 2.0], finished=True)
    b = write_run(tmp_path / "b", 0, [1.0, 2.0], finished=True)
    with pytest.raises(ConfigError, match="several run folders: name the report's folder with --output-dir"):
        make_report([a, b])
    spec = load_spec({"name": "s", "base": {"data": {"dataset": "x.hdf5"}}})
    prepare_sweep_dir(spec, expand(spec), tmp_path / "sweep")
    with pytest.raises(ConfigError, match="a sweep folder is reported on its own"):
        make_report([a, tmp_path / "sweep"], tmp_path / "out")
    with open(b / "metrics.jsonl", "a") as f:
        f.write("not json\n{}\n")
    with pytest.raises(RunFolderError, match=f"^{b / 'metrics.jsonl'}: line 5 is not JSON"):
        make_report(b)
    assert not (b / "report").exists()  # nothing written


def test_distinct_names_are_the_shortest_tails_that_differ(tmp_path):
    assert distinct_names([tmp_path / "x" / "a", tmp_path / "y" / "b"]) == ["a", "b"]
    assert distinct_names([tmp_path / "a" / "seed=0", tmp_path / "b" / "seed=0"]) == ["a/seed=0", "b/seed=0"]
    with pytest.raises(ConfigError, match="the same run folder is given twice"):
        distinct_names([tmp_path / "a", tmp_path / "a"])


def test_a_sweeps_run_folders_away_from_it_are_grouped_by_setting_again(tmp_path, synthetic_sweep):
    # research/results/campaign/ keeps a sweep's runs as SETTING/seed=N with their run.json, without sweep.json
    import shutil

    kept = tmp_path / "kept"
    for run in ("A/seed=0", "A/seed=1", "A/seed=2", "B/seed=0", "B/seed=1"):
        shutil.copytree(synthetic_sweep / "runs" / run, kept / run)
        (kept / run / "config.yaml").write_text("data:\n  dataset: x.hdf5\ntrain:\n  seed: 7\neval:\n  target_returns: null\n")
    from_sweep = {(r.setting, r.seeds, r.return_mean) for r in aggregate(load_study(synthetic_sweep))}
    report = make_report(kept, tmp_path / "report")
    study = report.study
    assert study.name == "kept" and study.settings == ["A", "B"]
    assert [(r.name, r.seed) for r in study.runs] == [("A/seed=0", 0), ("A/seed=1", 1), ("A/seed=2", 2),
                                                      ("B/seed=0", 0), ("B/seed=1", 1)]
    assert {(r.setting, r.seeds, r.return_mean) for r in report.rows} == from_sweep  # as the sweep's own report
    # no targets in the config: the environment's defaults, as the evaluations show them
    assert "| `eval.target_returns` | null (the environment's defaults: 3600, 1800) |" in report.markdown
    # given one by one, the same; a run folder without run.json is still its own setting
    other = write_run(tmp_path / "other", 3, [1.0, 2.0], finished=True)
    study = load_runs([kept / "B/seed=1", kept / "A/seed=0", kept / "B/seed=0", other])
    assert study.settings == ["B", "A", "other"] and [r.seed for r in study.runs] == [1, 0, 0, 3]
    with pytest.raises(ConfigError, match="the same run folder is given twice"):
        load_runs([kept / "A/seed=0", kept / "A" / ".." / "A" / "seed=0"])


def test_a_folder_with_no_run_folders_below_it_is_refused(tmp_path):
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    with pytest.raises(ConfigError, match="nor a folder of run folders"):
        make_report(tmp_path / "empty", tmp_path / "report")
    assert not (tmp_path / "report").exists()


def test_evaluations_in_other_env_versions_are_rows_of_their_own(tmp_path):
    # a sweep's also_evaluate writes the final model's evaluation in Hopper-v4 to eval_envs/
    run = write_run(tmp_path / "run", 0, [100.0, 300.0], finished=True)
    write_eval(run, 10, {3600: ([80.0, 120.0], [30, 50])}, "Hopper-v4", run / "eval_envs" / "Hopper-v4.json")
    (run / "eval_envs" / "Walker2d-v4.json").write_text(json.dumps({"env_id": "Walker2d-v4", "skipped": "no such env"}))
    md = make_report(run).markdown
    assert "| run | Hopper-v5 | 3600 | 10 | 1 | 2 | 200.0 | 30.0 |" in md
    assert "| run | Hopper-v4 | 3600 | 10 | 1 | 2 | 100.0 | 40.0 |" in md
    assert "Walker2d-v4" not in md  # a skipped evaluation has no episodes to report
