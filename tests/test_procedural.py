"""The learning curricula: procedurally generated offices and the map curriculum wrapper."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import coopmcl_env  # noqa: F401  (registers the ids)
from coopmcl_env.assets import map_path
from coopmcl_env.world.office import build_office_grid, rasterise
from coopmcl_env.world.procedural_office import (
    GENERATOR_VERSION,
    INNER_WALL,
    OUTER_WALL,
    RESOLUTION,
    ROBOT_CLEARANCE,
    TWIN_SHAPE,
    generate_office,
    office_plan,
    procedural_map_path,
)
from coopmcl_env.wrappers import TWINS_CURRICULUM_MAPS, MapCurriculum
from filters.maps import load_map
from filters.raycast import cast_rays

LASER_ONLY = "coopmcl_env:CoopMCL-Localize-LaserOnly-v0"


# ---------------------------------------------------------------------- the generator
def test_the_same_seed_gives_the_same_office_and_seeds_differ():
    a, b = generate_office(4), generate_office(4)
    assert np.array_equal(a.data, b.data)
    shapes = {generate_office(s).data.tobytes() for s in range(10)}
    assert len(shapes) == 10


@pytest.mark.parametrize("seed", range(0, 40, 3))
def test_every_office_is_one_drivable_floor_with_rooms_off_a_corridor(seed):
    import cv2

    grid = generate_office(seed)
    drivable = (grid.distance >= ROBOT_CLEARANCE).astype(np.uint8)
    n_labels, _ = cv2.connectedComponents(drivable, connectivity=8)
    assert n_labels == 2, "the robot can reach every room"
    # The floor is an office, not an open hall: closing its doors (at most 1.2 m wide) splits it
    # into rooms and the corridor.
    rooms, _ = cv2.connectedComponents(grid.free.astype(np.uint8) * (grid.distance >= 0.65).astype(np.uint8))
    assert rooms - 1 >= 6
    assert 8.0 <= grid.width_m <= 26.0 and 8.0 <= grid.height_m <= 13.0
    assert 0.5 <= grid.free.mean() <= 0.95


def test_half_of_the_sides_repeat_one_room_width():
    twins = sides = 0
    for seed in range(40):
        plan = office_plan(np.random.default_rng([GENERATOR_VERSION, seed]))
        for widths in plan.room_widths:
            sides += 1
            twins += bool(np.ptp(widths[:-1]) < 1e-9)  # the last room fills the side
    assert 0.3 <= twins / sides <= 0.7


@pytest.mark.parametrize("seed", range(6))
def test_a_twins_office_is_one_room_repeated_that_the_laser_cannot_tell_apart(seed):
    """procedural-office-twins-<seed>: each side's rooms (but its last) share one width, door and
    furniture, so a scan taken 1 m inside the south side's first room is the scan at the same
    place in its second."""

    def first_two_rooms_scans(shape):
        plan = office_plan(np.random.default_rng([GENERATOR_VERSION, seed]), shape)
        grid = rasterise(plan.rects, plan.width, plan.height, RESOLUTION, "t")
        w = plan.room_widths[0][0]
        angles = np.linspace(-np.pi, np.pi, 180, endpoint=False)
        scans = []
        for room in (0, 1):
            x = OUTER_WALL + room * (w + INNER_WALL) + 0.5 * w
            scans.append(cast_rays(grid.blocked, grid.resolution, grid.origin[:2], x, OUTER_WALL + 1.0, angles, 8.0))
        return plan, scans

    plan, (a, b) = first_two_rooms_scans(TWIN_SHAPE)
    for widths in plan.room_widths:
        assert np.ptp(widths[:-1]) == 0.0, "every side repeats one room"
    assert np.mean(np.abs(a - b) < 0.1) >= 0.9
    assert generate_office(seed, TWIN_SHAPE).data.tobytes() != generate_office(seed).data.tobytes()


def test_twins_offices_are_named_and_cached_like_the_others(tmp_path):
    path = procedural_map_path("procedural-office-twins-3", cache_dir=tmp_path)
    grid = load_map(path)
    assert np.array_equal(grid.data, generate_office(3, TWIN_SHAPE).data)
    assert path.stem == "procedural-office-twins-3"
    with pytest.raises(ValueError, match="procedural-office-twins-<seed>"):
        procedural_map_path("procedural-office-twin-3", cache_dir=tmp_path)


def test_the_twins_curriculum_names_the_office_and_twelve_twins_offices():
    assert TWINS_CURRICULUM_MAPS[0] == "office" and len(set(TWINS_CURRICULUM_MAPS)) == 13
    for name in TWINS_CURRICULUM_MAPS[1:]:
        seed = int(name.rsplit("-", 1)[1])
        assert np.array_equal(load_map(map_path(name)).data, generate_office(seed, TWIN_SHAPE).data)


def test_the_built_in_office_is_unchanged_by_the_shared_rasteriser():
    from coopmcl_env.assets import BUILTIN_MAPS

    assert np.array_equal(build_office_grid().data, load_map(BUILTIN_MAPS["office"]).data)


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_a_bad_seed_is_named(seed):
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        generate_office(seed)


def test_map_names_generate_map_server_files_once(tmp_path):
    path = procedural_map_path("procedural-office-5", cache_dir=tmp_path)
    assert path.is_file() and path.with_suffix(".pgm").is_file()
    assert np.array_equal(load_map(path).data, generate_office(5).data)
    stamp = path.stat().st_mtime_ns
    assert procedural_map_path("procedural-office-5", cache_dir=tmp_path) == path
    assert path.stat().st_mtime_ns == stamp, "a generated map is reused, not rewritten"
    with pytest.raises(ValueError, match="procedural-office-<seed>"):
        procedural_map_path("procedural-office-x", cache_dir=tmp_path)
    with pytest.raises(FileNotFoundError, match="nor a procedural office"):
        map_path("procedural-ofice-3")


@pytest.mark.parametrize("name", ["procedural-office-2", "procedural-office-twins-2"])
def test_an_env_runs_on_a_procedural_office(name):
    env = gym.make(LASER_ONLY, config={"map": name, "time_limit": 3.0})
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert env.unwrapped.scenario.grid.name == name
    assert info["sample_error_m"] > 0


# ---------------------------------------------------------------------- the curriculum
def _curriculum(maps=("office", "procedural-office-0", "procedural-office-1"), time_limit=2.0):
    return MapCurriculum(gym.make(LASER_ONLY, config={"time_limit": time_limit}), maps=list(maps))


def _rollout(env, seed, episodes=6):
    out = []
    env.reset(seed=seed)
    for _ in range(episodes):
        done = False
        while not done:
            _, reward, terminated, truncated, info = env.step(0)
            done = terminated or truncated
        out.append((info["map"], info["sample_error_m"], float(reward)))
        env.reset()
    return out


def test_episodes_visit_every_map_and_a_seeded_sequence_repeats():
    a = _rollout(_curriculum(), seed=3, episodes=12)
    assert {m for m, _, _ in a} == {"office", "procedural-office-0", "procedural-office-1"}
    assert a == _rollout(_curriculum(), seed=3, episodes=12)
    assert a != _rollout(_curriculum(), seed=4, episodes=12)


def test_the_curriculum_passes_gymnasium_env_checker_and_pickles():
    from gymnasium.utils.env_checker import check_env

    env = _curriculum()
    with pytest.warns(UserWarning, match="different from the unwrapped"):
        check_env(env, skip_render_check=True)
    env.reset(seed=1)
    env.step(0)
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(5):
        x, y = env.step(1), copy.step(1)
        assert np.array_equal(x[0]["raster"], y[0]["raster"]) and x[4]["map"] == y[4]["map"]


@pytest.mark.parametrize(
    ("maps", "message"),
    [
        ([], "non-empty list"),
        ("office", "non-empty list"),
        (["office", "office"], "each map once"),
        (["office", "no-such-map"], "no-such-map"),
    ],
)
def test_bad_curricula_are_named(maps, message):
    with pytest.raises((ValueError, FileNotFoundError), match=message):
        MapCurriculum(gym.make(LASER_ONLY), maps=maps)


def test_a_template_tied_to_one_map_is_refused():
    env = gym.make(LASER_ONLY, config={"start": {"pose": [2.0, 6.0, 0.0]}})
    with pytest.raises(ValueError, match="fixed start pose"):
        MapCurriculum(env, maps=["office", "procedural-office-0"])
