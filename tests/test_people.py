"""People: routes at their speed, loop and ping-pong, pauses, yielding, colours, bad input."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from coopmcl_env.world.people import MARKER_BGR, PALETTE_BGR, People, PersonSpec, is_marker_like
from filters.maps import OccupancyGrid, load_map

MAPS = Path(__file__).resolve().parents[1] / "coopmcl_env" / "data" / "maps"


def open_floor(size_m: float = 20.0, resolution: float = 0.1) -> OccupancyGrid:
    n = round(size_m / resolution)
    data = np.zeros((n, n), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return OccupancyGrid(data, resolution=resolution, name="open")


def walk(people: People, seconds: float, dt: float = 0.1, seed: int = 0, **robot) -> np.ndarray:
    """Positions after every step, shape (steps, P, 2)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(round(seconds / dt)):
        people.step(dt, rng, **robot)
        out.append(people.positions)
    return np.array(out)


# ---------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"route": []}, "route"),
        ({"route": [(1.0, 2.0, 3.0)]}, "route"),
        ({"route": (1.0, 2.0)}, "route"),
        ({"route": [(1.0, float("nan"))]}, "route"),
        ({"route": "here"}, "route"),
        ({"speed": -0.1}, "speed"),
        ({"speed": float("inf")}, "speed"),
        ({"radius": 0.0}, "radius"),
        ({"radius": "big"}, "radius"),
        ({"height": -1.75}, "height"),
        ({"mode": "bounce"}, "mode"),
        ({"start_offset": -1.0}, "start_offset"),
        ({"pause_s": float("nan")}, "pause_s"),
        ({"colour": (255, 0)}, "colour"),
        ({"colour": (256, 0, 0)}, "colour"),
        ({"colour": (1.5, 0, 0)}, "colour"),
        ({"colour": MARKER_BGR}, "colour"),
        ({"colour": (200, 40, 160)}, "colour"),  # purple
    ],
)
def test_invalid_person_spec_names_the_field(kwargs: dict, field: str) -> None:
    spec = {"route": [(1.0, 1.0), (3.0, 1.0)], **kwargs}
    with pytest.raises(ValueError, match=field):
        PersonSpec(**spec)


def test_errors_in_a_list_name_the_person_index() -> None:
    grid = open_floor()
    good = {"route": [(2.0, 2.0), (5.0, 2.0)]}
    with pytest.raises(ValueError, match=r"people\[1\]\.speed"):
        People([good, {"route": [(3.0, 3.0)], "speed": -1}], grid)
    with pytest.raises(ValueError, match=r"people\[2\]\.spede: unknown"):
        People([good, good, {"route": [(3.0, 3.0)], "spede": 1.0}], grid)
    with pytest.raises(ValueError, match=r"people\[0\]\.route is required"):
        People([{"speed": 1.0}], grid)
    with pytest.raises(ValueError, match=r"people\[0\]"):
        People(["nobody"], grid)  # type: ignore[list-item]
    bad = (("speed_jitter", -0.1), ("yield_margin", float("nan")), ("random_start", 1), ("patience_s", -1))
    for name, value in bad:
        with pytest.raises(ValueError, match=rf"people\.{name}"):
            People([good], grid, **{name: value})


def test_waypoints_in_blocked_cells_are_refused_naming_person_and_waypoint() -> None:
    grid = load_map(MAPS / "lse-arena" / "lse_arena.yaml")
    free_xy = grid.sample_free_poses(np.random.default_rng(0), 1, clearance=0.3)[0, :2]
    rows, cols = np.nonzero(grid.blocked)
    wall_xy = grid.cell_to_world(np.array([rows[0], cols[0]]))
    spec_ok = PersonSpec(route=[tuple(free_xy)])
    with pytest.raises(ValueError, match=r"people\[1\]\.route: waypoint 1 .* blocked"):
        People([spec_ok, PersonSpec(route=[tuple(free_xy), tuple(wall_xy)])], grid)
    with pytest.raises(ValueError, match=r"people\[0\]\.route: waypoint 0"):
        People([PersonSpec(route=[(-50.0, -50.0)])], grid)  # off the map


def test_legs_through_walls_are_refused() -> None:
    data = np.zeros((100, 100), dtype=np.int8)
    data[:, 50] = 100  # a wall at x in [5.0, 5.1]
    grid = OccupancyGrid(data, resolution=0.1)
    with pytest.raises(ValueError, match=r"people\[0\]\.route: the leg from"):
        People([PersonSpec(route=[(2.0, 2.0), (8.0, 2.0)])], grid)
    # a loop's closing leg counts too
    with pytest.raises(ValueError, match="leg"):
        People([PersonSpec(route=[(2.0, 2.0), (4.0, 2.0), (4.0, 9.0), (8.0, 9.0)], mode="loop")], grid)
    People([PersonSpec(route=[(2.0, 2.0), (4.0, 2.0), (4.0, 9.0)], mode="pingpong")], grid)


# ---------------------------------------------------------------------- colours and arrays
def test_palette_avoids_the_marker_hues() -> None:
    assert is_marker_like(MARKER_BGR)
    assert not any(is_marker_like(c) for c in PALETTE_BGR)
    hsv = cv2.cvtColor(np.array([PALETTE_BGR], dtype=np.uint8), cv2.COLOR_BGR2HSV)[0]
    saturated = hsv[:, 1] > 60
    assert np.all((hsv[saturated, 0] < 120) | (hsv[saturated, 0] > 170))
    # the palette is assigned by index, deterministically; explicit colours are kept
    grid = open_floor()
    specs = [PersonSpec(route=[(2.0 + i * 0.5, 2.0)]) for i in range(len(PALETTE_BGR) + 2)]
    specs[3] = PersonSpec(route=[(3.5, 2.0)], colour=(10, 200, 30))
    people = People(specs, grid)
    assert people.colours.dtype == np.uint8 and people.colours.shape == (len(specs), 3)
    assert tuple(people.colours[0]) == PALETTE_BGR[0]
    assert tuple(people.colours[3]) == (10, 200, 30)
    assert tuple(people.colours[len(PALETTE_BGR)]) == PALETTE_BGR[0]
    np.testing.assert_array_equal(People(specs, grid).colours, people.colours)


def test_arrays_have_the_documented_shapes_and_constants_are_read_only() -> None:
    specs = [PersonSpec(route=[(2.0, 2.0), (6.0, 2.0)], radius=0.3, height=1.6), PersonSpec(route=[(9.0, 9.0)])]
    people = People(specs, open_floor())
    assert people.positions.shape == (2, 2) and people.headings.shape == (2,)
    np.testing.assert_array_equal(people.radii, [0.3, 0.22])
    np.testing.assert_array_equal(people.heights, [1.6, 1.75])
    with pytest.raises(ValueError):
        people.radii[0] = 1.0
    people.positions[0] = (100.0, 100.0)  # a copy: the person does not teleport
    np.testing.assert_array_equal(people.positions[0], [2.0, 2.0])
    nobody = People([], open_floor())
    assert len(nobody) == 0 and nobody.positions.shape == (0, 2) and nobody.colours.shape == (0, 3)
    nobody.step(0.1, np.random.default_rng(0))


# ---------------------------------------------------------------------- walking
def test_walks_the_route_at_its_speed() -> None:
    people = People([PersonSpec(route=[(2.0, 2.0), (12.0, 2.0)], speed=0.7, mode="pingpong")], open_floor(),
                    speed_jitter=0.0)  # fmt: skip
    track = walk(people, 10.0)[:, 0]
    t = 0.1 * np.arange(1, 101)
    np.testing.assert_allclose(track[:, 0], 2.0 + 0.7 * t, atol=1e-9)
    np.testing.assert_allclose(track[:, 1], 2.0, atol=1e-12)
    assert people.headings[0] == pytest.approx(0.0)


def test_loop_goes_round_and_returns_to_the_start() -> None:
    square = [(2.0, 2.0), (6.0, 2.0), (6.0, 6.0), (2.0, 6.0)]
    people = People([PersonSpec(route=square, speed=1.0, mode="loop")], open_floor(), speed_jitter=0.0)
    assert people.cycle_lengths[0] == pytest.approx(16.0)
    track = walk(people, 16.0)[:, 0]
    np.testing.assert_allclose(track[39], (6.0, 2.0), atol=1e-9)  # t = 4 s: first corner
    np.testing.assert_allclose(track[59], (6.0, 4.0), atol=1e-9)
    np.testing.assert_allclose(track[109], (3.0, 6.0), atol=1e-9)  # on the third leg, heading -x
    np.testing.assert_allclose(track[139], (2.0, 4.0), atol=1e-9)  # on the closing leg, heading -y
    np.testing.assert_allclose(track[-1], (2.0, 2.0), atol=1e-9)
    assert people.headings[0] == pytest.approx(-math.pi / 2)


def test_pingpong_turns_back_at_the_ends() -> None:
    people = People([PersonSpec(route=[(2.0, 2.0), (4.0, 2.0), (4.0, 4.0)], speed=1.0, mode="pingpong")],
                    open_floor(), speed_jitter=0.0)  # fmt: skip
    assert people.cycle_lengths[0] == pytest.approx(8.0)
    track = walk(people, 12.0)[:, 0]
    np.testing.assert_allclose(track[39], (4.0, 4.0), atol=1e-9)  # the far end at t = 4 s
    np.testing.assert_allclose(track[49], (4.0, 3.0), atol=1e-9)  # coming back down
    np.testing.assert_allclose(track[69], (3.0, 2.0), atol=1e-9)
    np.testing.assert_allclose(track[79], (2.0, 2.0), atol=1e-9)  # back at the start at t = 8 s
    np.testing.assert_allclose(track[99], (4.0, 2.0), atol=1e-9)  # and off again
    assert np.all(track[:, 0] >= 2.0 - 1e-12) and np.all(track[:, 0] <= 4.0 + 1e-12)


def test_pauses_at_waypoints_and_start_offset() -> None:
    spec = PersonSpec(route=[(2.0, 2.0), (4.0, 2.0)], speed=1.0, mode="pingpong", pause_s=1.0, start_offset=1.0)
    people = People([spec], open_floor(), speed_jitter=0.0)
    np.testing.assert_allclose(people.positions[0], (3.0, 2.0))
    track = walk(people, 5.0)[:, 0]
    np.testing.assert_allclose(track[9], (4.0, 2.0), atol=1e-9)  # reached the end at t = 1 s
    np.testing.assert_allclose(track[14], (4.0, 2.0), atol=1e-9)  # still pausing at t = 1.5 s
    np.testing.assert_allclose(track[19], (4.0, 2.0), atol=1e-9)  # pause over at t = 2 s
    np.testing.assert_allclose(track[24], (3.5, 2.0), atol=1e-9)  # walking back
    # a pause that ends mid-step: the rest of the step is walked
    off_grid = People([PersonSpec(route=[(2.0, 2.0), (4.0, 2.0)], speed=1.0, mode="pingpong", pause_s=0.25,
                                  start_offset=1.95)], open_floor(), speed_jitter=0.0)  # fmt: skip
    positions = walk(off_grid, 0.5)[:, 0, 0]
    # 0.05 s to the end, pause 0.25 s until t = 0.3 s, then back at 1 m/s: x(0.5) = 4 − 0.2
    assert positions[-1] == pytest.approx(3.8, abs=1e-9)


def test_a_single_point_stands_still() -> None:
    people = People([PersonSpec(route=[(5.0, 5.0)], mode="pingpong")], open_floor())
    track = walk(people, 5.0)
    np.testing.assert_array_equal(track[:, 0], np.tile([5.0, 5.0], (50, 1)))


def test_speed_jitter_averages_out_to_the_speed() -> None:
    spec = PersonSpec(route=[(2.0, 2.0), (18.0, 2.0)], speed=0.7, mode="pingpong")
    people = People([spec] * 20, open_floor(), speed_jitter=0.1)
    track = walk(people, 20.0)
    travelled = track[-1, :, 0] - 2.0
    assert np.std(travelled) > 0.0  # jitter is there
    # mean over 20 people × 200 steps of a 10 % jitter: standard error ≈ 0.7·20·0.1/√4000
    assert np.mean(travelled) == pytest.approx(0.7 * 20.0, abs=5 * 0.7 * 20 * 0.1 / math.sqrt(4000))


def test_yields_to_the_robot_then_goes_on() -> None:
    people = People([PersonSpec(route=[(2.0, 5.0), (12.0, 5.0)], speed=1.0, mode="pingpong")], open_floor(),
                    speed_jitter=0.0, yield_margin=0.1, patience_s=100.0)  # fmt: skip
    robot_xy, robot_radius = np.array([6.0, 5.0]), 0.25
    track = walk(people, 8.0, robot_xy=robot_xy, robot_radius=robot_radius)[:, 0]
    gaps = np.linalg.norm(track - robot_xy, axis=1)
    assert np.all(gaps >= 0.22 + 0.25 + 0.1 - 1e-9)
    assert track[-1, 0] == pytest.approx(6.0 - 0.57, abs=0.1 + 1e-9)  # waiting in front of the robot
    assert people.positions[0, 0] < 6.0
    # the robot leaves: the person carries on
    rng = np.random.default_rng(1)
    for _ in range(20):
        people.step(0.1, rng, robot_xy=np.array([6.0, 8.0]), robot_radius=robot_radius)
    assert people.positions[0, 0] == pytest.approx(track[-1, 0] + 2.0, abs=1e-9)


def test_a_back_and_forth_walker_kept_waiting_turns_back_a_loop_walker_waits() -> None:
    robot_xy, robot_radius = np.array([6.0, 5.0]), 0.25
    pingpong = People([PersonSpec(route=[(2.0, 5.0), (12.0, 5.0)], speed=1.0, mode="pingpong")], open_floor(),
                      speed_jitter=0.0, patience_s=3.0)  # fmt: skip
    track = walk(pingpong, 12.0, robot_xy=robot_xy, robot_radius=robot_radius)[:, 0]
    arrived = int(np.argmax(track[:, 0] > 5.4))  # at the robot after ~3.4 s
    waiting = track[arrived : arrived + 29, 0]  # … waits 3 s …
    assert np.ptp(waiting) == pytest.approx(0.0, abs=1e-9)
    assert track[arrived + 40, 0] < waiting[0] - 0.5  # … and walks back the way it came
    assert np.all(np.linalg.norm(track - robot_xy, axis=1) >= 0.2 + 0.25 + 0.1 - 1e-9)
    loop = People([PersonSpec(route=[(2.0, 5.0), (12.0, 5.0), (12.0, 8.0), (2.0, 8.0)], speed=1.0, mode="loop")],
                  open_floor(), speed_jitter=0.0, patience_s=3.0)  # fmt: skip
    track = walk(loop, 12.0, robot_xy=robot_xy, robot_radius=robot_radius)[:, 0]
    assert track[-1, 0] == pytest.approx(6.0 - 0.55, abs=0.1)  # still waiting in front of the robot


def test_a_person_overlapping_the_robot_may_walk_away_but_not_closer() -> None:
    spec = PersonSpec(route=[(5.0, 5.0), (9.0, 5.0)], speed=1.0, mode="pingpong")
    away = People([spec], open_floor(), speed_jitter=0.0)
    away.step(0.1, np.random.default_rng(0), robot_xy=np.array([4.8, 5.0]), robot_radius=0.25)
    assert away.positions[0, 0] == pytest.approx(5.1)
    towards = People([spec], open_floor(), speed_jitter=0.0)
    towards.step(0.1, np.random.default_rng(0), robot_xy=np.array([5.3, 5.0]), robot_radius=0.25)
    assert towards.positions[0, 0] == pytest.approx(5.0)


def test_same_seed_same_walk_bit_for_bit_and_random_start() -> None:
    grid = open_floor()
    specs = [PersonSpec(route=[(2.0, 2.0), (8.0, 3.0), (5.0, 9.0)], speed=0.8, pause_s=0.3),
             PersonSpec(route=[(12.0, 12.0), (16.0, 12.0)], mode="pingpong")]  # fmt: skip

    def run(seed: int, random_start: bool) -> np.ndarray:
        people = People(specs, grid, random_start=random_start)
        people.reset(np.random.default_rng(seed))
        return walk(people, 10.0, seed=seed, robot_xy=np.array([5.0, 5.0]), robot_radius=0.25)

    np.testing.assert_array_equal(run(3, False), run(3, False))
    np.testing.assert_array_equal(run(3, True), run(3, True))
    assert not np.array_equal(run(3, True), run(4, True))
    assert not np.array_equal(run(3, False)[0], run(3, True)[0])


def test_step_input_is_checked() -> None:
    people = People([PersonSpec(route=[(2.0, 2.0), (6.0, 2.0)])], open_floor())
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="dt"):
        people.step(0.0, rng)
    with pytest.raises(ValueError, match="robot_xy"):
        people.step(0.1, rng, robot_xy=np.array([1.0, float("nan")]))
    with pytest.raises(ValueError, match="robot_radius"):
        people.step(0.1, rng, robot_xy=np.array([1.0, 1.0]), robot_radius=-1.0)


def test_accepts_any_dataclass_with_the_person_fields() -> None:
    """A scenario module may keep its own walker records; People takes them as they are."""

    @dataclass(frozen=True)
    class Walker:
        route: tuple
        speed: float
        radius: float = 0.2
        colour: tuple = (60, 40, 170)  # crimson: close to red, not to the magenta marker

    people = People([Walker(route=((1.0, 1.0), (5.0, 1.0)), speed=0.5)], open_floor())
    assert people.radii[0] == 0.2 and tuple(people.colours[0]) == (60, 40, 170)
    with pytest.raises(ValueError, match=r"people\[0\]\.speed"):
        People([Walker(route=((1.0, 1.0),), speed=-1.0)], open_floor())
