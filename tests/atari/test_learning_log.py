"""The logged Atari learning run: its log holds every true transition once, in order, and
a run killed with SIGKILL resumes to the run that was never interrupted."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from seqrl.behaviour.atari_env_state import capture_atari_env, restore_atari_env
from seqrl.behaviour.atari_learn_config import AtariLearnConfig
from seqrl.behaviour.atari_log import (LogError, LogWriter, check_log, episode_table, read_manifest, read_shard,
                                        shard_name, truncate_log)
from seqrl.envs.atari import make_atari_env
from seqrl.utils.io import file_sha256

pytest.importorskip("stable_baselines3")

# 2 copies x 16 steps a rollout, a shard (and a checkpoint) every 2 rollouts: 64 rows
TINY = dict(num_envs=2, n_steps=16, batch_size=16, shard_rollouts=2, snapshot_every=128, record_every_shards=2)
TINY_STEPS = 448  # 7 shards


def frame(value: int) -> np.ndarray:
    return np.full((84, 84), value % 256, dtype=np.uint8)


# ----------------------------------------------------------------------------------------------
# The environment's state


def test_a_restored_environment_continues_bit_for_bit_across_episode_ends():
    rng = np.random.default_rng(0)
    played = make_atari_env("breakout")
    played.reset(seed=3)
    for _ in range(300):
        *_, terminated, truncated, _ = played.step(int(rng.integers(4)))
        if terminated or truncated:
            played.reset()
    values, arrays = capture_atari_env(played)
    json.dumps(values)  # it goes into state.json
    restored = make_atari_env("breakout")
    restored.reset(seed=99)
    restore_atari_env(restored, values, arrays)
    ends = 0
    for _ in range(1500):
        action = int(rng.integers(4))
        a, b = played.step(action), restored.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4] and a[4]["lives"] == b[4]["lives"]
        if a[2] or a[3]:  # the next reset draws its no-ops from the restored RNG
            ends += 1
            assert np.array_equal(played.reset()[0], restored.reset()[0])
    assert ends >= 2


# ----------------------------------------------------------------------------------------------
# The log, written by hand


HEADER = {"game": "breakout", "seed": 0, "num_envs": 2, "frame_shape": [84, 84]}


def write_by_hand(folder: Path, resume: bool = False) -> LogWriter:
    """Two copies, five vector steps, a shard after three: copy 1 ends (terminated) at step 1 and
    again (truncated) at step 4; copy 0 loses a life at step 2 and never ends. With ``resume``, a new
    writer takes over after the first shard, from the old one's state as a checkpoint keeps it."""
    writer = LogWriter(folder, 2, HEADER)
    steps = [  # rewards, terminated, truncated, life_lost
        ([0, 1], [0, 0], [0, 0], [0, 0]),
        ([1, 4], [0, 1], [0, 0], [0, 0]),
        ([0, 0], [0, 0], [0, 0], [1, 0]),
        ([2, 1], [0, 0], [0, 0], [0, 0]),
        ([0, 1], [0, 0], [0, 1], [0, 0]),
    ]
    for t, (rewards, terminated, truncated, life_lost) in enumerate(steps):
        done = np.array(terminated) | np.array(truncated)
        finals = {i: frame(200 + 10 * t + i) for i in np.flatnonzero(done)}
        writer.add(np.stack([frame(10 * t), frame(10 * t + 1)]), [t % 4, (t + 1) % 4], rewards, terminated, truncated,
                   life_lost, finals)
        if t == 2:
            writer.flush()
            if resume:
                writer = LogWriter(folder, 2, HEADER, json.loads(json.dumps(writer.state())))
    writer.flush()
    return writer


def test_the_log_holds_each_step_its_episode_and_the_episode_records_as_written(tmp_path):
    folder = tmp_path / "log"
    writer = write_by_hand(folder)
    manifest = read_manifest(folder)
    assert [(e["first_row"], e["rows"]) for e in manifest["shards"]] == [(0, 6), (6, 4)] and manifest["rows"] == 10
    first, second = read_shard(folder, 0), read_shard(folder, 1)
    row = {f: np.concatenate([first[f], second[f]]) for f in first if not f.startswith("ep_")}
    assert row["env"].tolist() == [0, 1] * 5
    assert row["learner_step"].tolist() == [0, 0, 2, 2, 4, 4, 6, 6, 8, 8]
    assert row["frame"][:, 0, 0].tolist() == [0, 1, 10, 11, 20, 21, 30, 31, 40, 41]
    assert row["action"].tolist() == [0, 1, 1, 2, 2, 3, 3, 0, 0, 1]
    assert row["reward"].tolist() == [0, 1, 1, 4, 0, 0, 2, 1, 0, 1]
    # copy 0 plays episode 0 throughout; copy 1 plays episode 1 (steps 0-1), then 2 (steps 2-4), then starts 3
    assert row["episode"].tolist() == [0, 1, 0, 1, 0, 2, 0, 2, 0, 2]
    assert row["episode_step"].tolist() == [0, 0, 1, 1, 2, 0, 3, 1, 4, 2]
    assert np.flatnonzero(row["terminated"]).tolist() == [3] and np.flatnonzero(row["truncated"]).tolist() == [9]
    assert np.flatnonzero(row["life_lost"]).tolist() == [4]
    # episode 1 ends in the first shard, episode 2 in the second
    assert first["ep_id"].tolist() == [1] and second["ep_id"].tolist() == [2]
    assert (first["ep_first_row"][0], first["ep_last_row"][0], first["ep_length"][0], first["ep_return"][0]) == (1, 3, 2, 5)
    assert (second["ep_first_row"][0], second["ep_last_row"][0], second["ep_length"][0], second["ep_return"][0]) == (5, 9, 3, 2)
    assert first["ep_terminated"].tolist() == [True] and second["ep_terminated"].tolist() == [False]
    assert first["ep_final_frame"][0, 0, 0] == 211 and second["ep_final_frame"][0, 0, 0] == 241
    assert list(writer.recent_returns) == [5.0, 2.0]
    assert check_log(folder) == {"rows": 10, "shards": 2, "episodes_ended": 2, "episodes_running": 1}
    table = episode_table(folder)
    assert table["ep_id"].tolist() == [1, 2] and table["ep_end_step"].tolist() == [2, 8]


def test_a_writer_resumed_from_its_state_goes_on_as_if_never_stopped(tmp_path):
    straight, resumed = write_by_hand(tmp_path / "straight"), write_by_hand(tmp_path / "resumed", resume=True)
    assert straight.state() == resumed.state()
    digests = [[e["sha256"] for e in read_manifest(tmp_path / run)["shards"]] for run in ("straight", "resumed")]
    assert digests[0] == digests[1]


def test_truncating_drops_the_shards_after_the_checkpoint_and_any_leftovers(tmp_path):
    folder = tmp_path / "log"
    write_by_hand(folder)
    (folder / ".shard_000002.npz.x.tmp").write_bytes(b"half")
    truncate_log(folder, 1)
    assert sorted(p.name for p in folder.iterdir()) == ["manifest.json", shard_name(0)]
    assert read_manifest(folder)["rows"] == 6 and check_log(folder)["rows"] == 6
    truncate_log(folder, 0)
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize("damage, message", [
    ("repeat", "step 0 of episode 2 after step 0 of episode 2: a transition is missing or repeated"),
    ("lose", "step 2 of episode 2 after step 0 of episode 2: a transition is missing or repeated"),
    ("drop_shard", "expected shard 1 at row 6"),
    ("bytes", "checksum differs"),
])
def test_the_check_finds_a_repeated_or_lost_transition(tmp_path, damage, message):
    folder = tmp_path / "log"
    write_by_hand(folder)
    manifest = read_manifest(folder)
    if damage in ("repeat", "lose"):  # the second shard's first step of copy 1 repeats the step before it, or skips one
        shard = read_shard(folder, 1)
        shard["episode_step"][1] += -1 if damage == "repeat" else 1
        np.savez_compressed(folder / shard_name(1), **shard)
        manifest["shards"][1]["sha256"] = file_sha256(folder / shard_name(1))
    elif damage == "drop_shard":
        manifest["shards"] = [manifest["shards"][0], {**manifest["shards"][1], "index": 2}]
    else:
        data = bytearray((folder / shard_name(0)).read_bytes())
        data[len(data) // 2] ^= 0xFF
        (folder / shard_name(0)).write_bytes(bytes(data))
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(LogError, match=message):
        check_log(folder)


# ----------------------------------------------------------------------------------------------
# What the learner sees, against the log and the environment


def test_the_learner_sees_clipped_rewards_and_lost_lives_as_ends_and_the_log_the_true_game(tmp_path):
    folder = tmp_path / "log"
    from seqrl.behaviour.atari_learner_env import learner_view, make_true_envs

    cfg = AtariLearnConfig("qbert", seed=5, total_steps=1024, **TINY)
    writer = LogWriter(folder, 2, {"game": "qbert", "seed": 5, "num_envs": 2, "frame_shape": [84, 84]})
    view = learner_view(make_true_envs(cfg), writer, cfg)
    obs = view.reset()
    rng = np.random.default_rng(0)
    seen, next_frames, finals = [], [], {}
    for t in range(400):
        obs, rewards, dones, infos = view.step(rng.integers(6, size=2))
        seen.append((rewards, dones))
        next_frames.append(obs[:, -1])
        for i in np.flatnonzero(dones):
            if "terminal_observation" in infos[i]:
                finals[2 * t + i] = infos[i]["terminal_observation"][-1]
    writer.flush()
    log = read_shard(folder, 0)
    rewards, dones = (np.stack(x).ravel() for x in zip(*seen))
    true_end = log["terminated"] | log["truncated"]
    assert np.array_equal(rewards, np.sign(log["reward"])) and log["reward"].max() >= 25  # Qbert: 25 a cube
    assert np.array_equal(dones, true_end | log["life_lost"]) and log["life_lost"].sum() >= 2 and true_end.sum() >= 1
    # the frame logged at a copy's next step is the observation the step returned (a reset's, after an end)
    assert np.array_equal(log["frame"][2:], np.stack(next_frames).reshape(-1, 84, 84)[:-2])
    assert sorted(finals) == log["ep_last_row"].tolist()
    assert all(np.array_equal(finals[r], f) for r, f in zip(log["ep_last_row"].tolist(), log["ep_final_frame"]))

    # the log is the game: the logged actions played again in fresh copies give its frames, rewards and ends
    for i in range(2):
        env = make_atari_env("qbert")
        stack, _ = env.reset(seed=5 + i)  # DummyVecEnv seeds copy i with seed + i
        for r in range(i, len(log["action"]), 2):
            assert np.array_equal(stack[-1], log["frame"][r]), r
            stack, reward, terminated, truncated, _ = env.step(int(log["action"][r]))
            assert (reward, terminated, truncated) == (log["reward"][r], log["terminated"][r], log["truncated"][r])
            if terminated or truncated:
                stack, _ = env.reset()


# ----------------------------------------------------------------------------------------------
# A run killed with SIGKILL, resumed


RUN = """
import sys
from seqrl.behaviour.atari_learn_config import AtariLearnConfig
from seqrl.behaviour.atari_learning import AtariLearningRun
AtariLearningRun(AtariLearnConfig("breakout", seed=1, total_steps={steps}, **{tiny}), sys.argv[1]).train(progress=False)
"""


def run_command(run_dir: Path) -> list[str]:
    return [sys.executable, "-c", RUN.format(steps=TINY_STEPS, tiny=TINY), str(run_dir)]


def checkpointed_shards(run_dir: Path) -> int:
    try:
        return json.loads((run_dir / "checkpoint" / "latest.json").read_text())["shards"]
    except (OSError, ValueError, KeyError):
        return 0


def kill_when(proc: subprocess.Popen, ready) -> None:
    deadline = time.monotonic() + 300
    while not ready():
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "the run never got there"
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def test_a_run_killed_twice_resumes_to_the_uninterrupted_run_with_no_transition_lost_or_repeated(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    straight = subprocess.Popen(run_command(tmp_path / "straight"), env=env, stderr=subprocess.PIPE, text=True)
    killed = tmp_path / "killed"
    # first kill: right after the second checkpoint, while the third shard is being collected; then a
    # shard that no checkpoint covers (as a kill between a shard and its checkpoint leaves one)
    proc = subprocess.Popen(run_command(killed), env=env, stderr=subprocess.PIPE, text=True)
    kill_when(proc, lambda: checkpointed_shards(killed) >= 2)
    covered = checkpointed_shards(killed)
    manifest = read_manifest(killed / "log")
    manifest["shards"] = manifest["shards"][:covered] + [{**manifest["shards"][0], "index": covered,
                                                          "file": shard_name(covered)}]
    (killed / "log" / shard_name(covered)).write_bytes(b"not a shard")
    (killed / "log" / "manifest.json").write_text(json.dumps(manifest))
    # second kill: as soon as a shard two further on is written (its checkpoint may not be yet)
    proc = subprocess.Popen(run_command(killed), env=env, stderr=subprocess.PIPE, text=True)
    kill_when(proc, lambda: (killed / "log" / shard_name(covered + 2)).exists())
    resumed = subprocess.run(run_command(killed), env=env, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert straight.wait(timeout=600) == 0, straight.stderr.read()
    assert "resumed" in resumed.stdout

    counts = check_log(killed / "log")  # contiguous rows, every episode's steps in order, records consistent
    assert counts == check_log(tmp_path / "straight" / "log")
    assert counts["rows"] == TINY_STEPS and counts["shards"] == TINY_STEPS // 64
    a, b = read_manifest(tmp_path / "straight" / "log"), read_manifest(killed / "log")
    assert [e["sha256"] for e in a["shards"]] == [e["sha256"] for e in b["shards"]]  # the same transitions, bit for bit
    for name in sorted(p.name for p in (tmp_path / "straight" / "snapshots").iterdir()):
        assert (tmp_path / "straight" / "snapshots" / name).read_bytes() == (killed / "snapshots" / name).read_bytes()
    # a snapshot loads back into a fresh policy (its shared features extractor stored once)
    from safetensors.torch import load_file
    from stable_baselines3 import PPO

    from seqrl.behaviour.atari_learner_env import make_true_envs
    from seqrl.behaviour.atari_learning import load_policy_weights, policy_weights

    final = load_file(str(killed / "snapshots" / f"policy_{TINY_STEPS:010d}.safetensors"))
    policy = PPO("CnnPolicy", make_true_envs(AtariLearnConfig("breakout", total_steps=TINY_STEPS, **TINY))).policy
    load_policy_weights(policy, final)
    assert all(np.array_equal(v, final[k]) for k, v in policy_weights(policy).items()) and len(final) == 12
    curve = json.loads((killed / "curve.json").read_text())
    assert curve["steps"] == TINY_STEPS and curve["episodes"] == counts["episodes_ended"]
    assert (killed / "curve.png").exists()


# ----------------------------------------------------------------------------------------------
# The command line


def test_atari_learn_runs_logs_and_resumes_a_finished_run_on_the_command_line(tmp_path):
    from tests.test_cli import seqrl

    run_dir, record = tmp_path / "run", tmp_path / "record"
    args = ("atari", "learn", "pong", "--run-dir", run_dir, "--steps", 1024, "--shard-rollouts", 1, "--record-dir",
            record, "--no-progress")
    proc = seqrl(*args, env={"OMP_NUM_THREADS": "1"})
    assert "pong step 1,024/1,024 |" in proc.stdout and "steps/s | episodes 0 | return (last 0)" in proc.stdout
    assert check_log(run_dir / "log")["rows"] == 1024
    assert json.loads((record / "curve.json").read_text())["steps"] == 1024  # no plot before an episode ends
    again = seqrl(*args)
    assert "resumed" in again.stdout and "finished" in again.stdout


@pytest.mark.parametrize("args, message", [
    (["pacman"], "GAME 'pacman': not one of breakout, pong, qbert, seaquest"),
    (["pong", "--steps", "100"], "--steps 100: must be at least one rollout"),
    (["pong", "--seed", "-1"], "--seed -1"),
    (["pong", "--shard-rollouts", "0"], "--shard-rollouts 0"),
    (["pong", "--threads", "0"], "--threads 0"),
    (["pong", "--precision", "fp16"], "--precision fp16: not one of fp32, bf16, auto"),
    (["pong", "--record-dir", "FILE"], "--record-dir"),
])
def test_bad_input_gives_one_line_error_naming_the_option(tmp_path, args, message):
    from tests.test_cli import seqrl

    (tmp_path / "notes.md").write_text("mine\n")
    args = [str(tmp_path / "notes.md") if a == "FILE" else a for a in args]
    proc = seqrl("atari", "learn", *args, "--run-dir", tmp_path / "run", check=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("seqrl: error:") and message in lines[0], proc.stderr
    assert not (tmp_path / "run").exists()


def test_a_run_folder_resumed_with_other_settings_is_refused(tmp_path):
    from tests.test_cli import seqrl

    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text(json.dumps(AtariLearnConfig("pong", total_steps=2048).to_dict()))
    proc = seqrl("atari", "learn", "pong", "--run-dir", tmp_path / "run", "--steps", 4096, check=False)
    assert proc.returncode == 2 and "started with other settings" in proc.stderr and "--steps 2048" in proc.stderr


def test_the_launcher_starts_the_run_in_the_background_with_its_pid_file_and_log(tmp_path):
    repo = Path(__file__).resolve().parents[2]
    env = {**os.environ, "ATARI_ROOT": str(tmp_path), "PYTHON": "echo"}  # the job prints its command and ends
    done = subprocess.run(["bash", str(repo / "scripts/atari_learn.sh"), "pong"], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0 and "started the pong run (pid " in done.stdout, done.stderr
    assert int((tmp_path / "pong_seed0.pid").read_text()) > 0
    for _ in range(100):
        if "atari learn" in (tmp_path / "pong_seed0.log").read_text():
            break
        time.sleep(0.05)
    assert (f"-m seqrl.cli atari learn pong --run-dir {tmp_path}/pong_seed0 --seed 0 --steps 10000000 --record-dir "
            f"{repo}/training/atari/pong_seed0 --threads 1 --no-progress") in (tmp_path / "pong_seed0.log").read_text()


def test_bf16_runs_the_cnn_in_autocast_and_hands_fp32_features_to_the_heads():
    import torch
    from stable_baselines3 import PPO

    from seqrl.behaviour.atari_learner_env import make_true_envs
    from seqrl.behaviour.atari_learning import autocast_features

    cfg = AtariLearnConfig("breakout", total_steps=TINY_STEPS, **TINY)
    policy = PPO("CnnPolicy", make_true_envs(cfg), seed=0).policy
    obs = torch.randint(0, 256, (3, 4, 84, 84)).float()
    fp32 = policy.extract_features(obs)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        expected = policy.features_extractor(obs / 255.0)  # SB3 scales images to [0, 1] first
    autocast_features(policy)
    features = policy.extract_features(obs)
    assert features.dtype == torch.float32 and torch.equal(features, expected.float())
    assert not torch.equal(features, fp32) and torch.allclose(features, fp32, rtol=0.05, atol=0.05)
    values, log_prob, _ = policy.evaluate_actions(obs, torch.tensor([0, 1, 2]))
    assert values.dtype == torch.float32 and log_prob.dtype == torch.float32  # the heads in fp32
