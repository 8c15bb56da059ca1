"""Videos of evaluation episodes: episodes played again by the evaluator with the environment
rendering, each written as a GIF (Pillow, which matplotlib already needs; no video codec).

The episodes run through ``run_episodes`` with the agent and seeds of the evaluation, so a video
shows the very episode the evaluation scored (mean actions: the same return to the last bit).
"""

from __future__ import annotations

import gc
import math
import os
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from seqrl.envs.make import env_factory
from seqrl.evaluation.rollout import run_episodes
from seqrl.utils.io import atomic_path

GIF_FRAME_MS = 40  # keep a frame every k steps so that the GIF plays near real time at <= 25 frames/s
MAX_WIDTH = 320  # frames wider than this are scaled down (MuJoCo renders 480 x 480)


def check_rendering(env_id: str, env_kwargs: dict[str, Any] | None = None) -> None:
    """An EnvError, before anything is played, where ``env_id`` cannot render here."""
    from seqrl.envs.registry import EnvError

    _offscreen()
    problem = _render_problem(env_id, env_kwargs or {})
    if problem is not None:
        raise EnvError(f"--video: {env_id} cannot render here (MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {problem}); "
                       f"set MUJOCO_GL to a backend this machine has (egl, osmesa, glfw) or leave out --video")


def _render_problem(env_id: str, env_kwargs: dict[str, Any]) -> str | None:
    """The first line of what rendering one frame raised, or None. A viewer that failed to start
    fails again when it is freed (Gymnasium's ``OffScreenViewer.__del__``): silenced here, so that
    the error stays one line."""
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        try:
            env = env_factory(env_id, render_mode="rgb_array", **env_kwargs)()
            try:
                env.reset(seed=0)
                env.render()
            finally:
                env.close()
        except Exception as exc:  # noqa: BLE001 -- the OpenGL backends fail in many ways
            return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return None
    finally:
        gc.collect()
        sys.unraisablehook = hook


def _offscreen() -> None:
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")  # Gymnasium reads it when it first renders


def record_episodes(agent, env_id: str, target_return: float, seeds: list[int], folder: str | Path,
                    max_episode_steps: int, env_kwargs: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Play one episode per seed at ``target_return`` with ``agent`` and write each as
    ``folder/<env>_target<T>_seed<seed>.gif``; what was written: path, seed, return, length."""
    _offscreen()
    make_env = env_factory(env_id, max_episode_steps=max_episode_steps, render_mode="rgb_array", **(env_kwargs or {}))
    prefix = f"{env_id.replace('/', '-')}_target{target_return:g}"
    written: list[dict[str, Any]] = []
    run_episodes(agent, lambda: EpisodeRecorder(make_env(), Path(folder), prefix, written),
                 np.full(len(seeds), float(target_return)), list(seeds), max_episode_steps, "sync", slots=1)
    return [{**record, "target_return": float(target_return)} for record in written]


class EpisodeRecorder(gym.Wrapper):
    """Keeps a rendered frame every few steps of each episode reset with a seed; when the episode
    ends, writes the frames as ``folder/<prefix>_seed<seed>.gif`` and appends a record to ``written``."""

    def __init__(self, env: gym.Env, folder: Path, prefix: str, written: list[dict[str, Any]]):
        super().__init__(env)
        self.folder, self.prefix, self.written = folder, prefix, written
        _follow_the_body(env)
        step_ms = _step_ms(env)
        self.every = max(1, round(GIF_FRAME_MS / step_ms))
        self.frame_ms = max(20, 10 * round(self.every * step_ms / 10))  # GIF durations are in 10 ms
        self.seed, self.frames, self.steps, self.total = None, [], 0, 0.0

    def reset(self, *, seed=None, options=None):
        observation, info = self.env.reset(seed=seed, options=options)
        # the vector env's automatic reset after an episode has no seed: nothing to record
        self.seed, self.steps, self.total = seed, 0, 0.0
        self.frames = [self.env.render()] if seed is not None else []
        return observation, info

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        if self.seed is not None:
            self.steps += 1
            self.total += float(reward)
            if self.steps % self.every == 0 or terminated or truncated:
                self.frames.append(self.env.render())
            if terminated or truncated:
                self._write()
        return observation, reward, terminated, truncated, info

    def _write(self) -> None:
        from PIL import Image

        path = self.folder / f"{self.prefix}_seed{self.seed}.gif"
        images = [_scaled(Image.fromarray(np.asarray(frame))) for frame in self.frames]
        with atomic_path(path) as tmp:
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=self.frame_ms, loop=0)
        self.written.append({"path": str(path), "seed": int(self.seed), "return": self.total, "length": self.steps})
        self.seed, self.frames = None, []


def _step_ms(env: gym.Env) -> float:
    """Milliseconds of the environment's time per step: MuJoCo's ``dt``; Atari's frames per step
    (AtariPreprocessing's ``frame_skip``) at its rendering frame rate."""
    dt = getattr(env.unwrapped, "dt", None)
    if dt:
        return 1000 * dt
    try:
        frames = env.get_wrapper_attr("frame_skip")
    except AttributeError:
        frames = 1
    return 1000 * frames / env.metadata.get("render_fps", 30)


def _follow_the_body(env: gym.Env) -> None:
    """MuJoCo's default free camera stays where the episode starts, and a hopper soon leaves its
    view: render from the model's tracking camera (``track`` in Gymnasium's Hopper, Walker2d,
    HalfCheetah and Ant models), at the GIF's size."""
    renderer = getattr(env.unwrapped, "mujoco_renderer", None)
    if renderer is None:
        return
    import mujoco

    track = mujoco.mj_name2id(env.unwrapped.model, mujoco.mjtObj.mjOBJ_CAMERA, "track")
    if track >= 0:
        renderer.camera_id = track
    renderer.width, renderer.height = MAX_WIDTH, MAX_WIDTH * 3 // 4


def _scaled(image):
    if image.width <= MAX_WIDTH:
        return image
    return image.resize((MAX_WIDTH, math.ceil(image.height * MAX_WIDTH / image.width)))
