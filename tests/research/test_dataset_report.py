"""docs/datasets.md's statistics: records of the local datasets, the table made from them."""

import json
from pathlib import Path

import pytest

from research.campaign.cli import main
from seqrl.collection.datasets import make_dataset
from research.campaign import datasets as report

REPO = Path(__file__).resolve().parents[2]
PAGE = f"# Datasets\n\nprose\n\n{report.BEGIN}\nold\n{report.END}\n\nmore prose\n"


def _record(name, episodes, mean, seed=0, mujoco="4.2.0"):
    stats = {"episodes": episodes, "transitions": 1000000, "return_min": 1.0, "return_max": 2.0,
             "return_mean": mean, "return_std": 0.5}
    provenance = None if seed is None else {"seed": seed, "made_with": {"mujoco": mujoco, "seqrl": "0.1.0"}}
    return {"name": name, "minari_id": f"seqrl/{name}", "statistics": stats, "provenance": provenance}


def test_rows_in_level_order_beside_d4rl_with_the_targets_judged():
    records = {r["name"]: r for r in [_record("hopper-expert-v5", 1000, 3000.0), _record("hopper-medium-v5", 2000, 1422.1 * 1.25, seed=None),
                                      _record("ant-random-v5", 50, -53.0), _record("hopper-medium-v4", 2000, 1422.1)]}
    rows = report.render(records).splitlines()[2:]
    assert [r.split(" | ")[0] for r in rows] == [
        "| D4RL hopper-medium-v2", "| seqrl hopper-medium-v5", "| seqrl hopper-medium-v4",
        "| D4RL hopper-expert-v2", "| seqrl hopper-expert-v5", "| seqrl ant-random-v5"]
    assert "| 125% (target ±20%: not met) | not recorded |" in rows[1]
    assert "| 100% (target ±20%: met) | seed 0, MuJoCo 4.2.0, seqrl 0.1.0 |" in rows[2]
    assert "| 85.4% (target ≥ 90%: **not met**) |" in rows[4]  # 3000 / 3511.4
    assert rows[5].endswith("| -53.0 | 0.5 |  | seed 0, MuJoCo 4.2.0, seqrl 0.1.0 |")  # no D4RL Ant


def test_ant_levels_are_judged_against_d4rl_s_reference_score():
    # no D4RL Ant dataset figures: the expert score 3879.7 (D4RL's normalisation) and a third of it
    records = {r["name"]: r for r in [_record("ant-expert-v5", 1000, 3500.0), _record("ant-medium-v5", 1000, 1000.0)]}
    rows = report.render(records).splitlines()[2:]
    assert "| 77% of a third of D4RL's expert score (target ±20%: not met) |" in rows[0]  # 1000 / 1293.2
    assert "| 90.2% of D4RL's expert score 3879.7 (target ≥ 90%: met) |" in rows[1]  # 3500 / 3879.7


def test_collect_records_the_stores_datasets_and_the_report_round_trips(tmp_path):
    make_dataset("hopper-random-v5", seed=4, transitions=300, num_envs=2, progress=False)
    dest = tmp_path / "datasets"
    [path] = report.collect_datasets(dest)
    record = json.loads(path.read_text())
    assert path.name == "hopper-random-v5.json" and record["statistics"]["transitions"] == 300
    assert record["provenance"]["seed"] == 4 and record["provenance"]["policy_files"] == []
    assert report.collect_datasets(dest) == []  # unchanged: not rewritten

    def no_loading(*args, **kwargs):
        raise AssertionError("a dataset whose files match its record was loaded again")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("seqrl.data.formats.load_dataset", no_loading)
        assert report.collect_datasets(dest) == []
    # the same dataset made again later (a wiped machine, every session): the record is kept
    make_dataset("hopper-random-v5", seed=4, transitions=300, num_envs=2, progress=False, overwrite=True)
    provenance = report.dataset_folder("hopper-random-v5")[1] / "provenance.json"
    provenance.write_text(json.dumps({**json.loads(provenance.read_text()), "made_at": "2027-01-01T00:00:00+00:00"}))
    with pytest.MonkeyPatch.context() as patch:  # nor loaded again to find that out
        patch.setattr("seqrl.data.formats.load_dataset", no_loading)
        assert report.collect_datasets(dest) == [] and json.loads(path.read_text()) == record
    # a record written before the fingerprint left out made_at gets today's fingerprint once, and
    # keeps when the dataset was first made
    path.write_text(json.dumps({**record, "files_fingerprint": "from-an-older-seqrl"}))
    [updated] = report.collect_datasets(dest)
    assert json.loads(updated.read_text()) == record and report.collect_datasets(dest) == []
    make_dataset("hopper-random-v5", seed=5, transitions=400, num_envs=2, progress=False, overwrite=True)
    [again] = report.collect_datasets(dest)  # remade: its files changed, so it is read again
    assert json.loads(again.read_text())["statistics"]["transitions"] == 400

    doc = tmp_path / "datasets.md"
    doc.write_text(PAGE)
    assert not report.check_report(dest, doc)
    report.write_report(dest, doc)
    text = doc.read_text()
    assert text.startswith("# Datasets\n\nprose\n\n") and text.endswith(f"{report.END}\n\nmore prose\n")
    assert "| seqrl hopper-random-v5 | " in text and "| seed 5, MuJoCo" in text  # the remade one
    assert report.check_report(dest, doc)


def test_report_check_names_the_stale_page(tmp_path, capsys):
    specs = REPO / "research" / "campaign" / "specs"
    results = tmp_path / "results"
    (results / "datasets").mkdir(parents=True)
    (results / "datasets" / "hopper-random-v5.json").write_text(json.dumps(_record("hopper-random-v5", 10, 18.0)))
    results_doc, datasets_doc = tmp_path / "results.md", tmp_path / "datasets.md"
    from research.campaign.report import BEGIN, END, GLANCE_BEGIN, GLANCE_END

    results_doc.write_text(f"{BEGIN}\n{END}\n")
    datasets_doc.write_text(PAGE)
    readme = tmp_path / "README.md"  # never the repository's
    readme.write_text(f"{GLANCE_BEGIN}\n{GLANCE_END}\n")
    args = ["report", "--specs", str(specs), "--results", str(results), "--doc", str(results_doc),
            "--images", str(tmp_path / "images"), "--datasets-doc", str(datasets_doc), "--readme", str(readme)]
    assert main(args) == 0
    assert main([*args, "--check"]) == 0
    datasets_doc.write_text(PAGE)
    assert main([*args, "--check"]) == 1
    assert f"{datasets_doc}: the statistics block differs" in capsys.readouterr().err


@pytest.mark.parametrize("folder", ["research/results/campaign/datasets"])
def test_committed_datasets_page_matches_the_committed_records(folder):
    assert report.check_report(REPO / folder, REPO / "docs" / "datasets.md"), \
        "docs/datasets.md is out of date with research/results/campaign/datasets/: run `python -m research.campaign report` and commit"
