"""The boundaries of DESIGN.md, checked on the source: the robot's estimator (``filters/``) imports
nothing of the simulator, the environments, the agents or Gymnasium, so it cannot read the truth."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# The one exception: before any policy drives an environment, the robot calibrates its cameras
# itself with the scripted zig-zag — part of setting the world up, not the policy under study.
ALLOWED = {"coopmcl_env/calibration_runs.py": {"agents"}}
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
        bad = _imports(path) & set(FORBIDDEN_FOR[package]) - ALLOWED.get(relative, set())
        if bad:
            offenders[relative] = sorted(bad)
    assert not offenders, f"{package}/ must not import {FORBIDDEN_FOR[package]}: {offenders}"
