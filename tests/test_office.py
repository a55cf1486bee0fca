"""The built-in office: its map, its places and path, its cameras, people and occluder — the floor
the paper's experiments run on."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest

from coopmcl_env.world.appearance import DEFAULT_ROBOT
from coopmcl_env.world.office import (
    OFFICE_MAP_PATH,
    OFFICE_SCENARIO_PATH,
    build_office_grid,
    office_rectangles,
    write_office,
)
from coopmcl_env.world.scenario import ROBOT_RADIUS, load_scenario, scenario_for_map
from filters.maps import OccupancyGrid, load_map
from filters.visibility import visible_floor_mask

SPEED = 0.3


@pytest.fixture(scope="module")
def office():
    return load_scenario(OFFICE_SCENARIO_PATH)


def _distance_to_blocked_squares(grid: OccupancyGrid, points: np.ndarray) -> np.ndarray:
    """Exact distance from each point to the nearest blocked cell (as a square), brute force over
    the blocked cells near the points."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    rows, cols = np.nonzero(grid.blocked)
    lo = grid.cell_to_world(np.stack([rows, cols], axis=1)) - grid.resolution / 2
    near = np.all((lo > points.min(axis=0) - 2.0) & (lo < points.max(axis=0) + 2.0), axis=1)
    lo = lo[near]
    hi = lo + grid.resolution
    gap = np.maximum(np.maximum(lo[None] - points[:, None], points[:, None] - hi[None]), 0.0)
    return np.hypot(gap[..., 0], gap[..., 1]).min(axis=1)


def _along(waypoints: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step`` metres along the polyline, and their arc length."""
    pieces = []
    for p, q in itertools.pairwise(waypoints):
        n = max(2, math.ceil(np.hypot(*(q - p)) / step) + 1)
        pieces.append(p + np.linspace(0.0, 1.0, n)[:, None] * (q - p))
    points = np.concatenate(pieces)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    return points, arc


def _scan(grid: OccupancyGrid, pose, max_range: float = 8.0, beams: int = 181) -> np.ndarray:
    """A brute-force 180° laser scan (0.01 m steps) on the map."""
    angles = pose[2] + np.linspace(-math.pi / 2, math.pi / 2, beams)
    steps = np.arange(1, int(max_range / 0.01) + 1) * 0.01
    xs = pose[0] + np.cos(angles)[:, None] * steps
    ys = pose[1] + np.sin(angles)[:, None] * steps
    hit = grid.is_blocked(np.stack([xs, ys], axis=-1))
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), steps.size - 1)
    return steps[first]


# ---------------------------------------------------------------------- the map
def test_shipped_map_is_what_the_generator_writes(tmp_path):
    map_path, scenario_path = write_office(tmp_path)
    assert (tmp_path / "office.pgm").read_bytes() == OFFICE_MAP_PATH.with_suffix(".pgm").read_bytes()
    assert map_path.read_text() == OFFICE_MAP_PATH.read_text()
    assert scenario_path.read_text() == OFFICE_SCENARIO_PATH.read_text()
    assert np.array_equal(load_map(OFFICE_MAP_PATH).data, build_office_grid().data)


def test_office_has_the_intended_size_and_a_closed_boundary():
    grid = load_map(OFFICE_MAP_PATH)
    assert grid.resolution == 0.05 and grid.origin == (0.0, 0.0)
    assert grid.shape == (240, 500) and (grid.width_m, grid.height_m) == (25.0, 12.0)
    border = np.concatenate([grid.blocked[0], grid.blocked[-1], grid.blocked[:, 0], grid.blocked[:, -1]])
    assert border.all()
    assert not grid.unknown.any()
    free_share = grid.free.mean()
    assert 0.80 < free_share < 0.95, free_share
    assert 5_000 < int(grid.occupied.sum()) < 15_000


def test_walls_are_thin_and_doorways_let_the_robot_into_every_room(office):
    grid = office.grid
    for x0, y0, x1, y1 in office_rectangles():
        assert min(x1 - x0, y1 - y0) <= 0.15 + 1e-9 or (x1 - x0) * (y1 - y0) < 2.0  # walls, or small furniture
    # the robot's centre may go where the clearance exceeds its radius; all rooms must connect
    drivable = (grid.distance >= ROBOT_RADIUS + math.sqrt(2) * grid.resolution).astype(np.uint8)
    _, labels = cv2.connectedComponents(drivable, connectivity=4)
    start = grid.world_to_cell(office.places["A"][:2])
    home = labels[start[0], start[1]]
    room_centres = [(2.2 + 4.2 * k, y) for k in range(4) for y in (2.5, 9.5)] + [(20.0, 6.0), (23.5, 10.5)]
    for xy in room_centres:
        r, c = grid.world_to_cell(xy)
        assert labels[r, c] == home, f"{xy} is not reachable from A"


def test_corridor_block_is_symmetric_under_a_half_turn_except_the_cabinet():
    """What makes laser-only localization ambiguous: the block looks the same from a pose and its
    half-turned twin."""
    grid = build_office_grid()
    block = grid.blocked[3:237, 3:337]  # inside the outer walls, west of the hall wall
    differs = block != block[::-1, ::-1]
    rows, cols = np.nonzero(differs)
    xy = grid.cell_to_world(np.stack([rows + 3, cols + 3], axis=1))
    cabinet = (xy[:, 0] > 0.9) & (xy[:, 0] < 2.7) & (xy[:, 1] > 11.15)
    twin = (xy[:, 0] > 17.0 - 2.7) & (xy[:, 0] < 17.0 - 0.9) & (xy[:, 1] < 12.0 - 11.15)
    assert np.all(cabinet | twin)


def test_laser_cannot_tell_the_first_20_seconds_from_their_twin(office):
    """Along A→B for 20 s the brute-force scans equal those of the half-turned twin pose; by the
    end of the corridor they differ (the hall door) — the ambiguity is real but temporary."""
    grid = office.grid
    ax, ay, _ = office.places["A"]
    for t in np.arange(0.0, 20.5, 2.5):
        pose = (ax + SPEED * t, ay, 0.0)
        twin = (17.0 - pose[0], 12.0 - pose[1], math.pi)
        assert np.allclose(_scan(grid, pose), _scan(grid, twin), atol=0.021), t
    late = (13.0, ay, 0.0)
    assert np.abs(_scan(grid, late) - _scan(grid, (17.0 - 13.0, 12.0 - ay, math.pi))).max() > 1.0


# ---------------------------------------------------------------------- places and the path
def test_places_have_clearance(office):
    assert set(office.places) >= {"A", "B", "C"}
    xy = np.array([p[:2] for p in office.places.values()])
    assert np.all(_distance_to_blocked_squares(office.grid, xy) >= 0.6)


def test_paper_path_is_drivable_and_takes_40_to_60_seconds(office):
    assert office.paths["paper"] == ("A", "B", "C")
    points, arc = _along(office.path_points("paper"), 0.01)
    assert np.all(_distance_to_blocked_squares(office.grid, points) >= ROBOT_RADIUS)
    assert 40.0 <= arc[-1] / SPEED <= 60.0


def test_camera1_view_is_entered_about_15_s_after_a(office):
    points, arc = _along(office.path_points("paper"), 0.01)
    mask = office.visible_masks["cam1"]
    rc = office.grid.world_to_cell(points)
    inside = mask[rc[:, 0], rc[:, 1]]
    assert inside.any()
    entry_s = arc[inside.argmax()] / SPEED
    assert abs(entry_s - 15.0) <= 4.0, entry_s
    b = office.grid.world_to_cell(office.places["B"][:2])
    assert mask[b[0], b[1]], "camera 1 is near B: B lies in its view"


# ---------------------------------------------------------------------- cameras
def test_two_cameras_with_the_specified_mounts_and_intrinsics(office):
    assert [c.id for c in office.cameras] == ["cam1", "cam2"]
    for camera in office.cameras:
        assert 2.6 <= camera.position[2] <= 2.9
        assert math.radians(35) <= camera.pitch <= math.radians(50)
        k = camera.intrinsics
        assert (k.width, k.height, k.f, k.dx, k.dy, k.ncx, k.nfx, k.sx) == (320, 240, 3.0, 0.01, 0.01, 320, 320, 1.0)
        assert k.kappa1 == pytest.approx(5e-3) and abs(k.cx - 160) < 5 and abs(k.cy - 120) < 5
        assert (camera.rate_hz, camera.latency_s) == (10.0, 0.1)
        # mounted on a wall: a blocked cell within 0.1 m of its floor position
        assert _distance_to_blocked_squares(office.grid, camera.position[:2])[0] <= 0.1
    assert office.cameras[0].intrinsics != office.cameras[1].intrinsics


def test_camera_views_are_disjoint_non_empty_and_cover_the_path(office):
    masks = office.visible_masks
    points, _ = _along(office.path_points("paper"), 0.01)
    rc = office.grid.world_to_cell(points)
    for camera_id, mask in masks.items():
        area = mask.sum() * office.grid.resolution**2
        assert 3.0 <= area <= 30.0, (camera_id, area)
        assert mask[rc[:, 0], rc[:, 1]].any(), camera_id
        assert not mask.flags.writeable
    assert not np.any(masks["cam1"] & masks["cam2"])


def test_each_camera_sees_the_robots_marker_somewhere_on_the_path(office):
    """Positive information needs the marker (on top of the robot) in view, not just the floor."""
    points, arc = _along(office.path_points("paper"), 0.01)
    rc = office.grid.world_to_cell(points)
    for camera in office.cameras:
        at_marker = visible_floor_mask(camera.camera(), office.grid, height=DEFAULT_ROBOT.marker_height)
        seen = at_marker[rc[:, 0], rc[:, 1]]
        assert seen.sum() * 0.01 >= 0.5, camera.id  # at least half a metre of the path
    cam1 = visible_floor_mask(office.camera("cam1"), office.grid, height=DEFAULT_ROBOT.marker_height)
    entry_s = arc[cam1[rc[:, 0], rc[:, 1]].argmax()] / SPEED
    assert abs(entry_s - 15.0) <= 4.0, entry_s


# ---------------------------------------------------------------------- people and the occluder
def test_walkers_stay_in_free_space_and_off_the_robots_path(office):
    assert 2 <= len(office.people) <= 3
    path = office.path_points("paper")
    path_points, _ = _along(path, 0.02)
    for person in office.people:
        route = np.array(person.route + ((person.route[0],) if person.mode == "loop" else ()))
        points, _ = _along(route, 0.02)
        assert np.all(_distance_to_blocked_squares(office.grid, points) >= person.radius)
        gaps = np.hypot(*(points[:, None] - path_points[None]).transpose(2, 0, 1))
        assert gaps.min() >= ROBOT_RADIUS + person.radius + 0.05


def _hidden_by(person_xy, radius, height, camera_xyz, floor_xy):
    """Floor points whose ray to the camera passes through the person's upright cylinder."""
    c = np.asarray(camera_xyz)
    d = floor_xy - c[:2]
    t = np.clip(((np.asarray(person_xy) - c[:2]) @ d.T) / np.einsum("ij,ij->i", d, d), 0.0, 1.0)
    closest = c[:2] + t[:, None] * d
    ray_height = c[2] * (1.0 - t)
    return (np.hypot(*(closest - person_xy).T) < radius) & (ray_height < height)


def test_occluder_stands_in_camera1s_view_and_hides_part_of_it(office):
    (occluder,) = office.occluders
    assert occluder.camera == "cam1"
    grid, mask = office.grid, office.visible_masks["cam1"]
    r, c = grid.world_to_cell(occluder.position)
    assert mask[r, c]
    rows, cols = np.nonzero(mask)
    floor = grid.cell_to_world(np.stack([rows, cols], axis=1))
    camera_xyz = office.camera_mount("cam1").position
    share = _hidden_by(occluder.position, occluder.radius, occluder.height, camera_xyz, floor).mean()
    assert 0.02 < share < 0.5, share  # partly, not wholly
    at_b = np.array([office.places["B"][:2]])
    b_hidden = _hidden_by(occluder.position, occluder.radius, occluder.height, camera_xyz, at_b)
    assert not b_hidden[0], "the robot at B stays visible to camera 1"
    path_points, _ = _along(office.path_points("paper"), 0.02)
    assert np.hypot(*(path_points - occluder.position).T).min() >= ROBOT_RADIUS + occluder.radius + 0.05
    person = occluder.as_person()
    assert person.speed == 0.0 and person.route == (occluder.position,)


def test_scenario_for_the_office_map_is_the_shipped_scenario(office):
    assert scenario_for_map(OFFICE_MAP_PATH, seed=123) == office
