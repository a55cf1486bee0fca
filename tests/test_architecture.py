"""The boundaries of DESIGN.md, checked on the source: the robot's estimator (``filters/``) imports
nothing of the simulator, the environments, the agents or Gymnasium, so it cannot read the truth."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN_FOR = {
    "filters": ("coopmcl_env", "agents", "train", "gymnasium", "stable_baselines3", "torch"),
    "coopmcl_env": ("agents", "train"),
    "agents": ("train",),
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN_FOR))
def test_package_does_not_import_what_it_must_not_know(package):
    offenders = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        relative = path.relative_to(ROOT).as_posix()
        bad = _imports(path) & set(FORBIDDEN_FOR[package])
        if bad:
            offenders[relative] = sorted(bad)
    assert not offenders, f"{package}/ must not import {FORBIDDEN_FOR[package]}: {offenders}"


@pytest.mark.parametrize("package", sorted(FORBIDDEN_FOR))
def test_importing_a_package_loads_nothing_it_must_not_know(package):
    """Every module of the package imported in a fresh interpreter: none of the forbidden packages
    is loaded, however it is reached (a lazy import, ``importlib``, another package's import)."""
    script = (
        "import importlib, pkgutil, sys\n"
        f"import {package}\n"
        f"for info in pkgutil.walk_packages({package}.__path__, '{package}.'):\n"
        "    importlib.import_module(info.name)\n"
        f"forbidden = {FORBIDDEN_FOR[package]!r}\n"
        "print(sorted({name for name in sys.modules if name.split('.')[0] in forbidden}))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, check=True)
    loaded = done.stdout.strip().splitlines()[-1]
    assert loaded == "[]", f"importing {package}/ loads {loaded}"
