"""End-to-end runs of the command line, in subprocesses, on tiny datasets the tests write."""

import json
import os
import subprocess
import sys

import pytest

from seqrl.data.formats import load_dataset, write_minari
from tests.conftest import TINY_MODEL


def seqrl(*args, env=None, check=True):
    proc = subprocess.run([sys.executable, "-m", "seqrl.cli", *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"seqrl {' '.join(map(str, args))} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def test_train_then_eval_on_d4rl_hdf5(tmp_path, hopper_hdf5):
    run_dir = tmp_path / "run"
    proc = seqrl("train", f"data.dataset={hopper_hdf5}", "train.steps=20", "train.num_threads=1", *TINY_MODEL,
                 "--run-dir", run_dir, "--no-progress")
    assert "| target return |" in proc.stdout and "| 3600 |" in proc.stdout
    for name in ("config.yaml", "metrics.jsonl", "model/model.safetensors", "model/model.json", "eval_table.md"):
        assert (run_dir / name).exists(), name
    result_file = tmp_path / "eval.json"
    proc = seqrl("eval", run_dir, "--episodes", 3, "--targets", 500, "--max-episode-steps", 40, "--output", result_file,
                 "--no-progress")
    assert "| 500 | 3 |" in proc.stdout
    result = json.loads(result_file.read_text())
    assert len(result["episodes"]) == 3 and result["summaries"][0]["episodes"] == 3
    proc = seqrl("report", run_dir)  # the run's own report: its final evaluation, curves, in run_dir/report
    assert "| run | Hopper-v5 | 3600 | 20 | 1 |" in proc.stdout and "Runs: 1 (1 done)" in proc.stdout
    assert (run_dir / "report" / "report.md").exists() and (run_dir / "report" / "eval_return.png").exists()


def test_train_on_minari_dataset(tmp_path, hopper_hdf5, minari_store):
    write_minari(load_dataset(hopper_hdf5), "seqrl/hopper-v5/tiny-v0", "Hopper-v5", algorithm_name="random")
    run_dir = tmp_path / "run"
    proc = seqrl("train", "data.dataset=seqrl/hopper-v5/tiny-v0", "train.steps=10", "train.num_threads=1", *TINY_MODEL,
                 "--run-dir", run_dir, "--no-progress", env={"MINARI_DATASETS_PATH": str(minari_store)})
    assert "Hopper-v5" in proc.stdout


def test_data_stats_table(hopper_hdf5):
    proc = seqrl("data", "stats", hopper_hdf5, "--json")
    stats = json.loads(proc.stdout)[str(hopper_hdf5)]
    assert stats["transitions"] == 3000 and stats["episodes"] == load_dataset(hopper_hdf5).num_episodes
    assert "| return mean |" in seqrl("data", "stats", hopper_hdf5).stdout


def test_data_stats_plot_draws_each_dataset_and_keeps_the_json_clean(hopper_hdf5, tmp_path):
    from PIL import Image

    png = tmp_path / "stats" / "hopper.png"
    proc = seqrl("data", "stats", hopper_hdf5, hopper_hdf5, "--json", "--plot", png)
    assert set(json.loads(proc.stdout)) == {str(hopper_hdf5)}  # stdout: the JSON alone
    assert f"episode returns and lengths: {png}" in proc.stderr
    one = tmp_path / "stats" / "one.png"
    seqrl("data", "stats", hopper_hdf5, "--plot", one)
    (width, height), (_, one_height) = Image.open(png).size, Image.open(one).size
    assert width > 1000 and height > 1.7 * one_height  # a row of two panels per dataset


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "data.dataset=nowhere.hdf5"], "nowhere.hdf5: no such file"),
        (["train", "model.n_head=3", "model.embed_dim=16"], "n_head (3) must divide the embedding size (16)"),
        (["train", "model.context_length=0"], "context_length must be >= 1"),
        (["train", "train.stepz=3"], "unknown key 'train.stepz'"),
        (["train", "model.n_layr=4"], "(known: act_dim, action_head, "),
        (["train", "model.n_layr=4"], "weight_init); did you mean 'model.n_layer'?"),  # a typo's likely key
        (["train", "train.lr=1e-3"], "; did you mean 'train.learning_rate'?"),  # a common short name
        (["train", "train.steps=many"], "'train.steps' must be an integer"),
        (["train", "eval.env_id=Hopper-v99"], "unknown environment id 'Hopper-v99'"),
        (["train", "--init-from", "TMP/nope"], "train.init_from (--init-from) TMP/nope: no such run or model folder"),
        (["eval", "no/such/run"], "no/such/run: no such checkpoint folder"),
        (["data", "stats", "missing-dataset-v0"], "missing-dataset-v0: no such dataset"),
        # an output named unlike what is written to it is refused before the work (it replaced notes.md with a PNG)
        (["data", "stats", "DATA", "--plot", "TMP/notes.md"], "--plot TMP/notes.md: expected a .png file name"),
        (["data", "stats", "DATA", "--plot", "TMP"], "--plot TMP: is a folder (name the .png file to write)"),
        (["eval", "no/such/run", "--output", "TMP/notes.md"], "--output TMP/notes.md: expected a .json file name"),
        (["data", "export", "DATA", "TMP/notes.md"], "OUTPUT TMP/notes.md: expected a .hdf5 or .h5 or .hdf file name"),
        (["sweep", "studies/layers", "--sweep-dir", "TMP/notes.md"], "--sweep-dir TMP/notes.md: is a file, not a folder"),
        (["report", "TMP", "--output-dir", "TMP/notes.md"], "--output-dir TMP/notes.md: is a file, not a folder"),
    ],
)
def test_bad_input_gives_one_line_error_and_exit_2(tmp_path, hopper_hdf5, args, message):
    (tmp_path / "notes.md").write_text("mine\n")
    args = [a.replace("DATA", str(hopper_hdf5)).replace("TMP", str(tmp_path)) for a in args]
    message = message.replace("TMP", str(tmp_path))
    if args[0] == "train" and not any(a.startswith("data.dataset") for a in args):
        args.append(f"data.dataset={hopper_hdf5}")
    if args[0] == "train":
        args += ["--run-dir", str(tmp_path / "r")]
    proc = seqrl(*args, check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("seqrl: error:") and message in lines[0], proc.stderr
    assert (tmp_path / "notes.md").read_text() == "mine\n"


@pytest.mark.parametrize(
    "args, message",
    [
        (["evl", "run"], "invalid choice: 'evl' (choose from 'train', "),
        (["evl", "run"], "'configs'); did you mean 'eval'?"),
        (["data", "mak", "hopper-medium-v5"], "seqrl data: error: argument data_command: invalid choice: 'mak'"),
        (["data", "mak", "hopper-medium-v5"], "; did you mean 'make'?"),
        (["eval", "run", "--max_episode_steps", "5"], "seqrl eval: error: unrecognized arguments: --max_episode_steps 5; "
                                                      "did you mean '--max-episode-steps'?"),
        (["eval", "run", "--target-return", "3600"], "did you mean '--targets'?"),  # the one option of its first word
        (["data", "make", "hopper-medium-v5", "--transitons", "5"], "did you mean '--transitions'?"),
        # an option named as a config key: these commands take it as section.key=value
        (["train", "dt/hopper-medium", "--steps", "1000"], "seqrl train: error: unrecognized arguments: --steps 1000; "
                                                           "did you mean 'train.steps=1000'?"),
        (["train", "--lr=1e-3"], "did you mean 'train.learning_rate=1e-3'?"),
        (["train", "dt/hopper-medium", "--seed", "3"], "did you mean 'train.seed=3' or 'eval.seed=3'?"),
        (["finetune", "odt/hopper-medium", "--rounds", "3"], "did you mean 'online.rounds=3'?"),
        (["eval", "run", "--deterministic"], "did you mean 'eval.deterministic=...'?"),
    ],
)
def test_a_mistyped_command_or_option_ends_with_a_guess(capsys, args, message):
    from seqrl.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert message in last, last


def test_an_option_nothing_resembles_gets_no_guess(capsys):
    from seqrl.cli import main

    with pytest.raises(SystemExit):
        main(["train", "dt/hopper-medium", "--stepz", "5"])
    assert capsys.readouterr().err.strip().splitlines()[-1] == "seqrl train: error: unrecognized arguments: --stepz 5"


def test_env_dataset_mismatch(tmp_path, hopper_hdf5):
    proc = seqrl("train", f"data.dataset={hopper_hdf5}", "eval.env_id=HalfCheetah-v5", "--run-dir", tmp_path / "r",
                 check=False)
    assert proc.returncode == 2
    assert "observations have shape (11,), environment HalfCheetah-v5 gives (17,)" in proc.stderr


def test_existing_run_is_not_overwritten(tmp_path, hopper_hdf5):
    run_dir = tmp_path / "run"
    args = ["train", f"data.dataset={hopper_hdf5}", "train.steps=5", "train.num_threads=1", *TINY_MODEL,
            "--run-dir", run_dir, "--no-progress"]
    seqrl(*args)
    before = (run_dir / "model" / "model.safetensors").read_bytes()
    proc = seqrl(*args, check=False)
    assert proc.returncode == 2 and "pass --resume" in proc.stderr
    assert (run_dir / "model" / "model.safetensors").read_bytes() == before


def test_resume_without_a_config_uses_the_runs_own(tmp_path, hopper_hdf5):
    run_dir = tmp_path / "run"
    seqrl("train", f"data.dataset={hopper_hdf5}", "train.steps=5", "train.num_threads=1", *TINY_MODEL,
          "--run-dir", run_dir, "--no-progress")
    proc = seqrl("train", f"data.dataset={hopper_hdf5}", "train.steps=6", "--run-dir", run_dir, "--resume", check=False)
    assert proc.returncode == 2 and f"seqrl train --run-dir {run_dir} --resume reads this file" in proc.stderr
    before = (run_dir / "model" / "model.safetensors").read_bytes()
    proc = seqrl("train", "--run-dir", run_dir, "--resume", "--no-progress", check=False)
    assert proc.returncode == 0, proc.stderr
    assert (run_dir / "model" / "model.safetensors").read_bytes() == before  # already finished: nothing retrained
    proc = seqrl("train", "--run-dir", tmp_path / "missing", "--resume", check=False)
    assert proc.returncode == 2 and "missing/config.yaml: no such file" in proc.stderr


def test_init_from_another_tasks_run_and_a_body_that_differs(tmp_path, hopper_hdf5, walker_hdf5):
    common = ["train.steps=5", "train.num_threads=1", "train.eval_at_end=false", *TINY_MODEL, "--no-progress"]
    seqrl("train", f"data.dataset={hopper_hdf5}", *common, "--run-dir", tmp_path / "hopper")
    proc = seqrl("train", f"data.dataset={walker_hdf5}", *common, "--run-dir", tmp_path / "walker",
                 "--init-from", tmp_path / "hopper")
    assert (f"init from {tmp_path / 'hopper' / 'model'}: 19 tensors carried over; "
            f"new: embed_state, embed_action, action_head\n") in proc.stdout
    proc = seqrl("train", f"data.dataset={walker_hdf5}", *common, "model.n_layer=2", "--run-dir", tmp_path / "deeper",
                 "--init-from", tmp_path / "hopper", check=False)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "the transformer body differs: 'gpt.blocks.1.ln_1.weight' is (16,) in this run's model, absent" in proc.stderr
    assert not (tmp_path / "deeper").exists()


def test_corrupt_checkpoint_is_reported(tmp_path, hopper_hdf5):
    run_dir = tmp_path / "run"
    seqrl("train", f"data.dataset={hopper_hdf5}", "train.steps=5", "train.num_threads=1", *TINY_MODEL,
          "--run-dir", run_dir, "--no-progress")
    weights = run_dir / "model" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])
    proc = seqrl("eval", run_dir, check=False)
    assert proc.returncode == 2 and "model.safetensors: unreadable safetensors file" in proc.stderr


def test_quickstart_at_small_sizes(tmp_path, minari_store):
    tiny = [a for a in TINY_MODEL if not a.startswith("eval.episodes=")]
    proc = seqrl("quickstart", "--transitions", 400, "--steps", 4, "--episodes", 1, *tiny, "train.num_threads=1",
                 "eval.max_episode_steps=20", "--run-dir", tmp_path / "run", "--no-progress")
    assert "making hopper-medium-v5" in proc.stdout and "after 4 training steps" in proc.stdout
    assert "| 3600 | 1 |" in proc.stdout and "| 1800 | 1 |" in proc.stdout
    assert f"Next: seqrl eval {tmp_path / 'run'} --episodes 100" in proc.stdout
    assert f"seqrl report {tmp_path / 'run'} " in proc.stdout
    assert load_dataset("hopper-medium-v5").num_transitions == 400
