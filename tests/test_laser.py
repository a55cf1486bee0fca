"""The simulated laser: exact true ranges (map and people), the beam-model noise it draws, its
determinism, and its refusal of bad settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopmcl_env.assets import BUILTIN_MAPS
from coopmcl_env.world.laser import LaserConfig, LaserSimulator
from filters.maps import OccupancyGrid, load_map
from filters.messages import LaserScan
from filters.raycast import cast_rays

# A 6 m × 4 m room (0.05 m cells, walls two cells thick): every beam returns well within 8 m.
ROOM_DATA = np.full((80, 120), 100, dtype=np.int8)
ROOM_DATA[2:-2, 2:-2] = 0
ROOM = OccupancyGrid(data=ROOM_DATA, resolution=0.05, origin=(0.0, 0.0), name="room")
NOISE_FREE = LaserConfig(sigma_hit=0.0, p_short=0.0, p_max=0.0, p_rand=0.0)


def room_poses(n: int, seed: int) -> np.ndarray:
    return ROOM.sample_free_poses(np.random.default_rng(seed), n, clearance=0.3)


def many_scans(config: LaserConfig, n_scans: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(readings, true ranges), each (n_scans, n_beams), at random poses in the room."""
    laser = LaserSimulator(ROOM, config)
    rng = np.random.default_rng(seed)
    poses = room_poses(n_scans, seed + 1)
    readings = np.array([laser.scan(p, 0.1 * i, rng).ranges for i, p in enumerate(poses)])
    truth = np.array([laser.true_ranges(p) for p in poses])
    return readings, truth


# ---------------------------------------------------------------------- true ranges
@pytest.mark.parametrize("mount_x", [0.0, 0.2])
def test_noise_free_ranges_are_the_map_ray_cast_from_the_laser(mount_x):
    grid = load_map(BUILTIN_MAPS["lse-arena"])
    config = LaserConfig(mount_x=mount_x)
    laser = LaserSimulator(grid, config)
    for pose in grid.sample_free_poses(np.random.default_rng(0), 20, clearance=0.3):
        lx, ly = pose[0] + mount_x * math.cos(pose[2]), pose[1] + mount_x * math.sin(pose[2])
        expected = cast_rays(grid.blocked, grid.resolution, grid.origin, lx, ly, pose[2] + config.beam_angles,
                             config.max_range)
        np.testing.assert_array_equal(laser.true_ranges(pose), expected)
        np.testing.assert_allclose(laser.laser_pose(pose), [lx, ly, pose[2]])


def test_a_person_in_front_shortens_exactly_the_beams_that_meet_them():
    laser = LaserSimulator(ROOM, NOISE_FREE)
    pose = np.array([1.0, 2.0, 0.0])
    person, radius = np.array([3.0, 2.0]), 0.3
    without = laser.true_ranges(pose)
    with_person = laser.true_ranges(pose, person[None, :], np.array([radius]))
    angles = laser.beam_angles
    # Analytic: the beam (cos a, sin a) from the laser meets the circle at t = b − sqrt(b² − |c|² + ρ²).
    c = person - pose[:2]
    b = np.cos(angles) * c[0] + np.sin(angles) * c[1]
    disc = b * b - c @ c + radius**2
    meets = (disc >= 0) & (b > 0)
    t = b[meets] - np.sqrt(disc[meets])
    assert meets.sum() >= 15  # about ±8.6° of the 1°-spaced beams
    np.testing.assert_allclose(with_person[meets], np.minimum(t, without[meets]), atol=1e-12)
    np.testing.assert_array_equal(with_person[~meets], without[~meets])
    assert with_person[90] == pytest.approx(2.0 - radius, abs=1e-12)  # the straight-ahead beam


def test_people_behind_the_laser_or_behind_a_wall_change_nothing_and_inside_one_reads_zero():
    laser = LaserSimulator(ROOM, NOISE_FREE)
    pose = np.array([1.0, 2.0, 0.0])
    without = laser.true_ranges(pose)
    people = np.array([[0.4, 2.0], [7.0, 2.0]])  # behind the robot; outside the room, past the wall
    np.testing.assert_array_equal(laser.true_ranges(pose, people, np.array([0.25, 0.5])), without)
    assert np.all(laser.true_ranges(pose, [[1.1, 2.0]], [0.3]) == 0.0)


# ---------------------------------------------------------------------- noise
def test_hit_noise_is_gaussian_with_the_configured_sigma():
    sigma = 0.02
    readings, truth = many_scans(LaserConfig(sigma_hit=sigma, p_short=0.0, p_max=0.0, p_rand=0.0), 2000, seed=3)
    residual = (readings - truth).ravel()
    n = residual.size
    assert abs(residual.mean()) < 5 * sigma / math.sqrt(n)
    assert residual.std() == pytest.approx(sigma, rel=0.02)
    # Gaussian shape: the fraction within one sigma
    assert np.mean(np.abs(residual) < sigma) == pytest.approx(0.6827, abs=0.005)


def _binomial_ok(count: int, n: int, p: float) -> bool:
    return abs(count / n - p) <= 5 * math.sqrt(p * (1 - p) / n)


def test_max_range_and_random_readings_come_at_their_rates():
    config = LaserConfig(sigma_hit=0.0, p_short=0.0, p_max=0.05, p_rand=0.10)
    readings, truth = many_scans(config, 600, seed=4)
    n = readings.size
    is_max = readings == config.max_range
    is_hit = readings == truth
    is_random = ~is_max & ~is_hit
    assert np.all(truth < config.max_range)  # so a max-range reading is always a failure
    assert _binomial_ok(int(is_max.sum()), n, config.p_max)
    assert _binomial_ok(int(is_random.sum()), n, config.p_rand)
    assert _binomial_ok(int(is_hit.sum()), n, config.p_hit)
    # random readings are uniform on [0, max_range): mean and spread of a uniform
    uniform = readings[is_random] / config.max_range
    assert uniform.mean() == pytest.approx(0.5, abs=5 * math.sqrt(1 / 12 / uniform.size))
    assert np.histogram(uniform, bins=4, range=(0, 1))[0].min() > 0.2 * uniform.size


def test_short_readings_follow_the_exponential_truncated_at_the_true_range():
    config = LaserConfig(sigma_hit=0.0, p_short=0.3, lambda_short=1.0, p_max=0.0, p_rand=0.0)
    readings, truth = many_scans(config, 300, seed=5)
    short = readings < truth
    assert _binomial_ok(int(short.sum()), readings.size, config.p_short)
    assert np.all(readings[~short] == truth[~short])
    # Through its CDF F(z) = (1 − e^{−λz}) / (1 − e^{−λz*}) a short reading becomes uniform on [0, 1].
    lam = config.lambda_short
    u = np.expm1(-lam * readings[short]) / np.expm1(-lam * truth[short])
    assert u.mean() == pytest.approx(0.5, abs=5 * math.sqrt(1 / 12 / u.size))
    assert np.quantile(u, [0.1, 0.5, 0.9]) == pytest.approx([0.1, 0.5, 0.9], abs=0.02)


def test_readings_are_clipped_into_the_sensor_range_and_no_return_reads_max_range():
    laser = LaserSimulator(ROOM, LaserConfig(sigma_hit=1.0))
    rng = np.random.default_rng(6)
    readings = np.array([laser.scan([0.2, 0.2, 0.0], 0.0, rng).ranges for _ in range(50)])
    assert readings.min() == 0.0 and readings.max() <= laser.config.max_range
    open_floor = OccupancyGrid(data=np.zeros((400, 400), np.int8), resolution=0.05, name="open")
    short_laser = LaserSimulator(open_floor, LaserConfig(max_range=2.0, p_short=0.0, p_rand=0.0, p_max=0.0))
    assert np.all(short_laser.scan([10.0, 10.0, 0.3], 0.0, rng).ranges == 2.0)


# ---------------------------------------------------------------------- the message, determinism
def test_scan_message_and_beam_layout():
    config = LaserConfig()
    laser = LaserSimulator(ROOM, config)
    scan = laser.scan(np.array([1.0, 2.0, 0.5]), 12.5, np.random.default_rng(7), [[3.0, 2.0]], [0.25])
    assert isinstance(scan, LaserScan)
    assert scan.stamp == 12.5 and scan.range_max == config.max_range and scan.ranges.shape == (181,)
    assert scan.angles[0] == pytest.approx(-math.pi / 2) and scan.angles[-1] == pytest.approx(math.pi / 2)
    assert scan.angle_increment == pytest.approx(math.pi / 180)
    np.testing.assert_allclose(scan.angles, laser.beam_angles)
    assert np.all((scan.ranges >= 0) & (scan.ranges <= config.max_range))
    assert not scan.ranges.flags.writeable
    assert config.period == pytest.approx(0.1)


def test_same_seed_same_scan_and_no_global_random_state():
    laser = LaserSimulator(ROOM, LaserConfig())
    pose, people, radius = np.array([1.0, 2.0, 0.5]), np.array([[3.0, 2.0], [2.0, 3.0]]), np.array([0.25, 0.2])
    legacy_state = np.random.get_state()[1].copy()  # noqa: NPY002 - checking it is left alone
    first = laser.scan(pose, 0.0, np.random.default_rng(42), people, radius).ranges
    second = laser.scan(pose, 0.0, np.random.default_rng(42), people, radius).ranges
    other = laser.scan(pose, 0.0, np.random.default_rng(43), people, radius).ranges
    assert np.array_equal(first, second)
    assert not np.array_equal(first, other)
    assert np.array_equal(np.random.get_state()[1], legacy_state)  # noqa: NPY002


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_beams", 0), ("n_beams", 1), ("n_beams", 2.5), ("n_beams", True), ("n_beams", "181"),
        ("fov", 0.0), ("fov", -1.0), ("fov", 7.0), ("fov", float("nan")),
        ("max_range", 0.0), ("max_range", -8.0), ("max_range", float("inf")),
        ("sigma_hit", -0.01), ("sigma_hit", float("nan")),
        ("p_short", -0.1), ("p_short", 1.5),
        ("lambda_short", 0.0), ("lambda_short", -1.0),
        ("p_max", 1.01), ("p_max", None),
        ("p_rand", -0.01),
        ("rate_hz", 0.0), ("rate_hz", -10.0),
        ("mount_x", float("nan")), ("mount_x", "front"),
    ],
)
def test_every_invalid_setting_is_refused_by_name(field, value):
    with pytest.raises(ValueError, match=rf"laser\.{field} must be"):
        LaserConfig(**{field: value})


def test_failure_weights_must_leave_a_hit_weight():
    with pytest.raises(ValueError, match=r"laser: need p_short \+ p_max \+ p_rand <= 1 .*got p_short=0\.5, p_max="):
        LaserConfig(p_short=0.5, p_max=0.3, p_rand=0.3)
    assert LaserConfig(p_short=0.5, p_max=0.25, p_rand=0.25).p_hit == 0.0


def test_bad_scan_arguments_are_refused():
    laser = LaserSimulator(ROOM, LaserConfig())
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="pose"):
        laser.scan([1.0, 2.0], 0.0, rng)
    with pytest.raises(ValueError, match="pose"):
        laser.scan([1.0, np.nan, 0.0], 0.0, rng)
    with pytest.raises(ValueError, match="rng"):
        laser.scan([1.0, 2.0, 0.0], 0.0, np.random)  # the legacy global state is not accepted
    with pytest.raises(ValueError, match="stamp"):
        laser.scan([1.0, 2.0, 0.0], float("nan"), rng)
    with pytest.raises(ValueError, match="people_xy"):
        laser.scan([1.0, 2.0, 0.0], 0.0, rng, [[3.0, 2.0]], [0.2, 0.3])
    with pytest.raises(ValueError, match="people_radius"):
        laser.scan([1.0, 2.0, 0.0], 0.0, rng, [[3.0, 2.0]], [-0.2])
    with pytest.raises(ValueError, match="LaserConfig"):
        LaserSimulator(ROOM, {"n_beams": 181})  # type: ignore[arg-type]
