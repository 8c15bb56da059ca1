"""Running a sweep: each run in its own folder, in a bounded pool of local processes or on Ray.

Sweep folder layout::

    SWEEP_DIR/
      spec.yaml                  the spec as given (plus command-line overrides, if any)
      sweep.json                 the expanded study: settings and runs, read by the report
      runs/<setting>/seed=<s>/   one run: seqrl.offline.train's files, plus
        run.json                   what the run is (setting, seed, overrides, config hash)
        log.txt                    the run's stdout and stderr
        done.json                  written atomically once the run has finished: it is skipped on re-run
        failed.json                the error of the last failed attempt (removed when it is retried)

A run is ``entry(config, run_dir, resume=True)``: an interrupted or failed run continues from its
last checkpoint when the sweep is started again. One failing run never stops the others. Sweeps
of one spec started in one folder at once share its runs (``sweep_lock``, ``run_local``).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fnmatch
import hashlib
import json
import multiprocessing as mp
import multiprocessing.connection
import os
import signal
import socket
import sys
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable

import yaml

from seqrl.config import ConfigError, without_execution_keys
from seqrl.experiments.spec import (RunPlan, ran_as_planned, SweepSpec, config_digest, config_from_dict, dotted_overrides,
                                   expand, kind, load_spec)
from seqrl.experiments.other_envs import ExtraEvaluation, evaluate_elsewhere, extra_evaluations
from seqrl.experiments import timing
from seqrl.utils.io import atomic_write_json, atomic_write_text
from seqrl.utils.runs import RunFolderBusy, probe_lock, run_lock
from seqrl.utils.versions import library_versions

RUNS_DIR = "runs"
DONE = "done.json"
FAILED = "failed.json"
ELSEWHERE = "run by another seqrl sweep in this folder"
EVALUATED_ELSEWHERE = "evaluated by another seqrl sweep in this folder"
EXIT_NOT_OURS = 75  # a local worker's exit status: another process holds or has finished its run
BACKENDS = ("local", "ray")


@dataclass
class RunOutcome:
    name: str
    status: str  # done | skipped | failed | busy (another sweep trains it) | deferred; a dry run's:
    #              pending | started | running | done | failed | changed | committed | no dataset
    run_dir: Path
    seconds: float = 0.0
    error: str | None = None


@dataclass
class SweepResult:
    sweep_dir: Path
    outcomes: list[RunOutcome]
    missing_datasets: dict[str, list[str]] = field(default_factory=dict)  # dry run: dataset -> runs needing it
    extra_failed: list[str] = field(default_factory=list)  # "<run> in <env>: <error>" of also_evaluate

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    @property
    def failed(self) -> list[RunOutcome]:
        return [o for o in self.outcomes if o.status in ("failed", "changed")]

    def summary(self) -> str:
        counts = {s: self.count(s) for s in dict.fromkeys(o.status for o in self.outcomes)}
        parts = ", ".join(f"{n} {s}" for s, n in counts.items())
        return f"{len(self.outcomes)} runs in {self.sweep_dir}: {parts}"

    def table(self) -> str:
        lines = ["| run | status | note |", "| --- | --- | --- |"]
        lines += [f"| {o.name} | {o.status} | {o.error or ''} |" for o in self.outcomes]
        return "\n".join(lines)

    def missing_report(self) -> str:
        """Which datasets the runs need and do not find, and how to make each."""
        lines = [f"{len(self.missing_datasets)} dataset(s) missing:"]
        for dataset, runs in self.missing_datasets.items():
            lines.append(f"  {dataset} ({len(runs)} runs): {how_to_make(dataset)}")
        return "\n".join(lines)


def how_to_make(dataset: str) -> str:
    from seqrl.collection import atari
    from seqrl.collection.datasets import standard_transitions

    if standard_transitions(dataset) is not None:
        return f"seqrl data make {dataset}"
    if atari.is_atari_dataset_name(dataset):
        return f"seqrl data make {dataset} --transitions N"
    return "no such file, folder or Minari id (seqrl data list shows what is in the store)"


def missing_datasets(plans: list[RunPlan]) -> dict[str, list[str]]:
    """{dataset: [run names]} for the datasets of ``plans`` that are neither a path nor in the Minari store."""
    from seqrl.data.formats import dataset_exists

    missing: dict[str, list[str]] = {}
    for plan in plans:
        for dataset in config_datasets(plan.config):
            if not dataset_exists(dataset):
                missing.setdefault(dataset, []).append(plan.name)
    return missing


def config_datasets(config: dict[str, Any]) -> list[str]:
    """The datasets a run's config reads: ``data.datasets`` where it names several, else ``data.dataset``."""
    data = config.get("data") or {}
    return list(data.get("datasets") or ([data["dataset"]] if data.get("dataset") else []))


def default_workers() -> int:
    """Half the cores: each run also steps its evaluation environments, and torch uses a thread each."""
    return max(1, (os.cpu_count() or 1) // 2)


# ----------------------------------------------------------------------------------------------
# The sweep


def _nowhere(plan: RunPlan) -> Path | None:
    return None


@dataclass(frozen=True)
class SweepHooks:
    """What a program that runs many sweeps adds to one (for instance a results campaign that keeps
    its finished runs' files in a results folder, which may outlive the sweep folder). The
    defaults make a plain sweep.

    ``finished_copy``: the folder of a run finished outside the sweep folder, or None. Such a run
    is not trained again (where ``complete`` says so) and its time counts in ``finish_by``'s
    estimates. ``complete``: whether that copy is all the run needs (say, its extra evaluations are
    there too); default: any copy. ``other_finished``: finished runs of other sweeps, for the
    estimates of a sweep none of whose runs has finished. ``on_finished``: called with each run's
    outcome as it ends. ``run_deferred``: with ``finish_by``, run the deferred runs at the end
    (False: leave them ``deferred`` for the caller, to fill the time with other sweeps first).
    """

    finished_copy: Callable[[RunPlan], Path | None] = _nowhere
    complete: Callable[[RunPlan, Path], bool] = lambda plan, folder: True
    other_finished: Callable[[], list[tuple[RunPlan, Path]]] = list
    on_finished: Callable[[RunOutcome], None] | None = None
    run_deferred: bool = True

    def finished_elsewhere(self, plans: list[RunPlan]) -> set[str]:
        """The names of the plans finished outside the sweep folder: not run."""
        return {plan.name for plan in plans if (folder := self.finished_copy(plan)) and self.complete(plan, folder)}


def run_sweep(
    spec: str | Path | dict[str, Any] | SweepSpec,
    sweep_dir: str | Path | None = None,
    workers: int | None = None,
    backend: str = "local",
    dry_run: bool = False,
    overrides: list[str] | None = None,
    ray_address: str | None = None,
    log: Callable[[str], None] | None = print,
    make_datasets: bool = False,
    runs: list[str] | None = None,
    finish_by: _dt.datetime | None = None,
    hooks: SweepHooks | None = None,
) -> SweepResult:
    """Expand ``spec`` (a file, a mapping or a loaded spec) and run every run not finished yet.

    ``workers`` bounds the runs at once (default: half the cores locally; with Ray, every run is
    submitted and Ray's scheduler places them by the spec's ``resources``). ``dry_run`` validates
    and lists the runs with their state, writing nothing. ``make_datasets``: a run whose dataset
    seqrl can make and the store lacks makes it first, at its standard size (so the first run
    trains while the later runs' datasets are not made yet). A spec's ``also_evaluate`` evaluates
    each run's final model in another environment version as soon as it finishes, and first
    catches up on the finished runs that lack such an evaluation (``seqrl.experiments.other_envs``).
    ``runs``: only the runs whose name matches one of these glob patterns (``select_runs``); the
    sweep is still the whole spec's, so that it shares its folder with a sweep of other runs of it.
    ``finish_by`` (local backend): until then, a run expected to end later waits while another
    fits (``seqrl.experiments.timing``; the estimate reads the sweep's finished runs, scaled by
    this machine's training speed); the waiting runs follow once nothing else fits. ``hooks``:
    ``SweepHooks`` (default: a plain sweep's).
    """
    hooks = hooks or SweepHooks()
    if backend not in BACKENDS:
        raise ConfigError(f"--backend must be one of {', '.join(BACKENDS)}, got '{backend}'")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if finish_by is not None and backend != "local":
        raise ConfigError("--finish-by needs --backend local: Ray places and times its runs itself")
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec, overrides)
    plans = expand(spec)
    selected = select_runs(plans, runs)
    sweep_dir = Path(sweep_dir) if sweep_dir is not None else spec.default_sweep_dir()
    log = log or (lambda line: None)
    skip = hooks.finished_elsewhere(selected)
    if dry_run:
        return _dry_run(selected, sweep_dir, skip, make_datasets)

    if len(selected) < len(plans):
        log(f"{spec.name}: {len(selected)} of its {len(plans)} runs match --runs {' '.join(runs)}")
    rates: dict[str, float | None] = {}
    defer = None if finish_by is None else timing.finish_by_deferral(
        lambda: finished_runs(plans, sweep_dir, hooks.finished_copy), lambda plan: run_folder(sweep_dir, plan), finish_by,
        elsewhere=hooks.other_finished, rate=lambda plan: timing.rate_here(plan, rates))
    with sweep_lock(sweep_dir, study_key(plans)):
        prepare_sweep_dir(spec, plans, sweep_dir)
        result = _run_plans(spec, selected, sweep_dir, workers, backend, ray_address, log, skip, make_datasets,
                            hooks.on_finished, defer, hooks.run_deferred)
    log(result.summary())
    return result


def select_runs(plans: list[RunPlan], patterns: list[str] | None, option: str = "--runs ") -> list[RunPlan]:
    """The plans whose name (``SETTING/seed=N``) matches one of the glob ``patterns``, e.g.
    ``hopper,*`` or ``*/seed=0``; every plan where there are none. A pattern that matches no run
    is an error, naming it: a typo would otherwise run nothing and report success."""
    if not patterns:
        return plans
    for pattern in patterns:
        if not any(fnmatch.fnmatchcase(plan.name, pattern) for plan in plans):
            names = ", ".join(plan.name for plan in plans[:3]) + (", ..." if len(plans) > 3 else "")
            raise ConfigError(f"{option}{pattern}: matches no run of this sweep (its runs: {names})")
    return [plan for plan in plans if any(fnmatch.fnmatchcase(plan.name, pattern) for pattern in patterns)]


def finished_runs(plans: list[RunPlan], sweep_dir: Path,
                  elsewhere: Callable[[RunPlan], Path | None] | None = None) -> list[tuple[RunPlan, Path]]:
    """The plans finished in ``sweep_dir`` (or, where not, in the folder ``elsewhere`` gives), each
    with the folder that holds it; a run finished before an execution key changed is one of them
    (``ran_as_planned``)."""
    found = []
    for plan in plans:
        run_dir = run_folder(sweep_dir, plan)
        folder = run_dir if run_state(run_dir, plan) == "done" else elsewhere and elsewhere(plan)
        if folder:
            found.append((plan, folder))
    return found


def _run_plans(spec, plans, sweep_dir, workers, backend, ray_address, log, skip, make_datasets, on_finished,
               defer=None, run_deferred=True) -> SweepResult:
    extra_failed = run_extra_evaluations(spec, [plan for plan in plans if plan.name not in skip], sweep_dir, workers or 1, log)
    options = {"make_dataset": make_datasets, "also_evaluate": list(spec.also_evaluate)}
    outcomes: dict[str, RunOutcome] = {}
    todo = []
    for plan in plans:
        run_dir = run_folder(sweep_dir, plan)
        state = "done" if plan.name in skip else run_state(run_dir, plan)
        if state == "done":
            outcomes[plan.name] = RunOutcome(plan.name, "skipped", run_dir)
        elif state == "changed":
            error = "the run folder holds a finished run of a different config: delete it or use another sweep folder"
            outcomes[plan.name] = RunOutcome(plan.name, "failed", run_dir, error=error)
        else:
            todo.append(plan)
    at_once = "" if backend == "ray" else f", {min(workers or default_workers(), len(todo))} at a time"
    log(f"{spec.name}: {len(plans)} runs, {len(plans) - len(todo)} already finished or blocked, {len(todo)} to run"
        + (f" ({backend}{at_once})" if todo else ""))
    for outcome in outcomes.values():
        if outcome.status != "skipped":
            log(f"failed  {outcome.name}: {outcome.error}")
    if todo:
        if backend == "local":
            done = run_local(sweep_dir, todo, workers or default_workers(), log, options, on_finished, defer)
            deferred = {o.name for o in done if o.status == "deferred"}
            waiting = [plan for plan in todo if plan.name in deferred]
            if waiting and run_deferred:  # nothing else fits: better a run that may resume than an idle core
                log(f"{spec.name}: the {len(waiting)} deferred runs now")
                done += run_local(sweep_dir, waiting, workers or default_workers(), log, options, on_finished)
        else:
            done = run_ray(sweep_dir, todo, spec.resources, workers, ray_address, log, options, on_finished)
        outcomes.update({o.name: o for o in done})
        # a worker's evaluation that failed is tried once more here, where its error is reported
        extra_failed += run_extra_evaluations(spec, todo, sweep_dir, workers or 1, log)
    return SweepResult(sweep_dir, [outcomes[plan.name] for plan in plans], extra_failed=extra_failed)


@contextlib.contextmanager
def sweep_lock(sweep_dir: Path, study: str = ""):
    """Count this process among the sweeps working in ``sweep_dir`` for the block.

    Several processes may run the same ``study`` (``study_key``: its runs and their configs) in
    one folder at once, in two terminals or on two machines that share the filesystem: each run is
    trained by the process that holds its run lock, and the others pass over it. A sweep of
    another study there is refused, since it would rewrite the runs' ``run.json``. The holders are
    listed in ``SWEEP_DIR/.lock``; one left by a killed process on this host is dropped."""
    sweep_dir.mkdir(parents=True, exist_ok=True)
    me = {"pid": os.getpid(), "host": socket.gethostname()}
    with _lock_registry(sweep_dir / ".lock") as registry:
        holders = _live_holders(registry)
        if holders and registry.get("study") != study:
            other = holders[0]
            raise ConfigError(f"{sweep_dir}: another seqrl sweep (pid {other.get('pid')} on {other.get('host')}) "
                              f"is running another study in this folder; if it is not, delete {sweep_dir / '.lock'}")
        registry.clear()
        registry.update(study=study, holders=[*holders, me])
    try:
        yield
    finally:
        with _lock_registry(sweep_dir / ".lock") as registry:
            holders = _live_holders(registry)
            if me in holders:
                holders.remove(me)  # once: a process may hold the folder twice (nested, in tests)
            registry["holders"] = holders


def study_key(plans: list[RunPlan]) -> str:
    """What two sweeps must agree on to share a folder: every run's name and config, but for how
    the runs compute (``EXECUTION_KEYS``: one job may train with two threads beside another with one)."""
    runs = sorted((plan.name, config_digest(without_execution_keys(plan.config))) for plan in plans)
    return hashlib.sha256(json.dumps(runs).encode()).hexdigest()


def _live_holders(registry: dict[str, Any]) -> list[dict[str, Any]]:
    holders = registry.get("holders", [registry] if "pid" in registry else [])  # or one sweep's lock, as before
    host = socket.gethostname()
    return [h for h in holders if h.get("host") != host or _pid_alive(h.get("pid"))]


@contextlib.contextmanager
def _lock_registry(path: Path):
    """``path``'s JSON object, read and written back under an exclusive ``flock`` (removed when no
    holder is left). The lock is taken again if the file was replaced while this process waited."""
    import fcntl

    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            same_file = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same_file = False
        if same_file:
            break
        os.close(fd)  # removed by the last holder while this one waited
    try:
        with os.fdopen(os.dup(fd), "r") as f:
            text = f.read()
        try:
            registry = json.loads(text) if text.strip() else {}
        except json.JSONDecodeError:
            registry = {}
        registry = registry if isinstance(registry, dict) else {}
        yield registry
        if registry.get("holders"):
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(registry).encode(), 0)
        else:
            path.unlink(missing_ok=True)
    finally:
        os.close(fd)


def _pid_alive(pid: Any) -> bool:
    if not isinstance(pid, int):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_folder(sweep_dir: Path, plan: RunPlan) -> Path:
    return Path(sweep_dir) / RUNS_DIR / plan.setting / f"seed={plan.seed}"


def run_state(run_dir: Path, plan: RunPlan) -> str:
    """done | changed (finished, but with another config) | failed | started | pending."""
    done = _read_json(run_dir / DONE)
    if done is not None:
        return "done" if ran_as_planned(run_dir, done, plan.config) else "changed"
    if (run_dir / FAILED).exists():
        return "failed"
    if (run_dir / "checkpoints").exists():
        return "started"
    return "pending"


def _dry_run(plans: list[RunPlan], sweep_dir: Path, skip: set[str], make_datasets: bool) -> SweepResult:
    """Each run's state, writing nothing; the datasets missing that no run will make."""
    from seqrl.collection.datasets import standard_transitions

    missing = missing_datasets([plan for plan in plans if plan.name not in skip])
    made = {dataset for dataset in missing if make_datasets and standard_transitions(dataset) is not None}
    needs = {run: dataset for dataset, runs in missing.items() for run in runs}
    outcomes = [RunOutcome(plan.name, "committed", run_folder(sweep_dir, plan)) if plan.name in skip else
                _dry_run_outcome(sweep_dir, plan, needs.get(plan.name), needs.get(plan.name) in made) for plan in plans]
    return SweepResult(sweep_dir, outcomes, {dataset: runs for dataset, runs in missing.items() if dataset not in made})


def _dry_run_outcome(sweep_dir: Path, plan: RunPlan, missing_dataset: str | None = None,
                     made_first: bool = False) -> RunOutcome:
    run_dir = run_folder(sweep_dir, plan)
    state = run_state(run_dir, plan)
    note = ", ".join(f"{k}={v}" for k, v in plan.overrides.items())
    if state in ("pending", "started") and _busy(run_dir):  # a sweep's worker holds it
        rows = last_train_rows(run_dir)
        if not rows:
            return RunOutcome(plan.name, "running", run_dir, error="making its dataset or starting")
        return RunOutcome(plan.name, "running", run_dir, error=timing.progress(rows, plan.train_steps))
    if missing_dataset and made_first and state in ("pending", "started", "failed"):
        return RunOutcome(plan.name, state, run_dir, error=f"makes {missing_dataset} first")
    if missing_dataset and state in ("pending", "started", "failed"):
        return RunOutcome(plan.name, "no dataset", run_dir, error=f"{missing_dataset} is missing")
    if state == "failed":
        note = (_read_json(run_dir / FAILED) or {}).get("error", "")
    return RunOutcome(plan.name, state, run_dir, error=note or None)


def _busy(run_dir: Path) -> bool:
    try:
        probe_lock(run_dir)
    except RunFolderBusy:
        return True
    return False


def last_train_rows(run_dir: Path, count: int = 10) -> list[dict[str, Any]]:
    """A run's last ``count`` training rows in ``metrics.jsonl``, oldest first (none before the first)."""
    path = run_dir / "metrics.jsonl"
    if not path.is_file():
        return []
    rows = []
    for line in reversed(path.read_text().splitlines()):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line being written
        if row.get("kind") == "train" and "step" in row:
            rows.append(row)
            if len(rows) == count:
                break
    return rows[::-1]


def prepare_sweep_dir(spec: SweepSpec, plans: list[RunPlan], sweep_dir: Path) -> None:
    """Write the spec, the manifest (``sweep.json``) and each unfinished run's ``run.json``."""
    sweep_dir = Path(sweep_dir)
    raw = dict(spec.raw)
    if spec.cli_overrides:
        raw["cli_overrides"] = spec.cli_overrides
    atomic_write_text(sweep_dir / "spec.yaml", yaml.safe_dump(raw, sort_keys=False))
    settings = list(dict.fromkeys(plan.setting for plan in plans))
    manifest = {
        "name": spec.name,
        "description": spec.description,
        "budget": spec.budget,
        "cli_overrides": dotted_overrides(spec.cli_overrides),
        "spec": str(spec.path) if spec.path else None,
        "settings": [
            {"name": s, "overrides": next(p.overrides for p in plans if p.setting == s),
             "kind": next(p.kind for p in plans if p.setting == s)}
            for s in settings
        ],
        "seeds": list(spec.seeds),
        "runs": [
            {"name": p.name, "setting": p.setting, "seed": p.seed, "kind": p.kind,
             "dir": str(run_folder(Path("."), p))}
            for p in plans
        ],
    }
    atomic_write_json(sweep_dir / "sweep.json", manifest)
    for plan in plans:
        run_dir = run_folder(sweep_dir, plan)
        if (run_dir / DONE).exists():
            continue  # a finished run's run.json says what ran, even where the plan has changed since
        atomic_write_json(run_dir / "run.json", {
            "name": plan.name, "setting": plan.setting, "seed": plan.seed, "kind": plan.kind,
            "overrides": plan.overrides, "config_sha256": plan.config_sha256,
        })


# ----------------------------------------------------------------------------------------------
# One run (in a worker process or a Ray task)


def payload_for(sweep_dir: Path, plan: RunPlan, threads: int, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """What a worker needs, as plain data (it crosses process and machine boundaries); ``options``:
    ``make_dataset`` (bool) and ``also_evaluate`` (the spec's entries)."""
    return {
        **(options or {}),
        "name": plan.name,
        "kind": plan.kind,
        "run_dir": str(run_folder(sweep_dir, plan).resolve()),
        "sweep_dir": str(Path(sweep_dir).resolve()),
        "config": plan.config,
        "config_sha256": plan.config_sha256,
        "threads": threads,
        "cwd": os.getcwd(),  # relative paths in the config mean what they meant to the caller
    }


def _die_with_parent() -> None:
    """Linux: deliver SIGKILL to this worker when the runner that started it dies, so a killed
    sweep never leaves a run training on in the background (a re-run would train it twice)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    PR_SET_PDEATHSIG = 1
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


def execute_run(payload: dict[str, Any]) -> dict[str, Any]:
    """Train one run to completion; records ``done.json`` or ``failed.json``, never raises on a run's error."""
    if payload.get("die_with_parent"):
        _die_with_parent()
    run_dir = Path(payload["run_dir"])
    try:
        with run_lock(run_dir):  # held through done.json; train() takes it again (re-entrant)
            if _finished(run_dir, payload["config"]):
                return {"name": payload["name"], "status": "skipped", "seconds": 0.0, "error": ELSEWHERE}
            return _execute_locked(payload, run_dir)
    except RunFolderBusy:
        # another sweep sharing the folder trains it: the folder is not this process's to mark
        return {"name": payload["name"], "status": "busy", "seconds": 0.0, "error": ELSEWHERE}


def _finished(run_dir: Path, config: dict[str, Any]) -> bool:
    """Whether the run in ``run_dir`` finished ``config`` (another job sharing the folder may have
    finished it with other execution keys, such as its thread count: ``ran_as_planned``)."""
    done = _read_json(run_dir / DONE)
    return done is not None and ran_as_planned(run_dir, done, config)


def _run_in_child(payload: dict[str, Any]) -> None:
    """A local worker: ``execute_run``, which leaves its outcome in the run's files, and exit
    status ``EXIT_NOT_OURS`` where the run was another process's."""
    if execute_run(payload)["status"] in ("busy", "skipped"):
        sys.exit(EXIT_NOT_OURS)


def _execute_locked(payload: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    (run_dir / FAILED).unlink(missing_ok=True)
    start = time.perf_counter()
    cwd = payload.get("cwd")
    workdir = contextlib.chdir(cwd) if cwd and Path(cwd).is_dir() else contextlib.nullcontext()
    with workdir, open(run_dir / "log.txt", "a") as log_file, \
            contextlib.redirect_stdout(log_file), contextlib.redirect_stderr(log_file):
        print(f"--- {payload['name']}: started {_now()} (pid {os.getpid()})", flush=True)
        try:
            if payload.get("make_dataset"):
                make_dataset_of(payload["config"])
                start = time.perf_counter()  # the run's seconds are its training's
            result = _train(payload)
        except (KeyboardInterrupt, SystemExit):
            _write_failure(run_dir, payload["name"], "interrupted", traceback.format_exc())
            raise
        except Exception as exc:  # noqa: BLE001 -- any error of a run is that run's failure, recorded
            message = f"{exc.__class__.__name__}: {str(exc).splitlines()[0] if str(exc) else ''}".rstrip(": ")
            print(traceback.format_exc(), flush=True)
            _write_failure(run_dir, payload["name"], message, traceback.format_exc())
            return {"name": payload["name"], "status": "failed", "seconds": time.perf_counter() - start, "error": message}
        seconds = time.perf_counter() - start
        final = getattr(result, "final", None)
        atomic_write_json(run_dir / DONE, {
            "name": payload["name"],
            "config_sha256": payload["config_sha256"],
            "finished_at": _now(),
            "seconds": seconds,
            "final_step": None if final is None else final.extra.get("step"),
            "summaries": None if final is None else final.summaries,
            "versions": library_versions(),  # what the results depend on (seqrl.utils.versions)
        })
        print(f"--- {payload['name']}: done in {seconds:.1f} s", flush=True)
        _evaluate_elsewhere_now(payload, run_dir)
    return {"name": payload["name"], "status": "done", "seconds": seconds, "error": None}


def _evaluate_elsewhere_now(payload: dict[str, Any], run_dir: Path) -> None:
    """The run's ``also_evaluate`` evaluations, while its model is on this machine (its folder
    may not survive until the sweep's end); a failure is logged and retried by the sweep."""
    try:
        jobs = extra_evaluations(payload.get("also_evaluate"), payload["config"], run_dir)
    except ConfigError as exc:
        print(f"--- no evaluation in other environment versions: {exc}", flush=True)
        return
    for job in jobs:
        error = evaluate_elsewhere(job)
        print(f"--- evaluated in {job.env_id}: {error or job.path.name}", flush=True)


def pending_extra_evaluations(spec: SweepSpec, plans: list[RunPlan], sweep_dir: Path) -> list[ExtraEvaluation]:
    """The ``also_evaluate`` evaluations of the finished runs that have none yet (not those of a
    run whose worker still holds it: that worker evaluates them)."""
    todo = []
    for plan in plans:
        run_dir = run_folder(sweep_dir, plan)
        if spec.also_evaluate and run_state(run_dir, plan) == "done" and not _busy(run_dir):
            todo += [job for job in extra_evaluations(spec.also_evaluate, plan.config, run_dir) if not job.path.exists()]
    return todo


def run_extra_evaluations(spec: SweepSpec, plans: list[RunPlan], sweep_dir: Path, workers: int,
                          log: Callable[[str], None]) -> list[str]:
    """Run the pending extra evaluations of ``plans``, ``workers`` at once; the errors ("<run> in <env>: <error>")."""
    from concurrent.futures import ProcessPoolExecutor

    todo = pending_extra_evaluations(spec, plans, sweep_dir)
    if not todo:
        return []
    log(f"{spec.name}: {len(todo)} evaluations in other environment versions")
    errors = []
    with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=mp.get_context("spawn")) as pool:
        for job, error in zip(todo, pool.map(evaluate_held, todo), strict=True):
            where = f"{job.run_dir.relative_to(sweep_dir)} in {job.env_id}"
            if error == EVALUATED_ELSEWHERE:
                log(f"pass    {where}: {error}")
                continue
            log(f"{'failed ' if error else 'done   '} {where}{': ' + error if error else ''}")
            if error:
                errors.append(f"{where}: {error}")
    return errors


def evaluate_held(job: ExtraEvaluation) -> str | None:
    """``evaluate_elsewhere`` holding the run's lock, unless another sweep holds it or wrote the
    file meanwhile (``EVALUATED_ELSEWHERE``): two sweeps that list a run's pending evaluation at
    the same moment evaluate it once (before, both did, minutes of a core each)."""
    try:
        with run_lock(job.run_dir):
            return EVALUATED_ELSEWHERE if job.path.exists() else evaluate_elsewhere(job)
    except RunFolderBusy:
        return EVALUATED_ELSEWHERE


def make_dataset_of(config: dict[str, Any]) -> None:
    """Make a run's datasets at their standard size when seqrl can make them and the store lacks them
    (while another process makes it, wait for that one: ``make_dataset``'s lock)."""
    from seqrl.collection.datasets import make_dataset, standard_transitions
    from seqrl.data.formats import dataset_exists

    for dataset in config_datasets(config):
        transitions = None if dataset_exists(dataset) else standard_transitions(dataset)
        if transitions is None:
            continue  # there, or not one seqrl makes (training then fails, naming it)
        print(f"making {dataset} ({transitions} transitions) first, {_now()}", flush=True)
        print(f"wrote {make_dataset(dataset, transitions=transitions, progress=False, if_missing=True)}, {_now()}",
              flush=True)


def _train(payload: dict[str, Any]):
    import torch

    torch.set_num_threads(max(1, int(payload["threads"])))
    train = kind(payload["kind"]).run
    config = config_from_dict(payload["kind"], with_sweep_dir(payload["config"], payload.get("sweep_dir")))
    return train(config, run_dir=payload["run_dir"], resume=True, progress=False)


def with_sweep_dir(config: dict[str, Any], sweep_dir: str | None) -> dict[str, Any]:
    """A run's config with "{sweep_dir}" in ``train.init_from`` replaced by the sweep's folder.

    >>> with_sweep_dir({"train": {"init_from": "{sweep_dir}/../a/seed=0"}}, "/s/b")["train"]
    {'init_from': '/s/b/../a/seed=0'}
    """
    source = (config.get("train") or {}).get("init_from")
    if not isinstance(source, str) or "{sweep_dir}" not in source:
        return config
    if sweep_dir is None:
        raise ConfigError(f"train.init_from {source}: '{{sweep_dir}}' means the folder of a sweep; this run has none")
    return {**config, "train": {**config["train"], "init_from": source.replace("{sweep_dir}", sweep_dir)}}


def _write_failure(run_dir: Path, name: str, error: str, trace: str = "") -> None:
    atomic_write_json(run_dir / FAILED, {"name": name, "error": error, "traceback": trace, "failed_at": _now()})


def outcome_from_markers(run_dir: Path, name: str, config: dict[str, Any], seconds: float, exit_note: str) -> RunOutcome:
    """What a finished worker left behind; a worker that died without a word is recorded as failed."""
    if _finished(run_dir, config):
        return RunOutcome(name, "done", run_dir, seconds)
    failed = _read_json(run_dir / FAILED)
    if failed is not None:
        return RunOutcome(name, "failed", run_dir, seconds, failed.get("error"))
    error = f"the worker {exit_note} before recording a result"
    _write_failure(run_dir, name, error)
    return RunOutcome(name, "failed", run_dir, seconds, error)


# ----------------------------------------------------------------------------------------------
# Local backend: at most `workers` processes at once, one fresh process per run


def run_local(sweep_dir: Path, plans: list[RunPlan], workers: int, log: Callable[[str], None],
              options: dict[str, Any] | None = None, on_finished: Callable[[RunOutcome], None] | None = None,
              defer: Callable[[RunPlan], str | None] | None = None) -> list[RunOutcome]:
    workers = max(1, min(workers, len(plans)))
    threads = max(1, (os.cpu_count() or 1) // workers)
    # spawn: a clean interpreter per run (no forked torch or MuJoCo state); not daemonic, so a run
    # may start its own subprocesses (async vector envs)
    ctx = mp.get_context("spawn")
    queue = deque(plans)
    passed_over: list[RunPlan] = []  # held by another sweep when their turn came: looked at again at the end
    second_look = False
    running: dict[int, tuple[Any, RunPlan, float]] = {}
    outcomes: list[RunOutcome] = []

    def record(outcome: RunOutcome) -> None:
        outcomes.append(outcome)
        _log_outcome(log, outcome, len(outcomes), len(plans))
        if on_finished:
            on_finished(outcome)

    def not_ours(plan: RunPlan) -> None:
        run_dir = run_folder(sweep_dir, plan)
        if _finished(run_dir, plan.config):
            record(RunOutcome(plan.name, "skipped", run_dir, error=ELSEWHERE))
        elif second_look:
            record(RunOutcome(plan.name, "busy", run_dir, error=ELSEWHERE))
        else:
            passed_over.append(plan)
            log(f"pass    {plan.name}: {ELSEWHERE} (looked at again at the end)")

    try:
        while True:
            if not queue and not running and passed_over and not second_look:
                queue.extend(passed_over)  # a run whose sweep was killed meanwhile is taken over
                passed_over.clear()
                second_look = True
            if not queue and not running:
                break
            while queue and len(running) < workers:
                plan = queue.popleft()
                run_dir = run_folder(sweep_dir, plan)
                if _finished(run_dir, plan.config) or _busy(run_dir):
                    not_ours(plan)
                    continue
                if defer is not None and (reason := defer(plan)):
                    outcomes.append(RunOutcome(plan.name, "deferred", run_dir, error=reason))
                    log(f"defer   {plan.name}: {reason}")
                    continue
                payload = {**payload_for(sweep_dir, plan, threads, options), "die_with_parent": True}
                process = ctx.Process(target=_run_in_child, args=(payload,), name=f"seqrl-run:{plan.name}")
                process.start()
                running[process.sentinel] = (process, plan, time.perf_counter())
                log(f"start   {plan.name}")
            for sentinel in multiprocessing.connection.wait(list(running)) if running else ():
                process, plan, started = running.pop(sentinel)
                process.join()
                if process.exitcode == EXIT_NOT_OURS:
                    not_ours(plan)
                    continue
                record(outcome_from_markers(run_folder(sweep_dir, plan), plan.name, plan.config,
                                            time.perf_counter() - started, _exit_note(process.exitcode)))
    except BaseException:
        for process, _, _ in running.values():
            process.terminate()
        for process, _, _ in running.values():
            process.join()
        raise
    return outcomes


def _exit_note(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            return f"was killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"was killed by signal {-exitcode}"
    return f"exited with code {exitcode}"


def _log_outcome(log, outcome: RunOutcome, index: int, total: int) -> None:
    note = f": {outcome.error}" if outcome.error else ""
    log(f"[{index}/{total}] {outcome.status:<7} {outcome.name} ({outcome.seconds:.1f} s){note}")


# ----------------------------------------------------------------------------------------------
# Ray backend: one task per run, placed by Ray's scheduler


def run_ray(
    sweep_dir: Path,
    plans: list[RunPlan],
    resources: dict[str, float],
    max_in_flight: int | None,
    address: str | None,
    log: Callable[[str], None],
    options: dict[str, Any] | None = None,
    on_finished: Callable[[RunOutcome], None] | None = None,
) -> list[RunOutcome]:
    """Runs as Ray tasks with the spec's ``resources`` (cpus, gpus) each.

    Uses the Ray instance this process is connected to, else ``address`` (or ``RAY_ADDRESS``),
    else starts a local one. On a cluster, the sweep folder must be on a filesystem every node
    sees, and seqrl must be installed on every node.
    """
    from seqrl.utils.extras import require

    ray = require("ray", "ray", "--backend ray")
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    try:
        # a worker lost with its node is retried once: the run resumes from its last checkpoint
        task = ray.remote(num_cpus=resources["cpus"], num_gpus=resources["gpus"], max_retries=1)(execute_run)
        threads = max(1, int(resources["cpus"]))
        queue = deque(plans)
        in_flight: dict[Any, tuple[RunPlan, float]] = {}
        outcomes: list[RunOutcome] = []
        limit = max_in_flight or len(plans)
        while queue or in_flight:
            while queue and len(in_flight) < limit:
                plan = queue.popleft()
                in_flight[task.remote(payload_for(sweep_dir, plan, threads, options))] = (plan, time.perf_counter())
                log(f"submit  {plan.name}")
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            plan, started = in_flight.pop(ready[0])
            run_dir = run_folder(sweep_dir, plan)
            try:
                status = ray.get(ready[0])["status"]
                note = "ended"
            except ray.exceptions.RayError as exc:
                status, note = None, f"was lost to Ray ({exc.__class__.__name__}: {str(exc).strip().splitlines()[0][:200]})"
            if status in ("busy", "skipped"):
                outcome = RunOutcome(plan.name, status, run_dir, error=ELSEWHERE)
            else:
                outcome = outcome_from_markers(run_dir, plan.name, plan.config, time.perf_counter() - started, note)
            outcomes.append(outcome)
            _log_outcome(log, outcome, len(outcomes), len(plans))
            if on_finished:
                on_finished(outcome)
        return outcomes
    finally:
        if started_here:
            ray.shutdown()


# ----------------------------------------------------------------------------------------------


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _now() -> str:
    return _dt.datetime.now().isoformat(timespec="seconds")
