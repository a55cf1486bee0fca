"""The environments' config, spaces and bad input: one config validated once, clear errors."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import coopmcl_env  # noqa: F401
from coopmcl_env.assets import BUILTIN_MAPS, REAL_MAPS
from coopmcl_env.envs.base import merge_config
from coopmcl_env.envs.calibrate import CalibrateEnv
from coopmcl_env.envs.localize import LocalizeEnv
from coopmcl_env.world.laser import LaserConfig
from filters.visibility import visible_floor_mask

LASER_ONLY = {"cameras": {"enabled": False}, "filter": {"laser_model": "likelihood_field"}}


@pytest.fixture(scope="module")
def calibration_dir() -> str:
    """The robot's own (shipped) calibration of the office, handed over explicitly."""
    return str(BUILTIN_MAPS["office"].parent / "calibration")


# ---------------------------------------------------------------------- the config
def test_default_config_is_json_and_complete():
    cfg = LocalizeEnv.default_config()
    assert json.loads(json.dumps(cfg)) == cfg
    assert cfg["particles"] == 400 and cfg["map"] == "office" and cfg["action"]["type"] == "discrete"
    assert "calibration" in CalibrateEnv.default_config()


def test_unknown_key_suggests_the_closest_valid_one():
    with pytest.raises(ValueError, match=r"unknown config key 'particels'.*did you mean 'particles'"):
        LocalizeEnv(config={"particels": 100})
    with pytest.raises(ValueError, match=r"'cameras.postive'.*did you mean 'positive'"):
        LocalizeEnv(config={"cameras": {"postive": False}})
    with pytest.raises(ValueError, match=r"did you mean 'cameras.negative'"):
        LocalizeEnv(config={"negative": False})


def test_wrong_types_and_values_are_refused():
    with pytest.raises(ValueError, match="'particles' must be an integer"):
        LocalizeEnv(config={"particles": 1.5})
    with pytest.raises(ValueError, match="'dt' must be a number > 0"):
        LocalizeEnv(config={"dt": -0.1})
    with pytest.raises(ValueError, match=r"cameras\.mode"):
        LocalizeEnv(config={"cameras": {"mode": "video"}})
    with pytest.raises(ValueError, match=r"observation\.type"):
        LocalizeEnv(config={"observation": {"type": "pixels"}})
    with pytest.raises(ValueError, match="MCLConfig: unknown field 'alpha9'"):
        LocalizeEnv(config={"filter": {"alpha9": 0.1}})
    with pytest.raises(ValueError, match="exceeds the robot's limit"):
        LocalizeEnv(config={"action": {"linear_speed": 5.0}})


def test_variant_config_and_user_config_merge():
    env = gym.make(
        "coopmcl_env:CoopMCL-Localize-LaserOnly-v0",
        config={"particles": 100, "filter": {"laser_model": "likelihood_field"}},
    )
    raw = env.unwrapped
    assert raw.config["cameras"]["enabled"] is False and raw.config["particles"] == 100
    env.reset(seed=0)
    assert raw.filter.n_particles == 100 and raw.robot_cameras == {}


def test_free_form_filter_settings_merge_over_the_defaults():
    """``filter`` is checked by MCLConfig, not the schema, but merges key by key like the rest:
    Calibrate's ``recovery: False`` stays unless the user sets ``recovery`` too."""
    assert CalibrateEnv.configure({"filter": {"alpha1": 0.1}})["filter"] == {"recovery": False, "alpha1": 0.1}
    assert CalibrateEnv.configure({"filter": {"recovery": True}})["filter"] == {"recovery": True}
    assert CalibrateEnv.default_config()["filter"] == {"recovery": False}  # not mutated
    with pytest.raises(ValueError, match=r"'filter' must be a dict"):
        CalibrateEnv.configure({"filter": 3})


@pytest.mark.parametrize(("env_id", "scans_weighed"), [("CoopMCL-Localize-v0", 0), ("CoopMCL-Calibrate-v0", 20)])
def test_localize_envs_fold_in_no_scan_taken_where_the_last_one_was(env_id, scans_weighed):
    """The Localize envs' update gate (5 cm / 0.12 rad): a robot standing still keeps receiving
    scans, and the filter weighs none after the first; Calibrate-v0 tracks with every scan."""
    env = gym.make(f"coopmcl_env:{env_id}", config={"action": {"actions": [[0.0, 0.0]]}, "world": {"people": False}})
    env.reset(seed=0)
    mcl = env.unwrapped.filter
    weighed = []
    weigh = mcl._scan_log_likelihood
    mcl._scan_log_likelihood = lambda poses, *args: weighed.append(len(poses)) or weigh(poses, *args)
    for _ in range(20):
        env.step(0)
    assert env.unwrapped.last_scan.stamp == pytest.approx(2.0)  # the scans kept coming
    assert len(weighed) == scans_weighed
    env.close()


def test_merge_keeps_defaults_untouched():
    defaults = LocalizeEnv.default_config()
    merged = merge_config(defaults, {"reward": {"step_cost": 0.01}})
    assert merged["reward"]["step_cost"] == 0.01 and defaults["reward"]["step_cost"] == 0.0
    assert merged["reward"]["entropy"] == 1.0


# ---------------------------------------------------------------------- the range sensor
def test_the_default_range_sensor_is_the_laser():
    """``range_sensor``'s defaults build exactly the 180°, 8 m, 181-ray laser of ``LaserConfig()``."""
    assert LocalizeEnv.laser_config(LocalizeEnv.configure(None)) == LaserConfig()


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"range_sensor": {"fov_deg": 0.0}}, r"'range_sensor\.fov_deg' must be a number in \(0, 360\], got 0\.0"),
        ({"range_sensor": {"fov_deg": 361}}, r"'range_sensor\.fov_deg' must be a number in \(0, 360\]"),
        ({"range_sensor": {"fov_deg": "wide"}}, r"'range_sensor\.fov_deg' must be a finite number"),
        ({"range_sensor": {"range_m": 0.0}}, r"'range_sensor\.range_m' must be a number > 0"),
        ({"range_sensor": {"range_m": math.inf}}, r"'range_sensor\.range_m' must be a finite number"),
        ({"range_sensor": {"rays": 1}}, r"'range_sensor\.rays' must be an integer > 1"),
        ({"range_sensor": {"rays": 64.5}}, r"'range_sensor\.rays' must be an integer"),
        ({"range_sensor": {"fov": 60.0}}, r"unknown config key 'range_sensor\.fov'.*did you mean 'fov_deg'"),
        ({"range_sensor": {"rays": 40}}, r"'laser_beams' = 60 exceeds .*'range_sensor\.rays' = 40"),
        (
            {"range_sensor": {"rays": 24}, "laser_beams": 20},
            r"'observation\.laser_beams' = 32 exceeds .*'range_sensor\.rays' = 24",
        ),
    ],
)
def test_bad_range_sensor_settings_are_refused(config, message):
    with pytest.raises(ValueError, match=message):
        LocalizeEnv.configure(config)


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"observation": {"raster_size": 100_000}}, r"'observation\.raster_size' must be in \[8, 512\], got 100000"),
        ({"observation": {"raster_size": 4}}, r"'observation\.raster_size' must be in \[8, 512\]"),
        ({"action_repeat": 1_000_000}, r"'action_repeat' = 1000000: one step .* would outlast the episode"),
        ({"dt": 1e-9}, r"'time_limit' / 'dt' = 60\.0 / 1e-09 give 6e\+10 ticks per episode; at most 1,000,000"),
        ({"time_limit": 1e9}, r"ticks per episode; at most 1,000,000"),
        ({"dt": 5.0}, r"'dt' must be <= 1\.0 s, got 5\.0"),
        ({"particles": 10**9}, r"'particles' must be <= 1,000,000, got 1,000,000,000"),
        ({"observation": {"type": "hypotheses", "egocentric_size": 4096}}, None),
    ],
)
def test_values_that_would_exhaust_the_machine_are_refused(config, message):
    """Each of these once ran out of memory or made one step (or episode) run for ever."""
    if message is None:  # checked when the observation type is built
        with pytest.raises(ValueError, match=r"'observation\.egocentric_size' must be 0 \(off\) or in \[8, 512\]"):
            gym.make("coopmcl_env:CoopMCL-Localize-v0", config=config)
        return
    with pytest.raises(ValueError, match=message):
        LocalizeEnv.configure(config)


def test_n_cameras_on_a_map_with_its_own_scenario_is_refused():
    # The office ships its cameras: n_cameras would be ignored, so it is refused instead.
    with pytest.raises(ValueError, match=r"'n_cameras' = 8: map 'office' ships its own scenario with 2 cameras"):
        gym.make("coopmcl_env:CoopMCL-Localize-v0", config={"n_cameras": 8})


def test_the_scan_and_the_filter_follow_the_range_sensor():
    """The world scans with the configured field of view, range and rays; the filter weighs
    ``laser_beams`` of them, all within the field of view, and its range table is built for the
    sensor's range."""
    sensor = {"fov_deg": 90.0, "range_m": 4.0, "rays": 46}
    config = {**LASER_ONLY, "range_sensor": sensor, "laser_beams": 12, "observation": {"laser_beams": 8}}
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config=config)
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(0)
    base = env.unwrapped
    scan = base.last_scan
    half = math.radians(sensor["fov_deg"]) / 2
    assert scan.ranges.size == sensor["rays"] and scan.range_max == sensor["range_m"]
    assert scan.angle_min == pytest.approx(-half)
    assert scan.angle_min + scan.angle_increment * (sensor["rays"] - 1) == pytest.approx(half)
    assert scan.ranges.max() <= sensor["range_m"] and obs["laser"].shape == (8,)
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    z, angles = base.filter._beams_used(scan, ranges, scan.range_max)
    assert 0 < angles.size <= 12 and z.max() <= sensor["range_m"]
    assert np.all(np.abs(angles) <= half + 1e-12)
    env.close()


def test_the_depth_variant_is_a_narrow_short_range_sensor():
    env = gym.make("coopmcl_env:CoopMCL-Localize-Depth-v0")
    env.reset(seed=0)
    base = env.unwrapped
    assert base.world.config.laser == LaserConfig(n_beams=64, fov=math.radians(60.0), max_range=5.0)
    assert base.filter.config.laser_beams == 32 and base.robot_cameras  # cameras as in the default
    assert base.last_scan.range_max == 5.0
    assert base.filter._laser.expected_ranges.max_range == 5.0  # the range table is the sensor's
    env.close()


# ---------------------------------------------------------------------- maps
@pytest.mark.parametrize("name", REAL_MAPS)
def test_every_shipped_map_works_as_a_path(name):
    path = str(BUILTIN_MAPS[name])
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config={"map": path, **LASER_ONLY})
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    for _ in range(5):
        obs, reward, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and math.isfinite(reward)
    assert len(env.unwrapped.camera_ids) == 2  # cameras auto-placed
    assert env.render_mode is None


@pytest.mark.slow
def test_a_real_map_with_the_robots_own_camera_calibration(tmp_path):
    """The self-calibration (coopmcl_env.calibration_runs) runs once for an auto-placed camera
    layout and is cached in ``cameras.cache_dir``. (The zig-zag used to recurse without end on
    this layout — its legs between the pillars; it plans iteratively now.)"""
    path = str(BUILTIN_MAPS["nav2-turtlebot3-world"])
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config={"map": path, "cameras": {"cache_dir": str(tmp_path)}})
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) and set(env.unwrapped.robot_cameras) == {"cam1", "cam2"}
    for model in env.unwrapped.robot_cameras.values():
        assert model.n_pairs == 200 and model.errors["floor_rms_m"] <= 0.05
    assert len(list(tmp_path.rglob("*.json"))) == 2  # cached


@pytest.mark.slow
@pytest.mark.parametrize("name", ["nav2-depot", "nav2-warehouse"])
def test_a_big_map_with_the_robots_own_camera_calibration(name, tmp_path):
    """As above on the big real maps, whose auto-placed cameras the robot used never to meet:
    the depot's camera 2 lay 20 m from the path, the warehouse's B outside camera 1's view of
    the marker (coopmcl_env.world.scenario.marker_view_core); 200 pairs, floor RMS <= 5 cm. And
    the calibrated view covers the true one (the warehouse's camera 1, on the map's outer wall,
    has its estimated centre just outside the map: its view was empty, and P_D unmeasured, until
    line of sight ignored the mount's cells)."""
    config = {"map": str(BUILTIN_MAPS[name]), "cameras": {"cache_dir": str(tmp_path)}}
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config=config)
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    assert env.observation_space.contains(obs) and set(base.robot_cameras) == {"cam1", "cam2"}
    scenario = base.world.scenario
    marker = base.robot_cameras["cam1"].marker_height  # the calibrated view is where the marker is seen
    true_views = {spec.id: visible_floor_mask(spec.camera(), scenario.grid, marker) for spec in scenario.cameras}
    for cid, model in base.robot_cameras.items():
        assert model.n_pairs == 200 and model.errors["floor_rms_m"] <= 0.05
        assert model.errors["detection_probability_frames"] > 0
        overlap = np.count_nonzero(model.visible_region & true_views[cid]) / np.count_nonzero(true_views[cid])
        assert overlap >= 0.9, (cid, overlap)


def test_missing_map_is_a_clear_error():
    with pytest.raises(FileNotFoundError, match=r"no-such-map\.yaml"):
        LocalizeEnv(config={"map": "/nonexistent/no-such-map.yaml", **LASER_ONLY})


def test_camera_that_sees_no_floor_is_a_clear_error(tmp_path):
    from coopmcl_env.world.scenario import ScenarioError

    office = BUILTIN_MAPS["office"].parent
    for f in ("office.yaml", "office.pgm"):
        shutil.copy(office / f, tmp_path / f)
    text = (office / "office.scenario.yaml").read_text()
    text = text.replace("pitch_deg: 50.0", "pitch_deg: -60.0", 1)  # cam1 looks at the ceiling
    (tmp_path / "office.scenario.yaml").write_text(text)
    with pytest.raises(ScenarioError, match=r"cam1|floor"):
        LocalizeEnv(config={"scenario": str(tmp_path / "office.scenario.yaml"), **LASER_ONLY})


def test_missing_scenario_file_is_a_clear_error():
    with pytest.raises(FileNotFoundError, match="scenario file"):
        LocalizeEnv(config={"scenario": "/nonexistent.scenario.yaml", **LASER_ONLY})


# ---------------------------------------------------------------------- actions
def test_discrete_action_outside_the_space_is_refused():
    env = LocalizeEnv(config=LASER_ONLY)
    env.reset(seed=0)
    for bad in (5, -1, 2.5, "left", np.array([0, 1]), True, np.bool_(False)):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    env.step(np.int64(2))  # numpy integers are fine


def test_continuous_actions_scale_and_nan_is_refused():
    env = LocalizeEnv(config={"action": {"type": "continuous"}, **LASER_ONLY})
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    env.reset(seed=0)
    env.step(np.array([1.0, -1.0], dtype=np.float32))
    assert env.last_command == pytest.approx((0.3, -0.8))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match="outside the action space"):
        env.step(np.array([1.5, 0.0], dtype=np.float32))


def _collisions_driving_ahead(shield: bool, seeds: range = range(6)) -> tuple[int, int, int]:
    """Collided steps, steps, and steps whose driven command differs from the one asked, of a
    robot commanded ahead with a slow random weave (reset on every episode's end)."""
    env = LocalizeEnv(config={"action": {"type": "continuous", "shield": shield}, **LASER_ONLY})
    rng = np.random.default_rng(0)
    collided = steps = changed = 0
    for seed in seeds:
        env.reset(seed=seed)
        for t in range(300):
            if t % 20 == 0:
                action = np.array([1.0, rng.uniform(-0.3, 0.3)], dtype=np.float32)
            *_, terminated, truncated, _ = env.step(action)
            steps += 1
            collided += int(env.collided)
            changed += int(env.last_command != pytest.approx((0.3, 0.8 * float(action[1]))))
            if terminated or truncated:
                break
    return collided, steps, changed


def test_the_shield_keeps_commands_off_the_walls_the_scan_shows():
    collided, steps, changed = _collisions_driving_ahead(shield=False)
    assert collided > 0.2 * steps and changed == 0  # unshielded, the weave hits walls as commanded
    collided, steps, changed = _collisions_driving_ahead(shield=True)
    assert collided == 0 and changed > 0


def test_the_shield_option_is_a_boolean_of_the_command_types():
    with pytest.raises(ValueError, match=r"action\.shield"):
        LocalizeEnv(config={"action": {"type": "discrete", "shield": "yes"}, **LASER_ONLY})
    env = LocalizeEnv(config={"action": {"shield": True}, **LASER_ONLY})
    env.reset(seed=0)
    env.step(3)  # a turn in place passes as it is
    assert env.last_command == pytest.approx((0.0, 0.8))
    with pytest.raises(ValueError, match="outside the action space"):
        env.step(7)  # checked before any tick, shielded or not


def test_reset_with_a_given_pose_and_bad_options():
    env = LocalizeEnv(config=LASER_ONLY)
    env.reset(seed=0, options={"pose": [2.0, 6.0, 0.0]})
    assert np.allclose(env.world.true_pose, [2.0, 6.0, 0.0])
    with pytest.raises(ValueError, match="unknown key"):
        env.reset(seed=0, options={"pos": [2.0, 6.0, 0.0]})
    with pytest.raises(ValueError, match="wall"):
        env.reset(seed=0, options={"pose": [0.0, 0.0, 0.0]})


def test_filter_seed_gives_the_filter_its_own_stream_and_leaves_the_world_alone():
    def run(filter_seed, seed=3):
        env = LocalizeEnv(config={**LASER_ONLY, "filter_seed": filter_seed})
        env.reset(seed=seed)
        start = env.world.true_pose.copy()
        for _ in range(4):
            env.step(3)  # turning in place: the same commands whatever the belief
        return start, env.world.true_pose.copy(), env.last_scan.ranges.copy(), env.filter.poses.copy()

    first, second, again, shared = run(1), run(2), run(1), run(None)
    for a, b in zip(first[:3], second[:3], strict=True):  # the world: start, motion, scans
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[3], second[3])  # the filter: another draw
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(first[0], shared[0])  # the start is drawn before the filter
    with pytest.raises(ValueError, match="'filter_seed' must be None or an integer >= 0"):
        LocalizeEnv(config={**LASER_ONLY, "filter_seed": -1})
    with pytest.raises(ValueError, match="'filter_seed' must be None or int"):
        LocalizeEnv(config={**LASER_ONLY, "filter_seed": 1.5})


# ---------------------------------------------------------------------- spaces and info
def test_observation_spaces_suit_sb3_multi_input_policy():
    from stable_baselines3.common.preprocessing import is_image_space

    env = LocalizeEnv(config=LASER_ONLY)
    space = env.observation_space
    assert isinstance(space, gym.spaces.Dict)
    assert not any(isinstance(s, gym.spaces.Dict) for s in space.spaces.values())
    assert is_image_space(space["raster"]) and min(space["raster"].shape[1:]) >= 36
    for key in ("summary", "laser", "cameras"):
        assert space[key].dtype == np.float32 and np.all(np.isfinite(space[key].low))
    _, info = env.reset(seed=0)
    assert set(info) >= {"is_success", "pose_error_m", "sample_error_m", "entropy", "ess", "time_s", "collisions"}
    _, _, _, _, info = env.step(0)
    assert set(info["reward_terms"]) == {"entropy", "step_cost", "collision", "success"}


def test_vector_observation_type():
    env = LocalizeEnv(config={"observation": {"type": "vector"}, **LASER_ONLY})
    obs, _ = env.reset(seed=0)
    assert isinstance(env.observation_space, gym.spaces.Box) and env.observation_space.contains(obs)


def test_camera_models_are_the_robots_not_the_truth(calibration_dir):
    from filters.cameras import CalibratedCamera

    env = LocalizeEnv(config={"cameras": {"calibration_dir": calibration_dir}})
    assert set(env.robot_cameras) == {"cam1", "cam2"}
    for cid, model in env.robot_cameras.items():
        assert isinstance(model, CalibratedCamera)
        assert model is not env.world.cameras[cid].true_camera
    assert env.filter.cameras.keys() == env.robot_cameras.keys()


def test_localized_terminates_with_success(calibration_dir):
    env = LocalizeEnv(config={"cameras": {"calibration_dir": calibration_dir}, "reward": {"success": 10.0}})
    env.reset(seed=0, options={"pose": [2.0, 6.0, 0.0]})
    env.filter.reset_tracking(env.world.true_pose, [1e-4, 1e-4, 1e-4], env.np_random)
    env._refresh_belief()
    _, _, term, trunc, info = env.step(0)
    assert term and not trunc and info["is_success"] and info["reward_terms"]["success"] == 10.0


def test_time_limit_truncates():
    env = LocalizeEnv(config={"time_limit": 0.5, **LASER_ONLY})
    env.reset(seed=0)
    steps = 0
    for _ in range(5):
        _, _, term, trunc, info = env.step(3)
        steps += 1
        if term:
            pytest.skip("localized within 0.5 s")
    assert trunc and steps == 5 and info["time_s"] == pytest.approx(0.5)


def test_calibrate_env_collects_pairs_in_the_view():
    env = CalibrateEnv(
        config={
            "calibration": {"camera": "cam1", "pairs": 20, "min_spacing_m": 0.05},
            "filter": {"laser_model": "likelihood_field"},
        }
    )
    obs, info = env.reset(seed=0, options={"pose": [7.5, 6.0, 0.0]})
    assert info["camera"] == "cam1" and info["pairs"] == 0 and obs["task"][0] == 1.0
    total = 0.0
    for i in range(400):
        obs, _, term, trunc, info = env.step([0, 3, 0, 4][(i // 10) % 4])
        total += info["reward_terms"]["pair"]
        if term or trunc:
            break
    assert info["pairs"] > 0 and total == pytest.approx(0.05 * info["pairs"])
    assert obs["raster"][5].max() == 255  # kept pairs drawn in the last channel


def test_caches_are_read_only():
    from coopmcl_env.envs.observations import static_channels

    env = LocalizeEnv(config=LASER_ONLY)
    layers = static_channels(env.observation_type.context, 64)
    assert not layers.flags.writeable
    with pytest.raises(ValueError):
        layers[0, 0, 0] = 1


def test_given_camera_models_must_implement_the_protocol():
    with pytest.raises(ValueError, match="CameraModel"):
        LocalizeEnv(config={"filter": {"laser_model": "likelihood_field"}}, camera_models={"cam1": 1, "cam2": 2})


def test_map_without_scenario_gets_cameras_placed(tmp_path):
    src = Path(BUILTIN_MAPS["office"])
    for f in ("office.yaml", "office.pgm"):
        shutil.copy(src.parent / f, tmp_path / f)
    env = LocalizeEnv(config={"map": str(tmp_path / "office.yaml"), **LASER_ONLY})
    assert len(env.camera_ids) == 2 and "auto" in env.scenario.name


def test_overlay_config_sets_nested_keys_over_a_copy():
    from coopmcl_env.envs.config import overlay_config

    base = {"map": "office", "action": {"type": "discrete", "linear_speed": 0.3}}
    out = overlay_config(base, {"action": {"type": "goal"}, "observation": {"type": "hypotheses"}})
    assert out == {"map": "office", "action": {"type": "goal", "linear_speed": 0.3},
                   "observation": {"type": "hypotheses"}}
    assert base["action"]["type"] == "discrete"  # the base is not changed
    out["action"]["linear_speed"] = 0.1
    assert base["action"]["linear_speed"] == 0.3  # nor shared
    assert overlay_config(None, None) == {} and overlay_config(base, None) == base
