"""seqrl eval --video: the first episodes of each target played again rendering, as GIF files,
the very episodes the evaluation scored."""

import json
import os

import numpy as np
import pytest
import torch


def rendering_available() -> bool:
    import gymnasium as gym

    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        env = gym.make("Hopper-v5", render_mode="rgb_array", width=32, height=24)
        env.reset(seed=0)
        env.render()
        env.close()
    except Exception:  # noqa: BLE001 -- no offscreen OpenGL on this machine
        return False
    return True


needs_rendering = pytest.mark.skipif(not rendering_available(), reason="MuJoCo cannot render offscreen here")


def hopper_run(folder, steps=40):
    """A run folder with an untrained Hopper-v5 model whose episodes stop at ``steps``."""
    from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
    from seqrl.training.checkpoint import save_model

    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(11,), act_dim=3, embed_dim=16, n_layer=1, n_head=1,
                                         context_length=3, dropout=0.0, timestep_table_size=100))
    info = {"env_id": "Hopper-v5", "return_scale": 1000.0, "target_returns": [3600.0, 1800.0],
            "experiment": {"eval": {"episodes": 3, "max_episode_steps": steps}}}
    save_model(folder / "model", model, info)
    return folder


@needs_rendering
def test_each_video_is_the_evaluated_episode_with_its_seed(tmp_path, capsys):
    from PIL import Image

    from seqrl.cli import main
    from seqrl.evaluation.video import GIF_FRAME_MS

    run = hopper_run(tmp_path / "run")
    out = tmp_path / "eval.json"
    assert main(["eval", str(run), "--precision", "fp32", "--no-progress", "--video", str(tmp_path / "videos"),
                 "--video-episodes", "2", "--output", str(out)]) == 0
    printed = capsys.readouterr().out
    result = json.loads(out.read_text())
    assert len(result["videos"]) == 4  # 2 episodes x 2 targets
    evaluated = {(e["target_return"], e["seed"]): e for e in result["episodes"]}
    for video in result["videos"]:
        episode = evaluated[(video["target_return"], video["seed"])]
        assert (video["return"], video["length"]) == (episode["return"], episode["length"])
        assert f"video: {video['path']} (target {video['target_return']:g}, episode seed {video['seed']}: " in printed
        gif = Image.open(video["path"])
        # Hopper steps 8 ms: a frame every 5 steps (40 ms), plus the first and the last (Pillow
        # merges a frame identical to the one before into it, lengthening its duration)
        every = round(GIF_FRAME_MS / 8)
        frames = 1 + len(set(range(every, episode["length"] + 1, every)) | {episode["length"]})
        durations = []
        for index in range(gif.n_frames):
            gif.seek(index)
            durations.append(gif.info["duration"])
        assert gif.size == (320, 240) and sum(durations) == 40 * frames
    assert "not the scored episode" not in printed
    names = sorted(os.path.basename(v["path"]) for v in result["videos"])
    assert names == ["Hopper-v5_target1800_seed1000000.gif", "Hopper-v5_target1800_seed1000001.gif",
                     "Hopper-v5_target3600_seed1000000.gif", "Hopper-v5_target3600_seed1000001.gif"]


@needs_rendering
def test_the_camera_follows_the_hopper():
    """Before, the free camera stayed where the episode began and the hopper walked out of view."""
    import gymnasium as gym

    from seqrl.evaluation.video import EpisodeRecorder

    written = []
    env = EpisodeRecorder(gym.make("Hopper-v5", render_mode="rgb_array"), None, "x", written)
    env.reset(seed=0)
    first = np.asarray(env.frames[0])
    qpos = env.unwrapped.data.qpos.copy()
    qpos[0] += 5.0  # five metres on: the free camera would see the empty floor
    env.unwrapped.set_state(qpos, env.unwrapped.data.qvel.copy())
    moved = np.asarray(env.render())
    env.close()
    # the hopper's orange body is in the picture, in about the same place, before and after
    def body_columns(frame):
        r, g, b = (frame[..., i].astype(int) for i in range(3))
        return np.flatnonzero(((r > 120) & (r > g + 40) & (g > b + 20)).any(axis=0))

    assert first.shape == moved.shape == (240, 320, 3)
    before, after = body_columns(first), body_columns(moved)
    assert before.size > 5 and after.size > 5 and abs(before.mean() - after.mean()) < 20


def test_more_video_episodes_than_evaluated_is_refused(tmp_path, capsys):
    from seqrl.cli import main

    run = hopper_run(tmp_path / "run")
    assert main(["eval", str(run), "--precision", "fp32", "--no-progress", "--video", str(tmp_path / "v"),
                 "--video-episodes", "4"]) == 2
    assert "--video-episodes must be between 1 and the episodes per target (3), got 4" in capsys.readouterr().err
    assert not (tmp_path / "v").exists()


@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")  # the failed viewer's __del__
def test_a_machine_that_cannot_render_is_told_before_anything_is_played(tmp_path, capsys, monkeypatch):
    from seqrl.cli import main

    monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
    run = hopper_run(tmp_path / "run")
    assert main(["eval", str(run), "--precision", "fp32", "--no-progress", "--video", str(tmp_path / "v"),
                 "--output", str(tmp_path / "eval.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("seqrl: error: --video: Hopper-v5 cannot render here (MUJOCO_GL=no-such-backend: ")
    assert "\n" not in err and not (tmp_path / "v").exists() and not (tmp_path / "eval.json").exists()


@needs_rendering
def test_a_video_with_sampled_actions_says_it_is_another_draw(tmp_path, capsys):
    from seqrl.cli import main
    from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
    from seqrl.training.checkpoint import save_model

    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(observation_shape=(11,), act_dim=3, embed_dim=16, n_layer=1, n_head=1,
                                         context_length=3, dropout=0.0, timestep_table_size=100,
                                         action_head="tanh_gaussian"))
    save_model(tmp_path / "run" / "model", model, {"env_id": "Hopper-v5", "return_scale": 1000.0,
                                                   "target_returns": [3600.0],
                                                   "experiment": {"eval": {"episodes": 4, "max_episode_steps": 30}}})
    assert main(["eval", str(tmp_path / "run"), "--precision", "fp32", "--no-progress", "--actions", "sample",
                 "--video", str(tmp_path / "v")]) == 0
    assert "; not the scored episode: sampled actions draw their noise again)" in capsys.readouterr().out


@needs_rendering
def test_a_video_folder_that_cannot_be_made_is_named_before_the_evaluation(tmp_path, capsys):
    from seqrl.cli import main

    run = hopper_run(tmp_path / "run")
    (tmp_path / "a_file").write_text("")
    assert main(["eval", str(run), "--precision", "fp32", "--no-progress", "--video", str(tmp_path / "a_file" / "v"),
                 "--output", str(tmp_path / "eval.json")]) == 2
    assert f"--video {tmp_path / 'a_file' / 'v'}: cannot make that folder (" in capsys.readouterr().err
    assert not (tmp_path / "eval.json").exists()
