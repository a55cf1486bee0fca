"""The boundaries of DESIGN.md, checked on the source: the robot's estimator (``filters/``) imports
nothing of the simulator, the environments, the agents or Gymnasium, so it cannot read the truth."""

from __future__ import annotations

import ast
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
        bad = _imports(path) & set(FORBIDDEN_FOR[package])
        if bad:
            offenders[str(path.relative_to(ROOT))] = sorted(bad)
    assert not offenders, f"{package}/ must not import {FORBIDDEN_FOR[package]}: {offenders}"
