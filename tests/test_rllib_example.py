"""``train/rllib_localize.py``: RLlib PPO on ``CoopMCL-Localize-v0`` on a local Ray instance.

Ray pins its own Gymnasium, so it lives in a separate virtual environment (``make ray-setup``
builds ``.venv-ray``; ``$COOPMCL_RAY_PYTHON`` names another interpreter). The training test runs
the example as a subprocess with that interpreter and is skipped, with the reason, where it or ray
is missing (it fails instead where ``$COOPMCL_REQUIRE_RAY`` is set, as ``make test-ray`` does).
This process (the main ``.venv``) never imports ray: the other tests load only the example's
ray-free helpers (the env creator and its wrapper) and check just that.
"""

from __future__ import annotations

import importlib.util
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "train" / "rllib_localize.py"
_RAY_PYTHON = os.environ.get("COOPMCL_RAY_PYTHON") or str(ROOT / ".venv-ray" / "bin" / "python")
RAY_PYTHON = Path(shutil.which(_RAY_PYTHON) or _RAY_PYTHON)
ITERATION = re.compile(
    r"^iteration (\d+): episode_return_mean=(\S+) env_steps_sampled=(\d+) env_steps_total=(\d+)", re.MULTILINE
)


def _load_example():
    spec = importlib.util.spec_from_file_location("rllib_localize", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _ray_python_or_skip() -> Path:
    """The Ray interpreter; skips without one, or fails where ``$COOPMCL_REQUIRE_RAY`` is set
    (``make test-ray`` sets it, so that a broken .venv-ray cannot pass as a skip)."""
    missing = pytest.fail if os.environ.get("COOPMCL_REQUIRE_RAY") else pytest.skip
    if not (RAY_PYTHON.is_file() and os.access(RAY_PYTHON, os.X_OK)):
        missing(
            f"no Ray interpreter at {RAY_PYTHON}: build it with `make ray-setup` (.venv-ray) "
            "or point $COOPMCL_RAY_PYTHON at a python that has ray[rllib] and this project"
        )
    probe = subprocess.run(
        [str(RAY_PYTHON), "-c", "import importlib.util, sys; sys.exit(importlib.util.find_spec('ray') is None)"],
        capture_output=True,
        timeout=60,
    )
    if probe.returncode != 0:
        missing(f"ray is not installed in {RAY_PYTHON}: `make ray-setup` installs requirements-ray.txt")
    return RAY_PYTHON


def test_example_helpers_do_not_import_ray():
    _load_example()
    assert "ray" not in sys.modules


def test_env_creator_scales_the_raster_into_its_space():
    example = _load_example()
    args = example.parse_args(["--config", '{"particles": 100, "cameras": {"negative": false}}'])
    assert args.env_config == {"time_limit": 10.0, "particles": 100, "cameras": {"negative": False}}
    env = example.make_env({"env_id": args.env_id, "config": args.env_config})
    try:
        raster = env.observation_space["raster"]
        assert raster.dtype == np.float32 and raster.low.min() == 0.0 and raster.high.max() == 1.0
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert obs["raster"].max() <= 1.0 and obs["raster"].max() > 0.0
        assert env.unwrapped.config["time_limit"] == 10.0 and env.unwrapped.config["particles"] == 100
    finally:
        env.close()


def test_example_refuses_a_config_that_is_not_a_json_object(capsys):
    example = _load_example()
    with pytest.raises(SystemExit):
        example.parse_args(["--config", "[1, 2]"])
    assert "JSON object" in capsys.readouterr().err


def test_rllib_ppo_trains_two_iterations_on_a_local_ray_instance():
    python = _ray_python_or_skip()
    try:
        run = subprocess.run(
            [str(python), "-m", "train.rllib_localize", "--iterations", "2", "--seed", "0"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=600,
        )
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"the RLlib example did not finish in {exc.timeout} s:\n{exc.stdout}\n{exc.stderr}")
    report = f"exit {run.returncode}\n--- stdout\n{run.stdout}\n--- stderr (tail)\n{run.stderr[-4000:]}"
    assert run.returncode == 0, report
    iterations = ITERATION.findall(run.stdout)
    assert [int(i) for i, *_ in iterations] == [1, 2], report
    returns = [float(r) for _, r, _, _ in iterations]
    sampled = [int(s) for _, _, s, _ in iterations]
    total = int(iterations[-1][3])
    assert all(s > 0 for s in sampled) and total >= sum(sampled) > 0, report
    assert all(math.isfinite(r) for r in returns), report
    assert re.search(rf"^done: iterations=2 env_steps_total={total} ", run.stdout, re.MULTILINE), report
