"""The benchmark suite at its smoke size (seconds), and the baselines it measures against.

The benchmarks themselves are not part of the test suite; these tests check that every one of
them runs and reports, and that the reference re-implementations compute what seqrl computes
(a baseline that did something else would make every ratio meaningless).
"""

import json

import numpy as np
import pytest
import torch

from benchmarks import run
from benchmarks.baselines import ReferenceBatcher, ReferenceTrainer, discount_cumsum_loop, serial_evaluate
from benchmarks.common import FULL_LENGTH_EPISODES, hopper_model, synthetic_hopper
from seqrl.data.dataset import TrajectoryDataset
from seqrl.data.sampling import SamplerConfig, WindowSampler, window_indices


@pytest.fixture(autouse=True)
def one_thread():
    torch.set_num_threads(1)


def smoke(tmp_path, names):
    args = ["--size", "smoke", "--threads", "1", "--results-dir", str(tmp_path / "results"), "--output", str(tmp_path / "B.md")]
    for name in names:
        args += ["--only", name]
    assert run.main(args) == 0
    return (tmp_path / "B.md").read_text()


def check_report(tmp_path, text, names):
    for name in names:
        result = json.loads((tmp_path / "results" / f"{name}.json").read_text())
        assert result["rows"] and result["goals"], name
        assert all(np.isfinite(row["value"]) and row["value"] > 0 for row in result["rows"]), name
        assert result["machine"]["cpu"] and result["machine"]["torch"] == torch.__version__
        assert f"### {name}:" in text
        assert f"python -m benchmarks.run --only {name} --size smoke" in text
    # smoke figures are never presented as results
    assert text.count("**Preliminary**") == len(names)
    assert "| yes |" not in text and "| **no** |" not in text


def test_in_process_benchmarks_run_and_report(tmp_path):
    names = ["train-speed", "eval-speed", "protocol", "sampling"]
    text = smoke(tmp_path, names)
    check_report(tmp_path, text, names)
    eval_speed = json.loads((tmp_path / "results" / "eval-speed.json").read_text())
    assert any("differ by at most" in note for note in eval_speed["notes"])


def test_subprocess_benchmarks_run_and_report(tmp_path):
    names = ["sac", "dataset-time", "memory"]
    text = smoke(tmp_path, names)
    check_report(tmp_path, text, names)
    memory = json.loads((tmp_path / "results" / "memory.json").read_text())
    assert all(0.05 < row["value"] < 8 for row in memory["rows"])  # GiB: a real process, not a unit slip


def test_bf16_quality_runs_both_sides_and_judges_nothing_at_smoke_size(tmp_path):
    smoke(tmp_path, ["bf16-quality"])
    result = json.loads((tmp_path / "results" / "bf16-quality.json").read_text())
    labels = [row["label"] for row in result["rows"]]
    # per target: the fp32 score, bf16 training's score, and the fp32 model under bf16 inference
    for target in ("3600", "1800"):
        assert sum(label.startswith(f"target {target},") for label in labels) == 3
    assert any("bf16 inference" in label for label in labels)
    assert [goal["met"] for goal in result["goals"]] == [None, None]
    assert result["settings"]["threads_per_side"] == 1


def test_foreign_load_is_machine_busy_time_less_this_process_and_its_children(monkeypatch):
    from benchmarks import common

    busy, own, wall = [100.0], [20.0], [50.0]  # seconds: machine busy time, own CPU time, clock
    monkeypatch.setattr(common.ForeignLoad, "_sample", staticmethod(lambda: (busy[0], own[0], wall[0])))
    load = common.ForeignLoad()
    busy[0], own[0], wall[0] = 110.0, 23.0, 54.0  # 10 s busy in 4 s, 3 of them this process's
    assert load.cores() == pytest.approx(7.0 / 4.0)
    busy[0] = 112.0  # the machine cannot be less busy than this process: never negative
    own[0] = 40.0
    assert load.cores() == 0.0


def test_foreign_load_counts_a_process_it_does_not_wait_for():
    import subprocess
    import sys
    import time

    from benchmarks.common import ForeignLoad

    load = ForeignLoad()
    busy = subprocess.Popen([sys.executable, "-c", "import time\nt=time.time()\nwhile time.time()-t<1.0: pass"])
    time.sleep(1.2)
    foreign = load.cores()  # the child has ended but is not waited for: its CPU time is not ours
    busy.wait()
    assert foreign is not None and foreign > 0.4


def test_report_cells_keep_their_pipes_inside():
    from benchmarks.common import Goal, Result, Row

    result = Result("bf16-quality", "t", "full", rows=[Row("a | b", 1.0, "mean", None, "|Δ| = 2")],
                    goals=[Goal("g", "|Δ mean| ≤ 1", "within", True)], machine={"cores": 2, "other_processes_cores": 0.0})
    for table, columns in ((run.summary([result]), 6), (run.section(result), 5)):
        lines = [line for line in table.splitlines() if line.startswith("| ")]
        assert lines
        for line in lines:
            assert len(line.replace("\\|", "").split("|")) - 2 == columns, line


def test_report_keeps_other_benchmarks_results(tmp_path):
    smoke(tmp_path, ["sampling"])
    text = smoke(tmp_path, ["train-speed"])
    assert "### sampling:" in text and "### train-speed:" in text


# ----------------------------------------------------------------------------------------------
# The baselines compute what seqrl computes


def tiny_dataset():
    # two episodes (lengths 4 and 2); observation i holds the flat step index, so rows can be traced
    n = 6
    obs = np.repeat(np.arange(n, dtype=np.float32)[:, None], 2, axis=1)
    rewards = np.array([1.0, 2.0, 3.0, 4.0, 10.0, 20.0], dtype=np.float32)
    terminals = np.array([0, 0, 0, 1, 0, 1], dtype=bool)
    return TrajectoryDataset(observations=obs, actions=np.stack([obs[:, 0], -obs[:, 0]], 1) / 10, rewards=rewards,
                             terminals=terminals, timeouts=np.zeros(n, bool))


def test_discount_cumsum_loop_is_the_suffix_sum():
    np.testing.assert_allclose(discount_cumsum_loop(np.array([1.0, 2.0, 3.0])), [6.0, 5.0, 3.0])
    np.testing.assert_allclose(discount_cumsum_loop(np.array([1.0, 2.0]), gamma=0.5), [2.0, 2.0])


def test_reference_batches_match_the_window_sampler_on_real_steps():
    dataset = tiny_dataset()
    mean, std = np.array([1.0, 1.0], np.float32), np.array([2.0, 2.0], np.float32)
    K = 3
    reference = ReferenceBatcher(dataset, mean, std, context_length=K, return_scale=10.0, seed=0)
    sampler = WindowSampler(dataset, SamplerConfig(context_length=K, return_scale=10.0), mean, std)
    batch = reference.sample(200)
    seen_starts = set()
    for row in range(200):
        mask = batch["mask"][row].numpy() > 0
        first = int(round(batch["states"][row, mask][0, 0].item() * 2.0 + 1.0))  # un-normalise the step index
        seen_starts.add(first)
        idx, seqrl_mask = window_indices(dataset.episode_starts, dataset.episode_lengths, np.array([first]), K)
        ours = sampler.gather(idx, seqrl_mask)
        assert np.array_equal(mask, seqrl_mask[0])
        np.testing.assert_allclose(batch["states"][row, mask].numpy(), ours["states"][0, mask], atol=1e-6)
        np.testing.assert_allclose(batch["actions"][row, mask].numpy(), ours["actions"][0, mask], atol=1e-6)
        np.testing.assert_allclose(batch["returns_to_go"][row, :-1][mask].numpy(), ours["returns_to_go"][0, mask], atol=1e-6)
        assert np.array_equal(batch["timesteps"][row, mask].numpy(), ours["timesteps"][0, mask])
        # the DT code's padding: actions -10, states 0 before normalisation
        assert torch.all(batch["actions"][row, ~mask] == -10.0)
        np.testing.assert_allclose(batch["states"][row, ~mask].numpy(), ((0 - mean) / std)[None].repeat((~mask).sum(), 0))
    assert seen_starts == set(range(6))  # every step of every episode can start a window


def test_reference_trainer_learns():
    dataset = synthetic_hopper(2_000, min_len=50, max_len=200)
    mean, std = dataset.observations.mean(0), dataset.observations.std(0) + 1e-6
    model = hopper_model("smoke", predict_state=True, predict_return=True)
    trainer = ReferenceTrainer(model, ReferenceBatcher(dataset, mean, std, model.config.context_length), batch_size=16,
                               learning_rate=1e-3, warmup_steps=1)
    losses = [trainer.train_step() for _ in range(30)]
    assert np.mean(losses[-5:]) < np.mean(losses[:5])


def test_serial_evaluation_equals_the_batched_evaluator():
    from seqrl.envs.make import env_factory
    from seqrl.evaluation.agent import DTAgent
    from seqrl.evaluation.rollout import evaluate

    model = hopper_model("smoke", dropout=0.0).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.3)  # actions that vary from step to step
    mean, std = np.linspace(-1, 1, 11).astype(np.float32), np.full(11, 2.0, np.float32)
    max_len = 12  # longer than the context (5): the window slides
    env_fn = env_factory("Hopper-v5", max_episode_steps=max_len, **FULL_LENGTH_EPISODES)
    serial = serial_evaluate(model, env_fn, [3600.0, 3600.0, 1800.0], [7, 8, 7], mean, std, 1000.0, max_len)
    agent = DTAgent(model, mean, std, 1000.0)
    batched = evaluate(agent, "Hopper-v5", (3600.0, 1800.0), 2, max_len, seed=7, env_kwargs=FULL_LENGTH_EPISODES).episodes
    batched_returns = [batched[0]["return"], batched[1]["return"], batched[2]["return"]]
    np.testing.assert_allclose([e["return"] for e in serial], batched_returns, atol=1e-5)
    assert [e["length"] for e in serial] == [max_len] * 3
    assert len({round(r, 3) for r in batched_returns}) > 1  # targets and seeds matter: not a constant policy


def test_learning_benchmark_runs_and_reports(tmp_path):
    text = smoke(tmp_path, ["learning"])
    result = json.loads((tmp_path / "results" / "learning.json").read_text())
    labels = [row["label"] for row in result["rows"]]
    assert labels == [f"{arm}{suffix}" for arm in ("default", "reference DT")
                      for suffix in (", target 3600: normalized score, mean of 1 seed(s)",
                                     ", target 1800: normalized score, mean of 1 seed(s)", ": action loss, last 500 updates")]
    assert all(np.isfinite(row["value"]) for row in result["rows"])
    assert [goal["met"] for goal in result["goals"]] == [None, None]  # a smoke size judges nothing
    assert "### learning:" in text and "**Preliminary**" in text


def test_learning_ablation_runs_every_arm(tmp_path):
    from benchmarks.learning_ablation import ARMS

    smoke(tmp_path, ["learning-ablation"])
    result = json.loads((tmp_path / "results" / "learning-ablation.json").read_text())
    assert [row["label"] for row in result["rows"]] == [f"{name}, seed 0" for name in ARMS]
    assert all(np.isfinite(row["value"]) and row["value"] > 0 for row in result["rows"])


def test_reference_dt_hides_padding_and_the_future():
    from benchmarks.learning_ablation import ReferenceDT

    torch.manual_seed(0)
    model = ReferenceDT(state_dim=4, act_dim=2, activation="gelu", width=16, layers=1).eval()
    states, actions, rtg = torch.randn(1, 20, 4), torch.randn(1, 20, 2), torch.randn(1, 20, 1)
    timesteps, mask = torch.arange(20)[None], torch.ones(1, 20, dtype=torch.bool)
    mask[0, 15:] = False
    out = model(states, actions, rtg, timesteps, mask)
    changed = states.clone()
    changed[0, 10:] += 5.0  # a later state and the padding change no earlier action
    assert torch.allclose(model(changed, actions, rtg, timesteps, mask)[0, :10], out[0, :10], atol=1e-6)
    later = actions.clone()
    later[0, 5] += 5.0  # a_5 is read from s_5's token, which comes before a_5
    assert torch.allclose(model(states, later, rtg, timesteps, mask)[0, :6], out[0, :6], atol=1e-6)


def test_docs_blocks_quote_the_committed_benchmark_results():
    results = run.load_results(run.ROOT / "research" / "results" / "benchmarks")
    for doc in run.DOCS_WITH_BLOCKS:
        text = doc.read_text()
        assert run.refresh_blocks(text, results) == text, f"{doc}: run `python -m benchmarks.run --report-only`"


def test_refresh_blocks_replaces_only_measured_blocks():
    from benchmarks.common import Result, Row

    result = Result("learning", "a title", "full", rows=[Row("a row", 1.5, "score")])
    text = "intro\n<!-- benchmark:learning -->\nold\n<!-- /benchmark -->\n<!-- benchmark:sac -->\nkept\n<!-- /benchmark -->\n"
    new = run.refresh_blocks(text, [result])
    assert "old" not in new and "#### learning: a title" in new and "| a row | 1.5 | score |" in new
    assert "<!-- benchmark:sac -->\nkept\n<!-- /benchmark -->" in new and new.startswith("intro\n")


def test_campaign_throughput_times_both_ways(tmp_path):
    smoke(tmp_path, ["campaign-throughput"])
    result = json.loads((tmp_path / "results" / "campaign-throughput.json").read_text())
    assert [row["label"] for row in result["rows"]] == ["reference: one run at a time, two torch threads",
                                                        "two runs side by side, one torch thread each"]
    serial, side = (row["value"] for row in result["rows"])
    assert serial > 0 and side > 0 and result["rows"][1]["ratio"] == pytest.approx(side / serial)
    assert result["goals"][0]["measured"].startswith(("side by side", "one at a time"))


def test_learning_goal_allows_two_standard_errors_of_the_difference():
    from benchmarks.learning import TOLERANCE, allowed_shortfall

    # variances of the means: 200 / 2 and 800 / 2, so 2 * sqrt(500)
    assert allowed_shortfall([0.0, 20.0], [10.0, 50.0]) == pytest.approx(2 * np.sqrt(500.0))
    assert allowed_shortfall([40.0, 41.0], [50.0, 51.0]) == TOLERANCE  # seeds that agree: the floor
    assert allowed_shortfall([40.0], [30.0, 50.0]) == pytest.approx(2 * np.sqrt(200.0 / 2))  # one seed: its own spread unknown
