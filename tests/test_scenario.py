"""Scenario files: the round trip, automatic scenarios for maps that have none, and bad input."""

from __future__ import annotations

import copy
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from coopmcl_env.world.appearance import DEFAULT_ROBOT
from coopmcl_env.world.camera import CameraSpec
from coopmcl_env.world.office import OFFICE_DIR, OFFICE_SCENARIO_PATH
from coopmcl_env.world.scenario import (
    ROBOT_RADIUS,
    VIEW_MARGIN,
    ScenarioError,
    _straight_reach,
    default_intrinsics,
    is_drivable,
    load_scenario,
    marker_view_core,
    place_cameras,
    route_into,
    save_scenario,
    scenario_for_map,
    scenario_path_for_map,
)
from filters.maps import OccupancyGrid
from filters.visibility import visible_floor_mask

MAPS = Path(__file__).resolve().parents[1] / "coopmcl_env" / "data" / "maps"
REAL_MAPS = {
    "lse-arena": MAPS / "lse-arena" / "lse_arena.yaml",
    "willow-garage-office": MAPS / "willow-garage-office" / "willow-2010-02-18-0.10.yaml",
    "nav2-turtlebot3-world": MAPS / "nav2-turtlebot3-world" / "turtlebot3_world.yaml",
}
#: Maps large enough that a camera can be placed out of the path's reach (it was, on both).
BIG_MAPS = {
    "nav2-depot": MAPS / "nav2-depot" / "depot.yaml",
    "nav2-warehouse": MAPS / "nav2-warehouse" / "warehouse.yaml",
}
#: Maps of rooms and doors where no straight leg joins the two cameras' views: the path turns
#: corners into camera 2's (its view was off the path, and camera 2 never self-calibrated).
ROOM_MAPS = {
    "intel-lab": MAPS / "intel-lab" / "intel-lab.yaml",
    "procedural-office-4": "procedural-office-4",
}


# ---------------------------------------------------------------------- round trip
def test_office_scenario_round_trip(tmp_path):
    office = load_scenario(OFFICE_SCENARIO_PATH)
    saved = save_scenario(office, tmp_path / "elsewhere" / "copy.scenario.yaml")
    back = load_scenario(saved)
    assert back == office
    assert back.map_path == office.map_path  # the relative map reference was rewritten
    assert yaml.safe_load(saved.read_text())["map"].endswith("office/office.yaml")
    # writing what was read gives the same file again
    assert save_scenario(back, tmp_path / "elsewhere" / "again.scenario.yaml").read_text() == saved.read_text()


def test_office_scenario_content():
    office = load_scenario(OFFICE_SCENARIO_PATH)
    assert office.places["A"] == (2.0, 6.0, 0.0)
    assert office.path_points("paper").shape == (3, 2)
    assert office.camera("cam1").intrinsics.cx == 162.3
    with pytest.raises(KeyError, match="cam9"):
        office.camera("cam9")
    with pytest.raises(KeyError, match="nowhere"):
        office.path_points("nowhere")


def test_paths_may_list_inline_waypoints(tmp_path):
    document = _office_document()
    document["paths"]["detour"] = ["A", [5.0, 6.3], "B"]
    back = load_scenario(_write(tmp_path, document))
    assert back.paths["detour"] == ("A", (5.0, 6.3), "B")
    assert np.array_equal(back.path_points("detour"), [[2.0, 6.0], [5.0, 6.3], [8.0, 6.0]])


# ---------------------------------------------------------------------- automatic scenarios
@pytest.fixture(scope="module")
def auto_scenarios():
    return {(name, seed): scenario_for_map(path, seed) for name, path in REAL_MAPS.items() for seed in (0, 1)}


@pytest.mark.parametrize("name", sorted(REAL_MAPS))
def test_auto_cameras_see_free_floor_without_overlap(auto_scenarios, name):
    for seed in (0, 1):
        scenario = auto_scenarios[(name, seed)]
        grid = scenario.grid
        assert 1 <= len(scenario.cameras) <= 2
        assert [c.id for c in scenario.cameras] == [f"cam{k + 1}" for k in range(len(scenario.cameras))]
        for camera in scenario.cameras:
            assert 2.5 <= camera.position[2] <= 3.0
            assert 0.0 < camera.pitch < math.pi / 2
            # on a wall: the floor position is free and a blocked cell is next to it
            assert not grid.is_blocked(np.asarray(camera.position[:2]))
            assert grid.clearance(np.asarray(camera.position[:2])) <= 1.5 * grid.resolution
            mask = scenario.visible_masks[camera.id]
            assert mask.sum() * grid.resolution**2 >= 1.0
            assert np.all(grid.free[mask])
        if len(scenario.cameras) == 2:
            assert not np.any(scenario.visible_masks["cam1"] & scenario.visible_masks["cam2"])


@pytest.mark.parametrize("name", sorted(REAL_MAPS))
def test_auto_places_are_free_and_the_path_is_drivable(auto_scenarios, name):
    for seed in (0, 1):
        scenario = auto_scenarios[(name, seed)]
        grid = scenario.grid
        xy = np.array([scenario.places[k][:2] for k in "ABC"])
        assert not grid.is_blocked(xy).any()
        assert np.all(grid.clearance(xy) >= ROBOT_RADIUS + math.sqrt(2) * grid.resolution)
        assert is_drivable(grid, scenario.path_points("paper"))
        b = grid.world_to_cell(xy[1])
        assert scenario.visible_masks["cam1"][b[0], b[1]], "B lies in camera 1's view, as in the paper"


@pytest.mark.parametrize("name", sorted(REAL_MAPS))
def test_auto_scenarios_are_deterministic_per_seed_and_differ_between_seeds(auto_scenarios, name):
    again = scenario_for_map(REAL_MAPS[name], 0)
    assert again == auto_scenarios[(name, 0)]
    assert auto_scenarios[(name, 0)].cameras != auto_scenarios[(name, 1)].cameras


@pytest.mark.parametrize("name", sorted(BIG_MAPS) + sorted(ROOM_MAPS))
def test_auto_path_meets_each_camera_where_it_sees_the_marker(name):
    """The robot finds a camera it calibrates only by driving the path A → B → C: on a big map,
    B lies in camera 1's and C in camera 2's view *of the marker*, well inside (the depot's
    camera 2 was 20 m from the path, the warehouse's B beyond camera 1's view of the marker);
    among rooms, B → C turns the corners on the way (the intel lab's camera 2 was off the path)."""
    from coopmcl_env.assets import map_path

    for seed in (0, 1):
        scenario = scenario_for_map(map_path(BIG_MAPS.get(name) or ROOM_MAPS[name]), seed)
        grid = scenario.grid
        assert [c.id for c in scenario.cameras] == ["cam1", "cam2"]
        for place, camera_id in (("B", "cam1"), ("C", "cam2")):
            core = marker_view_core(scenario.camera(camera_id), grid)
            row, col = grid.world_to_cell(np.asarray(scenario.places[place][:2]))
            assert core[row, col], f"{name} seed {seed}: {place} outside the core of {camera_id}'s view"
        assert is_drivable(grid, scenario.path_points("paper"))


def _room(width_m: float, height_m: float, resolution: float = 0.05, walls: tuple = ()) -> OccupancyGrid:
    """An empty walled room; ``walls``: extra (x0, y0, x1, y1) blocked boxes in metres."""
    rows, cols = round(height_m / resolution), round(width_m / resolution)
    data = np.zeros((rows, cols), dtype=np.int8)
    data[[0, -1], :] = 100
    data[:, [0, -1]] = 100
    for x0, y0, x1, y1 in walls:
        data[round(y0 / resolution) : round(y1 / resolution), round(x0 / resolution) : round(x1 / resolution)] = 100
    return OccupancyGrid(data=data, resolution=resolution, name="room")


def test_marker_view_core_lies_inside_the_view_of_the_marker_with_a_margin():
    grid = _room(12.0, 8.0)
    spec = CameraSpec(
        id="cam", position=(0.1, 4.0, 2.8), yaw=0.0, pitch=math.radians(40.0), roll=0.0,
        intrinsics=default_intrinsics(),
    )  # fmt: skip
    camera = spec.camera()
    floor = visible_floor_mask(camera, grid)
    marker = visible_floor_mask(camera, grid, DEFAULT_ROBOT.marker_height)
    core = marker_view_core(camera, grid)
    x_of = lambda mask: grid.cell_to_world(np.argwhere(mask))[:, 0]  # noqa: E731
    # the view of the marker ends short of the floor view's far side: what the old places missed
    assert x_of(marker).max() < x_of(floor).max() - 0.3
    assert core.any() and not np.any(core & ~marker)
    # every core cell is VIEW_MARGIN from every cell outside the view of the marker
    outside = grid.cell_to_world(np.argwhere(~marker))
    inside = grid.cell_to_world(np.argwhere(core))[::7]
    gap = np.min(np.hypot(*(inside[:, None, :] - outside[None, ::3, :]).transpose(2, 0, 1)), axis=1)
    assert gap.min() >= VIEW_MARGIN - grid.resolution
    # a view narrower than the margin keeps its deepest cells rather than none
    narrow = marker_view_core(camera, grid, margin=50.0)
    assert narrow.any() and not np.any(narrow & ~marker)


def test_straight_reach_needs_one_drivable_leg_of_the_right_length():
    here = np.array([[2.0, 2.0]])
    open_floor = _room(16.0, 4.0)
    assert _straight_reach(open_floor, here, np.array([[6.0, 2.0]]))
    assert not _straight_reach(open_floor, here, np.array([[2.5, 2.0]]))  # too short a leg
    assert not _straight_reach(open_floor, here, np.array([[14.0, 2.0]]))  # beyond 10 m
    assert _straight_reach(open_floor, here, np.array([[14.0, 2.0], [9.0, 2.5]]))  # one target is enough
    walled = _room(16.0, 4.0, walls=((4.0, 0.0, 4.2, 4.0),))
    assert not _straight_reach(walled, here, np.array([[6.0, 2.0]]))  # a wall between
    assert not _straight_reach(open_floor, np.zeros((0, 2)), np.array([[6.0, 2.0]]))


def test_route_into_turns_the_corners_no_straight_leg_can():
    """Two rooms joined by a 1 m door at the top of the wall between them: the way from the
    left room into the right one's far half is drivable, ends there and bends at the door."""
    grid = _room(12.0, 6.0, walls=((5.9, 0.0, 6.1, 4.5),))
    target = np.zeros(grid.shape, dtype=bool)
    target[:, round(9.0 / grid.resolution) :] = True
    start = np.array([2.0, 1.0])
    route = route_into(grid, start, target)
    assert route is not None
    assert np.allclose(route[0], start)
    end = grid.world_to_cell(route[-1])
    assert target[end[0], end[1]]
    assert is_drivable(grid, route)
    assert not is_drivable(grid, route[[0, -1]]), "the wall blocks the straight line"
    assert 3 <= len(route) <= 6, "pulled taut: a corner or two at the door, not a cell staircase"
    assert np.any(route[1:-1, 1] > 4.5), "through the door"
    length = float(np.sum(np.hypot(*np.diff(route, axis=0).T)))
    assert length < 1.2 * (np.hypot(6.0 - 2.0, 5.2 - 1.0) + np.hypot(9.0 - 6.0, 5.2 - 1.0)), "near the shortest way"


def test_route_into_says_none_when_there_is_no_way():
    closed = _room(12.0, 6.0, walls=((5.9, 0.0, 6.1, 6.0),))
    target = np.zeros(closed.shape, dtype=bool)
    target[:, round(9.0 / closed.resolution) :] = True
    assert route_into(closed, np.array([2.0, 1.0]), target) is None
    assert route_into(closed, np.array([6.0, 3.0]), target) is None, "a start in the wall"
    door_too_narrow = _room(12.0, 6.0, walls=((5.9, 0.0, 6.1, 5.6),))
    assert route_into(door_too_narrow, np.array([2.0, 1.0]), target) is None, "0.4 m door, 0.5 m robot"


def test_placed_cameras_are_within_a_straight_drive_of_each_other():
    """A long hall: the largest disjoint view is often at the far end, out of the path's reach;
    camera 2 must be one 1.5–10 m drive from camera 1's view of the marker."""
    from coopmcl_env.world.scenario import _place_cells

    grid = _room(40.0, 5.0)
    for seed in range(3):
        cams = place_cameras(grid, np.random.default_rng(seed))
        assert len(cams) == 2
        cells = [_place_cells(grid, marker_view_core(c.camera(), grid) & grid.free) for c in cams]
        assert _straight_reach(grid, cells[0], cells[1]), f"seed {seed}"


@pytest.mark.parametrize("name", sorted(REAL_MAPS))
def test_auto_scenario_round_trip(auto_scenarios, name, tmp_path):
    scenario = auto_scenarios[(name, 1)]
    assert load_scenario(save_scenario(scenario, tmp_path / "auto.scenario.yaml")) == scenario


def test_a_map_with_its_own_scenario_file_uses_it(tmp_path):
    for suffix in (".yaml", ".pgm"):
        shutil.copy(REAL_MAPS["lse-arena"].with_suffix(suffix), tmp_path)
    map_path = tmp_path / "lse_arena.yaml"
    generated = scenario_for_map(map_path, seed=5)
    own = scenario_path_for_map(map_path)
    assert own == tmp_path / "lse_arena.scenario.yaml"
    save_scenario(generated, own)
    assert scenario_for_map(map_path, seed=99) == generated  # the file wins; the seed is ignored


# ---------------------------------------------------------------------- bad input
def _office_document() -> dict:
    document = yaml.safe_load(OFFICE_SCENARIO_PATH.read_text())
    document["map"] = str(OFFICE_DIR / "office.yaml")
    return document


def _write(tmp_path: Path, document) -> Path:
    path = tmp_path / "bad.scenario.yaml"
    path.write_text(document if isinstance(document, str) else yaml.safe_dump(document, sort_keys=False))
    return path


def _set(document: dict, dotted: str, value) -> dict:
    document = copy.deepcopy(document)
    *parents, last = dotted.split(".")
    node = document
    for key in parents:
        node = node[int(key)] if isinstance(node, list) else node[key]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return document


def _drop(document: dict, dotted: str) -> dict:
    document = copy.deepcopy(document)
    *parents, last = dotted.split(".")
    node = document
    for key in parents:
        node = node[int(key)] if isinstance(node, list) else node[key]
    del node[last]
    return document


BAD_CASES = {
    "unknown top-level key": (lambda d: _set(d, "camras", []), "'camras'"),
    "unknown camera key": (lambda d: _set(d, "cameras.0.fov", 60), "'cameras[0].fov'"),
    "unknown intrinsics key": (lambda d: _set(d, "cameras.1.intrinsics.k2", 0.0), "'cameras[1].intrinsics.k2'"),
    "unknown place key": (lambda d: _set(d, "places.A.z", 0.0), "'places.A.z'"),
    "unknown person key": (lambda d: _set(d, "people.0.name", "bob"), "'people[0].name'"),
    "missing places": (lambda d: _drop(d, "places"), "'places'"),
    "missing camera yaw": (lambda d: _drop(d, "cameras.0.yaw_deg"), "'cameras[0].yaw_deg'"),
    "unknown place in a path": (lambda d: _set(d, "paths.paper", ["A", "Q", "C"]), "'paths.paper[1]'"),
    "path of one place": (lambda d: _set(d, "paths.paper", ["A"]), "'paths.paper'"),
    "place in a wall": (lambda d: _set(d, "places.B", {"x": 8.0, "y": 7.05, "theta_deg": 0}), "'places.B'"),
    "place outside the map": (lambda d: _set(d, "places.C", {"x": 30.0, "y": 6.0}), "'places.C'"),
    "waypoint in a wall": (lambda d: _set(d, "paths.paper", ["A", [8.0, 4.95], "C"]), "'paths.paper[1]'"),
    "camera sees no floor": (lambda d: _set(d, "cameras.0.pitch_deg", -30.0), "'cameras[0]'"),
    "camera outside the map": (lambda d: _set(d, "cameras.0.position", [40.0, 6.9, 2.8]), "'cameras[0].position'"),
    "camera below the floor": (lambda d: _set(d, "cameras.0.position", [6.15, 6.98, -1.0]), "'cameras[0].position'"),
    "malformed yaw": (lambda d: _set(d, "cameras.0.yaw_deg", "east"), "'cameras[0].yaw_deg'"),
    "boolean as a number": (lambda d: _set(d, "places.A.x", True), "'places.A.x'"),
    "infinite number": (lambda d: _set(d, "places.A.y", float("inf")), "'places.A.y'"),
    "position of two numbers": (lambda d: _set(d, "cameras.1.position", [1.0, 2.0]), "'cameras[1].position'"),
    "zero frame rate": (lambda d: _set(d, "cameras.0.rate_hz", 0), "'cameras[0].rate_hz'"),
    "negative latency": (lambda d: _set(d, "cameras.0.latency_s", -0.1), "'cameras[0].latency_s'"),
    "negative focal length": (lambda d: _set(d, "cameras.0.intrinsics.f", -3.0), "'cameras[0].intrinsics'"),
    "fractional image width": (lambda d: _set(d, "cameras.0.intrinsics.width", 320.5), "'cameras[0].intrinsics.width'"),
    "duplicate camera id": (lambda d: _set(d, "cameras.1.id", "cam1"), "'cameras[1].id'"),
    "person waypoint in a wall": (
        lambda d: _set(d, "people.0.route", [[0.8, 5.4], [8.0, 7.05]]),
        "'people[0].route[1]'",
    ),
    "person route through a wall": (
        lambda d: _set(d, "people.0.route", [[0.8, 5.4], [2.2, 2.5]]),
        "'people[0].route'",
    ),
    "negative speed": (lambda d: _set(d, "people.0.speed", -1.0), "'people[0].speed'"),
    "unknown walking mode": (lambda d: _set(d, "people.0.mode", "random"), "'people[0].mode'"),
    "bad colour": (lambda d: _set(d, "people.1.colour", [300, 0, 0]), "'people[1].colour'"),
    "marker-coloured shirt": (lambda d: _set(d, "people.1.colour", [255, 0, 255]), "'people[1]'"),
    "occluder of an unknown camera": (lambda d: _set(d, "occluders.0.camera", "cam7"), "'occluders[0].camera'"),
    "occluder outside its camera's view": (
        lambda d: _set(d, "occluders.0.position", [2.0, 6.0]),
        "'occluders[0].position'",
    ),
    "cameras not a list": (lambda d: _set(d, "cameras", {"id": "cam1"}), "'cameras'"),
    "map that does not exist": (lambda d: _set(d, "map", "no-such-map.yaml"), "'map'"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_scenario_input_names_the_file_and_the_field(tmp_path, case):
    mutate, field = BAD_CASES[case]
    path = _write(tmp_path, mutate(_office_document()))
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    message = str(error.value)
    assert str(path) in message and field in message, message


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("map: [unclosed\n", "not valid YAML"),
        ("- just\n- a list\n", "must be a mapping"),
        ("places: {A: {x: 1, y: 1}}\n", "'map' is missing"),
    ],
)
def test_unreadable_scenario_files(tmp_path, text, needle):
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError, match=needle) as error:
        load_scenario(path)
    assert str(path) in str(error.value)


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "absent.scenario.yaml")


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(ROOM_MAPS))
def test_the_robot_self_calibrates_camera_2_along_a_path_that_turns_corners(name):
    """Camera 2 of these maps is met only on the routed way from B: the robot's own zig-zag
    now collects its 200 pairs and calibrates it to within a few centimetres on the floor."""
    from coopmcl_env.assets import map_path
    from coopmcl_env.calibration_runs import self_calibrate

    scenario = scenario_for_map(map_path(ROOM_MAPS[name]), 0)
    assert len(scenario.paths["paper"]) > 3, "the path has waypoints between B and C"
    _, report = self_calibrate(scenario, "cam2", 0, "geometric")
    assert report["pairs"] >= 200
    assert report["floor_rms_m"] < 0.05, report
