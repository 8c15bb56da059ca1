"""Running sweeps locally: parallel runs, skip on re-run, failure isolation, and the report of a real sweep."""

import datetime
import json
import os
import socket

import matplotlib.image
import pytest

from seqrl.config import ConfigError
from seqrl.experiments import make_report, run_sweep
from seqrl.experiments.runner import _dry_run_outcome, outcome_from_markers, run_folder, sweep_lock
from seqrl.experiments.spec import expand, load_spec
from tests.conftest import TINY_MODEL, write_d4rl_file

TINY_RUN = [*TINY_MODEL, "train.steps=10", "train.num_threads=1"]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def hopper_file(tmp_path_factory, hopper_arrays):
    path = tmp_path_factory.mktemp("data") / "hopper-random-tiny.hdf5"
    write_d4rl_file(path, hopper_arrays)
    return path


def tiny_spec(dataset, **extra):
    return {
        "name": "tiny",
        "description": "Context length on a tiny random Hopper dataset.",
        "base": {"data": {"dataset": str(dataset)}},
        "overrides": TINY_RUN,
        "evaluation": {"every": 5, "target_returns": [500, 250], "episodes": 2},
        **extra,
    }


@pytest.fixture(scope="module")
def finished_sweep(tmp_path_factory, hopper_file):
    """2 settings x 2 seeds, 2 at a time."""
    sweep_dir = tmp_path_factory.mktemp("sweep")
    spec = tiny_spec(hopper_file, grid={"model.context_length": [4, 5]}, seeds=[0, 1])
    result = run_sweep(spec, sweep_dir, workers=2, log=None)
    return spec, sweep_dir, result


def test_every_run_finishes_in_its_own_folder(finished_sweep):
    spec, sweep_dir, result = finished_sweep
    assert [o.status for o in result.outcomes] == ["done"] * 4, result.table()
    plans = expand(load_spec(spec))
    for plan in plans:
        run_dir = run_folder(sweep_dir, plan)
        done = json.loads((run_dir / "done.json").read_text())
        assert done["config_sha256"] == plan.config_sha256
        assert done["versions"]["mujoco"] and done["versions"]["torch"].startswith("2.")  # what the result depends on
        assert sorted(p.name for p in (run_dir / "eval").glob("step_*.json")) == ["step_00000005.json", "step_00000010.json"]
        config_text = (run_dir / "config.yaml").read_text()
        assert f"context_length: {plan.config['model']['context_length']}" in config_text
        assert f"seed: {plan.seed}" in config_text
    manifest = json.loads((sweep_dir / "sweep.json").read_text())
    assert [s["name"] for s in manifest["settings"]] == ["context_length=4", "context_length=5"]
    assert [r["dir"] for r in manifest["runs"]][:2] == ["runs/context_length=4/seed=0", "runs/context_length=4/seed=1"]
    # seeds differ, so their training differs
    losses = [json.loads((sweep_dir / r["dir"] / "metrics.jsonl").read_text().splitlines()[0])["loss"]
              for r in manifest["runs"][:2]]
    assert losses[0] != losses[1]


def test_rerun_skips_finished_runs(finished_sweep):
    spec, sweep_dir, _ = finished_sweep
    done_files = sorted(sweep_dir.glob("runs/*/*/done.json"))
    before = [p.stat().st_mtime_ns for p in done_files]
    result = run_sweep(spec, sweep_dir, workers=2, log=None)
    assert [o.status for o in result.outcomes] == ["skipped"] * 4
    assert [p.stat().st_mtime_ns for p in done_files] == before
    dry = run_sweep(spec, sweep_dir, dry_run=True, log=None)
    assert [o.status for o in dry.outcomes] == ["done"] * 4


def test_report_of_a_real_sweep(finished_sweep, tmp_path):
    _, sweep_dir, _ = finished_sweep
    report = make_report(sweep_dir, tmp_path / "report")
    assert [(r.setting, r.target, r.seeds, r.episodes, r.steps) for r in report.rows] == [
        ("context_length=4", 500.0, 2, 4, (10,)), ("context_length=4", 250.0, 2, 4, (10,)),
        ("context_length=5", 500.0, 2, 4, (10,)), ("context_length=5", 250.0, 2, 4, (10,)),
    ]
    assert (tmp_path / "report" / "report.md").read_text() == report.markdown
    assert "| context_length=5 | Hopper-v5 | 250 | 10 | 2 | 4 |" in report.markdown
    assert sorted(p.name for p in report.plots) == ["eval_return.png", "return_conditioning.png",
                                                    "return_distribution.png", "train_loss.png"]
    for plot in report.plots:
        assert plot.read_bytes()[:8] == PNG_SIGNATURE
        height, width, _ = matplotlib.image.imread(plot).shape
        assert height > 300 and width > 300


def test_a_failing_run_is_recorded_and_the_others_complete(tmp_path, hopper_file):
    spec = tiny_spec(hopper_file, settings=[
        {"name": "broken", "data.dataset": str(tmp_path / "nowhere.hdf5")},
        {"name": "good"},
    ])
    result = run_sweep(spec, tmp_path / "sweep", workers=2, log=None)
    assert {o.name: o.status for o in result.outcomes} == {"broken/seed=0": "failed", "good/seed=0": "done"}
    failed = json.loads((tmp_path / "sweep/runs/broken/seed=0/failed.json").read_text())
    assert failed["error"] == f"DatasetError: {tmp_path / 'nowhere.hdf5'}: no such file"
    assert "Traceback" in failed["traceback"]
    assert not (tmp_path / "sweep/runs/broken/seed=0/done.json").exists()
    assert (tmp_path / "sweep/runs/good/seed=0/model/model.safetensors").exists()
    assert "DatasetError" in (tmp_path / "sweep/runs/broken/seed=0/log.txt").read_text()
    report = make_report(tmp_path / "sweep")
    assert [r.setting for r in report.rows] == ["good", "good"]
    assert f"- `broken/seed=0`: DatasetError: {tmp_path / 'nowhere.hdf5'}: no such file" in report.markdown


def test_a_worker_that_dies_without_a_word_is_recorded_as_failed(tmp_path):
    outcome = outcome_from_markers(tmp_path, "x/seed=0", {"train": {"steps": 1}}, 1.0, "was killed by SIGKILL")
    assert outcome.status == "failed" and outcome.error == "the worker was killed by SIGKILL before recording a result"
    assert json.loads((tmp_path / "failed.json").read_text())["error"] == outcome.error


def test_a_finished_run_of_another_config_is_not_skipped_silently(tmp_path):
    spec = {"base": {"data": {"dataset": "x.hdf5"}}}
    [plan] = expand(load_spec(spec))
    run_dir = run_folder(tmp_path, plan)
    run_dir.mkdir(parents=True)
    (run_dir / "done.json").write_text(json.dumps({"config_sha256": "something else"}))
    result = run_sweep(spec, tmp_path, log=None)
    assert result.outcomes[0].status == "failed" and "a different config" in result.outcomes[0].error


def test_sweeps_of_one_study_share_a_folder_and_another_study_is_refused(tmp_path):
    lock = tmp_path / ".lock"
    holders = lambda: [h["pid"] for h in json.loads(lock.read_text())["holders"]]  # noqa: E731
    with sweep_lock(tmp_path, "study-a"):
        with sweep_lock(tmp_path, "study-a"):  # a second terminal, same spec
            assert holders() == [os.getpid(), os.getpid()]
            with pytest.raises(ConfigError, match="another seqrl sweep .* is running another study in this folder"):
                with sweep_lock(tmp_path, "study-b"):
                    pass
        assert holders() == [os.getpid()]
    assert not lock.exists()
    # a holder that is gone is dropped, whichever study it ran, and the old one-holder file too
    gone = {"pid": 2**22 + 12345, "host": socket.gethostname()}
    for left in ({"study": "study-b", "holders": [gone]}, gone):
        lock.write_text(json.dumps(left))
        with sweep_lock(tmp_path, "study-a"):
            assert holders() == [os.getpid()]
        assert not lock.exists()


def hold_in_thread(run_dir, release_when):
    """Hold ``run_dir``'s run lock, as another sweep's worker would, until ``release_when()``."""
    import fcntl
    import threading
    import time

    from seqrl.utils.runs import LOCK_NAME

    run_dir.mkdir(parents=True, exist_ok=True)
    lock = open(run_dir / LOCK_NAME, "w")
    fcntl.flock(lock, fcntl.LOCK_EX)

    def wait_then_release():
        while not release_when():
            time.sleep(0.05)
        lock.close()

    thread = threading.Thread(target=wait_then_release, daemon=True)
    thread.start()
    return thread


def test_a_run_another_sweep_holds_is_passed_over_and_left_alone(tmp_path, hopper_file):
    spec = tiny_spec(hopper_file, grid={"model.context_length": [4, 5]})
    first, second = (run_folder(tmp_path, plan) for plan in expand(load_spec(spec)))
    released = []
    hold_in_thread(first, lambda: bool(released))
    lines = []
    result = run_sweep(spec, tmp_path, workers=1, log=lines.append)
    released.append(True)
    assert [(o.name, o.status) for o in result.outcomes] == [("context_length=4/seed=0", "busy"),
                                                             ("context_length=5/seed=0", "done")]
    assert result.failed == [] and "pass    context_length=4/seed=0: run by another seqrl sweep in this folder (looked at again at the end)" in lines
    assert sorted(p.name for p in first.iterdir()) == [".seqrl.lock", "run.json"]  # no failed.json, no log
    assert (second / "done.json").exists()


def test_a_run_its_sweep_left_unfinished_is_taken_over_at_the_end(tmp_path, hopper_file):
    """The other sweep was killed while this one trained its own runs: the run it held is trained here."""
    spec = tiny_spec(hopper_file, grid={"model.context_length": [4, 5]})
    first, second = (run_folder(tmp_path, plan) for plan in expand(load_spec(spec)))
    hold_in_thread(first, lambda: (second / "config.yaml").exists())
    lines = []
    result = run_sweep(spec, tmp_path, workers=1, log=lines.append)
    assert [o.status for o in result.outcomes] == ["done", "done"]
    assert [line for line in lines if line.startswith(("start", "pass"))] == [
        "pass    context_length=4/seed=0: run by another seqrl sweep in this folder (looked at again at the end)",
        "start   context_length=5/seed=0", "start   context_length=4/seed=0"]


def test_two_sweeps_started_together_train_each_run_once(tmp_path, hopper_file):
    import subprocess
    import sys

    import yaml

    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(tiny_spec(hopper_file, grid={"model.context_length": [4, 5]}, seeds=[0, 1])))
    command = [sys.executable, "-m", "seqrl.cli", "sweep", str(spec), "--sweep-dir", str(tmp_path / "sweep"),
               "--workers", "1"]
    sweeps = [subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(2)]
    outputs = [sweep.communicate(timeout=600)[0] for sweep in sweeps]
    assert [sweep.returncode for sweep in sweeps] == [0, 0], outputs
    runs = sorted((tmp_path / "sweep/runs").glob("*/seed=*"))
    assert len(runs) == 4
    for run in runs:
        assert (run / "done.json").exists() and not (run / "failed.json").exists()
        assert (run / "log.txt").read_text().count(": started") == 1, run  # trained by one of the two
    trained = [output.count("] done") for output in outputs]
    assert sum(trained) == 4, outputs
    assert not (tmp_path / "sweep/.lock").exists()


def test_a_run_makes_its_missing_dataset_first_and_a_dataset_it_cannot_make_fails_it(tmp_path, monkeypatch):
    """The campaign's runs make their datasets as they start (a wiped machine trains its first run
    without waiting for every dataset of the spec); a dataset that cannot be made is that run's failure."""
    from seqrl.collection import datasets
    from seqrl.data.dataset import DatasetError
    from seqrl.data.formats import load_dataset
    from seqrl.experiments.runner import execute_run, payload_for

    monkeypatch.setattr(datasets, "standard_transitions", lambda name: 300)
    plan = expand(load_spec(tiny_spec("hopper-medium-v5")))[0]
    result = execute_run(payload_for(tmp_path / "sweep", plan, threads=1, options={"make_dataset": True}))
    assert result["status"] == "done", result
    log = (run_folder(tmp_path / "sweep", plan) / "log.txt").read_text()
    assert "making hopper-medium-v5 (300 transitions) first" in log
    assert load_dataset("hopper-medium-v5").num_transitions == 300

    def cannot(name, **kwargs):
        raise DatasetError(f"{name}: no behaviour policy for Walker2d-v5")

    monkeypatch.setattr(datasets, "make_dataset", cannot)
    plan = expand(load_spec(tiny_spec("walker2d-expert-v5")))[0]
    result = execute_run(payload_for(tmp_path / "other", plan, threads=1, options={"make_dataset": True}))
    assert (result["status"], result["error"]) == ("failed", "DatasetError: walker2d-expert-v5: no behaviour policy for Walker2d-v5")
    assert json.loads((run_folder(tmp_path / "other", plan) / "failed.json").read_text())["error"] == result["error"]


def test_dry_run_shows_a_running_runs_step_and_which_runs_make_their_dataset_first(tmp_path):
    import fcntl

    from seqrl.utils.runs import LOCK_NAME

    spec = tiny_spec("hopper-medium-v5", settings=[{"name": "made"}, {"name": "file", "data.dataset": str(tmp_path / "none.hdf5")}])
    plans = expand(load_spec(spec))
    busy = run_folder(tmp_path / "sweep", plans[0])
    busy.mkdir(parents=True)
    (busy / "metrics.jsonl").write_text("\n".join(json.dumps(row) for row in [
        {"step": 100, "kind": "train", "loss": 1.0, "steps_per_s": 0.05}, {"step": 150, "kind": "train", "loss": 0.7, "steps_per_s": 0.03},
        {"step": 200, "kind": "train", "loss": 0.5, "steps_per_s": 0.1},
        {"step": 200, "kind": "eval"}]) + "\n")
    outcomes = lambda **kw: {o.name: (o.status, o.error) for o in run_sweep(spec, tmp_path / "sweep", dry_run=True, log=None, **kw).outcomes}  # noqa: E731
    assert outcomes(make_datasets=True) == {"made/seed=0": ("pending", "makes hopper-medium-v5 first"),
                                            "file/seed=0": ("no dataset", f"{tmp_path / 'none.hdf5'} is missing")}
    assert outcomes()["made/seed=0"] == ("no dataset", "hopper-medium-v5 is missing")
    assert list(run_sweep(spec, tmp_path / "sweep", dry_run=True, log=None, make_datasets=True).missing_datasets) == [
        str(tmp_path / "none.hdf5")]  # the one no run makes
    with open(busy / LOCK_NAME, "w") as lock:  # a worker training it
        fcntl.flock(lock, fcntl.LOCK_EX)
        assert outcomes(make_datasets=True)["made/seed=0"] == ("running", "at step 200 of 10")  # past its steps: no time left
        plans[0].config["train"]["steps"] = 500  # 300 steps to go at 0.05 steps/s, the median of its rows' paces
        assert _dry_run_outcome(tmp_path / "sweep", plans[0]).error == (
            "at step 200 of 500, about 100 min of training left at 0.05 steps/s")
    assert outcomes(make_datasets=True)["made/seed=0"][0] == "pending"  # it stopped


def test_each_run_is_evaluated_in_the_other_version_as_it_finishes(tmp_path, hopper_file):
    """also_evaluate runs in the worker, right after training: a run folder that does not survive
    until the sweep's end (a wiped machine) has its v4 evaluation already (before, the evaluations
    waited for the whole sweep, and a lost folder meant training the run again)."""
    spec = tiny_spec(hopper_file, grid={"model.context_length": [4, 5]}, also_evaluate=[{"env_version": 4}])
    result = run_sweep(spec, tmp_path / "sweep", workers=1, log=None)
    assert [o.status for o in result.outcomes] == ["done", "done"] and result.extra_failed == []
    first, second = (run_folder(tmp_path / "sweep", plan) for plan in expand(load_spec(spec)))
    v4 = json.loads((first / "eval_envs/Hopper-v4.json").read_text())
    assert (v4["env_id"], v4["trained_env_id"], v4["step"], len(v4["episodes"])) == ("Hopper-v4", "Hopper-v5", 10, 4)
    assert "--- evaluated in Hopper-v4: Hopper-v4.json" in (first / "log.txt").read_text()
    # written before the second run started (its config is the first file it writes)
    assert (first / "eval_envs/Hopper-v4.json").stat().st_mtime_ns < (second / "config.yaml").stat().st_mtime_ns
    # a finished run without it (the file lost) is caught up on the next start, before any run
    (second / "eval_envs/Hopper-v4.json").unlink()
    lines = []
    run_sweep(spec, tmp_path / "sweep", workers=1, log=lines.append)
    assert (second / "eval_envs/Hopper-v4.json").exists()
    assert lines[0] == "tiny: 1 evaluations in other environment versions"


def test_an_evaluation_another_sweep_took_since_it_was_listed_is_passed_over(tmp_path, hopper_file, monkeypatch):
    """Two sweeps started together list the same pending also_evaluate evaluation: the one that
    holds the run's lock evaluates it, the other passes (before, both evaluated it)."""
    from seqrl.experiments import runner
    from seqrl.experiments.other_envs import extra_evaluations

    spec = tiny_spec(hopper_file, also_evaluate=[{"env_version": 4}])
    assert [o.status for o in run_sweep(spec, tmp_path, workers=1, log=None).outcomes] == ["done"]
    [plan] = expand(load_spec(spec))
    run_dir = run_folder(tmp_path, plan)
    [job] = extra_evaluations([{"env_version": 4}], plan.config, run_dir)
    written = job.path.read_bytes()
    assert runner.evaluate_held(job) == runner.EVALUATED_ELSEWHERE  # written meanwhile: not evaluated again
    assert job.path.read_bytes() == written
    job.path.unlink()
    monkeypatch.setattr(runner, "_busy", lambda run_dir: False)  # listed before the other sweep took the run
    released = []
    hold_in_thread(run_dir, lambda: bool(released))
    lines = []
    errors = runner.run_extra_evaluations(load_spec(spec), [plan], tmp_path, 1, lines.append)
    released.append(True)
    assert errors == [] and not job.path.exists()
    assert lines[-1] == f"pass    {run_dir.relative_to(tmp_path)} in Hopper-v4: evaluated by another seqrl sweep in this folder"


def test_a_finished_run_without_evaluations_is_not_evaluated_elsewhere_and_the_worker_goes_on(tmp_path, capsys):
    from seqrl.experiments.runner import _evaluate_elsewhere_now

    (tmp_path / "run").mkdir()
    _evaluate_elsewhere_now({"also_evaluate": [{"env_version": 4}], "config": {"train": {"precision": "fp32"}}}, tmp_path / "run")
    assert "--- no evaluation in other environment versions: " in capsys.readouterr().out
    assert not (tmp_path / "run" / "eval_envs").exists()


def test_a_finished_runs_run_json_outlives_a_change_of_an_execution_key(tmp_path, hopper_file):
    """run.json says what ran: started again with another checkpoint interval (an execution key),
    the sweep skips the finished run and leaves its run.json (and so the hash that done.json has)."""
    spec = tiny_spec(hopper_file)
    assert [o.status for o in run_sweep(spec, tmp_path, log=None).outcomes] == ["done"]
    run_dir = run_folder(tmp_path, expand(load_spec(spec))[0])
    before = (run_dir / "run.json").read_text()
    again = run_sweep(spec, tmp_path, log=None, overrides=["train.checkpoint_every=7"])
    assert [o.status for o in again.outcomes] == ["skipped"]
    assert (run_dir / "run.json").read_text() == before
    assert json.loads(before)["config_sha256"] == json.loads((run_dir / "done.json").read_text())["config_sha256"]


def test_a_run_finished_before_an_execution_key_changed_counts_as_finished_for_the_time_estimates(tmp_path, hopper_file):
    """--finish-by's estimates read the sweep's finished runs: one finished before the plan's hash
    changed (another checkpoint interval, or a setting added since) is still one of them."""
    from seqrl.experiments.runner import finished_runs

    spec = tiny_spec(hopper_file)
    run_sweep(spec, tmp_path, log=None)
    [plan] = expand(load_spec(spec, ["train.checkpoint_every=7"]))
    assert [folder for _, folder in finished_runs([plan], tmp_path)] == [run_folder(tmp_path, plan)]


def test_runs_picks_the_runs_by_pattern_and_the_sweep_shares_its_folder_with_the_whole_specs(tmp_path, hopper_file, capsys):
    """`seqrl sweep --runs GLOB` trains only the matching runs, while a sweep of the whole spec
    holds the folder (the same study: the spec's runs and configs, not the runs picked)."""
    import yaml

    from seqrl.cli import main
    from seqrl.experiments.runner import study_key

    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(tiny_spec(hopper_file, grid={"model.context_length": [4, 5]}, seeds=[0, 1])))
    sweep_dir = tmp_path / "sweep"
    with sweep_lock(sweep_dir, study_key(expand(load_spec(spec)))):  # the whole spec's sweep, in another terminal
        assert main(["sweep", str(spec), "--sweep-dir", str(sweep_dir), "--workers", "1",
                     "--runs", "context_length=5/*", "--runs", "*=4/seed=1"]) == 0
    finished = sorted(str(p.parent.relative_to(sweep_dir / "runs")) for p in sweep_dir.glob("runs/*/seed=*/done.json"))
    assert finished == ["context_length=4/seed=1", "context_length=5/seed=0", "context_length=5/seed=1"]
    assert "tiny: 3 of its 4 runs match --runs context_length=5/* *=4/seed=1" in capsys.readouterr().out
    assert len(json.loads((sweep_dir / "sweep.json").read_text())["runs"]) == 4  # the manifest is the whole spec's

    assert main(["sweep", str(spec), "--sweep-dir", str(sweep_dir), "--runs", "context_length=6*"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == ("seqrl: error: --runs context_length=6*: matches no run of this sweep "
                           "(its runs: context_length=4/seed=0, context_length=4/seed=1, context_length=5/seed=0, ...)")
    assert not (sweep_dir / "runs/context_length=4/seed=0/done.json").exists()


def test_finish_by_starts_the_runs_that_fit_first_and_then_the_others(tmp_path, hopper_file, capsys, monkeypatch):
    """`seqrl sweep --finish-by`: an hour before it, a run whose setting's finished run took two
    hours waits while one of a setting that took seconds trains; then it trains too (a run that
    may resume beats an idle core). The estimate reads the finished runs' metrics, at the pace
    this machine trains each config (here K = 4's as its finished run did, K = 5's unmeasured)."""
    import yaml

    import seqrl.setup
    from seqrl.cli import main

    monkeypatch.setattr(seqrl.setup, "measure_train_rate",
                        lambda config: 10 / 7200 if config.model.context_length == 4 else None)

    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(tiny_spec(hopper_file, grid={"model.context_length": [4, 5]}, seeds=[0, 1])))
    sweep_dir = tmp_path / "sweep"
    assert main(["sweep", str(spec), "--sweep-dir", str(sweep_dir), "--workers", "1", "--runs", "*/seed=0"]) == 0
    slow = sweep_dir / "runs/context_length=4/seed=0/metrics.jsonl"
    slow.write_text(json.dumps({"kind": "train", "step": 10, "steps_per_s": 10 / 7200}) + "\n")
    capsys.readouterr()
    finish_by = (datetime.datetime.now() + datetime.timedelta(hours=1)).strftime("%Y-%m-%dT%H:%M")
    assert main(["sweep", str(spec), "--sweep-dir", str(sweep_dir), "--workers", "1", "--finish-by", finish_by]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith(("start", "defer", "tiny: the"))]
    assert lines[0].startswith("defer   context_length=4/seed=1: expected to take 120 min at the 0.00139 steps/s it "
                               "trains at here, ")
    assert lines[1:] == ["start   context_length=5/seed=1", "tiny: the 1 deferred runs now", "start   context_length=4/seed=1"]
    assert (sweep_dir / "runs/context_length=4/seed=1/done.json").exists()
    assert main(["sweep", str(spec), "--backend", "ray", "--finish-by", "12:00", "--sweep-dir", str(sweep_dir)]) == 2
    assert "--finish-by needs --backend local" in capsys.readouterr().err


def test_a_deferred_run_is_not_started(tmp_path):
    from seqrl.experiments.runner import run_local

    plans = expand(load_spec(tiny_spec("hopper-medium-v5", grid={"model.context_length": [4, 5]})))
    lines = []
    outcomes = run_local(tmp_path / "sweep", plans, 1, lines.append, {}, None, defer=lambda plan: "not now")
    assert [(o.name, o.status, o.error) for o in outcomes] == [(p.name, "deferred", "not now") for p in plans]
    assert lines == [f"defer   {p.name}: not now" for p in plans]
    assert not (tmp_path / "sweep").exists()


def test_a_run_another_job_finished_with_other_execution_keys_is_not_trained_again(tmp_path, hopper_file):
    """Two campaign jobs share a sweep folder, one with another thread count (an execution key):
    a run the other job finished meanwhile is skipped by this one's worker, not trained again or
    marked failed."""
    from seqrl.experiments.runner import execute_run, payload_for

    spec = tiny_spec(hopper_file)
    assert [o.status for o in run_sweep(spec, tmp_path, log=None).outcomes] == ["done"]
    [plan] = expand(load_spec(spec, ["train.num_threads=2"]))
    run_dir = run_folder(tmp_path, plan)
    done_before = (run_dir / "done.json").read_text()
    outcome = execute_run(payload_for(tmp_path, plan, threads=2))
    assert outcome["status"] == "skipped"
    assert (run_dir / "done.json").read_text() == done_before and not (run_dir / "failed.json").exists()


def test_a_job_with_another_thread_count_shares_the_folder_of_the_same_study(tmp_path, hopper_file):
    """One campaign job may train with two threads while another trains the same specs with one:
    the thread count is how a run computes, not what it is, so both sweeps are one study; another
    setting still makes another study."""
    from seqrl.experiments.runner import study_key

    spec = tiny_spec(hopper_file)
    one, two, other = (study_key(expand(load_spec(spec, overrides)))
                       for overrides in ([], ["train.num_threads=2"], ["train.steps=11"]))
    assert one == two != other
    with sweep_lock(tmp_path, one):
        with sweep_lock(tmp_path, two):
            pass


def test_a_setting_starts_from_another_settings_run_of_the_same_seed(tmp_path, hopper_file):
    settings = [{"name": "pretrain", "train.steps": 4},
                {"name": "finetune", "train.init_from": "{sweep_dir}/runs/pretrain/seed={seed}"}]
    spec = tiny_spec(hopper_file, settings=settings, seeds=[0, 1], evaluation={"every": 0, "episodes": 1})
    plans = {plan.name: plan for plan in expand(load_spec(spec))}
    assert plans["finetune/seed=1"].config["train"]["init_from"] == "{sweep_dir}/runs/pretrain/seed=1"  # portable
    result = run_sweep(spec, tmp_path / "sweep", workers=1, log=None)
    assert all(o.status == "done" for o in result.outcomes), [o.error for o in result.outcomes]
    for seed in (0, 1):
        meta = json.loads((tmp_path / "sweep" / "runs" / "finetune" / f"seed={seed}" / "model" / "model.json").read_text())
        source = (tmp_path / "sweep" / "runs" / "pretrain" / f"seed={seed}" / "model").resolve()
        assert meta["initialised_from"]["model"] == str(source)
    again = run_sweep(spec, tmp_path / "sweep", workers=1, log=None)
    assert all(o.status == "skipped" for o in again.outcomes)
