"""What a sweep's report and dry run say about what the runs actually use: their budget, their data."""

from seqrl.experiments import make_report, run_sweep
from tests.experiments.test_sweep_runner import tiny_spec
from tests.test_cli import seqrl


def test_report_states_the_settings_the_runs_used(tmp_path, hopper_hdf5):
    spec = tiny_spec(hopper_hdf5, budget="2 runs x 100k steps, 100 episodes", seeds=[0, 1])
    run_sweep(spec, tmp_path / "sweep", workers=1, overrides=["train.steps=6", "eval.episodes=1"], log=None)
    markdown = make_report(tmp_path / "sweep", tmp_path / "report").markdown
    assert "Budget in the spec (the command-line overrides below changed it): 2 runs x 100k steps" in markdown
    assert "| `train.steps` | 6 |" in markdown and "| `eval.episodes` | 1 |" in markdown
    assert "| `train.eval_every` | 5 |" in markdown and "| `eval.target_returns` | [500.0, 250.0] |" in markdown
    assert "Overridden on the command line: `train.steps=6`, `eval.episodes=1`." in markdown


def test_report_without_overrides_keeps_the_budget_and_lists_differing_values(tmp_path, hopper_hdf5):
    spec = tiny_spec(hopper_hdf5, budget="tiny", settings=[{"name": "short", "train.steps": 4},
                                                           {"name": "long", "train.steps": 6}])
    run_sweep(spec, tmp_path / "sweep", workers=1, log=None)
    markdown = make_report(tmp_path / "sweep", tmp_path / "report").markdown
    assert "\nBudget: tiny\n" in markdown and "Overridden on the command line" not in markdown
    assert "| `train.steps` | 4, 6 (differs between runs) |" in markdown


def test_dry_run_names_the_missing_datasets_and_how_to_make_them(tmp_path, hopper_hdf5):
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        "name: data\nbase: {train: {steps: 10}}\nseeds: 2\nsettings:\n"
        f"  - {{name: here, data.dataset: {hopper_hdf5}}}\n"
        "  - {name: made, data.dataset: walker2d-medium-v5}\n"
        "  - {name: file, data.dataset: nowhere/hopper.hdf5}\n"
    )
    proc = seqrl("sweep", spec, "--dry-run", "--sweep-dir", tmp_path / "sweep")
    assert "6 runs in" in proc.stdout and "2 pending, 4 no dataset" in proc.stdout
    assert "| made/seed=0 | no dataset | walker2d-medium-v5 is missing |" in proc.stdout
    assert proc.stdout.rstrip().endswith(
        "2 dataset(s) missing:\n"
        "  walker2d-medium-v5 (2 runs): seqrl data make walker2d-medium-v5\n"
        "  nowhere/hopper.hdf5 (2 runs): no such file, folder or Minari id (seqrl data list shows what is in the store)"
    )
    assert not (tmp_path / "sweep").exists()
