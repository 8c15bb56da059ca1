"""A fault run of real ``seqrl`` processes, for the figures in docs/reliability.md.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/fault_run.py OUT_DIR [--kills 10] [--concurrent 6] [--seed 0]
        [--full-disk MOUNTED_DIR [--full-disk-runs 5]] [--only-full-disk]

1. bad inputs: each must end with exit code 2, one line ``seqrl: error: ...``, no traceback, and
   leave the files it was aimed at as they were;
2. kills: ``seqrl train`` SIGKILLed at random moments (1 to 3 times a run), resumed to the end,
   compared with an uninterrupted run (weights, optimiser, RNG and sampler state, metrics rows,
   evaluations: tests/reliability/resume_checks.assert_same_run);
3. concurrent starts: a second ``seqrl train`` in a folder another one trains in (started once it
   holds the folder, or at the same moment): one must be refused, the other end as the
   uninterrupted run;
4. a full disk (with ``--full-disk``, a small filesystem of its own): ``seqrl train`` runs out of
   space at a random point; it must fail with one line naming the file, leave its last checkpoint
   whole, and, once there is space again, resume to the uninterrupted run.

Run from the repository root, with it on PYTHONPATH (it uses the test helpers). Prints a JSON summary and writes it to
OUT_DIR/summary.json.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tests.conftest import TINY_MODEL, random_hopper_arrays, write_d4rl_file
from tests.reliability.resume_checks import assert_same_run

TRAIN_ARGS = [*TINY_MODEL, "train.steps=240", "train.num_threads=1", "train.log_every=1", "train.checkpoint_every=7",
              "train.eval_every=120", "eval.episodes=1", "eval.max_episode_steps=30", "eval.target_returns=[3600]"]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"}


def seqrl(*args, wait: bool = True):
    cmd = [sys.executable, "-m", "seqrl.cli", *map(str, args)]
    if not wait:
        return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV)
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=900, check=False)


def train_args(dataset: Path, run_dir: Path, *extra) -> list:
    return ["train", f"data.dataset={dataset}", *TRAIN_ARGS, *extra, "--run-dir", run_dir, "--no-progress"]


def fingerprint(*paths: Path) -> dict[str, str]:
    out = {}
    for root in paths:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file()) if root.exists() else []
        for p in files:
            if p.name != ".seqrl.lock":
                out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


# ----------------------------------------------------------------------------------------------
# 1. bad inputs


def bad_inputs(out: Path, dataset: Path, finished: Path) -> list[tuple[str, list, list[Path]]]:
    """(name, argv, files that must not change) for each bad input; the files are made here."""
    arrays = {k: v[:200].copy() for k, v in random_hopper_arrays(200).items()}

    def dataset_with(name: str, key: str, change) -> Path:
        changed = dict(arrays)
        changed[key] = change(changed[key].astype(np.float32).copy())
        path = out / "inputs" / f"{name}.hdf5"
        write_d4rl_file(path, changed)
        return path

    def one(array, row, col, value):
        array[row, col] = value
        return array

    def copy_run(name: str, change) -> Path:
        target = out / "inputs" / name
        shutil.copytree(finished, target)
        change(target)
        return target

    def flip(path: Path) -> None:
        data = bytearray(path.read_bytes())
        start = 8 + struct.unpack("<Q", data[:8])[0] + 40
        data[start] ^= 0xFF
        path.write_bytes(bytes(data))

    (out / "inputs").mkdir(parents=True)
    d = out / "inputs"
    (d / "cfg-dir.yaml").mkdir()
    (d / "cfg-binary.yaml").write_bytes(bytes(range(256)))
    (d / "cycle-a.yaml").write_text("base: cycle-b.yaml\n")
    (d / "cycle-b.yaml").write_text("base: cycle-a.yaml\n")
    (d / "run-dir-file").write_text("x\n")
    (d / "existing.hdf5").write_bytes(b"not to be replaced")
    user = d / "user-folder"
    user.mkdir()
    (user / "config.yaml").write_text("mine: true\n")
    (user / "notes.txt").write_text("mine\n")
    group = d / "group.hdf5"
    shutil.copy(dataset, group)
    import h5py

    with h5py.File(group, "a") as f:
        del f["rewards"]
        f.create_group("rewards")
    truncated = d / "truncated.hdf5"
    truncated.write_bytes(dataset.read_bytes()[:5000])

    def new(name: str) -> Path:  # run folders that must not appear
        return d / f"new-{name}"

    cases = [
        ("lr NaN", train_args(dataset, new("a"), "train.learning_rate=.nan"), [new("a")]),
        ("grad clip inf", train_args(dataset, new("b"), "train.grad_clip=.inf"), [new("b")]),
        ("LayerNorm eps NaN", train_args(dataset, new("c"), "model.layer_norm_eps=.nan"), [new("c")]),
        ("return scale NaN", train_args(dataset, new("d"), "data.return_scale=.nan"), [new("d")]),
        ("steps inf", train_args(dataset, new("e"), "train.steps=.inf"), [new("e")]),
        ("loss weight, no head", train_args(dataset, new("f"), "train.state_loss_weight=1"), [new("f")]),
        ("eval seed -1", train_args(dataset, new("g"), "eval.seed=-1"), [new("g")]),
        ("absent device", train_args(dataset, new("h"), "train.device=cuda:7"), [new("h")]),
        ("batch 1e8", train_args(dataset, new("i"), "train.batch_size=100000000"), [new("i")]),
        ("one NaN observation element", ["data", "stats", dataset_with("nan-obs", "observations",
                                                                       lambda a: one(a, 17, 3, np.nan))], []),
        ("one inf action element", ["data", "stats", dataset_with("inf-act", "actions",
                                                                  lambda a: one(a, 9, 1, np.inf))], []),
        ("reward 1e30", ["data", "stats", dataset_with("huge", "rewards", lambda a: np.where(a > -1e9, 1e30, a))], []),
        ("HDF5 group for rewards", ["data", "stats", group], [group]),
        ("truncated HDF5", ["data", "stats", truncated], [truncated]),
        ("config is a folder", ["train", d / "cfg-dir.yaml", "--run-dir", new("j")], [new("j")]),
        ("config is binary", ["train", d / "cfg-binary.yaml", "--run-dir", new("k")], [new("k")]),
        ("base: cycle", ["train", d / "cycle-a.yaml", "--run-dir", new("l")], [new("l")]),
        ("--run-dir is a file", train_args(dataset, d / "run-dir-file"), [d / "run-dir-file"]),
        ("user's own folder", train_args(dataset, user), [user]),
        ("finished run, checkpoints pruned, --resume",
         train_args(dataset, run := copy_run("pruned", lambda r: shutil.rmtree(r / "checkpoints")), "--resume"), [run]),
        ("flipped weight bytes", ["eval", run := copy_run("flipped", lambda r: flip(r / "model" / "model.safetensors")),
                                  "--episodes", 1], [run]),
        ("latest.json a list", train_args(dataset, run := copy_run(
            "pointer", lambda r: (r / "checkpoints" / "latest.json").write_text("[]")), "--resume"), [run]),
        ("metrics row not an object", train_args(dataset, run := copy_run(
            "metrics", lambda r: (r / "metrics.jsonl").write_text("7\n" + (r / "metrics.jsonl").read_text())),
            "--resume"), [run]),
        ("eval --env other obs size", ["eval", finished, "--env", "Walker2d-v5", "--episodes", 1], [finished]),
        ("eval --episodes 0", ["eval", finished, "--episodes", 0], [finished]),
        ("data make --hdf5 existing", ["data", "make", "hopper-random-v5", "--transitions", 100, "--hdf5",
                                       d / "existing.hdf5", "--no-progress"], [d / "existing.hdf5"]),
        ("sac train --steps 5000", ["sac", "train", "Hopper-v5", "--run-dir", new("m"), "--steps", 5000], [new("m")]),
        ("sac ship without --out", ["sac", "ship", new("n")], [new("n")]),
    ]
    return cases


def run_bad_inputs(out: Path, dataset: Path, finished: Path) -> dict:
    results = []
    for name, argv, guarded in bad_inputs(out, dataset, finished):
        before = fingerprint(*guarded)
        proc = seqrl(*argv)
        lines = proc.stderr.strip().splitlines()
        clean = (proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("seqrl: error:")
                 and fingerprint(*guarded) == before)
        results.append({"input": name, "exit": proc.returncode, "clean": clean, "error": lines[-1] if lines else ""})
        print(f"  {'ok ' if clean else 'BAD'} {name}: {lines[-1] if lines else proc.returncode}", flush=True)
    return {"tried": len(results), "clean": sum(r["clean"] for r in results), "cases": results}


# ----------------------------------------------------------------------------------------------
# 2. kills


def run_kills(out: Path, dataset: Path, reference: Path, trials: int, rng: random.Random) -> dict:
    kills = exact = 0
    for trial in range(trials):
        run_dir = out / "kills" / f"run{trial}"
        for number in range(rng.randint(1, 3)):
            proc = seqrl(*train_args(dataset, run_dir, *(["--resume"] if number else [])), wait=False)
            time.sleep(rng.uniform(0.5, 9.0))  # startup, training, an evaluation or a checkpoint
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
                kills += 1
            proc.wait()
        exact += resumes_exactly(dataset, run_dir, reference, f"run {trial}")
        print(f"  run {trial}: {kills} kills so far, {exact} exact", flush=True)
    return {"runs": trials, "kills": kills, "exact_resumes": exact}


def resumes_exactly(dataset, run_dir, reference, label: str) -> bool:
    """``--resume`` the run to its end; whether it is then the same run as ``reference``."""
    final = seqrl(*train_args(dataset, run_dir, "--resume"))
    try:
        assert final.returncode == 0, final.stderr
        assert_same_run(reference, run_dir)
        return True
    except AssertionError as exc:
        print(f"  {label}: NOT the same run: {str(exc).splitlines()[0]}", flush=True)
        return False


# ----------------------------------------------------------------------------------------------
# 3. concurrent starts


def holds_lock(run_dir: Path, pid: int) -> bool:
    try:
        return (run_dir / ".seqrl.lock").read_text().strip() == str(pid)
    except OSError:
        return False


def run_concurrent(out: Path, dataset: Path, reference: Path, trials: int) -> dict:
    refused = same = 0
    for trial in range(trials):
        run_dir = out / "concurrent" / f"run{trial}"
        first = seqrl(*train_args(dataset, run_dir), wait=False)
        if trial % 2 == 0:  # once the first holds the folder: a run of another seed, or --resume
            while not holds_lock(run_dir, first.pid) and first.poll() is None:
                time.sleep(0.05)
            second = seqrl(*train_args(dataset, run_dir, *(["train.seed=9"] if trial % 4 == 0 else ["--resume"])))
            codes = [first.wait(), second.returncode]
            errors = [second.stderr.strip()]
        else:  # the same command twice at the same moment
            other = seqrl(*train_args(dataset, run_dir), wait=False)
            codes = [first.wait(), other.wait()]
            errors = [p.stderr.read().strip() for p in (first, other)]
        if sorted(codes) == [0, 2] and all(len(e.splitlines()) <= 1 for e in errors):
            refused += 1
        try:
            assert_same_run(reference, run_dir)
            same += 1
        except (AssertionError, FileNotFoundError) as exc:
            print(f"  trial {trial}: the run differs: {str(exc).splitlines()[0]}", flush=True)
        print(f"  trial {trial}: exit codes {codes}, {[e for e in errors if e]}", flush=True)
    return {"trials": trials, "second_refused": refused, "run_unharmed": same}


# ----------------------------------------------------------------------------------------------
# 4. a full disk (a small filesystem mounted at --full-disk, e.g. `mount -t tmpfs -o size=3m tmpfs DIR`)


def run_full_disk(dataset: Path, reference: Path, mount: Path, trials: int, rng: random.Random) -> dict:
    from seqrl.training.checkpoint import load_model

    ran_out = named = exact = 0
    for trial in range(trials):
        for entry in mount.iterdir():
            shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
        stat = os.statvfs(mount)
        room = rng.randint(150_000, 600_000)  # what is left for the run (a whole run needs about 700 kB)
        (mount / "filler").write_bytes(b"\0" * max(0, stat.f_bavail * stat.f_frsize - room))
        run_dir = mount / "run"
        proc = seqrl(*train_args(dataset, run_dir))
        line = proc.stderr.strip()
        pointer = run_dir / "checkpoints" / "latest.json"
        if pointer.exists():
            load_model(run_dir / "checkpoints" / json.loads(pointer.read_text())["folder"])  # the last one is whole
        ran_out += proc.returncode != 0
        if proc.returncode == 2 and "\n" not in line and "No space left on device" in line and f"{mount}/" in line:
            named += 1
        (mount / "filler").unlink()
        exact += resumes_exactly(dataset, run_dir, reference, f"full disk {trial}")
        print(f"  full disk {trial} ({room} bytes left): {line}", flush=True)
    return {"runs": trials, "ran_out_of_space": ran_out, "failed_naming_the_file": named, "exact_resumes": exact}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--concurrent", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--full-disk", help="a small filesystem mounted here for full-disk runs")
    parser.add_argument("--full-disk-runs", type=int, default=5)
    parser.add_argument("--only-full-disk", action="store_true", help="(after a fault run in OUT: its reference)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=args.only_full_disk)
    os.environ["MINARI_DATASETS_PATH"] = ENV["MINARI_DATASETS_PATH"] = str(out / "minari")
    dataset, reference = out / "hopper-random.hdf5", out / "reference"
    if not args.only_full_disk:
        write_d4rl_file(dataset, random_hopper_arrays(3000))
        assert seqrl(*train_args(dataset, reference)).returncode == 0
    started, rng = time.time(), random.Random(args.seed)
    summary = json.loads((out / "summary.json").read_text()) if args.only_full_disk else {}
    if not args.only_full_disk:
        summary["bad_inputs"] = run_bad_inputs(out, dataset, reference)
        summary["kills"] = run_kills(out, dataset, reference, args.kills, rng)
        summary["concurrent"] = run_concurrent(out, dataset, reference, args.concurrent)
    if args.full_disk:
        summary["full_disk"] = run_full_disk(dataset, reference, Path(args.full_disk), args.full_disk_runs, rng)
    summary["seconds"] = summary.get("seconds", 0) + round(time.time() - started)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "cases"} if isinstance(v, dict) else v
                      for k, v in summary.items()}, indent=2))


if __name__ == "__main__":
    main()
