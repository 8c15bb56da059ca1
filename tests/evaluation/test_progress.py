"""The evaluation bar counts episodes, so it reaches its end also when episodes end early."""

import numpy as np
import tqdm

from seqrl.envs.make import env_factory
from seqrl.evaluation.rollout import run_episodes
from tests.evaluation.test_pipelined import agent


class RecordingBar:
    made = []

    def __init__(self, total, **kwargs):
        self.total, self.n, self.kwargs, self.postfix = total, 0, kwargs, {}
        RecordingBar.made.append(self)

    def update(self, k):
        self.n += k

    def set_postfix(self, refresh=True, **values):
        self.postfix = values

    def close(self):
        pass


def test_eval_bar_counts_episodes_to_the_end_when_they_end_early(monkeypatch):
    monkeypatch.setattr(tqdm, "tqdm", RecordingBar)
    env_fn = env_factory("Hopper-v5", max_episode_steps=1000)  # random-ish actions: Hopper falls long before 1000
    rollouts = run_episodes(agent(), env_fn, np.array([3600.0, 1800.0, 900.0]), [0, 1, 2], 1000, progress=True)
    assert rollouts.lengths.max() < 1000
    bar = RecordingBar.made[-1]
    assert bar.kwargs["unit"] == "episode" and (bar.n, bar.total) == (3, 3)
    assert bar.postfix == {"step": int(rollouts.lengths.max()), "live": 0}
