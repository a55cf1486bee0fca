"""The layers of docs/design.md, checked on the source.

* ``filters/`` (the robot) imports nothing of the simulator, the environments, the agents or the
  learning libraries, so it cannot read the truth;
* ``coopmcl_env/`` (the world and the envs) and ``agents/`` (the policies) both build on
  ``filters/`` and never on each other; ``train/`` (the jobs) is on top and nothing imports it;
* the robot's message loop exists once: outside ``filters/``, only benchmarks, which time the
  filter's updates themselves, call them directly; every other job feeds a
  :class:`filters.runtime.RobotRuntime`.
"""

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
    "agents": ("coopmcl_env", "train"),
}
#: The filter's updates, which only the runtime (and benchmarks timing them) may call.
FILTER_UPDATES = {"predict", "update_laser", "update_detection"}
#: (file, function) of the benchmarks that time the updates themselves.
TIMING = {("train/replay_log.py", "update_rates"), ("train/replay_log.py", "_time_updates")}


def _sources(package: str) -> list[tuple[str, ast.Module]]:
    return [
        (path.relative_to(ROOT).as_posix(), ast.parse(path.read_text(), filename=str(path)))
        for path in sorted((ROOT / package).rglob("*.py"))
    ]


def _imports(tree: ast.Module) -> set[str]:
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
    for relative, tree in _sources(package):
        bad = _imports(tree) & set(FORBIDDEN_FOR[package])
        if bad:
            offenders[relative] = sorted(bad)
    assert not offenders, f"{package}/ must not import {FORBIDDEN_FOR[package]}: {offenders}"


def _direct_update_calls(relative: str, tree: ast.Module) -> list[str]:
    """``file:line function`` of each call of a filter update outside the timing benchmarks."""
    found = []
    for function in ast.walk(tree):
        if not isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)) or (relative, function.name) in TIMING:
            continue
        for node in ast.walk(function):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr in FILTER_UPDATES
                # a filter's predict takes one odometry increment; SB3's model.predict(obs, ...) is not one
                and (node.func.attr != "predict" or _names_filter(node.func.value))
            ):
                found.append(f"{relative}:{node.lineno} {function.name}")
    return found


def _names_filter(value: ast.expr) -> bool:
    text = ast.unparse(value)
    return text in {"mcl", "self.mcl", "filter", "self.filter", "f", "sim"} or text.endswith(".filter")


def test_the_message_loop_exists_once():
    offenders = []
    for package in ("coopmcl_env", "agents", "train"):
        for relative, tree in _sources(package):
            if not Path(relative).name.startswith("bench_"):
                offenders.extend(_direct_update_calls(relative, tree))
    assert not sorted(set(offenders)), (
        "feed the robot through filters.runtime.RobotRuntime.receive instead of calling the filter's updates: "
        f"{sorted(set(offenders))}"
    )


def test_robot_state_is_on_the_robot_side():
    """The contract the policies read is the robot's, so it lives in filters/, not in the env."""
    for relative, tree in _sources("coopmcl_env") + _sources("agents"):
        defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.ClassDef)}
        assert "RobotState" not in defined, relative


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


MAX_FUNCTION_LINES = 80


def _compiled(function: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return any("jit" in ast.unparse(decorator) for decorator in function.decorator_list)


def test_functions_read_at_a_glance():
    """No function outside the compiled kernels (which are written out for speed) is longer than
    about a screen: a longer one does several things, each of which deserves a name."""
    long = []
    for package in ("filters", "coopmcl_env", "agents", "train"):
        for relative, tree in _sources(package):
            for node in ast.walk(tree):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not _compiled(node):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_FUNCTION_LINES:
                        long.append(f"{relative}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, long
