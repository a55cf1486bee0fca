"""Beam model and likelihood field: normalised densities, the table path, and sensible likelihoods."""

import itertools
import math

import numpy as np
import pytest
from mcl_fixtures import BoxRanges, box_grid

from filters.maps import OccupancyGrid
from filters.mcl.beam_model import MIN_EXPECTED_RANGE, BeamModelParams, beam_log_likelihoods, beam_range_finder_model
from filters.mcl.likelihood_field import LikelihoodField, likelihood_field_range_finder_model


def _integrate(density, breakpoints, lo, hi, per_segment=20_001):
    """Trapezoid integral over [lo, hi], split at the density's discontinuities."""
    points = sorted({lo, hi, *[b for b in breakpoints if lo < b < hi]})
    total = 0.0
    for a, b in itertools.pairwise(points):
        z = np.linspace(a, b, per_segment)
        # evaluate just inside the segment so that a jump at an end is not sampled twice
        z[0], z[-1] = a + 1e-12 * (b - a), b - 1e-12 * (b - a)
        total += np.trapezoid(density(z), z)
    return total


PARAMS = [
    BeamModelParams(0.8, 0.05, 0.05, 0.1, 0.2, 0.1, 8.0, 0.05),
    BeamModelParams(0.5, 0.3, 0.1, 0.1, 0.05, 2.0, 4.0, 0.02),
    BeamModelParams(0.25, 0.25, 0.25, 0.25, 0.5, 0.5, 30.0, 0.1),
    BeamModelParams(1.0, 0.0, 0.0, 0.0, 0.1, 1.0, 5.0, 0.05),
]


@pytest.mark.parametrize("params", PARAMS)
@pytest.mark.parametrize("fraction", [0.0, 0.01, 0.3, 0.7, 0.995, 1.0])
def test_beam_density_integrates_to_one(params, fraction):
    z_exp = max(fraction * params.max_range, MIN_EXPECTED_RANGE)
    m, w = params.max_range, params.max_range_bin
    total = _integrate(lambda z: beam_range_finder_model(z, z_exp, params), [z_exp, m - w], 0.0, m)
    assert total == pytest.approx(1.0, abs=2e-4)


def test_beam_density_shape():
    p = PARAMS[0]
    near = beam_range_finder_model(3.0, 3.0, p)
    assert near > beam_range_finder_model(3.5, 3.0, p) > beam_range_finder_model(5.0, 3.0, p)
    # short readings are likelier than long ones by the exponential term; max readings get the bin
    assert beam_range_finder_model(1.0, 3.0, p) > beam_range_finder_model(5.0, 3.0, p)
    assert beam_range_finder_model(8.0, 3.0, p) == pytest.approx(p.z_max / p.max_range_bin + p.z_rand / 8.0)
    assert beam_range_finder_model(9.0, 3.0, p) == beam_range_finder_model(8.0, 3.0, p)  # clipped


def test_table_path_matches_the_density():
    grid = box_grid()
    expected = BoxRanges.for_box(grid, 8.0)
    rng = np.random.default_rng(0)
    poses = grid.sample_free_poses(rng, 300, clearance=0.2)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 30)
    z = np.clip(expected.ranges(poses[:1], angles)[0] + rng.normal(0, 0.1, angles.size), 0, 8)
    params = PARAMS[0]
    got = beam_log_likelihoods(expected, poses, z, angles, params, tempering=0.5, quantum=0.01)
    ref = 0.5 * np.log(beam_range_finder_model(z[None, :], expected.ranges(poses, angles), params)).sum(axis=1)
    assert np.allclose(got, ref, atol=0.01 * angles.size)
    assert np.argmax(got) == 0 or got[0] >= np.sort(got)[-3]


def test_beam_model_peaks_at_the_true_pose_with_the_range_table():
    from filters.raycast import RangeTable, cast_rays

    grid = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0), (4.0, 2.5, 4.4, 3.5)])
    true = np.array([1.2, 2.9, 0.4])
    angles = np.linspace(-math.pi / 2, math.pi / 2, 60)
    z = cast_rays(grid.blocked, grid.resolution, grid.origin, true[0], true[1], true[2] + angles, 8.0)
    table = RangeTable.for_grid(grid, 8.0)
    offsets = np.array([[0, 0, 0], [0.3, 0, 0], [0, -0.3, 0], [0, 0, 0.2], [1.0, 0.5, 1.0]])
    ll = beam_log_likelihoods(table, true + offsets, z, angles, PARAMS[0])
    assert np.argmax(ll) == 0


def test_likelihood_field_hit_part_integrates_to_one_where_distance_is_the_range_error():
    # Synthetic check of the normalisation: with d = |z − z*| (a surface crossed at right angles,
    # free on both sides, e.g. a thin line obstacle), the density integrates to one over z.
    res = 0.005
    data = np.zeros((round(2.0 / res), round(10.0 / res)), dtype=np.int8)
    data[:, round(4.0 / res)] = 100  # a 5 mm thin wall at x = 4 m, map borders ≥ 1 m = 5σ away
    grid = OccupancyGrid(data=data, resolution=res, name="line")
    max_range, z_max, z_rand, bin_w, sigma = 7.0, 0.05, 0.1, 0.05, 0.2
    z_hit = 1.0 - z_max - z_rand
    field = LikelihoodField(grid, z_hit, z_rand, sigma, max_range, max_distance=5.0)
    pose = np.array([[1.0025, 1.0025, 0.0]])
    zs = np.arange(0.0, max_range - bin_w, 0.0025)
    ll = np.array([likelihood_field_range_finder_model(field, pose, np.array([z]), np.zeros(1), z_max, z_rand, bin_w)[0]
                   for z in zs])
    total = np.trapezoid(np.exp(ll), zs) + z_max + z_rand * bin_w / max_range  # plus the max-range bin
    assert total == pytest.approx(1.0, abs=0.02)


def test_likelihood_field_peaks_at_the_true_pose():
    from filters.raycast import cast_rays

    grid = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0)])
    true = np.array([1.2, 2.9, 0.4])
    angles = np.linspace(-math.pi / 2, math.pi / 2, 60)
    z = cast_rays(grid.blocked, grid.resolution, grid.origin, true[0], true[1], true[2] + angles, 8.0)
    field = LikelihoodField.for_grid(grid, 0.85, 0.1, 0.2, 8.0, 2.0)
    assert field.log_field.flags.writeable is False
    offsets = np.array([[0, 0, 0], [0.3, 0, 0], [0, -0.3, 0], [0, 0, 0.2]])
    ll = likelihood_field_range_finder_model(field, true + offsets, z, angles, 0.05, 0.1, 0.05)
    assert np.argmax(ll) == 0


def test_fused_range_table_path_equals_the_two_pass_path():
    # The filter's fused kernel (RangeTable) and the generic two-pass path give the same
    # log-likelihoods, including blocked, off-map and non-finite-heading particles.
    from filters.raycast import RangeTable

    grid = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0)])
    table = RangeTable.for_grid(grid, 8.0, 90)

    class TwoPass:
        def ranges(self, poses, beam_angles, out=None):
            return table.ranges(poses, beam_angles, out=out)

    rng = np.random.default_rng(3)
    n = 6000  # above SORT_MIN_PARTICLES: weighed in table order, then put back
    poses = np.c_[rng.uniform(-0.5, 6.5, n), rng.uniform(-0.5, 4.5, n), rng.uniform(-7, 7, n)]
    poses[0, 2] = np.nan
    angles = np.linspace(-math.pi / 2, math.pi / 2, 37)
    z = rng.uniform(0.0, 8.0, angles.size)
    z[5] = 8.0
    fused = beam_log_likelihoods(table, poses, z, angles, PARAMS[0], 0.3)
    two_pass = beam_log_likelihoods(TwoPass(), poses, z, angles, PARAMS[0], 0.3)
    np.testing.assert_array_equal(fused, two_pass)
    assert np.all(np.isfinite(fused))
    few = beam_log_likelihoods(table, poses[:100], z, angles, PARAMS[0], 0.3)  # in input order
    np.testing.assert_array_equal(few, fused[:100])
    for size in (0, 1, 31, 32, 33):  # the kernel's blocks of TOUCH_BLOCK particles, whole and partial
        part = beam_log_likelihoods(table, poses[1:1 + size], z, angles, PARAMS[0], 0.3)
        np.testing.assert_array_equal(part, two_pass[1:1 + size])


def test_scan_likelihood_is_the_bilinear_interpolation_of_the_sensor_table_bit_for_bit():
    # The sensor table's rows are computed on demand by the density's formula, so they equal
    # beam_log_density_table at the grid readings to the bit; a scan's likelihood is those rows
    # interpolated in z, then in z*, whatever the order in which pose sets read them (the
    # filter weighs the recovery's candidates and its particles with one scan).
    from filters.mcl import beam_model
    from filters.raycast import RangeTable

    grid = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0)])
    table = RangeTable.for_grid(grid, 8.0, 90)
    rng = np.random.default_rng(5)
    angles = np.linspace(-math.pi, math.pi, 41)
    z = rng.uniform(0.0, 8.0, angles.size)
    z[3], z[4], z[5] = 8.0, 9.5, 2.0  # maximum, beyond it (clipped), exactly on a grid reading
    # parameters no other test uses, so that the shared table starts empty
    params, quantum = BeamModelParams(0.7, 0.1, 0.05, 0.15, 0.2, 0.1, 8.0, 0.05), 0.02
    sensor = beam_model.sensor_model_table(params, quantum)
    assert sensor.rows_computed == 0
    grid_readings = np.linspace(0.0, 8.0, sensor.z_exp.size)
    full, inv_spacing = beam_model.beam_log_density_table(grid_readings, params, quantum)
    last = full.shape[1] - 1

    def row(reading):
        f = min(max(reading, 0.0), 8.0) * inv_spacing
        i = int(f)
        if i >= last or f == i:
            return full[min(i, last)]
        s = f - i
        return full[i] * (1.0 - s) + full[i + 1] * s

    rows = [row(reading) for reading in z]

    def reference(poses):
        ranges = table.ranges(poses, angles)
        out = np.empty(poses.shape[0])
        for n in range(poses.shape[0]):
            acc = 0.0
            for b in range(angles.size):
                f = ranges[n, b] * inv_spacing
                if not f > 0.0:
                    acc += rows[b][0]
                elif int(f) >= last:
                    acc += rows[b][-1]
                else:
                    k, t = int(f), f - int(f)
                    acc += rows[b][k] * (1.0 - t) + rows[b][k + 1] * t
            out[n] = 0.4 * acc
        return out

    beam_model._LAST_SCAN.clear()
    few = np.c_[rng.uniform(1, 1.2, 20), rng.uniform(1, 1.2, 20), rng.uniform(-3, 3, 20)]
    many = np.c_[rng.uniform(-0.5, 6.5, 500), rng.uniform(-0.5, 4.5, 500), rng.uniform(-7, 7, 500)]
    for poses in (few, many, few):
        got = beam_log_likelihoods(table, poses, z, angles, params, 0.4, quantum=quantum)
        np.testing.assert_array_equal(got, reference(poses))
    # two rows per reading at most; one for readings on the grid and at or beyond the maximum
    assert 0 < sensor.rows_computed <= 2 * angles.size - 3
    np.testing.assert_array_equal(sensor.log_density[sensor.ready], full[sensor.ready])


@pytest.mark.parametrize("params", PARAMS[:3])
def test_scan_rows_follow_the_density_within_the_interpolation_bound(params):
    # Off the grid readings the rows interpolate log p in z: within h²/(3σ²) of the density's
    # own values (beam_log_density_table at the readings themselves), except within one grid
    # step of the jumps at z = z* and at the edge of the maximum-range bin.
    from filters.mcl import beam_model

    quantum = 0.02
    rng = np.random.default_rng(7)
    z = rng.uniform(0.0, params.max_range - params.max_range_bin - quantum, 300)
    exact, _ = beam_model.beam_log_density_table(z, params, quantum)
    rows = beam_model.sensor_model_table(params, quantum).scan_rows(z)
    z_exp = np.linspace(0.0, params.max_range, exact.shape[1])
    away = np.abs(z_exp[None, :] - z[:, None]) > quantum
    error = np.abs(rows - exact)[away]
    assert error.max() <= quantum**2 / (3 * params.sigma_hit**2)
    assert np.median(error) < 1e-5
