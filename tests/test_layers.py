"""The layer rule (docs/architecture.md): each project package imports only the packages below it.
Checked twice: on the import statements of every module (ast, including imports inside
functions), and on what a fresh interpreter has loaded after importing every module of a
package (which also sees imports made by name at run time)."""
from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BELOW = {
    "rigcore": set(),
    "wire": {"rigcore"},
    "drivers": {"rigcore", "wire"},
    "mock_hw": {"rigcore", "wire"},
    "estimator": {"rigcore"},
    "cluster": {"rigcore"},
    "bench": {"rigcore", "estimator", "mock_hw", "cluster"},
    "daq": {"rigcore", "wire", "drivers", "mock_hw", "estimator", "bench", "cluster"},
    "tools": {"rigcore", "wire", "drivers", "mock_hw", "estimator", "bench", "daq", "cluster"},
}
"""Project package -> the project packages it may import."""
PACKAGES = sorted(p.parent.name for p in REPO.glob("*/__init__.py"))


def _module_name(path: Path, root: Path = REPO) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_packages(path: Path, root: Path = REPO) -> dict[str, int]:
    """Top-level package -> first line importing it, for every import in the module at `path`."""
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: dict[str, int] = {}
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's package, up level - 1
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                targets = [".".join(base + ([node.module] if node.module else []))]
            else:
                targets = [node.module]
        else:
            continue
        for target in targets:
            out.setdefault(target.split(".")[0], node.lineno)
    return out


def test_every_package_has_a_place_in_the_rule():
    assert set(PACKAGES) == set(BELOW), "add the new package to BELOW (and to docs/architecture.md)"


@pytest.mark.parametrize("package", sorted(BELOW))
def test_imports_go_only_downwards(package):
    modules = sorted((REPO / package).rglob("*.py"))
    assert modules
    breaches = []
    for path in modules:
        for target, line in imported_packages(path).items():
            if target in BELOW and target != package and target not in BELOW[package]:
                breaches.append(f"{path.relative_to(REPO)}:{line} imports {target}")
    assert breaches == [], f"{package} may import only {sorted(BELOW[package]) or 'no project package'}"


def test_the_check_sees_relative_and_nested_imports(tmp_path):
    """The parser behind the rule: a relative import climbing out of a package, and one inside a function."""
    pkg = tmp_path / "mock_hw" / "sub"
    pkg.mkdir(parents=True)
    module = pkg / "m.py"
    module.write_text("from ...drivers import open_rig\nfrom . import sibling\n\n"
                      "def f():\n    import estimator.registry\n")
    assert imported_packages(module, tmp_path) == {"drivers": 1, "mock_hw": 2, "estimator": 5}


@pytest.mark.parametrize("package", [p for p in sorted(BELOW) if p != "daq"])
def test_importing_a_package_loads_nothing_above_it(package):
    names = [_module_name(p) for p in sorted((REPO / package).rglob("*.py"))]
    script = ("import importlib, json, sys\n"
              f"for name in {names!r}: importlib.import_module(name)\n"
              "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True,
                         env={**os.environ, "MPLBACKEND": "Agg"}, check=False)
    assert out.returncode == 0, out.stderr
    loaded = set(json.loads(out.stdout.strip().splitlines()[-1])) & set(BELOW)
    assert loaded - {package} <= BELOW[package], sorted(loaded - {package} - BELOW[package])
