"""ODT's trajectory replay buffer and hindsight return relabeling (Zheng et al. 2022, section 4.3).

The buffer holds whole trajectories, oldest first. It starts with the N offline trajectories of
highest return (in increasing order of return, so the weakest is the first to go) and every new
trajectory replaces the oldest one once N are held. Training windows are drawn as the offline
sampler draws them: a trajectory with probability proportional to its length, then a K-step
window starting uniformly inside it, cut at the trajectory's end and left-padded to K (one
uniform draw over all held steps gives exactly that distribution, see ``seqrl.data.sampling``).

Hindsight return relabeling: a rollout is conditioned on the exploration target g_online, but
its stored returns-to-go are those it actually obtained, ``g_t = sum_{t' >= t} r_t'``, so that
the last step's return-to-go is its own reward (``relabel``).

Atari: a buffer made with ``frame_stack`` holds single uint8 frames (the newest frame of each
stack: stacks (T, S, H, W) given to ``add`` are cut down to it) and rebuilds the stacks when a
batch is drawn, as ``seqrl.data.frame_dataset.FrameDataset`` does. Memory: every held step once (7 kB a
step for 84x84 frames: 1000 trajectories of 1000 steps are 7 GB), and for a moment twice, while
the sampling arrays are rebuilt after ``add``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from seqrl.data import transforms
from seqrl.data.frame_dataset import frames_from_stacks, stack_frames
from seqrl.data.dataset import TrajectoryDataset
from seqrl.data.sampling import WINDOWS, SamplerConfig

STORED_KEYS = ("observations", "actions", "rewards", "returns_to_go")


def relabel(trajectory: dict[str, np.ndarray], discount: float = 1.0) -> dict[str, np.ndarray]:
    """A copy of ``trajectory`` with ``returns_to_go`` (T,) recomputed from its own rewards.

    >>> relabel({"rewards": np.array([1.0, 2.0, 3.0])})["returns_to_go"]
    array([6., 5., 3.])
    """
    rewards = np.asarray(trajectory["rewards"], dtype=np.float64)
    length = np.array([rewards.shape[0]])
    rtg = transforms.returns_to_go(rewards, np.array([0]), length, discount)
    return {**trajectory, "returns_to_go": rtg}


class TrajectoryReplay:
    """A FIFO buffer of at most ``capacity`` trajectories that samples K-step training windows.

    Batches have the layout of ``WindowSampler.sample``. States are normalised with the fixed
    ``state_mean``/``state_std`` the model was trained with (None: left as they are, as uint8
    pixels are); returns-to-go are divided by ``config.return_scale``; timesteps are clipped to
    ``config.timestep_limit - 1``. ``frame_stack``/``stack_padding``: keep single frames and
    rebuild stacks of that depth and padding (module doc).
    """

    def __init__(self, capacity: int, config: SamplerConfig, state_mean: np.ndarray | None, state_std: np.ndarray | None,
                 seed: int = 0, frame_stack: int | None = None, stack_padding: str = "reset"):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.config = config
        self.state_mean = None if state_mean is None else np.asarray(state_mean, dtype=np.float32)
        self.state_std = None if state_std is None else np.asarray(state_std, dtype=np.float32)
        self.frame_stack, self.stack_padding = frame_stack, stack_padding
        self.rng = np.random.default_rng(seed)
        self.trajectories: list[dict[str, np.ndarray]] = []  # oldest first
        self._flat: dict[str, np.ndarray] | None = None  # the held steps as flat arrays, rebuilt after add()

    @classmethod
    def from_dataset(cls, dataset: TrajectoryDataset, capacity: int, config: SamplerConfig,
                     state_mean: np.ndarray, state_std: np.ndarray, seed: int = 0) -> TrajectoryReplay:
        """A buffer holding the ``capacity`` episodes of ``dataset`` with the highest returns (a frame
        dataset gives a buffer of frames with its stacking)."""
        buffer = cls(capacity, config, state_mean, state_std, seed, getattr(dataset, "frame_stack", None),
                     getattr(dataset, "stack_padding", "reset"))
        best = np.argsort(dataset.episode_returns(), kind="stable")[-capacity:]  # increasing return
        buffer.add([relabel(dataset.episode(int(i)), config.discount) for i in best])
        return buffer

    # -- contents --------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.trajectories)

    @property
    def num_transitions(self) -> int:
        return int(sum(t["rewards"].shape[0] for t in self.trajectories))

    def add(self, trajectories: list[dict[str, np.ndarray]]) -> None:
        """Append relabeled trajectories (see ``relabel``), dropping the oldest beyond capacity."""
        for trajectory in trajectories:
            if "returns_to_go" not in trajectory:
                raise ValueError("trajectories need 'returns_to_go': pass them through relabel() first")
            if trajectory["rewards"].shape[0] == 0:
                raise ValueError("cannot store an empty trajectory")
            actions = np.asarray(trajectory["actions"])
            self.trajectories.append({
                "observations": self._stored_observations(np.asarray(trajectory["observations"])),
                "actions": actions.astype(np.int64 if np.issubdtype(actions.dtype, np.integer) else np.float32, copy=False),
                "rewards": np.asarray(trajectory["rewards"], dtype=np.float32),
                "returns_to_go": np.asarray(trajectory["returns_to_go"], dtype=np.float64),
            })
        del self.trajectories[: max(0, len(self.trajectories) - self.capacity)]
        self._flat = None

    def _stored_observations(self, observations: np.ndarray) -> np.ndarray:
        if self.frame_stack is None:
            return observations if observations.dtype == np.uint8 else observations.astype(np.float32, copy=False)
        if observations.ndim == 4:  # (T, S, H, W) stacks, as the environment gives them
            if observations.shape[1] != self.frame_stack:
                raise ValueError(f"stacks of {observations.shape[1]} frames given to a buffer of {self.frame_stack}-frame stacks")
            observations = frames_from_stacks(observations)
        return observations.astype(np.uint8, copy=False)

    def returns(self) -> np.ndarray:
        """Undiscounted return of each held trajectory, oldest first."""
        return np.array([float(np.sum(t["rewards"], dtype=np.float64)) for t in self.trajectories])

    def return_summary(self, newest: int = 0) -> dict[str, float]:
        """Min, quartiles, max and mean of the held returns, and the mean of the ``newest`` ones."""
        returns = self.returns()
        q = np.quantile(returns, [0.0, 0.25, 0.5, 0.75, 1.0]) if returns.size else np.full(5, np.nan)
        summary = dict(zip(("min", "p25", "median", "p75", "max"), map(float, q)))
        summary["mean"] = float(returns.mean()) if returns.size else float("nan")
        if newest:
            summary["newest_mean"] = float(returns[-newest:].mean())
        return summary

    def _flatten(self) -> dict[str, np.ndarray]:
        if self._flat is None:
            if not self.trajectories:
                raise ValueError("the replay buffer is empty")
            lengths = np.array([t["rewards"].shape[0] for t in self.trajectories], dtype=np.int64)
            starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
            cat = {k: np.concatenate([t[k] for t in self.trajectories]) for k in STORED_KEYS}
            self._share(cat, starts[1:])
            timesteps = transforms.timesteps_in_episode(starts, lengths)
            observations = cat["observations"]
            if self.state_mean is not None and self.frame_stack is None:
                observations = ((observations - self.state_mean) / self.state_std).astype(np.float32)
            self._flat = {
                "starts": starts,
                "lengths": lengths,
                "stored": cat,
                "states": observations,  # normalised states, or the frames the stacks are rebuilt from
                "actions": cat["actions"],
                "rewards": cat["rewards"],
                "returns_to_go": (cat["returns_to_go"] / self.config.return_scale).astype(np.float32),
                "timesteps": np.minimum(timesteps, self.config.timestep_limit - 1),
            }
        return self._flat

    def _share(self, cat: dict[str, np.ndarray], bounds: np.ndarray) -> None:
        """Make every held trajectory a view into the flat arrays, so that each step is held once."""
        for key, array in cat.items():
            for trajectory, part in zip(self.trajectories, np.split(array, bounds)):
                trajectory[key] = part

    # -- sampling ----------------------------------------------------------------------------------
    def sample(self, batch_size: int | None = None, rng: np.random.Generator | None = None) -> dict[str, np.ndarray]:
        """A batch drawn with the buffer's own RNG, or with ``rng`` (which leaves the buffer's as it was)."""
        flat = self._flatten()
        batch_size = batch_size or self.config.batch_size
        total = int(flat["lengths"].sum())
        drawn = (self.rng if rng is None else rng).integers(0, total, size=batch_size)
        indices, mask = WINDOWS[self.config.window_sampling](flat["starts"], flat["lengths"], drawn,
                                                             self.config.context_length)

        def take(key: str) -> np.ndarray:
            out = flat[key][indices]
            out[~mask] = 0
            return out

        if self.frame_stack is None:
            states = take("states")  # (B, K, S)
        else:
            states = stack_frames(flat["states"], flat["starts"], indices, self.frame_stack, self.stack_padding)
            states[~mask] = 0  # (B, K, frame_stack, H, W) uint8
        return {
            "states": states,
            "actions": take("actions"),  # (B, K, A), or (B, K) action indices
            "rewards": take("rewards"),  # (B, K)
            "returns_to_go": take("returns_to_go")[..., None],  # (B, K, 1)
            "timesteps": take("timesteps"),  # (B, K)
            "mask": mask,  # (B, K) bool
        }

    # -- state, for exact resume (arrays go to safetensors through the trainer) -------------------
    def get_state(self) -> dict[str, Any]:
        lengths = np.array([t["rewards"].shape[0] for t in self.trajectories], dtype=np.int64)
        arrays = self._flatten()["stored"] if self.trajectories else {}
        return {"rng": self.rng.bit_generator.state, "lengths": lengths, **arrays}

    def set_state(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
        bounds = np.cumsum(np.asarray(state["lengths"], dtype=np.int64))[:-1]
        n = len(state["lengths"])
        columns = {k: np.split(np.asarray(state[k]), bounds) for k in STORED_KEYS} if n else {}
        self.trajectories = [{k: columns[k][i] for k in STORED_KEYS} for i in range(n)]
        self._flat = None
