"""The results campaign: its specs, collecting finished runs, and the results page made from them."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from research.campaign.cli import main
from seqrl.cli import main as seqrl_main
from seqrl.config import ConfigError
from seqrl.envs.scores import normalized_score
from research.campaign import datasets as dataset_report
from research.campaign import run as campaign
from seqrl.experiments import timing
from research.campaign import report
from seqrl.experiments.spec import expand, load_spec

REPO = Path(__file__).resolve().parents[2]
SPECS = REPO / "research" / "campaign" / "specs"
ENVS = ("hopper", "halfcheetah", "walker2d", "ant")
LEVELS = ("random", "medium", "medium-replay", "medium-expert", "expert")


def spec_named(name):
    return next(load_spec(p) for p in campaign.campaign_specs(SPECS) if load_spec(p).name == name)


# ----------------------------------------------------------------------------------------------
# The specs


def test_only_runs_the_specs_in_the_order_given_and_a_pattern_picks_a_specs_runs(capsys):
    """`--only 02_context_length:hopper,* 04_tokenization 02_context_length`: hopper's context
    runs, then tokenization, then the rest of the context-length study (its runs not finished)."""
    passes = campaign.campaign_passes(SPECS, ["02_context_length:hopper,*", "tokenization", "02_context_length"])
    assert [(path.stem, pattern) for path, pattern in passes] == [
        ("02_context_length", "hopper,*"), ("04_tokenization", None), ("02_context_length", None)]
    assert [(p, None) for p in campaign.campaign_specs(SPECS)] == campaign.campaign_passes(SPECS)
    with pytest.raises(ConfigError, match=r"^--only 02_context_length:hoper,\*: matches no run of this sweep"):
        campaign.campaign_passes(SPECS, ["01_main_table", "02_context_length:hoper,*"])
    # the dry run lists the passes so
    assert main(["run", "--dry-run", "--specs", str(SPECS), "--root", "/nonexistent/campaign",
                 "--only", "02_context_length:hopper,context_length=10/*", "00_calibration"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("02_context_length.yaml (hopper,context_length=10/*): 3 runs in /nonexistent/campaign/context_length")
    assert out[1].startswith("00_calibration.yaml: 2 runs")


def test_campaign_specs_run_in_order_with_the_fast_settings():
    paths = campaign.campaign_specs(SPECS)
    assert [p.stem for p in paths] == ["00_calibration", "01_main_table", "02_context_length", "04_tokenization",
                                       "05_architecture", "06_main_table_seeds", "07_window_sampling",
                                       "08_conditioning_hopper", "09_conditioning_walker2d", "10_stability",
                                       "11_transfer_sources", "12_transfer"]
    for path in paths:
        for plan in expand(load_spec(path)):
            train, evaluation = plan.config["train"], plan.config["eval"]
            # bf16 where native (the calibration's runs were made so before auto existed), one thread a run;
            # the conditioning comparison names its precision in the setting (CORL's DT runs in fp32)
            precision = {"00_calibration": "bf16", "10_stability": "bf16"}.get(path.stem, "auto")
            if path.stem.endswith(("_hopper", "_walker2d")):
                precision = plan.setting.rsplit("-", 1)[1]
            assert (train["precision"], train["num_threads"]) == (precision, 1), plan.name
            if path.stem == "00_calibration":
                assert (train["steps"] >= 50000, train["eval_every"], evaluation["episodes"]) == (True, 5000, 20)
            elif path.stem.startswith(("08_", "09_", "10_")):  # 20 episodes per target at every evaluation, the final one too
                assert (train["eval_every"], evaluation["episodes"], evaluation["interim_episodes"]) == (2500, 20, 20)
            elif path.stem == "11_transfer_sources":  # models to start from: their own curve is not the study's
                assert (train["steps"], train["eval_every"], evaluation["episodes"]) == (20000, 5000, 20)
            elif path.stem == "12_transfer":  # the curve over the finetuning steps, each arm against scratch
                assert (train["steps"], train["eval_every"], evaluation["episodes"], evaluation["interim_episodes"]) \
                    == (10000, 2500, 50, 20), plan.name
            else:  # the reports' figures are learning curves (the Survey report's along the DT code's 10k-update iterations)
                every = 10000 if path.stem == "02_context_length" else 5000
                assert (train["eval_every"], train["eval_at_end"], evaluation["episodes"], evaluation["interim_episodes"]) \
                    == (every, True, 100, 20), plan.name


def test_main_table_covers_every_v5_dataset_and_is_also_evaluated_in_v4():
    main, seeds = spec_named("main_table"), spec_named("main_table_seeds")
    plans = expand(main)
    assert sorted(p.config["data"]["dataset"] for p in plans) == sorted(f"{e}-{lv}-v5" for e in ENVS for lv in LEVELS)
    assert {p.seed for p in plans} == {0} and main.also_evaluate == ({"env_version": 4},)
    seed_plans = expand(seeds)
    assert {p.setting for p in seed_plans} == {f"{e}-{lv}" for e in ENVS for lv in LEVELS if lv != "random"}
    assert {p.seed for p in seed_plans} == {1, 2} and seeds.also_evaluate == main.also_evaluate
    # the extra seeds are the main table's runs but for the seed
    main_configs = {p.setting: p.config for p in plans}
    for plan in seed_plans:
        assert {**plan.config, "train": {**plan.config["train"], "seed": 0}} == main_configs[plan.setting]
    # the window-sampling check is the main table's run but for end-drawn windows
    windows = expand(spec_named("window_sampling"))
    assert windows[0].setting == "walker2d-medium-expert" and {p.seed for p in windows} == {0, 1, 2}
    for plan in windows:
        assert plan.config["data"]["window_sampling"] == "end"
        start_drawn = {**plan.config, "data": {**plan.config["data"], "window_sampling": "start"}}
        assert {**start_drawn, "train": {**start_drawn["train"], "seed": 0}} == main_configs[plan.setting]
    # its start-drawn seeds 1 and 2 are the main table's extra seeds
    assert {p.setting for p in windows} <= {p.setting for p in seed_plans}


def test_studies_vary_what_the_reports_vary():
    context = expand(spec_named("context_length"))
    assert len(context) == 27
    assert {(p.config["data"]["dataset"], p.config["model"]["context_length"]) for p in context} == {
        (f"{e}-medium-v5", k) for e in ("hopper", "halfcheetah", "walker2d") for k in (10, 20, 30)}
    tokens = expand(spec_named("tokenization"))
    assert {p.config["model"]["token_order"] for p in tokens} == {"RSA", "RAS", "SRA", "SAR", "ARS", "ASR"}
    assert {p.config["model"]["information_integration"] for p in tokens} == {False, True}
    assert min(sum(p.setting == s for p in tokens) for s in {p.setting for p in tokens}) >= 2
    architecture = expand(spec_named("architecture"))
    assert {p.config["model"]["embed_dim"] for p in architecture} == {32, 64, 128, 256, 512}
    assert {p.config["model"]["n_layer"] for p in architecture} == {1, 2, 3, 4, 6}
    assert {p.config["model"]["n_head"] for p in architecture} == {1, 2, 4, 8}
    assert {p.config["train"]["batch_size"] for p in architecture} == {16, 32, 64, 128, 256}


@pytest.mark.parametrize("value, message", [
    ([{"env_version": 0}], "'also_evaluate.env_version' must be an integer >= 1"),
    ([{"episodes": 5}], "needs 'env_version'"),
    ([{"env_version": 4, "env": "x"}], "unknown key 'also_evaluate.env'"),
    ({"env_version": 4}, "'also_evaluate' must be a list"),
])
def test_bad_also_evaluate_names_the_key(tmp_path, value, message):
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump({"name": "s", "also_evaluate": value}))
    with pytest.raises(ConfigError, match=message):
        load_spec(path)


def test_cli_unknown_spec_is_one_line_and_exit_code_2(capsys):
    assert main(["run", "--specs", str(SPECS), "--only", "99_nothing"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--only 99_nothing: no such campaign spec" in err and len(err.splitlines()) == 1


def test_other_version():
    from seqrl.experiments.other_envs import other_version

    assert other_version("Hopper-v5", 4) == "Hopper-v4"
    assert other_version("HalfCheetah-v5", 4) == "HalfCheetah-v4"


def test_plateau_step_is_the_first_checkpoint_within_noise_of_the_later_ones():
    # checkpoint 2 (score 10): later mean 14, std sqrt(8/3) = 1.63, off by 4; checkpoint 3 (score 14):
    # later [12, 16] mean 14, std 2, off by 0
    assert report.plateau_step([1, 2, 3, 4, 5], [0, 10, 14, 12, 16]) == (3, 14.0, 2.0)
    # 20 is 6 above the later [12, 16] (std 2); the last two have too few later checkpoints
    assert report.plateau_step([1, 2, 3, 4, 5], [0, 10, 20, 12, 16]) is None
    assert report.plateau_step([1, 2], [5, 5]) is None
    # a flat curve drifting by tenths of a point (halfcheetah-medium's calibration at target 6000,
    # 5k to 50k, as the report rounds them) is there from the start: the noise is at least one
    # point. With the spread of the later checkpoints alone (about 0.2) 20k would be the first
    flat, steps = [37.5, 37.5, 37.4, 37.0, 37.4, 37.1, 37.4, 36.8, 37.3, 37.1], list(range(5, 55, 5))
    assert report.plateau_step(steps, flat) == (5, pytest.approx(np.mean(flat[1:])), 1.0)
    assert report.plateau_step(steps, flat, min_noise=0.0)[0] == 20


# ----------------------------------------------------------------------------------------------
# Fake results: what a finished run leaves, with known episode returns


def evaluation(env_id, returns_by_target, step):
    episodes = [{"target_return": float(t), "return": float(r), "length": 100, "seed": 1000000 + i,
                 "normalized_score": normalized_score(env_id, r)}
                for t, returns in returns_by_target.items() for i, r in enumerate(returns)]
    return {"env_id": env_id, "summaries": [], "episodes": episodes, "env_steps": 100 * len(episodes), "seconds": 1.0,
            "step": step}


def write_run(run_dir, plan, evaluations, extra=None, tensorboard=True):
    """A finished run's folder as seqrl sweep leaves it, with the heavy files results never hold."""
    (run_dir / "eval").mkdir(parents=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(plan.config))
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps({"kind": "train", "step": s, "loss": 1.0 / s}) + "\n"
                                                   for s in (10, 20)))
    (run_dir / "run.json").write_text(json.dumps({"name": plan.name, "config_sha256": plan.config_sha256}))
    for e in evaluations:
        (run_dir / "eval" / f"step_{e['step']:08d}.json").write_text(json.dumps(e))
    for env_id, data in (extra or {}).items():
        (run_dir / campaign.EXTRA_EVAL_DIR).mkdir(exist_ok=True)
        (run_dir / campaign.EXTRA_EVAL_DIR / f"{env_id}.json").write_text(json.dumps(data))
    for heavy in ("checkpoints/step_00000020/trainer.pt", "model/model.safetensors", "log.txt",
                  *(["tensorboard/events.out"] if tensorboard else [])):
        (run_dir / heavy).parent.mkdir(parents=True, exist_ok=True)
        (run_dir / heavy).write_bytes(b"\0" * 64)
    (run_dir / "done.json").write_text(json.dumps({"name": plan.name, "config_sha256": plan.config_sha256,
                                                   "final_step": evaluations[-1]["step"]}))


def tiny_specs(folder):
    """Small specs named as the campaign's, on made-up datasets (nothing here reads a dataset)."""
    folder.mkdir()
    common = {"base": {"train": {"steps": 20}}, "evaluation": {"episodes": 3}}
    specs = {
        "00_calibration": {"name": "calibration", "settings": [{"name": "hopper-medium", "data.dataset": "hopper-medium-v5"}],
                           **common, "base": {"train": {"steps": 50}}, "evaluation": {"every": 10, "episodes": 3}},
        "01_main_table": {"name": "main_table", "also_evaluate": [{"env_version": 4}],
                          "settings": [{"name": n, "data.dataset": f"{n}-v5"} for n in ("hopper-medium", "ant-medium")], **common},
        "04_tokenization": {"name": "tokenization", "description": "Token orders.", "grid": {"model.token_order": ["RSA", "SAR"]},
                            "base": {"data": {"dataset": "hopper-medium-v5"}, "train": {"steps": 20}}, "seeds": 2},
        "06_main_table_seeds": {"name": "main_table_seeds", "settings": [{"name": "hopper-medium", "data.dataset": "hopper-medium-v5"}],
                                "seeds": [1, 2], **common},
    }
    for stem, spec in specs.items():
        (folder / f"{stem}.yaml").write_text(yaml.safe_dump(spec))
    return folder


RETURNS = {"hopper-medium/seed=0": [1000.0, 2000.0, 3000.0], "hopper-medium/seed=1": [1500.0, 1500.0, 1500.0]}
CURVE_START = [2400.0, 2600.0, 2800.0]  # the main table's hopper-medium at its first evaluation, step 10: its best


def fake_campaign_root(root, specs_dir):
    """A campaign folder: calibration, main table and one extra seed finished; a tokenization run half-way."""
    plans = {load_spec(p).name: expand(load_spec(p)) for p in campaign.campaign_specs(specs_dir)}
    calibration = plans["calibration"][0]
    write_run(root / "calibration/runs/hopper-medium/seed=0", calibration,
              [evaluation("Hopper-v5", {3600: [500.0, 700.0], 1800: [400.0]}, 10),
               evaluation("Hopper-v5", {3600: [900.0, 1100.0], 1800: [800.0]}, 20),
               *(evaluation("Hopper-v5", {3600: [r3600], 1800: [r1800]}, step)
                 for step, r3600, r1800 in ((30, 1400.0, 800.0), (40, 1200.0, 700.0), (50, 1600.0, 900.0)))])
    hopper, ant = plans["main_table"]
    write_run(root / "main_table/runs/hopper-medium/seed=0", hopper,
              [evaluation("Hopper-v5", {3600: CURVE_START}, 10), evaluation("Hopper-v5", {3600: RETURNS["hopper-medium/seed=0"]}, 20)],
              {"Hopper-v4": evaluation("Hopper-v4", {3600: [100.0, 200.0, 300.0]}, 20)})
    write_run(root / "main_table/runs/ant-medium/seed=0", ant, [evaluation("Ant-v5", {6000: [1000.0]}, 20)],
              {"Ant-v4": {"env_id": "Ant-v4", "skipped": "Ant-v4 observations have shape [27], the model's [105]"}})
    seed1 = next(p for p in plans["main_table_seeds"] if p.seed == 1)
    write_run(root / "main_table_seeds/runs/hopper-medium/seed=1", seed1,
              [evaluation("Hopper-v5", {3600: RETURNS["hopper-medium/seed=1"]}, 20)], tensorboard=False)
    for name, spec_plans in plans.items():
        (root / name).mkdir(parents=True, exist_ok=True)
        (root / name / "sweep.json").write_text(json.dumps({"name": name, "runs": [
            {"name": p.name, "setting": p.setting, "seed": p.seed, "dir": f"runs/{p.setting}/seed={p.seed}"} for p in spec_plans]}))
    started = root / "tokenization/runs/token_order=SAR/seed=1"
    started.mkdir(parents=True)
    (started / "metrics.jsonl").write_text(json.dumps({"kind": "train", "step": 10, "loss": 0.5}) + "\n")
    return plans


@pytest.fixture
def collected(tmp_path):
    specs_dir = tiny_specs(tmp_path / "specs")
    root, dest = tmp_path / "campaign", tmp_path / "repo" / "research" / "results" / "campaign"
    fake_campaign_root(root, specs_dir)
    summary = campaign.collect(root, dest)
    return specs_dir, root, dest, summary


# ----------------------------------------------------------------------------------------------
# Collecting


def test_collect_copies_only_the_small_result_files_and_is_idempotent(collected):
    specs_dir, root, dest, summary = collected
    assert (summary.runs, summary.unfinished) == (4, 1)
    files = sorted(p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file())
    hopper = "main_table/hopper-medium/seed=0/"
    assert [f for f in files if f.startswith(hopper)] == [hopper + f for f in (
        "config.yaml", "done.json", "eval/step_00000010.json", "eval/step_00000020.json", "eval_envs/Hopper-v4.json",
        "metrics.jsonl", "run.json")]
    assert not any(part in f for f in files for part in ("checkpoints", "model", "tensorboard", "log.txt"))
    source = root / "main_table/runs" / hopper.split("/", 1)[1]
    assert (dest / hopper / "eval/step_00000020.json").read_bytes() == (source / "eval/step_00000020.json").read_bytes()
    assert json.loads((dest / "tokenization" / campaign.PROGRESS).read_text()) == {
        "runs": {"token_order=SAR/seed=1": {"state": "started", "step": 10, "checkpoint": 0}}}
    mtimes = {p: p.stat().st_mtime_ns for p in dest.rglob("*") if p.is_file()}
    assert campaign.collect(root, dest).copied == []
    assert {p: p.stat().st_mtime_ns for p in dest.rglob("*") if p.is_file()} == mtimes


def test_collect_picks_up_what_changed_since(collected):
    specs_dir, root, dest, _ = collected
    run = root / "tokenization/runs/token_order=SAR/seed=1"
    plan = next(p for p in expand(load_spec(specs_dir / "04_tokenization.yaml")) if p.name == "token_order=SAR/seed=1")
    (run / "metrics.jsonl").unlink()
    run.rmdir()
    write_run(run, plan, [evaluation("Hopper-v5", {3600: [10.0]}, 20)])
    copied = campaign.collect(root, dest).copied
    assert {p.relative_to(dest).parts[:3] for p in copied} == {("tokenization", "token_order=SAR", "seed=1")}
    assert not (dest / "tokenization" / campaign.PROGRESS).exists()


def test_a_run_trained_again_replaces_the_collected_files_of_the_one_before(collected):
    """The main table's runs were first evaluated only at the end, then trained again with learning
    curves: had the earlier run evaluated at a step the later does not, its file would have stayed
    among the later run's and been read as one of its evaluations."""
    specs_dir, root, dest, _ = collected
    folder = dest / "main_table/hopper-medium/seed=0"
    (folder / "eval/step_00000015.json").write_text("{}")  # the run before's
    copied = campaign.collect(root, dest).copied
    assert folder / "eval/step_00000015.json" in copied and not (folder / "eval/step_00000015.json").exists()
    assert sorted(p.name for p in (folder / "eval").iterdir()) == ["step_00000010.json", "step_00000020.json"]
    assert campaign.collect(root, dest).copied == []


def test_committed_runs_are_not_trained_again_where_the_campaign_folder_was_lost(collected, tmp_path, monkeypatch, capsys):
    from seqrl.experiments import runner

    specs_dir, _, dest, _ = collected
    trained = []
    monkeypatch.setattr(runner, "run_local", lambda sweep_dir, todo, workers, log, options, on_finished, defer=None: trained.extend(
        p.name for p in todo) or [runner.RunOutcome(p.name, "done", runner.run_folder(sweep_dir, p)) for p in todo])

    def run_on_a_wiped_machine(*overrides):
        trained.clear()
        lines = []
        campaign.run_campaign(specs_dir, tmp_path / "wiped", only=["main_table"], overrides=list(overrides),
                              log=lines.append, results_dir=dest)
        return lines

    lines = run_on_a_wiped_machine()
    assert lines[0] == f"main_table: 2 runs committed in {dest} already, not trained again"
    assert trained == []
    assert main(["run", "--dry-run", "--specs", str(specs_dir), "--only", "main_table",
                 "--root", str(tmp_path / "wiped"), "--results", str(dest)]) == 0
    assert "main_table: 2 committed" in capsys.readouterr().out
    run_on_a_wiped_machine("train.precision=fp32", "train.num_threads=2", "train.device=cpu", "train.checkpoint_every=7",
                          "train.keep_checkpoints=0")
    assert trained == []  # how a run computes (seqrl.config.EXECUTION_KEYS) does not make it another run
    run_on_a_wiped_machine("train.steps=30")  # another config: not the committed runs
    assert trained == ["hopper-medium/seed=0", "ant-medium/seed=0"]
    # a committed run without its v4 evaluation is trained again: that evaluation needs its model, never committed
    (dest / "main_table/hopper-medium/seed=0/eval_envs/Hopper-v4.json").unlink()
    run_on_a_wiped_machine()
    assert trained == ["hopper-medium/seed=0"]


def test_each_finished_run_is_collected_as_it_finishes(tmp_path, monkeypatch):
    """--collect: a run's files reach the results folder (the repository's, uncommitted changes
    outlive an interrupted session) when it ends, not at the next `campaign collect`."""
    from seqrl.experiments import runner

    specs_dir, results = tiny_specs(tmp_path / "specs"), tmp_path / "results"
    seen_at_second_start = []

    def fake_run_local(sweep_dir, todo, workers, log, options, on_finished, defer=None):
        outcomes = []
        for plan in todo:  # the worker writes the run's folder, v4 evaluation included
            seen_at_second_start.append(sorted(p.name for p in (results / "main_table").glob("*")) if outcomes else None)
            env = "Hopper" if plan.setting.startswith("hopper") else "Ant"
            write_run(runner.run_folder(sweep_dir, plan), plan, [evaluation(f"{env}-v5", {3600: [1000.0]}, 20)],
                      {f"{env}-v4": evaluation(f"{env}-v4", {3600: [900.0]}, 20)})
            outcomes.append(runner.RunOutcome(plan.name, "done", runner.run_folder(sweep_dir, plan)))
            on_finished(outcomes[-1])
        return outcomes

    monkeypatch.setattr(runner, "run_local", fake_run_local)
    lines = []
    campaign.run_campaign(specs_dir, tmp_path / "root", only=["main_table"], log=lines.append, results_dir=results,
                          collect_finished=True)
    assert seen_at_second_start == [None, ["hopper-medium"]]
    assert f"collected hopper-medium/seed=0 into {results / 'main_table/hopper-medium/seed=0'}" in lines
    assert sorted(p.relative_to(results / "main_table/ant-medium/seed=0").as_posix()
                  for p in (results / "main_table/ant-medium/seed=0").rglob("*") if p.is_file()) == [
        "config.yaml", "done.json", "eval/step_00000020.json", "eval_envs/Ant-v4.json", "metrics.jsonl", "run.json"]
    spec = load_spec(specs_dir / "01_main_table.yaml")
    hooks = campaign.campaign_hooks(spec, specs_dir / "01_main_table.yaml", None, results)
    assert hooks.finished_elsewhere(expand(spec)) == {"hopper-medium/seed=0", "ant-medium/seed=0"}


def test_collect_of_a_missing_root_is_a_clear_error(tmp_path, capsys):
    assert main(["collect", "--root", str(tmp_path / "nothing"), "--dest", str(tmp_path / "d")]) == 2
    assert "no campaign folder there" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------
# The report


def doc_with_block(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"# Results\n\nIntro.\n\n{report.BEGIN}\nold text\n{report.END}\n\n## Other results\n\nKept.\n")
    return path


def readme_with_block(path):
    path.write_text(f"# seqrl\n\n## Results at a glance\n\n{report.GLANCE_BEGIN}\n{report.GLANCE_END}\n\n## More\n")
    return path


def test_report_of_collected_results(collected, tmp_path):
    specs_dir, _, dest, _ = collected
    (dest / "datasets").mkdir()
    (dest / "datasets" / "hopper-medium-v5.json").write_text(json.dumps({"name": "hopper-medium-v5", "statistics": {
        "return_mean": 1600.0}}))  # what the main table's "data's mean" reads of a dataset record
    doc, images = doc_with_block(tmp_path / "docs" / "results.md"), tmp_path / "docs" / "images" / "campaign"
    plots = report.write_report(specs_dir, dest, doc, images)
    text = doc.read_text()
    assert text.startswith("# Results\n\nIntro.\n\n") and text.endswith(f"{report.END}\n\n## Other results\n\nKept.\n")
    assert "old text" not in text
    # the index lists the studies, each on a page of its own beside it
    assert "| [Budget calibration](calibration.md) | `00_calibration.yaml` | 1 of 1 |  |" in text
    assert "| [Tokenization](tokenization.md) | `04_tokenization.yaml` | 0 of 4 | Token orders. |" in text
    calibration = (doc.parent / "calibration.md").read_text()
    assert calibration.startswith(f"# Budget calibration\n\n{report.PAGE_NOTE}\n\n")
    assert "Reproduce: `python -m research.campaign run --only 00_calibration`" in calibration
    tokenization = (doc.parent / "tokenization.md").read_text()
    assert tokenization == (f"# Tokenization\n\n{report.PAGE_NOTE}\n\nToken orders.\n\nReproduce: `python -m "
                            "research.campaign run --only 04_tokenization`, then `python -m research.campaign collect` and "
                            "`python -m research.campaign report` (research/README.md). [All results](README.md).\n\n"
                            "No finished runs committed yet.\n")
    assert not (doc.parent / "main-table-seeds.md").exists() and not (doc.parent / "main-table.md").exists()
    # status, from the specs and the committed files
    assert "- `01_main_table.yaml` (main_table, 2 runs): 2 done, 0 pending" in text
    assert ("- `04_tokenization.yaml` (tokenization, 4 runs): 0 done, 1 in progress, 3 pending\n"
            "  - token_order=SAR/seed=1: at step 10 of 20, no checkpoint yet: starts over\n") in text
    assert "- `06_main_table_seeds.yaml` (main_table_seeds, 2 runs): 1 done, 1 pending" in text
    assert "2 done, 0 pending; trained in fp32: 2\n" in text  # the precision the runs' config.yaml records
    # the main table: v5 and v4 of seed 0, seeds 0-1 across seeds, published numbers
    v5 = np.array([normalized_score("Hopper-v5", r) for r in RETURNS["hopper-medium/seed=0"]])
    v4 = np.array([normalized_score("Hopper-v4", r) for r in (100.0, 200.0, 300.0)])
    seed_means = np.array([v5.mean(), normalized_score("Hopper-v5", 1500.0)])
    row = (f"| hopper-medium | 3600 | {v5.mean():.1f} ± {v5.std():.1f} | {normalized_score('Hopper-v5', 2600.0):.1f} (10) "
           f"| {v4.mean():.1f} ± {v4.std():.1f} "
           f"| {seed_means.mean():.1f} ± {seed_means.std():.1f} (2 seeds) "
           f"| {normalized_score('Hopper-v5', 1600.0):.1f} / {normalized_score('Hopper-v5', 1422.1):.1f} "
           "| 67.6 ± 1.0 | 65.10 / 69.42 |")
    assert row in text
    assert "| ant-medium | 6000 |" in text and "skipped (Ant-v4 observations have shape [27], the model's [105])" in text
    assert "| – / – |" in text  # ant-medium: no record, no D4RL Ant dataset
    # v4 against v5 by episode seed (the fake v4 returns are 900-2700 lower; ant-medium's v4 was skipped)
    assert "- hopper-medium: the same length in 3 of 3 episodes; returns differ by at most 2700.0" in text
    assert "- ant-medium:" not in text
    # what v5 changed, for the environments compared (before, one sentence said the versions play the
    # same episodes, which Walker2d's foot friction makes untrue)
    assert "- Hopper: the healthy reward (1 a step) is no longer paid on the step that ends an episode by a fall" in text
    assert "- Ant:" not in text and "- Walker2d:" not in text
    # the calibration: every step, the plot
    first = np.array([normalized_score("Hopper-v5", r) for r in (500.0, 700.0)])
    assert f"| 10 | {first.mean():.1f} ± {first.std() / np.sqrt(2):.1f} |" in calibration
    assert "![Calibration: normalized score vs. training step](images/campaign/calibration.png)" in calibration
    # plateaus (normalizing is affine, so the returns decide): target 3600's means 600, 1000, 1400, 1200,
    # 1600 reach theirs at 30 (the later 1200 and 1600: mean 1400, std 200), target 1800's 400, 800, 800,
    # 700, 900 at 20 (the later 800, 700, 900: mean 800); the main table's 20 steps are below 30
    level = normalized_score("Hopper-v5", 1400.0)
    noise = normalized_score("Hopper-v5", 1400.0) - normalized_score("Hopper-v5", 1200.0)
    assert f"- hopper-medium, target 3600: 30 (later level {level:.1f} ± {noise:.1f})" in calibration
    assert "- hopper-medium, target 1800: 20 (" in calibration
    assert "Latest plateau: step 30." in calibration and "`01_main_table.yaml` 20 (below the latest plateau)" in calibration
    assert plots == [images / "calibration.png", images / "main_table_curves.png", images / "main_table_loss.png"]
    assert all(plot.read_bytes().startswith(b"\x89PNG\r\n\x1a\n") for plot in plots)
    # the main table's learning curves: hopper-medium's two evaluations (ant-medium has one: no curve)
    def se(returns):
        scores = np.array([normalized_score("Hopper-v5", r) for r in returns])
        return f"{scores.mean():.1f} ± {scores.std() / np.sqrt(scores.size):.1f}"

    assert "| dataset | target | step 10 | step 20 |\n| --- | ---: | ---: | ---: |\n" \
           f"| hopper-medium | 3600 | {se(CURVE_START)} | {se(RETURNS['hopper-medium/seed=0'])} |\n\n" in text
    assert "![Main table: normalized score vs. training step](images/campaign/main_table_curves.png)" in text
    assert "![Main table: training loss vs. training step](images/campaign/main_table_loss.png)" in text
    # the seeds spec has no section of its own
    assert "Main table seeds" not in text
    assert report.check_report(specs_dir, dest, doc, images)
    # the README's results at a glance: seed 0 at the higher target, a row per environment
    glance = report.glance_block(report.load_campaign(specs_dir, dest))
    assert "| DT, normalized score | random | medium | medium-replay | medium-expert | expert |" in glance
    assert f"| hopper | – | {v5.mean():.1f} (67.6) | – | – | – |" in glance
    assert "20 updates, seed 0" in glance and "mean over 3 episodes" in glance


def test_check_fails_on_a_hand_edit_and_on_new_results(collected, tmp_path):
    specs_dir, root, dest, _ = collected
    doc, images = doc_with_block(tmp_path / "results.md"), tmp_path / "images"
    report.write_report(specs_dir, dest, doc, images)
    datasets_doc = tmp_path / "datasets.md"  # no dataset records in dest: an empty statistics table
    datasets_doc.write_text(f"{dataset_report.BEGIN}\n{dataset_report.render({})}{dataset_report.END}\n")
    readme = readme_with_block(tmp_path / "README.md")
    report.write_report(specs_dir, dest, doc, images, readme=readme)
    check = ["report", "--check", "--specs", str(specs_dir), "--results", str(dest), "--doc", str(doc),
             "--images", str(images), "--datasets-doc", str(datasets_doc), "--readme", str(readme)]
    assert main(check) == 0
    doc.write_text(doc.read_text().replace("2 done", "3 done", 1))
    assert not report.check_report(specs_dir, dest, doc, images)
    report.write_report(specs_dir, dest, doc, images)
    assert report.check_report(specs_dir, dest, doc, images)
    page = tmp_path / "tokenization.md"
    page.write_text(page.read_text() + "A note by hand.\n")
    assert not report.check_report(specs_dir, dest, doc, images)
    report.write_report(specs_dir, dest, doc, images)
    assert main(check) == 0
    (dest / "tokenization" / campaign.PROGRESS).unlink()  # e.g. the run finished and was collected
    assert main(check) == 1


def test_a_result_of_another_config_is_flagged(collected, tmp_path):
    specs_dir, _, dest, _ = collected
    spec = yaml.safe_load((specs_dir / "01_main_table.yaml").read_text())
    spec["base"]["train"]["steps"] = 40  # the calibration decided another budget
    (specs_dir / "01_main_table.yaml").write_text(yaml.safe_dump(spec))
    block, _, _ = report.make_block(specs_dir, dest, tmp_path / "results.md", tmp_path / "images")
    assert ("- `01_main_table.yaml` (main_table, 2 runs): 0 done, 2 finished with another config than the spec's now "
            "(hopper-medium/seed=0, ant-medium/seed=0), 0 pending") in block


def test_a_page_without_the_markers_is_a_clear_error(tmp_path, capsys):
    doc = tmp_path / "results.md"
    doc.write_text("# Results\n")
    (tmp_path / "r").mkdir()
    assert main(["report", "--specs", str(SPECS), "--results", str(tmp_path / "r"), "--doc", str(doc),
                 "--images", str(tmp_path / "i")]) == 2
    assert "no generated block" in capsys.readouterr().err


def test_a_readme_without_its_markers_leaves_both_pages(collected, tmp_path, capsys):
    specs_dir, _, dest, _ = collected
    doc, readme = doc_with_block(tmp_path / "results.md"), tmp_path / "README.md"
    readme.write_text("# seqrl\n")
    datasets_doc = tmp_path / "datasets.md"
    datasets_doc.write_text(f"{dataset_report.BEGIN}\n{dataset_report.END}\n")
    before = doc.read_text()
    assert main(["report", "--specs", str(specs_dir), "--results", str(dest), "--doc", str(doc),
                 "--images", str(tmp_path / "images"), "--datasets-doc", str(datasets_doc), "--readme", str(readme)]) == 2
    assert f"{readme}: no generated block" in capsys.readouterr().err
    assert doc.read_text() == before and readme.read_text() == "# seqrl\n"


def test_committed_results_page_matches_the_committed_results():
    """docs/results/README.md's campaign block is what `python -m research.campaign report` makes of research/results/campaign/."""
    assert report.check_report(SPECS, REPO / "research" / "results" / "campaign", REPO / "docs" / "results" / "README.md",
                               REPO / "docs" / "images" / "campaign", REPO / report.ODT_RESULTS), \
        "docs/results/README.md is out of date with research/results/campaign/: run `python -m research.campaign report` and commit"
    assert report.stale_pages(SPECS, REPO / "research" / "results" / "campaign", REPO / "docs" / "results" / "README.md",
                              REPO / "docs" / "images" / "campaign", REPO / report.ODT_RESULTS, REPO / "README.md") == [], \
        "README.md's results at a glance are out of date with research/results/campaign/: run `python -m research.campaign report` and commit"


def test_each_committed_runs_run_json_names_the_config_it_finished_with():
    """run.json and done.json of a committed run agree on its config's hash (a sweep once rewrote
    a finished run's run.json with a changed plan's hash)."""
    for done in sorted((REPO / "research" / "results" / "campaign").glob("*/*/seed=*/done.json")):
        run = json.loads((done.parent / "run.json").read_text())
        assert run["config_sha256"] == json.loads(done.read_text())["config_sha256"], done.parent


# ----------------------------------------------------------------------------------------------
# End to end: python -m research.campaign run -> collect -> report, on a tiny dataset

SMOKE = ["train.steps=20", "train.warmup_steps=5", "train.log_every=5", "train.checkpoint_every=10", "train.eval_every=10",
         "model.embed_dim=16", "model.n_layer=1", "model.n_head=2", "model.context_length=5", "train.batch_size=8",
         "eval.episodes=2", "eval.max_episode_steps=50"]


def smoke_specs(folder):
    """The campaign's calibration and main-table specs, cut to their hopper-medium setting."""
    folder.mkdir()
    for stem in ("00_calibration", "01_main_table"):
        spec = yaml.safe_load((SPECS / f"{stem}.yaml").read_text())
        spec["base"] = str((SPECS / spec["base"]).resolve())
        spec["settings"] = [s for s in spec["settings"] if s["name"] == "hopper-medium"]
        (folder / f"{stem}.yaml").write_text(yaml.safe_dump(spec))
    return folder


@pytest.mark.slow
def test_campaign_run_collect_report_end_to_end(tmp_path, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert seqrl_main(["data", "make", "hopper-medium-v5", "--transitions", "2000", "--num-envs", "4", "--no-progress"]) == 0
    specs, root, dest = smoke_specs(tmp_path / "specs"), tmp_path / "campaign", tmp_path / "results"
    run = ["run", *SMOKE, "--specs", str(specs), "--root", str(root), "--no-make-datasets"]
    assert main(run) == 0
    v4 = json.loads((root / "main_table/runs/hopper-medium/seed=0/eval_envs/Hopper-v4.json").read_text())
    assert v4["env_id"] == "Hopper-v4" and v4["trained_env_id"] == "Hopper-v5" and v4["step"] == 20
    assert len(v4["episodes"]) == 4 and {e["seed"] for e in v4["episodes"]} == {1000000, 1000001}
    mtime = (root / "main_table/runs/hopper-medium/seed=0/eval_envs/Hopper-v4.json").stat().st_mtime_ns
    assert main(run) == 0  # again: every run and evaluation is skipped
    assert (root / "main_table/runs/hopper-medium/seed=0/eval_envs/Hopper-v4.json").stat().st_mtime_ns == mtime
    assert main(["collect", "--root", str(root), "--dest", str(dest)]) == 0
    assert sorted(p.name for p in (dest / "calibration/hopper-medium/seed=0/eval").iterdir()) == [
        "step_00000010.json", "step_00000020.json"]
    doc, images = doc_with_block(tmp_path / "docs/results/README.md"), tmp_path / "docs/images/campaign"
    datasets_doc = tmp_path / "docs/datasets.md"  # never the repository's (this test once rewrote it from its tiny store)
    datasets_doc.write_text(f"{dataset_report.BEGIN}\n{dataset_report.END}\n")
    readme = readme_with_block(tmp_path / "README.md")  # nor the repository's README
    paths = ["--specs", str(specs), "--results", str(dest), "--doc", str(doc), "--images", str(images),
             "--datasets-doc", str(datasets_doc), "--readme", str(readme)]
    assert main(["report", *paths]) == 0
    text = doc.read_text()
    assert "(main_table, 1 runs): 0 done, 1 finished with another config" in text  # the smoke's overrides
    assert "| hopper-medium | 3600 |" in text and "| 10 |" in text and (images / "calibration.png").exists()
    assert main(["report", "--check", *paths]) == 0
    assert "| seqrl hopper-medium-v5 | 6 | 2000 |" in datasets_doc.read_text()  # the 2000 steps made above
    assert "| hopper | – | other config | – | – | – |" in readme.read_text()  # the smoke's overrides


def test_an_unfinished_runs_curve_so_far_is_kept_and_reported(tmp_path):
    """A run folder outside the repository may be lost: its evaluations so far go to progress.json."""
    from research.campaign.report import RunResult, _so_far

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    rows = [{"kind": "train", "step": 100, "loss": 0.1},
            {"kind": "eval", "step": 5000, "target_3600/normalized_mean": 24.8, "target_1800/normalized_mean": 23.3},
            {"kind": "eval", "step": 10000, "target_3600/normalized_mean": 37.3, "target_1800/normalized_mean": 30.1},
            {"kind": "train", "step": 10100, "loss": 0.05}]
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    progress = campaign.run_progress(run_dir)
    assert progress == {"state": "started", "step": 10100, "checkpoint": 0,
                        "normalized": {"5000": {"3600": 24.8, "1800": 23.3}, "10000": {"3600": 37.3, "1800": 30.1}}}
    [plan] = expand(load_spec({"name": "s", "settings": [{"name": "a"}], "seeds": [0]}))
    run = RunResult(plan, "started", progress["step"], normalized=progress["normalized"])
    assert _so_far(run) == "; normalized score so far, target 3600: 24.8 at 5000, 37.3 at 10000; target 1800: 23.3 at 5000, 30.1 at 10000"
    assert campaign.run_progress(tmp_path / "never started") is None


def test_progress_says_which_checkpoint_an_unfinished_run_resumes_from(tmp_path):
    """A run that logged steps past its last checkpoint goes on from the checkpoint; one that
    logged steps but has none starts over (before, both showed only the logged step, so a run
    that would start over read as nearly done)."""
    from research.campaign.report import RunResult, SpecResults, status_section
    from seqrl.training import checkpoint as ckpt

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "metrics.jsonl").write_text(json.dumps({"kind": "train", "step": 2000, "loss": 0.1}) + "\n")
    assert campaign.run_progress(run_dir)["checkpoint"] == 0
    folder = run_dir / "checkpoints" / "step_00001000"
    folder.mkdir(parents=True)
    for name in ("model.safetensors", "model.json", "trainer.safetensors", "trainer.json"):
        (folder / name).write_text("{}")
    (run_dir / "checkpoints" / "latest.json").write_text(json.dumps({"step": 1000, "folder": folder.name}))
    assert ckpt.latest_training_checkpoint(run_dir / "checkpoints") == folder
    assert campaign.run_progress(run_dir)["checkpoint"] == 1000
    (run_dir / "checkpoints" / "latest.json").write_text("{not json")  # the trainer would refuse it
    assert campaign.run_progress(run_dir)["checkpoint"] == 0

    spec = load_spec({"name": "s", "base": {"train": {"steps": 20000}}, "settings": [{"name": "a"}, {"name": "b"}, {"name": "c"}], "seeds": [0]})
    a, b, c = expand(spec)
    runs = [RunResult(a, "started", 2000, 0), RunResult(b, "started", 10900, 10000), RunResult(c, "started", 5000)]
    lines = status_section([SpecResults(Path("s.yaml"), spec, runs)])
    assert [x for x in lines if x.startswith("- ")] == ["- `s.yaml` (s, 3 runs): 0 done, 3 in progress, 0 pending"]
    assert [x for x in lines if x.startswith("  - ")] == [
        "  - a/seed=0: at step 2000 of 20000, no checkpoint yet: starts over",
        "  - b/seed=0: at step 10900 of 20000, resumes from 10000",
        "  - c/seed=0: at step 5000 of 20000"]  # a progress.json of before this change: no checkpoint recorded


def test_offline_vs_online_table_from_the_context_runs_and_the_collected_odt_runs(tmp_path):
    specs_dir = tmp_path / "specs"
    specs_dir.mkdir()
    (specs_dir / "02_context_length.yaml").write_text(yaml.safe_dump({
        "name": "context_length", "base": {"train": {"steps": 20}}, "evaluation": {"episodes": 2},
        "settings": [{"name": "hopper", "data.dataset": "hopper-medium-v5"}],
        "grid": {"model.context_length": [10, 20]}, "seeds": 1}))
    root = tmp_path / "results"
    for plan in expand(load_spec(specs_dir / "02_context_length.yaml")):
        k = plan.config["model"]["context_length"]  # only K = 20 is the offline row
        write_run(root / "context_length" / plan.setting / f"seed={plan.seed}", plan,
                  [evaluation("Hopper-v5", {3600: [1000.0, 3000.0] if k == 20 else [5.0, 5.0], 1800: [7.0]}, 20)])
    odt = tmp_path / "odt" / "hopper"
    for seed, before, after in ((0, [100.0, 300.0], [400.0, 400.0]), (1, [500.0, 500.0], [600.0, 800.0])):
        for name, returns in (("round_00000", before), ("round_00100", after)):
            (odt / f"lamb_untimed_seed{seed}" / "eval").mkdir(parents=True, exist_ok=True)
            (odt / f"lamb_untimed_seed{seed}" / "eval" / f"{name}.json").write_text(
                json.dumps(evaluation("Hopper-v5", {3600: returns}, 0)))
    (odt / "lamb_seed0" / "eval").mkdir(parents=True)  # another arm: not read
    block, _, pages = report.make_block(specs_dir, root, tmp_path / "results.md", tmp_path / "images", tmp_path / "odt")
    page = pages["offline-vs-online.md"]
    assert "| [Offline vs online (Survey report, Tables 12-13)](offline-vs-online.md) |" in block
    # offline: one seed, 1000 and 3000; pretrained: seed means 200, 500 (episode stds 100, 0), all four
    # 100, 300, 500, 500: 350 ± 166; finetuned: means 400, 700 (stds 0, 100), all 400, 400, 600, 800: 550 ± 166
    assert "| hopper-medium | offline DT | 3600 | 1 | 2000 | 1000 | 2000 ± 1000 | 1866.7 ± 220.0 |" in page
    assert "| hopper-medium | ODT pretrained | 3600 | 2 | 350 ± 150 | 50 | 350 ± 166 | 1903.0 ± 179.1 |" in page
    assert "| hopper-medium | ODT finetuned | 3600 | 2 | 550 ± 150 | 50 | 550 ± 166 | 1998.0 ± 289.0 |" in page
    assert "| walker2d-medium | ODT finetuned | 5000 | 0 | pending |  |  | 3335.6 ± 216.9 |" in page


def test_the_training_loss_curve_is_a_running_mean_of_the_logged_batches():
    rows = [{"kind": "train", "step": 100 * (i + 1), "loss": loss} for i, loss in enumerate([1.0, 2.0, 3.0, 6.0])]
    steps, loss = report.smoothed_loss([*rows[:2], {"kind": "train", "step": 250}, *rows[2:]], window=2)  # a row without loss: left out
    np.testing.assert_array_equal(steps, [100, 200, 300, 400])
    np.testing.assert_allclose(loss, [1.0, 1.5, 2.5, 4.5])  # the first point averages the one row there is
    np.testing.assert_allclose(report.smoothed_loss(rows, window=10)[1], [1.0, 1.5, 2.0, 3.0])
    assert [len(a) for a in report.smoothed_loss([])] == [0, 0]


def test_the_main_tables_training_loss_is_plotted_and_linked(collected, tmp_path):
    specs_dir, _, dest, _ = collected
    [main] = [s for s in report.load_campaign(specs_dir, dest) if s.spec.name == "main_table"]
    assert report.plot_losses(main, tmp_path / "loss.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    lines = report.main_table_section(main, None, {}, None, "images/loss.png")
    assert "![Main table: training loss vs. training step](images/loss.png)" in lines
    assert not any("training loss" in line for line in report.main_table_section(main, None, {}))


def test_the_context_length_study_is_drawn_against_k_as_the_reports_figures_7_to_9(tmp_path):
    from seqrl.experiments.report import RunRecord

    path = tmp_path / "02_context_length.yaml"
    path.write_text(yaml.safe_dump({
        "name": "context_length", "base": {"train": {"steps": 20}}, "evaluation": {"episodes": 2},
        "settings": [{"name": "hopper", "data.dataset": "hopper-medium-v5"}],
        "grid": {"model.context_length": [20, 10]}, "seeds": 2}))
    spec = load_spec(path)
    returns = {(10, 0): [100.0, 300.0], (10, 1): [500.0, 500.0], (20, 0): [1000.0, 1000.0]}  # K = 20 seed 1 not done

    def result(plan):
        done = returns.get((plan.config["model"]["context_length"], plan.seed))
        if done is None:
            return report.RunResult(plan, "pending")
        evaluations = [evaluation("Hopper-v5", {3600: done, 1800: [7.0]}, 20)]
        return report.RunResult(plan, "done", record=RunRecord(plan.name, plan.setting, plan.seed, "done", None,
                                                                evaluations, [], plan.config))

    study = report.SpecResults(path, spec, [result(p) for p in expand(spec)])
    points = report.by_context_length(study.finished())
    assert list(points) == ["hopper-medium-v5"] and list(points["hopper-medium-v5"]) == [3600.0, 1800.0]
    by_k = points["hopper-medium-v5"][3600.0]
    assert list(by_k) == [10, 20]  # in K order, whatever the spec's
    means, stds = by_k[10]  # seed 0: 100, 300 (mean 200, std 100); seed 1: 500, 500
    np.testing.assert_allclose(means, [200.0, 500.0])
    np.testing.assert_allclose(stds, [100.0, 0.0])
    np.testing.assert_allclose(by_k[20][0], [1000.0])
    np.testing.assert_allclose(by_k[20][1], [0.0])
    np.testing.assert_allclose(points["hopper-medium-v5"][1800.0][10][0], [7.0, 7.0])
    assert report.plot_context_by_k(study, tmp_path / "k.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    lines = report.context_by_k_lines(study, "images/k.png")
    assert "![02_context_length.yaml: return mean and standard deviation vs. context length](images/k.png)" in lines
    assert report.context_by_k_lines(study, None) == []
    nothing = report.SpecResults(path, spec, [report.RunResult(p, "pending") for p in expand(spec)])
    assert report.plot_context_by_k(nothing, tmp_path / "none.png") is None and report.context_by_k_lines(nothing, "x.png") == []


def test_a_study_of_one_dataset_gets_a_panel_per_varied_key_with_the_baseline_in_each():
    from types import SimpleNamespace

    def run(setting, dataset="halfcheetah-medium-v5"):
        return report.RunResult(SimpleNamespace(setting=setting, config={"data": {"dataset": dataset}}), "done")

    runs = [run("baseline"), run("n_layer=1"), run("embed_dim=32"), run("n_layer=4")]
    panels = report.study_panels(runs)
    assert {panel: list(lines) for panel, lines in panels.items()} == {  # the Exploration report's Figures 6-9
        "halfcheetah-medium-v5: n_layer": ["baseline", "n_layer=1", "n_layer=4"],
        "halfcheetah-medium-v5: embed_dim": ["baseline", "embed_dim=32"]}
    assert panels["halfcheetah-medium-v5: embed_dim"]["baseline"] == [runs[0]]
    assert list(report.study_panels([runs[0]])) == ["halfcheetah-medium-v5"]  # nothing varied: one panel
    by_dataset = report.study_panels([run("hopper,context_length=10", "hopper-medium-v5"),
                                      run("walker2d,context_length=10", "walker2d-medium-v5")])
    assert list(by_dataset) == ["hopper-medium-v5", "walker2d-medium-v5"]  # several datasets: a panel each


def test_a_study_evaluated_during_training_shows_its_curves(tmp_path):
    """Tokenization and architecture evaluate every 5000 steps (the Exploration report's Figures 6-11
    are learning curves): their section links the plot, whose lines pool each setting's seeds."""
    from seqrl.experiments.report import RunRecord

    specs_dir = tiny_specs(tmp_path / "specs")
    spec = load_spec(specs_dir / "04_tokenization.yaml")

    def finished(plan, steps):
        evaluations = [evaluation("Hopper-v5", {3600: [1000.0 + step + plan.seed]}, step) for step in steps]
        record = RunRecord(plan.name, plan.setting, plan.seed, "done", None, evaluations, [], plan.config)
        return report.RunResult(plan, "done", record=record)

    curved = report.SpecResults(specs_dir / "04_tokenization.yaml", spec, [finished(p, (10, 20)) for p in expand(spec)])
    lines = report.settings_section(curved, "images/campaign/tokenization_curves.png")
    assert "![04_tokenization.yaml: score vs. training step](images/campaign/tokenization_curves.png)" in lines
    for band in ("se", "std"):  # the context-length study shows the episodes' spread, as its report's figures
        plot = report.plot_study_curves(curved, tmp_path / f"curves_{band}.png", band)
        assert plot.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    final_only = report.SpecResults(curved.path, spec, [finished(p, (20,)) for p in expand(spec)])
    assert not any(line.startswith("![") for line in report.settings_section(final_only, "x.png"))
    assert report.plot_study_curves(final_only, tmp_path / "none.png") is None


def test_a_stale_run_being_trained_again_shows_its_step(tmp_path):
    """A spec changed after a run finished: the page shows the committed run as stale, and the
    step its new run has reached (before, the new run's progress was not shown at all)."""
    specs_dir = tiny_specs(tmp_path / "specs")
    spec = load_spec(specs_dir / "01_main_table.yaml")
    hopper, ant = expand(spec)
    runs = [report.RunResult(hopper, "stale", 12), report.RunResult(ant, "stale")]
    [line] = [x for x in report.status_section([report.SpecResults(specs_dir / "01_main_table.yaml", spec, runs)])
              if x.startswith("- ")]
    assert line.endswith("0 done, 2 finished with another config than the spec's now "
                         "(hopper-medium/seed=0: trained again, at step 12 of 20, ant-medium/seed=0), 0 pending")


def test_status_says_how_long_the_rest_of_a_spec_takes_at_its_finished_runs_pace(tmp_path):
    """The status line of a spec with finished runs estimates the core time its other runs need,
    from the finished runs' committed metrics (a resumed run's done.json has only its last
    session's seconds); a spec with none finished says nothing."""
    from seqrl.experiments.report import RunRecord

    specs_dir = tiny_specs(tmp_path / "specs")
    spec = load_spec(specs_dir / "04_tokenization.yaml")
    plans = expand(spec)

    def done(plan, rates, eval_seconds, v4_seconds=None):
        rows = [{"step": 1000 * (i + 1), "kind": "train", "steps_per_s": rate} for i, rate in enumerate(rates)]
        record = RunRecord(plan.name, plan.setting, plan.seed, "done", None, [{"step": 1000, "seconds": eval_seconds}],
                           rows, plan.config)
        extra = {} if v4_seconds is None else {"Hopper-v4": {"seconds": v4_seconds}}
        return report.RunResult(plan, "done", record=record, extra=extra)

    # 1000 steps at 1 step/s, 1000 at 0.5 (a resumed run's rows: another session's rate), an
    # evaluation of 600 s and one in v4 of 1000 s: 1000 + 2000 + 600 + 1000 s
    first = done(plans[0], [1.0, 0.5], 600.0, 1000.0)
    assert report.run_seconds(first) == 4600.0
    runs = [first, done(plans[1], [0.5, 0.5], 1400.0),  # 4000 + 1400 s
            report.RunResult(plans[2], "started", 10), report.RunResult(plans[3], "pending")]
    [line] = [x for x in report.status_section([report.SpecResults(specs_dir / "04_tokenization.yaml", spec, runs)])
              if x.startswith("- ")]
    # (4600 + 5400) / 2 s = 83 minutes a run; 2 runs left: 167 minutes
    assert line.endswith("1 pending; about 3 hours of a core left at the 83 minutes its 2 finished runs took; "
                         "trained in fp32: 2")
    # one run left of 83 minutes: minutes, not "1 hours"
    runs = runs[:3] + [done(plans[3], [0.5, 0.5], 1400.0)]
    [line] = [x for x in report.status_section([report.SpecResults(specs_dir / "04_tokenization.yaml", spec, runs)])
              if x.startswith("- ")]
    assert "; about 86 minutes of a core left at the 86 minutes its 3 finished runs took" in line, line  # (4600 + 2 x 5400) / 3 s
    runs = [report.RunResult(plan, "pending") for plan in plans]
    [line] = [x for x in report.status_section([report.SpecResults(specs_dir / "04_tokenization.yaml", spec, runs)])
              if x.startswith("- ")]
    assert line.endswith("4 pending")


def test_step_arithmetic_counts_the_blocks_multiply_adds():
    config = {"model": {"embed_dim": 4, "n_layer": 2, "context_length": 1}, "train": {"batch_size": 3}}
    # batch 3 x 3 tokens x 2 layers x (12 * 4^2 + 2 * 3 * 4) = 18 * 216
    assert timing.step_arithmetic(config) == 3888.0
    wider = {**config, "model": {**config["model"], "embed_dim": 8}}  # 18 * (768 + 48)
    assert timing.step_arithmetic(wider) == 14688.0
    assert timing.step_arithmetic({"model": {"embed_dim": 4}}) is None


def test_status_says_where_pending_settings_do_more_work_per_step_than_the_finished_ones(tmp_path):
    """The architecture study finished its two smallest models first: the time its other runs
    need is then far more than its finished runs' time says, and the status line says so."""
    from seqrl.experiments.report import RunRecord

    path = tmp_path / "05_architecture.yaml"
    path.write_text(yaml.safe_dump({"name": "architecture", "base": {"train": {"steps": 20}}, "settings": [
        {"name": "small", "model.embed_dim": 32}, {"name": "baseline"}, {"name": "wide", "model.embed_dim": 256},
        {"name": "batch=256", "train.batch_size": 256}]}))
    spec = load_spec(path)
    small, baseline, wide, big_batch = plans = expand(spec)
    rows = [{"step": 20, "kind": "train", "steps_per_s": 1.0}]
    record = RunRecord(small.name, small.setting, 0, "done", None, [{"step": 20, "seconds": 0.0}], rows, small.config)
    runs = [report.RunResult(small, "done", record=record), *(report.RunResult(p, "pending") for p in plans[1:])]
    [line] = [x for x in report.status_section([report.SpecResults(path, spec, runs)]) if x.startswith("- ")]
    ratio = timing.step_arithmetic(big_batch.config) / timing.step_arithmetic(small.config)  # 4 x 211968 / 16128
    assert f"(3 pending settings do more arithmetic per step than any finished run, up to {ratio:.2g} times as much: " \
           "expect longer)" in line
    runs[1:3] = [report.RunResult(baseline, "done", record=record), report.RunResult(wide, "done", record=record)]
    [line] = [x for x in report.status_section([report.SpecResults(path, spec, runs)]) if x.startswith("- ")]
    assert "arithmetic" not in line  # batch 256 at embedding 128: within 5% of the wide model's step (1.04 times)


# ----------------------------------------------------------------------------------------------
# --finish-by: the runs that fit the time left first


def commit_run_that_took(results, spec, plan, seconds):
    """A committed run whose metrics say it cost ``seconds``: its 20 steps, then a 1 s evaluation."""
    folder = campaign.committed_folder(results, spec.name, plan.setting, plan.seed)
    write_run(folder, plan, [evaluation("Hopper-v5", {3600: [1000.0]}, 20)])
    rows = [{"kind": "train", "step": 10, "steps_per_s": 20 / (seconds - 1)},
            {"kind": "train", "step": 20, "steps_per_s": 20 / (seconds - 1)}, {"kind": "eval", "step": 20, "seconds": 1.0}]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_finish_by_runs_what_fits_across_the_specs_first_and_the_rest_after(tmp_path, monkeypatch):
    """An hour before --finish-by, a main-table run (2 hours) waits and the tokenization runs (a
    minute each) go first; then the main-table run, rather than an idle core."""
    from datetime import datetime, timedelta

    from seqrl.experiments import runner

    specs_dir, results = tiny_specs(tmp_path / "specs"), tmp_path / "results"
    main_table, tokenization = (load_spec(specs_dir / f"{stem}.yaml") for stem in ("01_main_table", "04_tokenization"))
    commit_run_that_took(results, main_table, expand(main_table)[0], 7200.0)
    (campaign.committed_folder(results, "main_table", "hopper-medium", 0) / "eval_envs").mkdir()
    (campaign.committed_folder(results, "main_table", "hopper-medium", 0) / "eval_envs/Hopper-v4.json").write_text(
        json.dumps(evaluation("Hopper-v4", {3600: [900.0]}, 20) | {"seconds": 0.0}))
    commit_run_that_took(results, tokenization, expand(tokenization)[0], 60.0)
    trained = []

    def fake_run_local(sweep_dir, todo, workers, log, options, on_finished, defer=None):
        outcomes = []
        for plan in todo:
            if defer is not None and (reason := defer(plan)):
                outcomes.append(runner.RunOutcome(plan.name, "deferred", runner.run_folder(sweep_dir, plan), error=reason))
                log(f"defer   {plan.name}: {reason}")
                continue
            trained.append(f"{sweep_dir.name}: {plan.name}")
            outcomes.append(runner.RunOutcome(plan.name, "done", runner.run_folder(sweep_dir, plan)))
        return outcomes

    monkeypatch.setattr(runner, "run_local", fake_run_local)
    monkeypatch.setattr(timing, "rate_here", lambda plan, cache: None)  # this machine trains as the committed runs did
    lines = []
    campaign.run_campaign(specs_dir, tmp_path / "root", only=["main_table", "tokenization"], log=lines.append,
                          results_dir=results, finish_by=datetime.now() + timedelta(hours=1))
    assert trained == ["tokenization: token_order=RSA/seed=1", "tokenization: token_order=SAR/seed=0",
                       "tokenization: token_order=SAR/seed=1", "main_table: ant-medium/seed=0"]
    [deferred] = [x for x in lines if x.startswith("defer")]
    assert deferred.startswith("defer   ant-medium/seed=0: expected to take 120 min, 60 min left before --finish-by ")
    assert "01_main_table: the 1 deferred runs now" in lines


def test_on_a_machine_that_trains_at_half_the_committed_pace_a_run_that_fits_waits(tmp_path, monkeypatch):
    """On a slower CPU a main-table run committed at 89 minutes takes 170. Three hours before
    --finish-by, a 2-hour main-table run starts at the committed pace and waits at half of it."""
    from datetime import datetime, timedelta

    from seqrl.experiments import runner

    specs_dir, results = tiny_specs(tmp_path / "specs"), tmp_path / "results"
    main_table, tokenization = (load_spec(specs_dir / f"{stem}.yaml") for stem in ("01_main_table", "04_tokenization"))
    commit_run_that_took(results, main_table, expand(main_table)[0], 7200.0)  # trained at 20 / 7199 steps/s
    (campaign.committed_folder(results, "main_table", "hopper-medium", 0) / "eval_envs").mkdir()
    (campaign.committed_folder(results, "main_table", "hopper-medium", 0) / "eval_envs/Hopper-v4.json").write_text(
        json.dumps(evaluation("Hopper-v4", {3600: [900.0]}, 20) | {"seconds": 0.0}))
    commit_run_that_took(results, tokenization, expand(tokenization)[0], 60.0)

    def rate_here(plan, pace):  # the main table's pending run is Ant's; tokenization's are on hopper
        return pace * (20 / 7199 if plan.config["data"]["dataset"] == "ant-medium-v5" else 20 / 59)

    def started_first(pace):
        started = []

        def fake_run_local(sweep_dir, todo, workers, log, options, on_finished, defer=None):
            outcomes = []
            for plan in todo:
                status = "deferred" if defer is not None and defer(plan) else "done"
                if status == "done":
                    started.append(f"{sweep_dir.name}: {plan.name}")
                outcomes.append(runner.RunOutcome(plan.name, status, runner.run_folder(sweep_dir, plan), error="later"))
            return outcomes

        monkeypatch.setattr(runner, "run_local", fake_run_local)
        monkeypatch.setattr(timing, "rate_here", lambda plan, cache: rate_here(plan, pace))
        campaign.run_campaign(specs_dir, tmp_path / f"root{pace}", only=["main_table", "tokenization"],
                              log=lambda line: None, results_dir=results, finish_by=datetime.now() + timedelta(hours=3))
        return started[0]

    assert started_first(1.0) == "main_table: ant-medium/seed=0"
    assert started_first(0.5) == "tokenization: token_order=RSA/seed=1"


def test_a_study_not_begun_waits_behind_the_longest_committed_run_of_the_others(tmp_path, monkeypatch):
    """Before, with no run of a spec finished, its runs started at once, so the architecture
    study (80 minutes a run) took the cores 40 minutes before --finish-by, where the shorter runs
    of the study in progress had been deferred. Now a spec none of whose runs has finished expects
    the longest committed run of the campaign's other specs (here the main table's 2 hours)."""
    from datetime import datetime, timedelta

    from seqrl.experiments import runner

    specs_dir, results = tiny_specs(tmp_path / "specs"), tmp_path / "results"
    main_table, tokenization = (load_spec(specs_dir / f"{stem}.yaml") for stem in ("01_main_table", "04_tokenization"))
    commit_run_that_took(results, main_table, expand(main_table)[0], 7200.0)
    commit_run_that_took(results, tokenization, expand(tokenization)[0], 60.0)
    lines, started = [], []

    def fake_run_local(sweep_dir, todo, workers, log, options, on_finished, defer=None):
        outcomes = []
        for plan in todo:
            if defer is not None and (reason := defer(plan)):
                log(f"defer   {sweep_dir.name}: {plan.name}: {reason}")
                outcomes.append(runner.RunOutcome(plan.name, "deferred", runner.run_folder(sweep_dir, plan), error=reason))
            else:
                started.append(f"{sweep_dir.name}: {plan.name}")
                outcomes.append(runner.RunOutcome(plan.name, "done", runner.run_folder(sweep_dir, plan)))
        return outcomes

    monkeypatch.setattr(runner, "run_local", fake_run_local)
    monkeypatch.setattr(timing, "rate_here", lambda plan, cache: None)
    campaign.run_campaign(specs_dir, tmp_path / "root", only=["main_table_seeds", "tokenization"], log=lines.append,
                          results_dir=results, finish_by=datetime.now() + timedelta(hours=1))
    assert started[:3] == ["tokenization: token_order=RSA/seed=1", "tokenization: token_order=SAR/seed=0",
                           "tokenization: token_order=SAR/seed=1"]  # what fits goes first
    assert started[3:] == ["main_table_seeds: hopper-medium/seed=1", "main_table_seeds: hopper-medium/seed=2"]
    assert [x.split(": expected")[0] for x in lines if x.startswith("defer")] == [
        "defer   main_table_seeds: hopper-medium/seed=1", "defer   main_table_seeds: hopper-medium/seed=2"]
    assert "expected to take 120 min" in next(x for x in lines if x.startswith("defer"))


def test_a_bad_finish_by_is_one_line_and_nothing_runs(tmp_path, capsys):
    assert main(["run", "--specs", str(SPECS), "--root", str(tmp_path / "root"), "--finish-by", "25:61"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--finish-by 25:61: not a time (HH:MM, or YYYY-MM-DDTHH:MM)" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "root").exists()


def test_falls_along_the_curves_show_a_dip_where_every_episode_falls_early():
    """walker2d-medium's curve went 58, 1, 30, 48: at 1 every episode fell within a dozen steps.
    The falls table says so; a run whose episodes never fell (HalfCheetah's) has no row."""
    from research.campaign.report import RunResult
    from seqrl.experiments.report import RunRecord

    walker, cheetah = expand(load_spec({"name": "s", "settings": [{"name": "walker"}, {"name": "cheetah"}], "seeds": [0]}))

    def evaluation_of(step, episodes):  # (length, terminated) at target 5000, and one fall at 2500
        return {"env_id": "Walker2d-v5", "step": step, "episodes": [
            *({"target_return": 5000.0, "return": 1.0, "length": n, "terminated": t, "seed": i} for i, (n, t) in enumerate(episodes)),
            {"target_return": 2500.0, "return": 1.0, "length": 5, "terminated": True, "seed": 0}]}

    def run(plan, evaluations):
        return RunResult(plan, "done", record=RunRecord(plan.name, plan.setting, 0, "done", None, evaluations, [], plan.config))

    walker_run = run(walker, [evaluation_of(5, [(1000, False), (1000, False), (300, True), (200, True)]),
                              evaluation_of(10, [(11, True), (12, True), (10, True)])])
    cheetah_run = run(cheetah, [{"env_id": "HalfCheetah-v5", "step": 10, "episodes": [
        {"target_return": 6000.0, "return": 1.0, "length": 1000, "terminated": False, "seed": 0}]}])
    lines = report.falls_lines([walker_run, cheetah_run], [5, 10])
    assert lines[2:] == ["| dataset | target | step 5 | step 10 |", "| --- | ---: | ---: | ---: |",
                         "| walker | 5000 | 50% at 250 | 100% at 11 |", ""]
    assert report.falls_lines([cheetah_run], [10]) == []


@pytest.mark.parametrize("option", ["--results", "--specs", "--odt-results", "--doc", "--datasets-doc", "--readme"])
def test_report_with_a_mistyped_path_names_it_and_leaves_the_page(tmp_path, capsys, option):
    """A mistyped --results once gave a page of pending runs, written over the real one."""
    results, doc = tmp_path / "results", doc_with_block(tmp_path / "results.md")
    (results / "datasets").mkdir(parents=True)
    datasets_doc = tmp_path / "datasets.md"
    datasets_doc.write_text(f"{dataset_report.BEGIN}\n{dataset_report.END}\n")
    paths = {"--specs": str(SPECS), "--results": str(results), "--odt-results": str(tmp_path),
             "--doc": str(doc), "--datasets-doc": str(datasets_doc), "--images": str(tmp_path / "images"),
             "--readme": str(readme_with_block(tmp_path / "README.md"))}
    before = doc.read_text(), datasets_doc.read_text()
    paths[option] = str(tmp_path / "typo")
    assert main(["report", *(x for pair in paths.items() for x in pair)]) == 2
    assert capsys.readouterr().err.startswith(f"seqrl: error: {option} {tmp_path / 'typo'}: no such ")
    assert (doc.read_text(), datasets_doc.read_text()) == before and not (tmp_path / "images").exists()


def test_a_study_trained_in_two_precisions_says_which_seed_used_which(tmp_path):
    """train.precision=auto trains in bf16 on one machine and fp32 on another: a study's table
    names each setting's precisions once its runs differ, and says nothing where they agree."""
    import copy

    from seqrl.experiments.report import RunRecord

    specs_dir = tiny_specs(tmp_path / "specs")
    spec = load_spec(specs_dir / "04_tokenization.yaml")

    def finished(plan, precision):
        config = copy.deepcopy(plan.config)
        config["train"]["precision"] = precision  # what the run's config.yaml records
        record = RunRecord(plan.name, plan.setting, plan.seed, "done", None,
                           [evaluation("Hopper-v5", {3600: [1000.0 + plan.seed]}, 20)], [], config)
        return report.RunResult(plan, "done", record=record)

    plans = expand(spec)  # two settings x seeds 0 and 1
    mixed = [finished(p, "bf16" if p.name == plans[0].name else "fp32") for p in plans]
    lines = report.settings_section(report.SpecResults(specs_dir / "04_tokenization.yaml", spec, mixed))
    rows = [line for line in lines if line.startswith(f"| {plans[0].setting} |") or line.startswith(f"| {plans[2].setting} |")]
    assert [row.split(" | ")[3] for row in rows] == ["2 (bf16: 1, fp32: 1)", "2 (fp32: 2)"]
    assert any("trained in more than one precision" in line for line in lines)
    alike = [finished(p, "fp32") for p in plans]
    lines = report.settings_section(report.SpecResults(specs_dir / "04_tokenization.yaml", spec, alike))
    assert [line.split(" | ")[3] for line in lines if line.startswith("| token_order")] == ["2", "2"]
    assert not any("precision" in line for line in lines)


def test_the_window_sampling_rows_get_the_main_tables_score_on_the_same_dataset_and_seeds(tmp_path):
    """07_window_sampling.yaml changes one thing from the main table: each of its rows sets the
    main table's normalized score beside its own, matched by dataset, target and seed."""
    from seqrl.experiments.report import RunRecord

    def finished(plan, returns):
        record = RunRecord(plan.name, plan.setting, plan.seed, "done", None,
                           [evaluation("Hopper-v5", {3600: returns}, 20)], [], plan.config)
        return report.RunResult(plan, "done", record=record)

    def spec_of(name, seeds):
        spec = load_spec({"name": name, "seeds": seeds, "base": {"train": {"steps": 20}},
                          "settings": [{"name": "hopper-medium", "data.dataset": "hopper-medium-v5"}]})
        return spec, expand(spec)

    main_spec, main_plans = spec_of("main_table", [0, 1])
    main = report.SpecResults(tmp_path / "01_main_table.yaml", main_spec,
                              [finished(main_plans[0], [1000.0, 2000.0]), finished(main_plans[1], [3000.0])])
    spec, plans = spec_of("window_sampling", [0])
    windows = report.SpecResults(tmp_path / "07_window_sampling.yaml", spec, [finished(plans[0], [2500.0])])
    lines = report.settings_section(windows, None, main)
    header = next(line for line in lines if line.startswith("| setting |"))
    assert header.endswith("| D4RL-normalized: mean ± std across seeds | 01_main_table.yaml, the same dataset and seeds: D4RL-normalized |")
    [row] = [line for line in lines if line.startswith("| hopper-medium |")]
    seed0 = np.mean([normalized_score("Hopper-v5", r) for r in (1000.0, 2000.0)])  # seed 0 only, as the row's
    assert row.endswith(f"| {normalized_score('Hopper-v5', 2500.0):.1f} | {seed0:.1f} |")
    both = report.SpecResults(windows.path, load_spec({**spec.raw, "seeds": [0, 1]}), [])
    both.runs = [finished(p, [2500.0]) for p in expand(both.spec)]
    [row] = [line for line in report.settings_section(both, None, main) if line.startswith("| hopper-medium |")]
    seed1 = normalized_score("Hopper-v5", 3000.0)
    assert row.endswith(f"| {np.mean([seed0, seed1]):.1f} ± {np.std([seed0, seed1]):.1f} |")
    missing = report.SpecResults(main.path, main_spec, main.runs[:1])  # the baseline lacks seed 1
    [row] = [line for line in report.settings_section(both, None, missing) if line.startswith("| hopper-medium |")]
    assert row.endswith("| – |")
    alone = next(line for line in report.settings_section(windows) if line.startswith("| setting |"))
    assert alone.endswith("| D4RL-normalized: mean ± std across seeds |")  # no baseline, no column


def test_the_window_sampling_curves_draw_the_main_tables_run_on_the_same_dataset_beside_each_line(tmp_path):
    from seqrl.experiments.report import RunRecord

    def finished(plan, steps):
        evaluations = [evaluation("Hopper-v5", {3600: [1000.0 + step]}, step) for step in steps]
        return report.RunResult(plan, "done", record=RunRecord(plan.name, plan.setting, plan.seed, "done", None,
                                                               evaluations, [], plan.config))

    def spec_of(name, datasets):
        spec = load_spec({"name": name, "seeds": [0], "base": {"train": {"steps": 20}},
                          "settings": [{"name": d, "data.dataset": f"{d}-v5"} for d in datasets]})
        return spec, expand(spec)

    main_spec, main_plans = spec_of("main_table", ["hopper-medium", "hopper-expert", "walker2d-medium"])
    main = report.SpecResults(tmp_path / "01_main_table.yaml", main_spec,
                              [finished(main_plans[0], (10, 20)), finished(main_plans[1], (20,)),
                               finished(main_plans[2], (10, 20))])
    spec, plans = spec_of("window_sampling", ["hopper-medium", "hopper-expert"])
    windows = report.SpecResults(tmp_path / "07_window_sampling.yaml", spec, [finished(p, (10, 20)) for p in plans])
    curves = report.study_curves(windows, main)
    assert list(curves) == ["hopper-medium-v5 (target 3600)", "hopper-expert-v5 (target 3600)"]
    medium = curves["hopper-medium-v5 (target 3600)"]
    assert list(medium) == ["hopper-medium (07_window_sampling.yaml)", "hopper-medium (01_main_table.yaml)"]
    assert medium["hopper-medium (01_main_table.yaml)"] == ([main.runs[0]], 3600.0)
    # the main table's hopper-expert has no curve (one evaluation): its panel has the study's line alone
    assert list(curves["hopper-expert-v5 (target 3600)"]) == ["hopper-expert (07_window_sampling.yaml)"]
    # without a baseline the lines keep their settings' names
    assert list(report.study_curves(windows)["hopper-medium-v5 (target 3600)"]) == ["hopper-medium"]
    assert report.plot_study_curves(windows, tmp_path / "w.png", baseline=main).read_bytes()[:4] == b"\x89PNG"
    assert report.study_curves(report.SpecResults(windows.path, spec, [])) == {}


def test_the_window_sampling_baseline_joins_the_main_tables_extra_seeds(tmp_path):
    """Seeds 1 and 2 of the start-drawn arm are the main table's extra seeds (06_main_table_seeds.yaml)."""
    def spec_of(name, seeds):
        spec = load_spec({"name": name, "seeds": seeds, "base": {"train": {"steps": 20}},
                          "settings": [{"name": "hopper-medium", "data.dataset": "hopper-medium-v5"}]})
        return report.SpecResults(tmp_path / f"{name}.yaml", spec, [report.RunResult(p, "pending") for p in expand(spec)])

    main, seeds, windows = spec_of("main_table", [0]), spec_of("main_table_seeds", [1, 2]), spec_of("window_sampling", [0, 1, 2])
    by_name = {s.spec.name: s for s in (main, seeds, windows)}
    baseline = report._baseline_of(windows, by_name)
    assert [r.plan.seed for r in baseline.runs] == [0, 1, 2] and baseline.spec is main.spec
    assert report._baseline_of(main, by_name) is None
    assert [r.plan.seed for r in report._baseline_of(windows, {"main_table": main}).runs] == [0]


def test_a_committed_source_run_whose_model_is_gone_is_trained_again(tmp_path):
    """A run that other runs start from (train.init_from) counts as committed only while its run
    folder holds its model: models are never committed."""
    import yaml as _yaml

    spec_path = tmp_path / "11_transfer_sources.yaml"
    spec_path.write_text(_yaml.safe_dump({"name": "transfer_sources", "base": {"train": {"steps": 20}},
                                          "settings": [{"name": "hopper-medium", "data.dataset": "hopper-medium-v5"}]}))
    spec = load_spec(spec_path)
    plan = expand(spec)[0]
    results, sweep_dir = tmp_path / "results", tmp_path / "root" / "transfer_sources"
    committed = campaign.committed_folder(results, spec.name, plan.setting, plan.seed)
    write_run(committed, plan, [evaluation("Hopper-v5", {3600: [1000.0]}, 20)])
    (committed / "done.json").write_text(json.dumps({"config_sha256": plan.config_sha256}))
    hooks = campaign.campaign_hooks(spec, spec_path, None, results, sweep_dir=sweep_dir)
    assert hooks.finished_copy(plan) is None  # no run folder: its model is gone
    (campaign.run_folder(sweep_dir, plan) / "model").mkdir(parents=True)
    assert hooks.finished_copy(plan) == committed
