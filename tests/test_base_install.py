"""The base install (no extras): every seqrl module imports without an optional dependency, and a
command that needs one stops with a one-line error naming the extra (exit 2).

The optional modules are blocked with a ``sys.meta_path`` finder in a fresh interpreter, so the
test sees what a machine without them sees even though the dev install has them all.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from seqrl.utils.extras import EXTRAS, MissingExtra, require

REPO = Path(__file__).resolve().parents[1]

BLOCKER = textwrap.dedent("""
    import importlib.abc, sys
    from seqrl.utils.extras import EXTRAS
    BLOCKED = {m for modules in EXTRAS.values() for m in modules}

    class Blocker(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ModuleNotFoundError(f"No module named '{name}' (blocked)", name=name)
            return None

    sys.meta_path.insert(0, Blocker())
""")


def run_blocked(body: str, tmp_path: Path) -> dict:
    script = BLOCKER + textwrap.dedent(body)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MINARI_DATASETS_PATH": str(tmp_path / "minari")}
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_every_module_imports_without_the_extras(tmp_path):
    result = run_blocked("""
        import importlib, json, pkgutil
        import seqrl, seqrl.cli
        names = [m.name for m in pkgutil.walk_packages(seqrl.__path__, "seqrl.")]
        for name in names:
            importlib.import_module(name)
        seqrl.cli.build_parser()
        print(json.dumps({"modules": names, "loaded": sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)}))
    """, tmp_path)
    assert "seqrl.data.frames" in result["modules"] and "seqrl.behaviour.sac" in result["modules"]
    assert result["loaded"] == []


COMMANDS = {
    "atari-data": (["data", "make", "breakout-random-v5", "--transitions", "10", "--no-progress"], "atari", "Atari"),
    "atari-env": (["eval", "{run}", "--env", "ALE/Breakout-v5", "--episodes", "1"], "atari", "Atari"),
    "sac": (["sac", "train", "Hopper-v5", "--run-dir", "{tmp}/sac", "--steps", "20000", "--no-progress"], "sac",
            "SAC training"),
}


def test_commands_that_need_an_extra_name_it(tmp_path):
    from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
    from seqrl.training.checkpoint import save_model

    run = tmp_path / "model"
    save_model(run, DecisionTransformer(DTConfig(embed_dim=16, n_layer=1, n_head=1)),
               {"env_id": "Hopper-v5", "return_scale": 1000.0, "target_returns": [3600.0]})
    argvs = {k: [a.format(run=run, tmp=tmp_path) for a in argv] for k, (argv, _, _) in COMMANDS.items()}
    result = run_blocked(f"""
        import contextlib, io, json
        from seqrl.cli import main
        out = {{}}
        for key, argv in {argvs!r}.items():
            err = io.StringIO()
            with contextlib.redirect_stderr(err):
                code = main(argv)
            out[key] = [code, err.getvalue()]
        print(json.dumps(out))
    """, tmp_path)
    for key, (_, extra, what) in COMMANDS.items():
        code, stderr = result[key]
        assert code == 2, (key, stderr)
        assert stderr == f"seqrl: error: {what} needs the '{extra}' extra: pip install 'seqrl[{extra}]'\n", key


def test_require_names_the_extra():
    assert require("json", "atari", "Atari").dumps({}) == "{}"
    with pytest.raises(MissingExtra, match=r"^Atari needs the 'atari' extra: pip install 'seqrl\[atari\]'$"):
        require("seqrl_no_such_module", "atari", "Atari")


def test_the_extras_table_matches_pyproject():
    import tomllib

    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert set(EXTRAS) <= set(extras)
