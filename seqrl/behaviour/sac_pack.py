"""Packing a SAC run's record to commit it (``seqrl sac pack``): what ``seqrl sac ship`` reads,
without the learner checkpoint."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from seqrl.utils.io import atomic_write_json


PACK_MARKER = "pack.json"


def pack_run(run_dir: str | os.PathLike, out_dir: str | os.PathLike) -> Path:
    """Copy the record of a run to commit it: config, log, plot, the actor snapshots in float16 and
    the final actor; everything ``seqrl sac ship`` reads, so a pack can be shipped on any machine.

    No learner checkpoint or optimiser state: rewritten at every pack, they made most of the
    repository's history. An unfinished run continues from its own folder (``checkpoint/``,
    optionally copied between machines outside git); if that folder is lost, the pack still ships
    the policies of the steps it reached. A ``checkpoint/`` left in ``out_dir`` by an older pack
    is removed; ``pack.json`` marks the folder as a pack, which ``SACRun`` refuses to resume.
    """
    from seqrl.behaviour.policies import compress_actor_file

    run_dir, out_dir = Path(run_dir), Path(out_dir)
    if not (run_dir / "config.json").exists():
        raise FileNotFoundError(f"{run_dir}: no config.json (is it a seqrl sac train run folder?)")
    (out_dir / "snapshots").mkdir(parents=True, exist_ok=True)
    for name in ("config.json", "metrics.jsonl", "eval_return.png"):
        if (run_dir / name).exists():
            shutil.copy(run_dir / name, out_dir / name)
    for snap in sorted((run_dir / "snapshots").glob("actor_*.safetensors")):
        target = out_dir / "snapshots" / snap.name
        if not target.exists():
            compress_actor_file(snap, target)
    if (run_dir / "actor_final.safetensors").exists():
        shutil.copy(run_dir / "actor_final.safetensors", out_dir / "actor_final.safetensors")
    shutil.rmtree(out_dir / "checkpoint", ignore_errors=True)
    pointer = run_dir / "checkpoint" / "latest.json"
    step = json.loads(pointer.read_text())["step"] if pointer.exists() else None
    atomic_write_json(out_dir / PACK_MARKER, {"run_dir": str(run_dir.resolve()), "checkpoint_step": step,
                                              "finished": (run_dir / "actor_final.safetensors").exists()})
    return out_dir
