"""The truth-side robot: kinematics against closed forms, and collisions against brute force."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from coopmcl_env.world.robot import DiffDriveRobot, RobotConfig
from filters.maps import OccupancyGrid, load_map

MAPS = Path(__file__).resolve().parents[1] / "coopmcl_env" / "data" / "maps"
REAL_MAPS = {
    "willow-garage-office": MAPS / "willow-garage-office" / "willow-2010-02-18-0.10.yaml",
    "lse-arena": MAPS / "lse-arena" / "lse_arena.yaml",
}


def open_floor(size_m: float = 20.0, resolution: float = 0.05, border: bool = True) -> OccupancyGrid:
    n = round(size_m / resolution)
    data = np.zeros((n, n), dtype=np.int8)
    if border:
        data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return OccupancyGrid(data, resolution=resolution, origin=(0.0, 0.0), name="open")


def closed_form_arc(pose: np.ndarray, v: float, w: float, t: float) -> np.ndarray:
    """Textbook unicycle solution (the ``v/w`` form; straight line when ``w == 0``)."""
    x, y, theta = pose
    if w == 0.0:
        end = np.array([x + v * t * math.cos(theta), y + v * t * math.sin(theta), theta])
    else:
        end = np.array(
            [
                x + v / w * (math.sin(theta + w * t) - math.sin(theta)),
                y - v / w * (math.cos(theta + w * t) - math.cos(theta)),
                theta + w * t,
            ]
        )
    end[2] = math.atan2(math.sin(end[2]), math.cos(end[2]))
    return end


def angle_error(a: float, b: float) -> float:
    return abs(math.atan2(math.sin(a - b), math.cos(a - b)))


class BruteForce:
    """Independent overlap test: disc against *every* candidate blocked cell square, in numpy.

    Only blocked cells with a free 8-neighbour ("frontier" cells, the outside of the map padded in
    as blocked) are candidates. That suffices when the disc's centre lies in a free cell: the
    segment from the centre to any overlapped blocked cell stays inside the disc and first
    enters the blocked region through a frontier cell, which it therefore overlaps.
    """

    def __init__(self, grid: OccupancyGrid, radius: float) -> None:
        self.grid = grid
        self.radius = radius
        blocked = np.pad(grid.blocked, 1, constant_values=True)
        free_padded = np.pad(~blocked, 1, constant_values=False)
        has_free_neighbour = np.zeros_like(blocked)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                has_free_neighbour |= free_padded[
                    1 + dr : 1 + dr + blocked.shape[0], 1 + dc : 1 + dc + blocked.shape[1]
                ]
        rows, cols = np.nonzero(blocked & has_free_neighbour)
        res = grid.resolution
        self.x0 = grid.origin[0] + (cols - 1) * res
        self.y0 = grid.origin[1] + (rows - 1) * res
        self.res = res

    def overlaps(self, centres: np.ndarray, chunk: int = 256) -> np.ndarray:
        centres = np.atleast_2d(centres)
        out = np.zeros(len(centres), dtype=bool)
        rc = self.grid.world_to_cell(centres[:, :2])
        inside = self.grid.in_bounds(rc)
        centre_free = np.zeros(len(centres), dtype=bool)
        centre_free[inside] = self.grid.free[rc[inside, 0], rc[inside, 1]]
        r2 = self.radius**2
        for start in range(0, len(centres), chunk):
            px = centres[start : start + chunk, 0:1]
            py = centres[start : start + chunk, 1:2]
            # skip squares that lie farther than the radius from the chunk's bounding box
            near = (
                (self.x0 + self.res > px.min() - self.radius)
                & (self.x0 < px.max() + self.radius)
                & (self.y0 + self.res > py.min() - self.radius)
                & (self.y0 < py.max() + self.radius)
            )
            x0, y0 = self.x0[near], self.y0[near]
            dx = np.maximum(np.maximum(x0 - px, 0.0), px - (x0 + self.res))
            dy = np.maximum(np.maximum(y0 - py, 0.0), py - (y0 + self.res))
            # a tie (disc exactly touching a square) is not an overlap; allow rounding there
            out[start : start + chunk] = np.any(dx * dx + dy * dy < r2 - 1e-12, axis=1)
        return out | ~centre_free


def people_overlap(centres: np.ndarray, people_xy: np.ndarray, people_r: np.ndarray, radius: float) -> np.ndarray:
    gaps = np.linalg.norm(centres[:, None, :2] - people_xy[None, :, :], axis=2)
    return np.any(gaps < radius + people_r[None, :] - 1e-12, axis=1)


# ---------------------------------------------------------------------- configuration
@pytest.mark.parametrize("field", ["radius", "default_speed", "max_linear_speed", "max_angular_speed", "dt"])
@pytest.mark.parametrize("bad", [-1.0, 0.0, float("nan"), float("inf"), "0.3", True])
def test_invalid_config_names_the_setting(field: str, bad: object) -> None:
    with pytest.raises(ValueError, match=rf"robot\.{field}"):
        RobotConfig(**{field: bad})


def test_default_speed_above_limit_is_refused() -> None:
    with pytest.raises(ValueError, match=r"robot: need default_speed <= max_linear_speed, got default_speed=0\.8"):
        RobotConfig(default_speed=0.8, max_linear_speed=0.75)


def test_defaults_are_a_pioneer() -> None:
    config = RobotConfig()
    assert (config.radius, config.default_speed, config.max_linear_speed, config.max_angular_speed, config.dt) == (
        0.25,
        0.3,
        0.75,
        1.75,
        0.1,
    )


@pytest.mark.parametrize(
    ("v", "w", "name"),
    [(0.76, 0.0, "v"), (-0.76, 0.0, "v"), (0.0, 1.76, "w"), (0.0, -1.76, "w"), (float("nan"), 0.0, "v"),
     (0.1, float("inf"), "w")],
)  # fmt: skip
def test_commands_beyond_limits_are_errors_not_clamped(v: float, w: float, name: str) -> None:
    robot = DiffDriveRobot(open_floor())
    with pytest.raises(ValueError, match=rf"command {name}"):
        robot.step(np.array([10.0, 10.0, 0.0]), v, w)


def test_commands_at_the_limits_are_allowed_and_saturate_clips() -> None:
    robot = DiffDriveRobot(open_floor())
    result = robot.step(np.array([10.0, 10.0, 0.0]), -0.75, 1.75)
    assert not result.collided
    assert robot.saturate(2.0, -9.0) == (0.75, -1.75)
    assert robot.saturate(0.1, 0.2) == (0.1, 0.2)
    with pytest.raises(ValueError):
        robot.saturate(float("nan"), 0.0)


def test_bad_pose_and_people_arguments() -> None:
    robot = DiffDriveRobot(open_floor())
    with pytest.raises(ValueError, match="pose"):
        robot.step(np.array([10.0, float("nan"), 0.0]), 0.1, 0.0)
    with pytest.raises(ValueError, match="pose"):
        robot.step(np.array([10.0, 10.0]), 0.1, 0.0)
    with pytest.raises(ValueError, match="people_radius"):
        robot.step(np.array([10.0, 10.0, 0.0]), 0.1, 0.0, people_xy=np.array([[12.0, 10.0]]))
    with pytest.raises(ValueError, match="people_radius"):
        robot.step(np.array([10.0, 10.0, 0.0]), 0.1, 0.0, np.array([[12.0, 10.0]]), np.array([0.2, 0.3]))
    with pytest.raises(ValueError, match="blocked"):
        robot.step(np.array([0.1, 10.0, 0.0]), 0.1, 0.0)


# ---------------------------------------------------------------------- kinematics
def test_straight_line_matches_closed_form() -> None:
    robot = DiffDriveRobot(open_floor())
    rng = np.random.default_rng(1)
    for _ in range(50):
        start = np.array([10.0, 10.0, rng.uniform(-math.pi, math.pi)])
        v = rng.uniform(-0.75, 0.75)
        pose = start
        for _ in range(20):
            result = robot.step(pose, v, 0.0)
            assert not result.collided
            assert result.travelled == pytest.approx(abs(v) * 0.1, rel=1e-12)
            pose = result.pose
        expected = start[:2] + 20 * 0.1 * v * np.array([math.cos(start[2]), math.sin(start[2])])
        np.testing.assert_allclose(pose[:2], expected, atol=1e-12)
        assert angle_error(pose[2], start[2]) < 1e-12


def test_arc_matches_closed_form() -> None:
    robot = DiffDriveRobot(open_floor())
    rng = np.random.default_rng(2)
    for _ in range(500):
        start = np.array([10.0, 10.0, rng.uniform(-math.pi, math.pi)])
        v, w = rng.uniform(-0.75, 0.75), rng.uniform(-1.75, 1.75)
        if rng.random() < 0.1:
            w = rng.choice([1e-9, -1e-7, 1e-5])  # the straight-line limit must stay accurate
        result = robot.step(start, v, w)
        expected = closed_form_arc(start, v, w, 0.1)
        np.testing.assert_allclose(result.pose[:2], expected[:2], atol=1e-12)
        assert angle_error(result.pose[2], expected[2]) < 1e-12
        assert -math.pi < result.pose[2] <= math.pi
        assert result.travelled == pytest.approx(abs(v) * 0.1, rel=1e-12)


def test_full_circle_returns_to_start() -> None:
    robot = DiffDriveRobot(open_floor())
    n_steps = 200
    w = 2 * math.pi / (n_steps * 0.1)
    v = w * 1.5  # radius 1.5 m
    start = np.array([10.0, 8.0, 0.3])
    pose = start
    for _ in range(n_steps):
        pose = robot.step(pose, v, w).pose
    np.testing.assert_allclose(pose[:2], start[:2], atol=1e-9)
    assert angle_error(pose[2], start[2]) < 1e-9
    # halfway round, the robot is a diameter away from the start, opposite the circle's centre
    pose = start
    for _ in range(n_steps // 2):
        pose = robot.step(pose, v, w).pose
    centre = start[:2] + 1.5 * np.array([-math.sin(0.3), math.cos(0.3)])
    np.testing.assert_allclose(pose[:2], 2 * centre - start[:2], atol=1e-9)


def test_substeps_are_at_most_half_a_cell() -> None:
    for resolution in (0.025, 0.05, 0.1):
        robot = DiffDriveRobot(open_floor(resolution=resolution))
        for v in np.linspace(-0.75, 0.75, 31):
            n = robot.n_substeps(v)
            assert abs(v) * 0.1 / n <= resolution / 2 + 1e-12
            assert n == 1 or abs(v) * 0.1 / (n - 1) > resolution / 2


# ---------------------------------------------------------------------- collisions
def wall_grid(wall_x: float = 12.0) -> OccupancyGrid:
    """Open floor 20 m × 20 m at 5 cm with every cell at x >= wall_x blocked."""
    grid = open_floor()
    data = np.array(grid.data)
    data[:, round(wall_x / grid.resolution) :] = 100
    return OccupancyGrid(data, resolution=grid.resolution, name="wall")


def test_stops_at_a_wall_and_reports_the_collision() -> None:
    robot = DiffDriveRobot(wall_grid(12.0))
    pose = np.array([10.0, 10.0, 0.0])
    collided_at = None
    for k in range(100):
        result = robot.step(pose, 0.75, 0.0)
        if result.collided:
            collided_at = k
            assert result.travelled < 0.075
            pose = result.pose
            break
        pose = result.pose
    assert collided_at is not None
    gap = 12.0 - pose[0] - 0.25
    assert 0.0 <= gap < 0.025  # the last free sub-step is within one sub-step of contact
    again = robot.step(pose, 0.75, 0.0)
    assert again.collided and again.travelled == 0.0
    np.testing.assert_array_equal(again.pose, pose)
    # turning on the spot against the wall is fine, and so is backing away
    turned = robot.step(pose, 0.0, 1.0)
    assert not turned.collided and angle_error(turned.pose[2], 0.1) < 1e-12
    back = robot.step(pose, -0.3, 0.0)
    assert not back.collided and back.pose[0] == pytest.approx(pose[0] - 0.03)


def test_disc_against_cell_square_is_exact_at_a_corner() -> None:
    """Near a cell's corner a bounding-box or cell-centre test would be wrong; this is exact."""
    data = np.zeros((100, 100), dtype=np.int8)
    data[50, 50] = 100  # the square [5.0, 5.1] × [5.0, 5.1]
    robot = DiffDriveRobot(OccupancyGrid(data, resolution=0.1))
    diagonal = np.array([-1.0, -1.0]) / math.sqrt(2.0)
    corner = np.array([5.0, 5.0])
    assert robot.is_free(corner + (0.25 + 1e-6) * diagonal)
    assert not robot.is_free(corner + (0.25 - 1e-6) * diagonal)
    # beside an edge: distance to the square is the distance to the edge
    assert robot.is_free(np.array([5.05, 5.0 - 0.25 - 1e-6]))
    assert not robot.is_free(np.array([5.05, 5.0 - 0.25 + 1e-6]))
    # heading does not matter for a disc
    assert robot.is_free(np.array([*(corner + 0.2501 * diagonal), 1.0]))


def test_outside_the_map_counts_as_blocked() -> None:
    robot = DiffDriveRobot(open_floor(size_m=5.0, border=False))
    assert robot.is_free(np.array([0.26, 2.5]))
    assert not robot.is_free(np.array([0.24, 2.5]))
    assert not robot.is_free(np.array([2.5, 4.76]))
    assert not robot.is_free(np.array([-3.0, 2.5]))
    pose = np.array([1.0, 2.5, math.pi])
    for _ in range(30):
        pose = robot.step(pose, 0.75, 0.0).pose
    assert 0.25 <= pose[0] < 0.25 + 0.025


def test_people_block_the_robot() -> None:
    robot = DiffDriveRobot(open_floor())
    person = np.array([[11.0, 10.0]])
    pose = np.array([10.0, 10.0, 0.0])
    collided = False
    for _ in range(30):
        result = robot.step(pose, 0.6, 0.0, person, 0.22)
        collided |= result.collided
        pose = result.pose
    assert collided
    assert 0.47 <= 11.0 - pose[0] < 0.47 + 0.025
    # per-person radii; a person elsewhere does not matter
    result = robot.step(pose, 0.6, 0.0, np.array([[11.0, 10.0], [3.0, 3.0]]), np.array([0.22, 1.0]))
    assert result.collided and result.travelled == 0.0


def test_a_person_overlapping_the_start_only_blocks_moving_closer() -> None:
    robot = DiffDriveRobot(open_floor())
    person, radius = np.array([[10.3, 10.0]]), 0.22  # already overlapping the robot at (10, 10)
    start = np.array([10.0, 10.0, 0.0])
    assert robot.step(start, 0.3, 0.0, person, radius).collided
    away = robot.step(start, -0.3, 0.0, person, radius)
    assert not away.collided and away.pose[0] < 10.0


def test_disc_collides_is_vectorised_and_matches_brute_force() -> None:
    grid = load_map(REAL_MAPS["lse-arena"])
    robot = DiffDriveRobot(grid)
    rng = np.random.default_rng(3)
    lo = np.array(grid.origin) - 0.5
    hi = lo + np.array([grid.width_m, grid.height_m]) + 1.0
    points = rng.uniform(lo, hi, size=(20_000, 2))
    got = robot.disc_collides(points)
    assert got.shape == (20_000,) and got.dtype == bool
    np.testing.assert_array_equal(got, BruteForce(grid, 0.25).overlaps(points))
    assert 0.05 < np.mean(~got) < 0.95  # both outcomes are exercised
    for p, hit in zip(points[:200], got[:200], strict=True):
        assert robot.is_free(p) == (not hit)
    people = rng.uniform(lo, hi, size=(5, 2))
    with_people = robot.disc_collides(points, people, 0.3)
    np.testing.assert_array_equal(with_people, got | people_overlap(points, people, np.full(5, 0.3), 0.25))


@pytest.mark.parametrize("map_name", sorted(REAL_MAPS))
def test_random_commands_never_enter_obstacles(map_name: str) -> None:
    """10,000 random commands: the disc never overlaps a blocked cell or a person (brute force), and
    ``collided`` is set exactly when the move was cut short of the unobstructed arc."""
    grid = load_map(REAL_MAPS[map_name])
    config = RobotConfig()
    robot = DiffDriveRobot(grid, config)
    brute = BruteForce(grid, config.radius)
    rng = np.random.default_rng(2024)
    n_commands, restart_every = 10_000, 500
    poses = np.empty((n_commands, 3))
    next_substep = np.full((n_commands, 3), np.nan)
    collided = np.zeros(n_commands, dtype=bool)
    next_hits_person = np.zeros(n_commands, dtype=bool)
    people_xy = np.zeros((0, 2))
    people_r = np.zeros(0)
    pose = None
    for k in range(n_commands):
        if k % restart_every == 0:
            pose = grid.sample_free_poses(rng, 1, clearance=0.4)[0]
            # three standing people somewhere on free floor, not on the robot
            candidates = grid.sample_free_poses(rng, 50, clearance=0.3)[:, :2]
            far = np.linalg.norm(candidates - pose[:2], axis=1) > 0.6
            people_xy = candidates[far][:3]
            people_r = rng.uniform(0.15, 0.3, size=len(people_xy))
        v = rng.uniform(-config.max_linear_speed, config.max_linear_speed)
        w = rng.uniform(-config.max_angular_speed, config.max_angular_speed)
        result = robot.step(pose, v, w, people_xy, people_r)
        free_end = closed_form_arc(pose, v, w, config.dt)
        if result.collided:
            assert result.travelled < abs(v) * config.dt
            n_sub = math.ceil(abs(v) * config.dt / (grid.resolution / 2) - 1e-12)
            done = round(result.travelled / (abs(v) * config.dt / n_sub))
            np.testing.assert_allclose(result.pose, closed_form_arc(pose, v, w, config.dt * done / n_sub), atol=1e-9)
            next_substep[k] = closed_form_arc(pose, v, w, config.dt * (done + 1) / n_sub)
            next_hits_person[k] = people_overlap(next_substep[k][None], people_xy, people_r, config.radius)[0]
        else:
            np.testing.assert_allclose(result.pose[:2], free_end[:2], atol=1e-12)
            assert angle_error(result.pose[2], free_end[2]) < 1e-12
            assert result.travelled == pytest.approx(abs(v) * config.dt)
        if people_xy.size:
            assert not people_overlap(result.pose[None], people_xy, people_r, config.radius)[0]
        poses[k], collided[k] = result.pose, result.collided
        pose = result.pose
    assert not np.any(brute.overlaps(poses)), "the robot disc overlapped a blocked cell"
    # each cut-short move really was blocked: the next sub-step would have overlapped something
    hits = brute.overlaps(next_substep[collided]) | next_hits_person[collided]
    assert np.all(hits), f"reported collisions with a free next sub-step at steps {np.nonzero(collided)[0][~hits]}"
    assert 100 < collided.sum() < n_commands // 2
