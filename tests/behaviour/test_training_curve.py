"""The SAC training curve a shipped policy comes with: every evaluation a point, the chosen steps marked."""

import matplotlib.image
import numpy as np

from seqrl.behaviour.sac_config import SACConfig
from seqrl.behaviour.sac_plots import plot_training_curve

COLORS = {"curve": (31, 119, 180), "medium": (255, 127, 14), "expert": (44, 160, 44)}  # tab:blue, orange, green


def pixels_of(image, rgb):
    return int((np.abs(image[..., :3] * 255 - np.array(rgb)) < 8).all(axis=-1).sum())


def test_a_single_evaluation_is_drawn_and_the_chosen_steps_are_marked(tmp_path):
    cfg = SACConfig(env_id="Hopper-v5")
    one = [{"kind": "train", "step": 500}, {"kind": "eval", "step": 1000, "return_mean": 300.0, "return_std": 20.0}]
    image = matplotlib.image.imread(plot_training_curve(one, tmp_path / "one.png", cfg))
    assert pixels_of(image, COLORS["curve"]) > 10  # a line through one point draws nothing: the point is drawn

    rows = [{"kind": "eval", "step": s, "return_mean": r, "return_std": 10.0}
            for s, r in ((1000, 300.0), (2000, 900.0), (3000, 2500.0))]
    marked = plot_training_curve(rows, tmp_path / "marked.png", cfg, {"medium": 2000, "expert": 3000})
    image = matplotlib.image.imread(marked)
    # a vertical dashed line of each colour, spanning most of the plot's height
    for name in ("medium", "expert"):
        column = max(range(image.shape[1]), key=lambda x: pixels_of(image[:, x:x + 1], COLORS[name]))
        assert pixels_of(image[:, column:column + 1], COLORS[name]) > 0.3 * image.shape[0], name
    assert plot_training_curve([{"kind": "train", "step": 1}], tmp_path / "none.png", cfg) is None
