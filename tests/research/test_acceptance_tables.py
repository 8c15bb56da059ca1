"""research/acceptance_tables.py: the early acceptance sections' tables in docs/results/ (first-runs.md, odt.md, atari.md) are
made from the committed evaluation files, and the page matches them."""

import importlib.util
import json
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("acceptance_tables", ROOT / "research" / "acceptance_tables.py")
tables = importlib.util.module_from_spec(spec)
spec.loader.exec_module(tables)


def summary(target, ret, ret_std, length, length_std, score, score_std, episodes=20):
    return {"target_return": target, "episodes": episodes, "return_mean": ret, "return_std": ret_std,
            "length_mean": length, "length_std": length_std, "normalized_mean": score, "normalized_std": score_std}


def write_eval(path: Path, env_id: str, summaries: list[dict], **extra) -> None:
    path.write_text(json.dumps({"env_id": env_id, "summaries": summaries, "episodes": [], "env_steps": 0,
                                "seconds": 1.0, **extra}))


def test_the_committed_page_matches_the_committed_files():
    assert tables.main(["--check"]) == 0


def test_an_atari_row_reads_the_dataset_updates_and_actions_from_the_file_name(tmp_path):
    name = "dt-pong-epsilon-greedy-v5_step1600_argmax.json"
    write_eval(tmp_path / name, "ALE/Pong-v5", [summary(20.0, -15.3, 2.94, 964.04, 71.9, 15.32, 8.1)])
    block = tables.atari_block(tmp_path, [(name, "Pong")]).splitlines()
    assert block[2] == ("| Pong | pong-epsilon-greedy-v5 | 1600 | argmax | 20 | 20 | -15.3 ± 2.9 | 964.0 ± 71.9 "
                        "| 15.3 ± 8.1 | -20.7 |")
    assert tables.atari_file_facts("dt-breakout-ppo-replay-v5_step1500.json") == ("breakout-ppo-replay-v5", 1500, "sampled")
    with pytest.raises(ValueError, match="notes.json"):
        tables.atari_file_facts("notes.json")


def test_the_odt_table_labels_the_first_and_last_rounds_and_counts_online_steps(tmp_path):
    write_eval(tmp_path / tables.DT_HOPPER, "Hopper-v5", [summary(3600.0, 1404.33, 517.14, 421.06, 150.33, 43.77, 15.89, 100),
                                                           summary(1800.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 100)])
    (tmp_path / tables.ODT_RUN).mkdir()
    for n, steps, ret in [(0, 0, 1552.5), (25, 8824, 1177.8), (100, 36570, 714.8)]:
        write_eval(tmp_path / tables.ODT_RUN / f"round_{n:05d}.json", "Hopper-v5",
                   [summary(3600.0, ret, 1.0, 2.0, 3.0, 4.0, 5.0, 100)], round=n, online_env_steps=steps)
    rows = tables.odt_block(tmp_path).splitlines()[2:]
    assert rows == [
        "| offline DT, for comparison (section above, 10k steps) | 0 | 1404.3 ± 517.1 | 421.1 ± 150.3 | 43.8 ± 15.9 |",
        "| ODT after pretraining (round 0) | 0 | 1552.5 ± 1.0 | 2.0 ± 3.0 | 4.0 ± 5.0 |",
        "| round 25 | 8.8k | 1177.8 ± 1.0 | 2.0 ± 3.0 | 4.0 ± 5.0 |",
        "| ODT after finetuning (round 100) | 36.6k | 714.8 ± 1.0 | 2.0 ± 3.0 | 4.0 ± 5.0 |",
    ]


def test_check_fails_when_a_committed_file_changes(tmp_path, monkeypatch):
    results = tmp_path / "results"
    shutil.copytree(tables.RESULTS, results, ignore=shutil.ignore_patterns("*.png"))
    docs = tmp_path / "docs"
    shutil.copytree(tables.DOCS, docs)
    doc = docs / tables.PAGES["dt-hopper-table"]
    monkeypatch.setattr(tables, "RESULTS", results)
    monkeypatch.setattr(tables, "DOCS", docs)
    assert tables.main(["--check"]) == 0
    data = json.loads((results / tables.DT_HOPPER).read_text())
    data["summaries"][0]["return_mean"] += 10.0
    (results / tables.DT_HOPPER).write_text(json.dumps(data))
    assert tables.main(["--check"]) == 1
    assert tables.main([]) == 0
    assert "| 3600 | 100 | 1414.3 ± 517.1 |" in doc.read_text()
    assert tables.main(["--check"]) == 0
