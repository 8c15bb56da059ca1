"""Run logging: one JSONL file (the record a report reads) and TensorBoard (for looking at)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from seqrl.utils.io import atomic_write_text, json_ready, named_os_error


class RunLogger:
    """Appends ``{"step": ..., "kind": ..., **metrics}`` rows to ``metrics.jsonl``.

    On resume, ``truncate_after(step)`` drops rows written after the checkpoint, so that a run
    interrupted and resumed logs exactly the rows an uninterrupted one would.
    """

    def __init__(self, run_dir: str | Path | None, tensorboard: bool = True):
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.tensorboard = tensorboard and self.run_dir is not None
        self._writer = None
        self._purge_step: int | None = None

    @property
    def path(self) -> Path | None:
        return None if self.run_dir is None else self.run_dir / "metrics.jsonl"

    def truncate_after(self, step: int) -> None:
        self._purge_step = step + 1
        if self.path is None or not self.path.exists():
            return
        lines = [line for line in self.path.read_text().splitlines() if line.strip()]
        if lines and not _is_json(lines[-1]):
            lines.pop()  # a row cut short by a crash mid-write; it came after the checkpoint
        kept = [line for number, line in enumerate(lines, 1) if _row_step(line, self.path, number) <= step]
        atomic_write_text(self.path, "".join(line + "\n" for line in kept))

    def log(self, step: int, kind: str, metrics: dict[str, Any]) -> None:
        row = {"step": int(step), "kind": kind}
        row.update({k: json_ready(v) for k, v in metrics.items()})
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            try:
                with open(self.path, "a") as f:
                    f.write(json.dumps(row) + "\n")
            except OSError as exc:
                raise named_os_error(exc, self.path) from exc
        if self.tensorboard:
            writer = self._tb()
            if writer is not None:
                for key, value in row.items():
                    if key not in ("step", "kind") and isinstance(value, (int, float)) and math.isfinite(value):
                        writer.add_scalar(f"{kind}/{key}", value, step)

    def _tb(self):
        if self._writer is None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # tensorboard is optional
                self.tensorboard = False
                return None
            self._writer = SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=self._purge_step)
            self._purge_step = None  # purge once, when the resumed run first writes
        return self._writer

    def flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a JSON-lines file (none if it is missing). A last line without its newline is a
    row a running process is writing, and is left out; a damaged line is a ``RunFolderError``
    naming the file and the line."""
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text()
    lines = text.splitlines()
    if lines and not text.endswith("\n"):
        lines.pop()
    rows = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            from seqrl.utils.runs import RunFolderError

            raise RunFolderError(f"{path}: line {number} is not JSON (the file was edited or damaged)") from None
    return rows


def _row_step(line: str, path: Path, number: int) -> int:
    try:
        step = json.loads(line)["step"]
    except (json.JSONDecodeError, TypeError, KeyError):
        step = None
    if not isinstance(step, int):
        from seqrl.utils.runs import RunFolderError

        raise RunFolderError(f"{path}: line {number} is not a metrics row with a 'step' "
                             f"(the file was edited or damaged)")
    return step


def _is_json(line: str) -> bool:
    try:
        json.loads(line)
    except json.JSONDecodeError:
        return False
    return True
