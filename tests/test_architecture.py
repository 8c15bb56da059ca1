"""The package's layers, as README's "Where the code lives" states them, kept by its imports.

Every module of ``seqrl`` is parsed (not imported) and every import in it, at module level or
inside a function, is an edge of the import graph; importing ``seqrl.a.b`` also runs package
``seqrl.a``, so it is an edge to that package too. The graph must have no circle, and no module
may import from a layer above its own.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "seqrl"

# the first name under seqrl -> its layer; a module may import from its own layer and the ones below
LAYERS = [
    ("_version", "utils"),
    ("data", "envs", "models"),
    ("evaluation",),  # batched acting and rollouts; their defaults are EvalConfig's (seqrl/evaluation/__init__.py)
    ("config",),
    ("training", "behaviour", "collection", "interop", "policy"),
    ("setup", "multi_env"),
    ("offline", "online"),
    ("experiments",),
    ("api", "cli", ""),  # "": the package itself (seqrl/__init__.py, whose exports are lazy)
]
LAYER = {part: rank for rank, parts in enumerate(LAYERS) for part in parts}


def module_files() -> dict[str, Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join(parts)] = path
    return modules


def imported_names(module: str, path: Path) -> set[str]:
    """Every seqrl name ``module`` imports (``from a import b`` gives both ``a`` and ``a.b``)."""
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([node.module] if node.module else []))
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return {name for name in names if name == "seqrl" or name.startswith("seqrl.")}


def import_graph() -> dict[str, set[str]]:
    """module -> the seqrl modules and packages it imports (its own packages left out)."""
    modules = module_files()
    graph = {}
    for module, path in modules.items():
        targets = set()
        for name in imported_names(module, path):
            parts = name.split(".")
            for end in range(2, len(parts) + 1):  # seqrl.a.b: package seqrl.a, then seqrl.a.b
                target = ".".join(parts[:end])
                if target in modules and not f"{module}.".startswith(f"{target}."):
                    targets.add(target)
        graph[module] = targets
    return graph


def layer_of(module: str) -> int:
    return LAYER[module.split(".")[1] if "." in module else ""]


def find_circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle (its modules, the first repeated at the end), or None."""
    state: dict[str, str] = {}
    stack: list[str] = []

    def visit(module: str) -> list[str] | None:
        state[module] = "open"
        stack.append(module)
        for target in sorted(graph[module]):
            if state.get(target) == "open":
                return stack[stack.index(target):] + [target]
            if target not in state:
                found = visit(target)
                if found:
                    return found
        stack.pop()
        state[module] = "done"
        return None

    for module in sorted(graph):
        if module not in state:
            found = visit(module)
            if found:
                return found
    return None


def test_every_module_has_a_layer():
    unplaced = sorted(m for m in module_files() if (m.split(".")[1] if "." in m else "") not in LAYER)
    assert not unplaced, f"modules in no layer (add them to LAYERS and README): {unplaced}"


def test_no_import_circles():
    circle = find_circle(import_graph())
    assert circle is None, "import circle: " + " -> ".join(circle)


def test_no_import_from_a_lower_layer_into_a_higher_one():
    upward = sorted(f"{module} (layer {layer_of(module)}) imports {target} (layer {layer_of(target)})"
                    for module, targets in import_graph().items() for target in targets
                    if layer_of(target) > layer_of(module))
    assert not upward, "imports into a higher layer:\n" + "\n".join(upward)


def test_the_graph_sees_function_level_and_relative_imports(tmp_path):
    path = tmp_path / "mod.py"
    path.write_text("def f():\n    from seqrl.api import train\n    from .sampling import WindowSampler\n")
    names = imported_names("seqrl.data.mod", path)
    assert {"seqrl.api", "seqrl.api.train", "seqrl.data.sampling"} <= names


def test_configs_and_the_cli_parser_load_without_torch():
    """Before, ``seqrl --help`` took about 3 s, 2.2 of them importing torch through seqrl.config's DTConfig."""
    import subprocess
    import sys

    code = ("import sys; from seqrl.cli import build_parser; from seqrl.config import load_config; "
            "from seqrl.collection.datasets import listing; "
            "build_parser(); load_config('dt/hopper-medium'); listing(); print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"  # seqrl data list as well (it took 3 s: the policies' module imports torch)


def test_the_library_holds_none_of_the_repositorys_research():
    """The results campaign (its code, specs and results) lives in research/, which is not installed:
    no seqrl module imports it, and nothing of it is inside the package."""
    importing = []
    for module, path in module_files().items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
            importing += [module for name in names if name.split(".")[0] in ("research", "benchmarks", "tests")]
    assert not importing, f"seqrl modules importing the repository's research: {sorted(set(importing))}"
    assert not sorted(p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*campaign*")), "campaign files inside seqrl/"
