"""Tests generated from the registry (Minigrid's ``tests/utils.py`` pattern): every registered
``CoopMCL-*`` id gets the API checkers, determinism, pickling, spec round trip, rendering,
subprocess creation and the vector envs — a new id is tested without a new test.

Camera models: the robot's own office calibration (``coopmcl_env/data/maps/office/calibration``),
which the envs find by default.
Subprocess tests use the likelihood-field laser model: a fresh process would otherwise spend
~10 s building the beam model's range table (once per process and map, by design).
"""

from __future__ import annotations

import functools
import json
import math
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import coopmcl_env
from coopmcl_env.assets import MAPS_DIR

ROOT = Path(__file__).resolve().parents[1]
ENV_IDS = sorted(env_id for env_id in gym.registry if env_id.startswith("CoopMCL-"))
MAIN_IDS = ["CoopMCL-Localize-v0", "CoopMCL-Calibrate-v0"]
FAST = {"filter": {"laser_model": "likelihood_field"}}


def test_registry_has_the_ids_of_the_issue():
    expected = {
        "CoopMCL-Localize-v0",
        "CoopMCL-Calibrate-v0",
        "CoopMCL-Localize-LaserOnly-v0",
        "CoopMCL-Localize-Positive-v0",
        "CoopMCL-Localize-PositiveNegative-v0",
        "CoopMCL-Localize-Occluded-v0",
        "CoopMCL-Localize-Depth-v0",
        "CoopMCL-Localize-Faulty-v0",
    }
    assert expected <= set(ENV_IDS)
    coopmcl_env.register_envs()  # idempotent
    assert sorted(e for e in gym.registry if e.startswith("CoopMCL-")) == ENV_IDS


@pytest.fixture(scope="session")
def calibration_dir() -> str | None:
    """The robot's own calibration of the office is shipped; the envs find it by default."""
    shipped = MAPS_DIR / "office" / "calibration"
    assert sorted(p.name for p in shipped.glob("*.json")) == ["cam1.json", "cam2.json"]
    return None


def _config(calibration_dir: str | None, **extra) -> dict:
    cfg: dict = {"cameras": {} if calibration_dir is None else {"calibration_dir": calibration_dir}}
    for key, value in extra.items():
        cfg[key] = {**cfg.get(key, {}), **value} if isinstance(value, dict) else value
    return cfg


def make(env_id: str, calibration_dir: str | None, render_mode: str | None = None, **extra) -> gym.Env:
    return gym.make(f"coopmcl_env:{env_id}", config=_config(calibration_dir, **extra), render_mode=render_mode)


def _rollout(env: gym.Env, seed: int, steps: int) -> list:
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [(obs, info)]
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        out.append((obs, reward, term, trunc, info))
        if term or trunc:
            break
    return out


def _assert_same(a, b, where=""):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), where
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert a == b, where


def _first_part(observation):
    """The raster of a belief observation (a Dict), the whole of an array one (the hypotheses)."""
    return observation["raster"] if isinstance(observation, dict) else observation


# ---------------------------------------------------------------------- API checkers
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env(env_id, calibration_dir):
    """The render check is run for rgb_array only: Gymnasium's checker would also make the env in
    "human" mode, which on this headless machine raises (on purpose) that it needs a display."""
    from gymnasium.utils.env_checker import check_env
    from gymnasium.utils.passive_env_checker import env_render_passive_checker

    env = make(env_id, calibration_dir, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
        env.reset(seed=0)
        env_render_passive_checker(env.unwrapped)
    messages = [str(w.message) for w in caught]
    assert not messages, messages
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env(env_id, calibration_dir):
    from stable_baselines3.common.env_checker import check_env

    env = make(env_id, calibration_dir)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, warn=True)
    messages = [str(w.message) for w in caught]
    assert not messages, messages


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_rollout_bit_for_bit(env_id, calibration_dir):
    a = _rollout(make(env_id, calibration_dir), seed=7, steps=60)
    b = _rollout(make(env_id, calibration_dir), seed=7, steps=60)
    _assert_same(a, b)
    c = _rollout(make(env_id, calibration_dir), seed=8, steps=5)
    assert not np.array_equal(_first_part(a[0][0]), _first_part(c[0][0])) or a[0][1] != c[0][1]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickle_round_trip_continues_the_same_episode(env_id, calibration_dir):
    env = make(env_id, calibration_dir)
    env.reset(seed=3)
    for _ in range(5):
        env.step(0)
    blob = pickle.dumps(env)
    assert len(blob) < 60 * 2**20, "the pickled env must not carry the range table"
    twin = pickle.loads(blob)
    for _ in range(10):
        _assert_same(env.step(1), twin.step(1))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spec_to_json_and_back(env_id):
    spec = gym.spec(env_id)
    text = spec.to_json()
    back = gym.envs.registration.EnvSpec.from_json(text)
    assert back == spec
    json.loads(text)  # plain JSON


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rgb_array_render(env_id, calibration_dir):
    env = make(env_id, calibration_dir, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[0] > 100 and frame.shape[1] > 100
    env.step(1)
    assert env.render().shape == frame.shape  # fixed size


def test_a_frame_shows_the_camera_images_and_the_particles(calibration_dir):
    import cv2

    env = make("CoopMCL-Localize-v0", calibration_dir, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    base = env.unwrapped
    frame = env.render()
    again = env.render()
    assert again is not frame and np.array_equal(again, frame)  # a new array each call
    renderer = base._renderer
    top = 38 + renderer.map_h + 2
    for k, cid in enumerate(base.camera_ids):
        xy, radii, heights, colours = base.world.people_state()
        image = base.world.cameras[cid].render(base.world.true_pose, xy, radii, heights, colours, stamp=base.time)
        inset = cv2.resize(image, (renderer.inset_w, renderer.inset_h), interpolation=cv2.INTER_AREA)[:, :, ::-1]
        x0 = k * (renderer.inset_w + 4)
        below_label = slice(16, renderer.inset_h)
        shown = frame[top : top + renderer.inset_h, x0 : x0 + renderer.inset_w]
        assert np.array_equal(shown[below_label], inset[below_label]), cid
    px = renderer.to_px(base.filter.poses[:, :2])
    heaviest = px[np.argmax(base.filter.weights)]
    assert tuple(frame[38 + heaviest[1], heaviest[0]]) == tuple(renderer.lut[255])  # drawn last, on top


# ---------------------------------------------------------------------- processes and vector envs
def _spawn_child(env_id: str, config: dict) -> tuple:
    """Runs in a spawned child: nothing of the parent's imports is there."""
    env = gym.make(f"coopmcl_env:{env_id}", config=config)
    obs, _ = env.reset(seed=0)
    obs, reward, *_ = env.step(env.action_space.sample())
    return sorted(obs) if isinstance(obs, dict) else obs.shape, float(reward)


def _subprocess_params():
    return [pytest.param(e, marks=() if e in MAIN_IDS else pytest.mark.slow) for e in ENV_IDS]


@pytest.mark.parametrize("env_id", _subprocess_params())
def test_make_in_a_fresh_spawned_process(env_id, calibration_dir):
    import multiprocessing as mp

    config = _config(calibration_dir, **FAST)
    with mp.get_context("spawn").Pool(1) as pool:
        keys, reward = pool.apply(_spawn_child, (env_id, config))
    assert math.isfinite(reward) and keys
    # and in a plain new interpreter, by id only
    code = (
        f"import gymnasium as gym; env = gym.make('coopmcl_env:{env_id}', config={config!r}); "
        "env.reset(seed=0); env.step(env.action_space.sample()); print('ok')"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd="/", capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sync_vector_env(env_id, calibration_dir):
    fn = functools.partial(gym.make, f"coopmcl_env:{env_id}", config=_config(calibration_dir, **FAST))
    vec = gym.vector.SyncVectorEnv([fn, fn])
    obs, _ = vec.reset(seed=[1, 2])
    assert len(_first_part(obs)) == 2
    for _ in range(3):
        obs, reward, *_ = vec.step(vec.action_space.sample())
    assert reward.shape == (2,)
    vec.close()


@pytest.mark.parametrize("env_id", _subprocess_params())
def test_async_vector_env(env_id, calibration_dir):
    fn = functools.partial(gym.make, f"coopmcl_env:{env_id}", config=_config(calibration_dir, **FAST))
    vec = gym.vector.AsyncVectorEnv([fn, fn], context="spawn")
    obs, _ = vec.reset(seed=[1, 2])
    for _ in range(3):
        obs, reward, *_ = vec.step(vec.action_space.sample())
    assert reward.shape == (2,) and len(_first_part(obs)) == 2
    vec.close()


@pytest.mark.parametrize("env_id", _subprocess_params())
def test_sb3_subproc_vec_env(env_id, calibration_dir):
    from stable_baselines3.common.vec_env import SubprocVecEnv

    fn = functools.partial(gym.make, f"coopmcl_env:{env_id}", config=_config(calibration_dir, **FAST))
    vec = SubprocVecEnv([fn, fn], start_method="spawn")
    vec.seed(0)
    obs = vec.reset()
    for _ in range(3):
        obs, reward, *_ = vec.step(np.array([vec.action_space.sample() for _ in range(2)]))
    assert reward.shape == (2,) and len(_first_part(obs)) == 2
    vec.close()


# ---------------------------------------------------------------------- learning
@pytest.mark.slow
@pytest.mark.parametrize("env_id", MAIN_IDS)
def test_short_ppo_run_completes(env_id, calibration_dir):
    from stable_baselines3 import PPO

    env = make(env_id, calibration_dir, **FAST)
    model = PPO("MultiInputPolicy", env, n_steps=256, batch_size=64, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=2048)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action if np.ndim(action) else int(action))


# ---------------------------------------------------------------------- the wrapper
def test_egocentric_raster_wrapper(calibration_dir):
    from coopmcl_env.wrappers import EgocentricRaster

    env = EgocentricRaster(make("CoopMCL-Localize-v0", calibration_dir), size=40, keep_global=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["raster"].shape == (6, 40, 40) and obs["raster_global"].shape == (6, 64, 64)
    obs, *_ = env.step(0)
    assert env.observation_space.contains(obs)
    # a belief concentrated at the estimate shows up at the crop's centre
    raw = env.unwrapped
    raw.filter.reset_tracking(raw.world.true_pose, [1e-4, 1e-4, 1e-4], raw.np_random)
    raw._refresh_belief()
    crop = env.observation(raw.observation_type.observe(raw.belief_snapshot()))["raster"]
    belief = crop[:4].max(axis=0)
    r, c = np.unravel_index(np.argmax(belief), belief.shape)
    assert abs(r - 19.5) <= 2 and abs(c - 19.5) <= 2
