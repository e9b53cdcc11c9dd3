"""Every third-party module the code imports is declared in ``pyproject.toml``.

A machine where a package happens to be installed hides an undeclared import; a fresh one fails.
Package code may import what the core dependencies or an extra brings; tests only what the core
dependencies and the ``test`` extra bring (the README's test command installs just those).
"""

from __future__ import annotations

import ast
import re
import sys
from importlib import metadata
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

ROOT = Path(__file__).resolve().parent.parent
OWN = {"rf_sb3", "envs", "tuning", "zoo_configs", "tests", "benchmarks", "conftest"}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_names(reqs: list[str]) -> set[str]:
    return {_norm(re.split(r"[\s<>=!~;\[(]", r.strip(), maxsplit=1)[0]) for r in reqs}


def _top_level_imports(folder: Path) -> dict[str, Path]:
    # modules of the folder itself, and the benchmark scripts some tests import from benchmarks/
    local = {p.stem for p in (*folder.glob("*.py"), *(ROOT / "benchmarks").glob("*.py"))}
    found: dict[str, Path] = {}
    for path in sorted(folder.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top not in OWN and top not in local:
                    found.setdefault(top, path)
    return found


def _undeclared(folder: str, allowed: set[str]) -> list[str]:
    dists = metadata.packages_distributions()
    missing = []
    for module, path in _top_level_imports(ROOT / folder).items():
        names = {_norm(d) for d in dists.get(module, [module])}
        if not names & allowed:
            missing.append(f"{module} ({path.relative_to(ROOT)}; distribution {sorted(names)})")
    return missing


def test_imports_are_declared():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = _requirement_names(project["dependencies"])
    extras = project["optional-dependencies"]
    any_extra = core.union(*(_requirement_names(v) for v in extras.values()))
    test = core | _requirement_names(extras["test"])
    problems = [m for pkg in ("rf_sb3", "envs", "tuning") for m in _undeclared(pkg, any_extra)]
    problems += _undeclared("tests", test)
    assert not problems, f"imported but not declared in pyproject.toml: {problems}"
