"""Run folders: one process at a time, and only folders seqrl wrote itself.

``RunLock`` holds an exclusive ``fcntl.flock`` on ``RUN_DIR/.seqrl.lock`` (the file keeps the
holder's pid, for the error a second process gets). The kernel drops the lock when its holder
dies, so a killed run never blocks its ``--resume``. ``check_run_dir`` recognises a run folder
by the names seqrl writes in it and refuses any other non-empty folder.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from pathlib import Path

LOCK_NAME = ".seqrl.lock"

# what `seqrl train` and `seqrl finetune` write in a run folder, and a sweep adds around them
DT_RUN_NAMES = frozenset({
    LOCK_NAME, "config.yaml", "metrics.jsonl", "tensorboard", "checkpoints", "eval", "model", "eval_table.md",
    "pretrained", "return_vs_samples.png", "run.json", "log.txt", "done.json", "failed.json",
    "eval_sampled", "eval_mean", "online_rounds.png",  # ODT: evaluations with the other action choice, the round plot
    "report",  # seqrl report RUN_DIR
})
# what `seqrl sac train` writes
SAC_RUN_NAMES = frozenset({
    LOCK_NAME, "config.json", "metrics.jsonl", "checkpoint", "snapshots", "eval_return.png", "actor_final.safetensors",
    "pack.json",  # a pack made by seqrl sac pack
})

_held: dict[str, list] = {}  # resolved folder -> [fd, depth]: this process's locks (re-entrant)


class RunFolderError(ValueError):
    """A run folder this command must not write in (the CLI's one-line error)."""


class RunFolderBusy(RunFolderError):
    pass


def _is_ours(name: str, known: frozenset[str]) -> bool:
    """A name seqrl writes, or one of its hidden leftovers (``.NAME.*.tmp``, ``.step_N.tmp``, ``.model.old``)."""
    if name in known:
        return True
    if name.startswith("."):
        stem = name[1:].split(".")[0]
        return stem in known or stem.startswith("step_") or name.endswith(".tmp")
    return False


def _pid_of(lock_path: Path) -> str:
    try:
        return lock_path.read_text().strip() or "unknown"
    except OSError:
        return "unknown"


def _busy(run_dir: Path) -> RunFolderBusy:
    return RunFolderBusy(f"{run_dir}: in use by another seqrl process (pid {_pid_of(run_dir / LOCK_NAME)}); "
                         f"wait for it to end, or choose another run folder")


def probe_lock(run_dir: Path) -> None:
    """Raise ``RunFolderBusy`` if another process holds ``run_dir``'s lock; writes nothing."""
    import fcntl

    path = run_dir / LOCK_NAME
    if str(run_dir.resolve()) in _held or not path.is_file():
        return
    with open(path, "rb") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise _busy(run_dir) from None
        fcntl.flock(f, fcntl.LOCK_UN)


def _try_flock(fd: int, operation: int, attempts: int = 10, wait_s: float = 0.05) -> bool:
    """Take the lock, trying a few times: ``probe_lock`` (a sweep or a status command looking at
    the folder) holds a shared lock for an instant, and a run must not fail for that."""
    import fcntl

    for attempt in range(attempts):
        try:
            fcntl.flock(fd, operation | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if attempt + 1 < attempts:
                time.sleep(wait_s)
    return False


@contextlib.contextmanager
def run_lock(run_dir: str | os.PathLike) -> Iterator[Path]:
    """Own ``run_dir`` (created if missing) for the block; re-entrant within one process."""
    import fcntl

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    key = str(run_dir.resolve())
    if key in _held:
        _held[key][1] += 1
    else:
        fd = os.open(run_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        if not _try_flock(fd, fcntl.LOCK_EX):
            os.close(fd)
            raise _busy(run_dir) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        _held[key] = [fd, 1]
    try:
        yield run_dir
    finally:
        _held[key][1] -= 1
        if _held[key][1] == 0:
            os.close(_held.pop(key)[0])  # closing the file releases the lock


def check_run_dir(run_dir: Path, known: frozenset[str], resume: bool, markers: tuple[str, ...],
                  finished: str | None = None, checkpoint: Path | None = None) -> None:
    """Refuse a run folder this command must not write in; reads only.

    ``markers``: one of them is the first file a run of this kind writes (its config, or a
    sweep's ``run.json`` or ``log.txt``); ``finished`` names what only a finished run holds, and
    ``checkpoint`` the pointer that lets it resume.
    """
    if run_dir.exists() and not run_dir.is_dir():
        raise RunFolderError(f"{run_dir}: is a file, not a run folder")
    probe_lock(run_dir)
    names = sorted(p.name for p in run_dir.iterdir()) if run_dir.is_dir() else []
    foreign = [n for n in names if not _is_ours(n, known)]
    visible = [n for n in names if not n.startswith(".")]
    if not foreign and not visible:  # empty, or a run killed before its first file (hidden leftovers only)
        return
    if foreign or not set(markers) & set(names):
        what = f"holds '{foreign[0]}'" if foreign else f"has no {markers[0]}"
        raise RunFolderError(f"{run_dir}: not empty and not a seqrl run folder ({what}); choose another run folder")
    if not resume:
        raise RunFolderError(f"{run_dir}: holds a run already; pass --resume to continue it, "
                             f"or choose another run folder")
    if finished and finished in names and checkpoint is not None and not checkpoint.exists():
        raise RunFolderError(f"{run_dir}: holds a finished run ({finished}) whose checkpoints are gone; "
                             f"it cannot be resumed (choose another run folder)")
