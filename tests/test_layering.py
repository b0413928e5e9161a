"""The import direction of the project, checked on the source (ast).

Inside ``ieds_gym`` the layers are folders, each importing only those below it:
physics -> tasks -> envs -> analysis -> evaluation -> cli (the package root and
``_numba_cache`` sit below them all). No module imports one of a higher layer, no set of modules
imports itself round a cycle, and nothing in ``ieds_gym`` imports ``baselines`` or ``agents``,
not even inside a function: they register into ``ieds_gym.evaluation.registry`` through entry
points. ``agents`` and ``baselines`` never import each other. Every import in a file counts
(module level or inside a function), since a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STDLIB_OK = {"__future__", "math", "dataclasses", "typing", "collections", "hashlib", "os",
             "shutil", "pathlib", "functools"}
#: ieds_gym's layers, lowest first; a module's layer is its first sub-package (or module).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("", "_numba_cache", "_io", "_cli_args", "_compile_notice"), ("physics",), ("tasks",),
    ("envs",), ("analysis",), ("evaluation",), ("cli",))


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of the nodes inside ``if TYPE_CHECKING:`` blocks (never run)."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            out |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return out


def imports(path: Path, root: Path = ROOT, known: set[str] | None = None,
            runtime_only: bool = False) -> set[str]:
    """Absolute module names imported anywhere in the file (relative ones resolved).

    ``from pkg import name`` counts as importing ``pkg.name`` when that is a module of
    ``known``, else as importing ``pkg``. ``runtime_only`` leaves out the imports of
    ``if TYPE_CHECKING:`` blocks.
    """
    tree = ast.parse(path.read_text())
    skip = _type_checking_nodes(tree) if runtime_only else set()
    pkg = module_name(path, root)
    if path.name != "__init__.py":
        pkg = pkg.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            subs = [f"{mod}.{a.name}" for a in node.names]
            hits = [m for m in subs if known and m in known]
            out |= set(hits) if len(hits) == len(subs) else {mod, *hits}
    return out


def layer_of(module: str, package: str = "ieds_gym") -> int:
    rest = module[len(package):].lstrip(".").split(".")[0]
    for rank, names in enumerate(LAYERS):
        if rest in names:
            return rank
    raise ValueError(f"{module} is in no layer of {LAYERS}: add its folder to LAYERS")


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layering_violations(root: Path, package: str = "ieds_gym",
                        forbidden: tuple[str, ...] = ("agents", "baselines")) -> list[str]:
    """Every upward import, import of ``forbidden`` and import cycle inside ``package``.

    Upward imports count wherever they are; cycles only through imports that run (an
    ``if TYPE_CHECKING:`` import of a sibling's type is not one).
    """
    paths = sorted((root / package).rglob("*.py"))
    mods = {module_name(p, root): p for p in paths}
    known = set(mods)
    graph: dict[str, set[str]] = {}
    bad = []
    for mod, path in mods.items():
        deps = imports(path, root, known)
        graph[mod] = {d for d in imports(path, root, known, runtime_only=True)
                      if d in known and d != mod}
        for d in sorted(deps):
            if d.split(".")[0] in forbidden:
                bad.append(f"{mod} imports {d} ({package} never imports {list(forbidden)})")
        for d in sorted(d for d in deps if d in known and d != mod):
            if layer_of(d, package) > layer_of(mod, package):
                bad.append(f"upward import: {mod} (layer {layer_of(mod, package)}) imports {d} "
                           f"(layer {layer_of(d, package)})")
    bad += [f"import cycle: {' -> '.join(c)}" for c in _cycles(graph)]
    return bad


def files(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def test_ieds_gym_layers_point_down_without_cycles():
    assert layering_violations(ROOT) == []


def _plant(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / "ieds_gym" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return tmp_path


@pytest.mark.parametrize("planted, expected", [
    ({"physics/motor.py": "from ..envs import vector\n"}, "upward import"),
    ({"tasks/__init__.py": "def f():\n    from ieds_gym.analysis import metrics\n"},
     "upward import"),
    ({"analysis/plots.py": "from . import simulate\n",
      "analysis/simulate.py": "def f():\n    from .plots import plot_run\n"}, "import cycle"),
    ({"envs/vector.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                        "    from ..evaluation.report import R\n"}, "upward import"),
    ({"evaluation/report.py": "def f():\n    import baselines.policies\n"}, "never imports"),
    ({"cli.py": "from agents.registry import policies\n"}, "never imports"),
])
def test_checker_catches_a_planted_violation(tmp_path, planted, expected):
    base = {"__init__.py": "", "physics/__init__.py": "", "physics/motor.py": "import math\n",
            "tasks/__init__.py": "from ..physics import motor\n", "envs/__init__.py": "",
            "envs/vector.py": "from ..tasks import x\n", "analysis/__init__.py": "",
            "analysis/metrics.py": "", "analysis/plots.py": "", "analysis/simulate.py": "",
            "evaluation/__init__.py": "",
            "evaluation/report.py": "from ..analysis import metrics\n",
            "cli.py": "from .evaluation import report\n"}
    root = _plant(tmp_path, base)
    assert layering_violations(root) == []
    _plant(tmp_path, planted)
    found = layering_violations(root)
    assert any(expected in f for f in found), found


@pytest.mark.parametrize("path", files("ieds_gym/physics"), ids=lambda p: p.name)
def test_physics_imports_only_numpy_numba(path):
    for mod in imports(path):
        top = mod.split(".")[0]
        assert top in {"numpy", "numba"} | STDLIB_OK or mod.startswith("ieds_gym.physics"), \
            f"{path.name} imports {mod}"


@pytest.mark.parametrize("folder, other", [("agents", "baselines"), ("baselines", "agents")])
def test_agents_and_baselines_never_import_each_other(folder, other):
    for path in files(folder):
        for mod in imports(path):
            assert mod.split(".")[0] != other, f"{path} imports {mod}"
