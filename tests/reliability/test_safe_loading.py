"""No code path unpickles a file: a scan of the source tree, and malicious files that must not run.

A pickle can run any code when it is loaded, so a checkpoint or dataset someone downloaded must
never reach ``pickle``, ``torch.load`` without ``weights_only=True`` or ``np.load`` with pickles
allowed.
"""

from __future__ import annotations

import ast
import os
import pickle
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCANNED = ("seqrl", "benchmarks")  # what users run; the tests may build malicious files on purpose

# calls that unpickle (or run code from) what they read, whatever their arguments
UNSAFE = {
    "pickle.load", "pickle.loads", "pickle.Unpickler", "_pickle.load", "_pickle.loads",
    "dill.load", "dill.loads", "cloudpickle.load", "cloudpickle.loads", "joblib.load",
    "marshal.load", "marshal.loads", "shelve.open", "pandas.read_pickle", "torch.jit.load",
    "yaml.load", "yaml.unsafe_load", "yaml.full_load", "numpy.lib.format.read_array",
}
# calls that are safe only with this keyword set to this literal
REQUIRED = {"torch.load": ("weights_only", True), "numpy.load": ("allow_pickle", False)}


def imported_names(tree: ast.AST) -> dict[str, str]:
    """Local name -> qualified name, from the module's imports (``np`` -> ``numpy``)."""
    names = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                names[alias.asname or alias.name.split(".")[0]] = alias.name if alias.asname else alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.module:
            for alias in node.names:
                names[alias.asname or alias.name] = f"{node.module}.{alias.name}"
    return names


def dotted(node: ast.AST) -> str | None:
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return ".".join([node.id, *reversed(parts)])


def unsafe_calls(source: str, filename: str = "<source>") -> list[str]:
    tree = ast.parse(source, filename)
    names = imported_names(tree)
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or (name := dotted(node.func)) is None:
            continue
        head, _, rest = name.partition(".")
        qualified = ".".join(filter(None, [names.get(head, head), rest]))
        where = f"{filename}:{node.lineno}: {qualified}"
        if qualified in UNSAFE:
            found.append(where)
        elif qualified in REQUIRED:
            key, value = REQUIRED[qualified]
            given = {kw.arg: kw.value for kw in node.keywords}
            if not (isinstance(given.get(key), ast.Constant) and given[key].value is value):
                found.append(f"{where} without {key}={value}")
    return found


def test_the_scanner_finds_unsafe_calls():
    source = """
import pickle, torch
import numpy as np
from pickle import loads as undo
import yaml
pickle.load(open("f", "rb"))
undo(b"")
torch.load("model.pt")
torch.load("model.pt", weights_only=False)
np.load("a.npz")
np.load("a.npz", allow_pickle=True)
yaml.load("a: 1")
torch.load("model.pt", weights_only=True)
np.load("a.npz", allow_pickle=False)
yaml.safe_load("a: 1")
pickle.UnpicklingError
"""
    found = unsafe_calls(source)
    assert [f.split(": ", 1)[1] for f in found] == [
        "pickle.load", "pickle.loads", "torch.load without weights_only=True", "torch.load without weights_only=True",
        "numpy.load without allow_pickle=False", "numpy.load without allow_pickle=False", "yaml.load",
    ]


def test_no_source_file_unpickles_anything():
    files = [p for folder in SCANNED for p in (ROOT / folder).rglob("*.py")]
    assert len(files) > 20
    found = [hit for path in files for hit in unsafe_calls(path.read_text(), str(path.relative_to(ROOT)))]
    assert not found, "unsafe loading:\n" + "\n".join(found)


class RunsCode:
    """A pickle payload: loading it creates a folder (any code could run instead)."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return os.mkdir, (self.marker,)


def test_a_pickle_posing_as_model_weights_is_refused_unrun(tmp_path):
    import torch

    from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
    from seqrl.training.checkpoint import CheckpointError, load_model, save_model

    folder, marker = tmp_path / "model", tmp_path / "code-ran"
    save_model(folder, DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, n_head=2, context_length=3)), {})
    (folder / "model.safetensors").write_bytes(pickle.dumps({"weight": RunsCode(marker)}))
    with pytest.raises(CheckpointError, match="model.safetensors: unreadable safetensors file"):
        load_model(folder)
    torch.save({"weight": RunsCode(marker)}, folder / "model.safetensors")  # a torch pickle, same name
    with pytest.raises(CheckpointError, match="model.safetensors: unreadable safetensors file"):
        load_model(folder)
    assert not marker.exists()


def test_a_replay_buffer_file_holding_objects_is_refused_unrun(tmp_path):
    from seqrl.behaviour.sac_replay import ReplayBuffer

    path, marker = tmp_path / "replay.npz", tmp_path / "code-ran"
    arrays = {name: np.zeros((2, 3), np.float32) for name in ("observations", "next_observations", "actions")}
    arrays.update(rewards=np.array([RunsCode(marker), 0.0], dtype=object), terminated=np.zeros(2), position=np.array(2))
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match="allow_pickle=False"):
        ReplayBuffer(4, 3, 3).load(path)
    assert not marker.exists()
