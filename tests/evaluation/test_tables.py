"""Evaluation and report tables name the normalized score they show."""

import numpy as np

from seqrl.evaluation.rollout import Rollouts, summarize
from seqrl.experiments.report import Row, render_markdown, results_table
from seqrl.experiments.report import Study


def result(env_id):
    rollouts = Rollouts(np.array([10.0, 20.0]), np.array([100, 200]), np.zeros(2, bool), np.array([5.0, 5.0]), [0, 1],
                        300, 1.0)
    return summarize(env_id, rollouts)


def row(env_id):
    return Row("s", env_id, 5.0, (10,), 1, 2, 15.0, 0.0, 150.0, 0.0, 1.0, 0.0, np.array([10.0, 20.0]))


def test_atari_tables_say_gamer_normalized_and_mujoco_tables_d4rl():
    assert "| gamer-normalized score |" in result("ALE/Breakout-v5").table().splitlines()[0]
    assert "| D4RL-normalized score |" in result("Hopper-v5").table().splitlines()[0]
    assert "| normalized score |" in result("Pendulum-v1").table().splitlines()[0]
    assert results_table([row("ALE/Pong-v5")]).splitlines()[0].endswith("| gamer-normalized score |")
    study = Study("s", "", "", ["s"], [])
    atari = render_markdown(study, [row("ALE/Pong-v5")], [])
    assert "0 = random, 100 = human gamer" in atari and "D4RL" not in atari
    assert "D4RL-normalized scores: 0 = random, 100 = expert" in render_markdown(study, [row("Hopper-v5")], [])
