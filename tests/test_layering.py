"""The import direction of STYLE.md, checked on the source (ast): physics -> tasks/scenarios
-> envs -> evaluation; agents/ and baselines/ on top and never importing each other; the CLI is
the one ieds_gym module that may reach up (lazily)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STDLIB_OK = {"__future__", "math", "dataclasses", "typing", "collections", "hashlib", "os",
             "shutil", "pathlib", "functools"}


def imports(path: Path) -> set[str]:
    """Absolute module names imported anywhere in the file (relative ones resolved)."""
    tree = ast.parse(path.read_text())
    pkg = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
    return out


def files(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


@pytest.mark.parametrize("path", files("ieds_gym/physics"), ids=lambda p: p.name)
def test_physics_imports_only_numpy_numba(path):
    for mod in imports(path):
        top = mod.split(".")[0]
        assert top in {"numpy", "numba"} | STDLIB_OK or mod.startswith("ieds_gym.physics"), \
            f"{path.name} imports {mod}"


@pytest.mark.parametrize("path", [p for p in files("ieds_gym") if p.name != "cli.py"],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_ieds_gym_never_imports_agents_or_baselines(path):
    for mod in imports(path):
        assert mod.split(".")[0] not in {"agents", "baselines"}, f"{path} imports {mod}"


@pytest.mark.parametrize("path", files("ieds_gym/envs") + files("ieds_gym/tasks"),
                         ids=lambda p: p.name)
def test_envs_and_tasks_do_not_import_the_evaluation_layer(path):
    for mod in imports(path):
        assert not mod.startswith("ieds_gym.evaluation"), f"{path} imports {mod}"


@pytest.mark.parametrize("folder, other", [("agents", "baselines"), ("baselines", "agents")])
def test_agents_and_baselines_never_import_each_other(folder, other):
    for path in files(folder):
        for mod in imports(path):
            assert mod.split(".")[0] != other, f"{path} imports {mod}"
