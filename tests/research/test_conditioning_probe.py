"""The return-conditioning probe on hand-made inputs: its windows and its three measures."""

import numpy as np

from research.conditioning import probe
from seqrl.data.dataset import TrajectoryDataset


def tiny_dataset():
    # two episodes, 25 and 30 steps; observation = (episode, step), reward 1 a step
    lengths = (25, 30)
    obs = np.concatenate([np.stack([np.full(n, e), np.arange(n)], 1) for e, n in enumerate(lengths)]).astype(np.float32)
    terminals = np.zeros(len(obs), bool)
    terminals[[24, 54]] = True
    return TrajectoryDataset(observations=obs, actions=obs[:, 1:] / 100, rewards=np.ones(len(obs), np.float32),
                             terminals=terminals, timeouts=np.zeros(len(obs), bool))


def test_windows_lie_whole_inside_an_episode_with_its_returns_to_go():
    w = probe.draw_windows(tiny_dataset(), count=50, starts=2, seed=1)
    assert w["states"].shape == (50, probe.K, 2) and w["rtg"].shape == (50, probe.K)
    episode, step = w["states"][..., 0], w["states"][..., 1]
    assert (episode == episode[:, :1]).all() and (np.diff(step, axis=1) == 1).all()
    assert np.array_equal(step, w["timesteps"])
    lengths = np.where(episode == 0, 25, 30)
    np.testing.assert_array_equal(w["rtg"], lengths - step)  # reward 1 a step: steps left, this one included
    assert sorted(w["first_states"][:, 1].tolist()) == [0.0, 0.0]


def test_an_actor_that_ignores_the_return_has_no_sensitivity_and_one_that_reads_it_has_the_raise():
    w = probe.draw_windows(tiny_dataset(), count=8, starts=2)
    deaf = probe.probe(lambda s, a, g, t: a[:, -1] * 0 + 0.5, w)
    assert deaf["window_sensitivity"] == 0.0 and deaf["start_sensitivity"] == 0.0
    assert deaf["imitation_error"] == np.abs(0.5 - w["actions"][:, -1]).mean()
    reader = probe.probe(lambda s, a, g, t: np.repeat(g[:, -1:] / 1000, a.shape[-1], 1), w)
    assert np.isclose(reader["window_sensitivity"], probe.RAISE / 1000)
    assert np.isclose(reader["start_sensitivity"], (probe.TARGETS[0] - probe.TARGETS[1]) / 1000)


def test_the_table_has_a_row_per_arm_and_seed_and_a_column_per_step(tmp_path):
    import json

    (tmp_path / "hopper-medium-v5").mkdir()
    measures = {"window_sensitivity": 0.0123, "start_sensitivity": 0.5, "imitation_error": 0.25}
    for arm, steps in (("corl", (2000,)), ("seqrl-fp32", (1000, 2000))):
        (tmp_path / "hopper-medium-v5" / f"{arm}-seed=3.json").write_text(json.dumps(
            {"program": arm.split("-")[0], "arm": arm, "seed": 3, "steps": {str(s): measures for s in steps}}))
    text = probe.render(tmp_path)
    assert "| arm | seed | 1000 | 2000 |" in text
    assert "| corl | 3 |  | 0.012 |" in text and "| seqrl-fp32 | 3 | 0.012 | 0.012 |" in text
    assert text.count("| seqrl-fp32 | 3 |") == 3  # one table per measure


def test_the_committed_probe_block_matches_the_records():
    assert probe.main(["table", "--check"]) == 0, "run python research/conditioning/probe.py table"
