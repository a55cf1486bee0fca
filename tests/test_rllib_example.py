"""``train/rllib_localize.py``: RLlib PPO on ``CoopMCL-Localize-v0`` on a local Ray instance,
through coopmcl's native vector env (``gym.make_vec`` with ``vector_entry_point``) by default.

Ray pins its own Gymnasium, so it lives in a separate virtual environment (``make ray-setup``
builds ``.venv-ray``; ``$COOPMCL_RAY_PYTHON`` names another interpreter). The training tests run
the example as a subprocess with that interpreter and are skipped, with the reason, where it or
ray is missing (they fail instead where ``$COOPMCL_REQUIRE_RAY`` is set, as ``make test-ray``
does). This process (the main ``.venv``) never imports ray: the other tests load only the
example's ray-free helpers and check what RLlib's env runner builds and reads, with Gymnasium
alone (``gym.make_vec`` and RLlib's ``DictInfoToList`` wrapper).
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

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers.vector import DictInfoToList

from coopmcl_env.envs.vector import CoopMCLVectorEnv

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "train" / "rllib_localize.py"
_RAY_PYTHON = os.environ.get("COOPMCL_RAY_PYTHON") or str(ROOT / ".venv-ray" / "bin" / "python")
RAY_PYTHON = Path(shutil.which(_RAY_PYTHON) or _RAY_PYTHON)
SAMPLING = re.compile(
    r"^sampling: env_runner=0 calls=1 env_steps=(\d+) time_s=\S+ env_steps_per_s=(\S+)$", re.MULTILINE
)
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


def test_defaults_are_the_native_vector_env_on_the_flat_observation():
    example = _load_example()
    args = example.parse_args([])
    assert args.vectorize == "vector_entry_point" and args.num_envs_per_runner == 4
    assert args.env_config == {"time_limit": 10.0, "observation": {"type": "hypotheses"}}
    # one round of the runner's 4 envs fills the 400-step batch
    assert example.rollout_fragment_length(args) == 100
    config = '{"particles": 100, "observation": {"hypotheses": 2}}'
    args = example.parse_args(["--config", config, "--vectorize", "sync"])
    assert args.vectorize == "sync"
    observation = {"type": "hypotheses", "hypotheses": 2}
    assert args.env_config == {"time_limit": 10.0, "particles": 100, "observation": observation}
    assert example.rollout_fragment_length(example.parse_args(["--num-envs-per-runner", "3"])) == 134


def test_the_default_env_config_builds_a_vector_env_with_a_flat_box():
    """What RLlib's env runner builds: ``gym.make_vec(id, num_envs, vectorization_mode, config=...)``."""
    example = _load_example()
    args = example.parse_args(["--num-envs-per-runner", "2"])
    envs = gym.make_vec(
        args.env_id, num_envs=args.num_envs_per_runner, vectorization_mode=args.vectorize, config=args.env_config
    )
    try:
        assert isinstance(envs.unwrapped, CoopMCLVectorEnv) and envs.num_envs == 2
        space = envs.single_observation_space
        assert isinstance(space, gym.spaces.Box) and space.dtype == np.float32 and len(space.shape) == 1
        assert example.scaled_raster_space(space) is space
        obs, _ = envs.reset(seed=0)
        first = obs[0]
        assert example.scale_raster(first) is first
    finally:
        envs.close()


def test_a_dict_observation_gets_its_raster_scaled_into_its_space():
    example = _load_example()
    env = gym.make(example.DEFAULT_ENV_ID, config={"time_limit": 10.0, "observation": {"type": "belief"}})
    try:
        space = example.scaled_raster_space(env.observation_space)
        raster = space["raster"]
        assert raster.dtype == np.float32 and raster.low.min() == 0.0 and raster.high.max() == 1.0
        assert space["summary"] == env.observation_space["summary"]
        obs, _ = env.reset(seed=0)
        obs, *_ = env.step(env.action_space.sample())
        scaled = example.scale_raster(obs)
        assert space.contains(scaled)
        np.testing.assert_array_equal(scaled["raster"] * 255.0, obs["raster"].astype(np.float32))
        assert scaled["raster"].max() > 0.0 and scaled["summary"] is obs["summary"]
    finally:
        env.close()


def test_rllibs_info_lists_match_a_sync_vector_env_through_next_step_autoresets():
    """RLlib's env runner wraps its vector env in ``DictInfoToList`` and expects next-step
    autoreset: the native vector env's per-env infos (``_key`` masks, nested ``reward_terms``,
    a reset env's ``{}`` beside the others' terms) come out as a ``SyncVectorEnv``'s do, with
    the same observations, rewards and flags, across episode ends."""
    from coopmcl_env.envs.config import overlay_config

    example = _load_example()
    config = overlay_config(example.DEFAULT_ENV_CONFIG, {"time_limit": 1.0})

    def make(mode: str):
        return DictInfoToList(gym.make_vec(example.DEFAULT_ENV_ID, num_envs=3, vectorization_mode=mode, config=config))

    native, sync = make("vector_entry_point"), make("sync")
    try:
        assert native.unwrapped.metadata["autoreset_mode"] == sync.unwrapped.metadata["autoreset_mode"]
        _assert_same(native.reset(seed=3), sync.reset(seed=3))
        native.action_space.seed(0)
        episode_ends = 0
        for _ in range(25):
            actions = native.action_space.sample()
            native_step, sync_step = native.step(actions), sync.step(actions)
            _assert_same(native_step, sync_step)
            infos = native_step[4]
            assert isinstance(infos, list) and len(infos) == 3 and all("reward_terms" in info for info in infos)
            episode_ends += int(np.sum(native_step[2] | native_step[3]))
        assert episode_ends >= 3  # every env ended an episode at least once (1 s time limit)
    finally:
        native.close()
        sync.close()


def _assert_same(a, b, where: str = "") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    else:
        assert np.asarray(a).dtype == np.asarray(b).dtype and np.array_equal(a, b), (where, a, b)


def test_example_refuses_a_config_that_is_not_a_json_object(capsys):
    example = _load_example()
    with pytest.raises(SystemExit):
        example.parse_args(["--config", "[1, 2]"])
    assert "JSON object" in capsys.readouterr().err
    for options in (["--num-envs-per-runner", "0"], ["--vectorize", "async"]):
        with pytest.raises(SystemExit):
            example.parse_args(options)


def _run_example(python: Path, *options: str) -> tuple[str, list[tuple[str, str, str, str]], str]:
    """Run the example with ``options``; its stdout, its iteration lines (parsed) and a report
    for failure messages, after checking that it exited 0 and reported each iteration."""
    try:
        run = subprocess.run(
            [str(python), "-m", "train.rllib_localize", *options],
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
    returns = [float(r) for _, r, _, _ in iterations]
    sampled = [int(s) for _, _, s, _ in iterations]
    total = int(iterations[-1][3]) if iterations else 0
    assert all(s > 0 for s in sampled) and total >= sum(sampled) > 0, report
    assert all(math.isfinite(r) for r in returns), report
    assert re.search(rf"^done: iterations={len(iterations)} env_steps_total={total} ", run.stdout, re.MULTILINE), report
    return run.stdout, iterations, report


@pytest.fixture(scope="module")
def vector_entry_point_run() -> tuple[str, list[tuple[str, str, str, str]], str]:
    """The example's defaults (coopmcl's native vector env, 4 envs on one EnvRunner), 2 iterations."""
    return _run_example(_ray_python_or_skip(), "--iterations", "2", "--seed", "0", "--sampling-rate", "1")


def test_rllib_ppo_trains_on_the_native_vector_env(vector_entry_point_run):
    stdout, iterations, report = vector_entry_point_run
    assert [int(i) for i, *_ in iterations] == [1, 2], report
    # gym_env_vectorize_mode took effect: the remote EnvRunner's env is coopmcl's own vector env
    assert re.search(r"^env_runner_env=CoopMCLVectorEnv num_envs=4$", stdout, re.MULTILINE), report
    rate = re.search(SAMPLING, stdout)
    assert rate and int(rate.group(1)) >= 400 and float(rate.group(2)) > 0.0, report


def test_the_sync_path_samples_the_same_episodes(vector_entry_point_run):
    """``--vectorize sync``: RLlib's SyncVectorEnv of single envs from the same id and config,
    seeded alike, so the same episodes and returns as on the native vector env."""
    _, native_iterations, _ = vector_entry_point_run
    stdout, iterations, report = _run_example(
        _ray_python_or_skip(), "--iterations", "2", "--seed", "0", "--vectorize", "sync"
    )
    assert re.search(r"^env_runner_env=SyncVectorEnv num_envs=4$", stdout, re.MULTILINE), report
    assert iterations == native_iterations, report


def test_a_dict_observation_trains_through_the_raster_scaling_connector():
    """The env's own ``belief`` Dict (a uint8 raster) on the native vector env: scaled by the
    example's connector piece, then flattened by RLlib's; a short run with short episodes."""
    config = '{"time_limit": 4.0, "observation": {"type": "belief"}}'
    options = ["--iterations", "1", "--batch-size", "80", "--num-envs-per-runner", "2", "--config", config]
    stdout, iterations, report = _run_example(_ray_python_or_skip(), *options)
    assert re.search(r"^env_runner_env=CoopMCLVectorEnv num_envs=2$", stdout, re.MULTILINE), report
    assert [int(i) for i, *_ in iterations] == [1], report
