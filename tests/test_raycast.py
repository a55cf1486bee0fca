"""Ray casting: exact traversal against analytic answers and a brute-force reference, its edge
cases, and the filter's expected-range table (accuracy, read-only caches, memory budget)."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmcl_env.assets import BUILTIN_MAPS
from filters.maps import OccupancyGrid, load_map
from filters.raycast import (
    RANGE_LEVELS,
    RangeTable,
    cast_rays,
    cast_rays_reference,
    lookup_cell,
    lookup_range_in_cell,
    lookup_range_one,
    lookup_ranges_kernel,
    range_in_row,
)

MAX_RANGE = 8.0

# A box room: 50 × 30 cells of 0.1 m, origin (-1, 2), walls two cells thick on every side, so the
# free interior is exactly [-0.8, 3.8] × [2.2, 4.8].
BOX_RES = 0.1
BOX_ORIGIN = (-1.0, 2.0)
BOX_BLOCKED = np.ones((30, 50), dtype=bool)
BOX_BLOCKED[2:-2, 2:-2] = False
BOX_X0, BOX_X1 = BOX_ORIGIN[0] + 2 * BOX_RES, BOX_ORIGIN[0] + 48 * BOX_RES
BOX_Y0, BOX_Y1 = BOX_ORIGIN[1] + 2 * BOX_RES, BOX_ORIGIN[1] + 28 * BOX_RES


def box_distance(x: np.ndarray, y: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Exact distance from inside the box room to its walls."""
    dx, dy = np.cos(angle), np.sin(angle)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tx = np.where(dx > 0, (BOX_X1 - x) / dx, np.where(dx < 0, (BOX_X0 - x) / dx, np.inf))
        ty = np.where(dy > 0, (BOX_Y1 - y) / dy, np.where(dy < 0, (BOX_Y0 - y) / dy, np.inf))
    return np.minimum(tx, ty)


def box_grid() -> OccupancyGrid:
    return OccupancyGrid(data=np.where(BOX_BLOCKED, 100, 0).astype(np.int8), resolution=BOX_RES, origin=BOX_ORIGIN,
                         name="box-room")


def random_free_rays(grid: OccupancyGrid, n: int, seed: int) -> np.ndarray:
    return grid.sample_free_poses(np.random.default_rng(seed), n)


def cast_poses(grid: OccupancyGrid, poses: np.ndarray, max_range: float = MAX_RANGE, **kwargs) -> np.ndarray:
    return cast_rays(grid.blocked, grid.resolution, grid.origin, poses[:, 0], poses[:, 1], poses[:, 2], max_range,
                     **kwargs)


# ====================================================================== exact traversal
def test_box_room_distances_are_exact():
    rng = np.random.default_rng(0)
    n = 20_000
    x = rng.uniform(BOX_X0, BOX_X1, n)
    y = rng.uniform(BOX_Y0, BOX_Y1, n)
    angle = rng.uniform(-np.pi, np.pi, n)
    got = cast_rays(BOX_BLOCKED, BOX_RES, BOX_ORIGIN, x, y, angle, 10.0)
    np.testing.assert_allclose(got, box_distance(x, y, angle), rtol=0, atol=1e-9)
    capped = cast_rays(BOX_BLOCKED, BOX_RES, BOX_ORIGIN, x, y, angle, 1.0)
    np.testing.assert_allclose(capped, np.minimum(box_distance(x, y, angle), 1.0), rtol=0, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(
    fx=st.floats(0.0, 1.0, exclude_max=True),
    fy=st.floats(0.0, 1.0, exclude_max=True),
    angle=st.floats(-4 * math.pi, 4 * math.pi),
)
def test_box_room_property(fx, fy, angle):
    # A micrometre inside: a start exactly on a wall face may round into the wall (and read 0), and
    # a grazing ray divides the start's rounding error by a tiny sine — hence the relative tolerance.
    x = BOX_X0 + 1e-6 + fx * (BOX_X1 - BOX_X0 - 2e-6)
    y = BOX_Y0 + 1e-6 + fy * (BOX_Y1 - BOX_Y0 - 2e-6)
    got = cast_rays(BOX_BLOCKED, BOX_RES, BOX_ORIGIN, x, y, angle, 10.0)[0]
    assert got == pytest.approx(box_distance(np.array(x), np.array(y), np.array(angle)), abs=1e-9, rel=1e-7)


@pytest.mark.parametrize(
    ("angle", "expected"),
    [(0.0, BOX_X1 - 0.55), (math.pi / 2, BOX_Y1 - 3.05), (math.pi, 0.55 - BOX_X0), (-math.pi / 2, 3.05 - BOX_Y0)],
)
def test_axis_aligned_rays_from_a_cell_centre_and_a_cell_corner(angle, expected):
    # (0.55, 3.05) is a cell centre; (0.5, 3.0) lies exactly on a cell corner.
    assert cast_rays(BOX_BLOCKED, BOX_RES, BOX_ORIGIN, 0.55, 3.05, angle, 10.0)[0] == pytest.approx(expected, abs=1e-12)
    corner_expected = box_distance(np.array(0.5), np.array(3.0), np.array(angle))
    assert cast_rays(BOX_BLOCKED, BOX_RES, BOX_ORIGIN, 0.5, 3.0, angle, 10.0)[0] == pytest.approx(corner_expected,
                                                                                               abs=1e-12)


def test_start_in_a_blocked_cell_or_off_the_map_reads_zero():
    angles = np.linspace(-np.pi, np.pi, 17)
    in_wall = cast_rays(BOX_BLOCKED, BOX_RES, BOX_ORIGIN, BOX_ORIGIN[0] + 0.05, 3.0, angles, 10.0)
    assert np.all(in_wall == 0.0)
    for x, y in [(BOX_ORIGIN[0] - 0.01, 3.0), (1.0, BOX_ORIGIN[1] + 3.0 + 1e-9), (1e30, -1e30)]:
        assert np.all(cast_rays(BOX_BLOCKED, BOX_RES, BOX_ORIGIN, x, y, angles, 10.0) == 0.0)


def test_ray_leaving_the_map_stops_at_its_edge():
    open_floor = np.zeros((20, 40), dtype=bool)  # no walls: the map's border is the only obstacle
    origin = (0.0, 0.0)
    got = cast_rays(open_floor, 0.05, origin, [0.3, 0.3, 1.0, 1.0], [0.5, 0.5, 0.2, 0.2],
                    [0.0, math.pi, math.pi / 2, -math.pi / 2], 10.0)
    np.testing.assert_allclose(got, [2.0 - 0.3, 0.3, 1.0 - 0.2, 0.2], atol=1e-12)
    diagonal = cast_rays(open_floor, 0.05, origin, 0.0, 0.0, math.atan2(1.0, 2.0), 10.0)[0]
    assert diagonal == pytest.approx(math.hypot(2.0, 1.0), abs=1e-12)  # corner to corner


def test_non_finite_input_gives_nan_and_broadcasting_and_parallel_agree():
    got = cast_rays(BOX_BLOCKED, BOX_RES, BOX_ORIGIN, [0.5, np.nan, 0.5], 3.0, [0.0, 0.0, np.inf], 10.0)
    assert got[0] == pytest.approx(BOX_X1 - 0.5) and np.isnan(got[1]) and np.isnan(got[2])
    rays = random_free_rays(box_grid(), 5000, seed=1)
    serial = cast_poses(box_grid(), rays)
    assert np.array_equal(serial, cast_poses(box_grid(), rays, parallel=True))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"resolution": 0.0}, "resolution"),
        ({"resolution": float("nan")}, "resolution"),
        ({"max_range": -1.0}, "max_range"),
        ({"blocked": np.zeros(5, dtype=bool)}, "blocked"),
        ({"origin": (0.0, float("inf"))}, "origin"),
    ],
)
def test_bad_grid_arguments_are_refused(kwargs, match):
    args = {"blocked": BOX_BLOCKED, "resolution": BOX_RES, "origin": BOX_ORIGIN, "max_range": 5.0} | kwargs
    with pytest.raises(ValueError, match=match):
        cast_rays(args["blocked"], args["resolution"], args["origin"], 0.5, 3.0, 0.0, args["max_range"])


@pytest.mark.parametrize("map_name", ["lse-arena", "willow-garage-office"])
def test_cast_rays_agrees_with_the_brute_force_reference_on_real_maps(map_name):
    grid = load_map(BUILTIN_MAPS[map_name])
    rays = random_free_rays(grid, 1500, seed=2)
    exact = cast_poses(grid, rays)
    reference = cast_rays_reference(grid.blocked, grid.resolution, grid.origin, rays[:, 0], rays[:, 1], rays[:, 2],
                                    MAX_RANGE)
    error = np.abs(exact - reference)
    assert np.mean(error <= grid.resolution) >= 0.99
    assert np.median(error) <= grid.resolution / 50
    # The reference samples every res/50 and so misses a cell the ray clips by less than that; a
    # much finer reference on the disagreeing rays must agree with the exact traversal.
    odd = np.nonzero(error > grid.resolution)[0]
    if odd.size:
        finer = cast_rays_reference(grid.blocked, grid.resolution, grid.origin, rays[odd, 0], rays[odd, 1],
                                    rays[odd, 2], MAX_RANGE, step_fraction=1e-4)
        np.testing.assert_allclose(exact[odd], finer, atol=grid.resolution * 1e-3)


# ====================================================================== the expected-range table
BEAMS = np.linspace(-np.pi / 2, np.pi / 2, 60)


def table_errors(grid: OccupancyGrid, table: RangeTable, n: int, seed: int) -> np.ndarray:
    poses = random_free_rays(grid, n, seed)
    looked_up = table.ranges(poses, BEAMS)
    headings = (poses[:, 2:3] + BEAMS).ravel()
    exact = cast_rays(grid.blocked, grid.resolution, grid.origin, np.repeat(poses[:, 0], BEAMS.size),
                      np.repeat(poses[:, 1], BEAMS.size), headings, table.max_range)
    return np.abs(looked_up - exact.reshape(looked_up.shape)) / grid.resolution


def _real_map_accuracy_cases():
    cases = [("lse-arena", 0.95), pytest.param("willow-garage-office", 0.85, marks=pytest.mark.slow)]
    if BUILTIN_MAPS["office"].is_file():  # the built-in office, the map the filter runs on
        cases.append(pytest.param("office", 0.95, marks=pytest.mark.slow))
    return cases


@pytest.mark.parametrize(("map_name", "min_within_one_cell"), _real_map_accuracy_cases())
def test_range_table_is_accurate_to_about_a_cell(map_name, min_within_one_cell):
    """Most beams within one cell; the rest are beams whose sub-cell shift makes them pass an
    obstacle's edge or graze a wall — commonest on Willow's cluttered 10 cm grid."""
    grid = load_map(BUILTIN_MAPS[map_name])
    table = RangeTable.for_grid(grid, MAX_RANGE)
    error_cells = table_errors(grid, table, 2000, seed=3)
    assert np.mean(error_cells <= 1.0) >= min_within_one_cell
    assert np.median(error_cells) <= 0.1


def test_range_table_on_the_box_room_and_exact_at_cell_centres_on_bin_headings():
    grid = box_grid()
    table = RangeTable.for_grid(grid, 10.0, n_headings=360)
    assert np.mean(table_errors(grid, table, 2000, seed=4) <= 1.0) >= 0.99
    rows, cols = np.nonzero(~grid.blocked)
    centres = grid.cell_to_world(np.stack([rows, cols], -1))
    bins = np.arange(0, 360, 7) * (2 * np.pi / 360)
    poses = np.column_stack([centres, np.zeros(len(centres))])
    looked_up = table.ranges(poses, bins)
    exact = cast_rays(grid.blocked, grid.resolution, grid.origin, np.repeat(centres[:, 0], bins.size),
                      np.repeat(centres[:, 1], bins.size), np.tile(bins, len(centres)), 10.0)
    np.testing.assert_allclose(looked_up.ravel(), exact, atol=table.quantum)


def test_range_table_special_poses():
    grid = box_grid()
    table = RangeTable.for_grid(grid, 10.0)
    poses = np.array([
        [BOX_ORIGIN[0] + 0.05, 3.0, 0.0],  # in the wall
        [-50.0, 3.0, 0.0],  # off the map
        [0.55, 3.05, np.nan],  # no heading
        [0.55, 3.05, 0.3],
        [0.55, 3.05, 0.3 + 4 * np.pi],  # unwrapped heading: same bins
        [0.55, 3.05, 0.3 - 6 * np.pi],
    ])
    got = table.ranges(poses, BEAMS)
    assert got.shape == (6, BEAMS.size)
    assert np.all(got[:2] == 0.0) and np.all(np.isnan(got[2]))
    np.testing.assert_allclose(got[4], got[3], atol=1e-9)
    np.testing.assert_allclose(got[5], got[3], atol=1e-9)
    buffer = np.empty((6, BEAMS.size))
    assert table.ranges(poses, BEAMS, out=buffer) is buffer
    with pytest.raises(ValueError, match="out"):
        table.ranges(poses, BEAMS, out=np.empty((6, 3)))
    with pytest.raises(ValueError, match="poses"):
        table.ranges(np.zeros((4, 2)), BEAMS)


@numba.njit
def _user_fused_kernel(range_table, poses, beams, out):
    for n in range(poses.shape[0]):
        for b in range(beams.shape[0]):
            out[n, b] = lookup_range_one(range_table, poses[n, 0], poses[n, 1], poses[n, 2] + beams[b])


@numba.njit
def _user_cell_kernel(range_table, poses, beams, by_cell, by_row):
    # the per-particle half (lookup_cell) once, then each beam — from the table or the cell's row
    args_table, cell_index, inv_direction, ox, oy, res, max_range = range_table
    bins_per_radian = args_table.shape[1] / (2.0 * np.pi)
    quantum = max_range / RANGE_LEVELS
    for n in range(poses.shape[0]):
        cell = lookup_cell(cell_index, ox, oy, res, poses[n, 0], poses[n, 1])
        index, offset_x, offset_y = cell
        for b in range(beams.shape[0]):
            position = (poses[n, 2] + beams[b]) * bins_per_radian + 0.5
            by_cell[n, b] = lookup_range_in_cell(range_table, cell, position)
            by_row[n, b] = range_in_row(args_table[index], inv_direction, quantum, max_range, offset_x, offset_y,
                                        position)


def test_kernel_pieces_compose_in_a_user_kernel():
    grid = load_map(BUILTIN_MAPS["lse-arena"])
    table = RangeTable.for_grid(grid, MAX_RANGE)
    poses = np.vstack([random_free_rays(grid, 300, seed=5), [[-1.0, -1.0, 0.0]]])
    fused = np.empty((poses.shape[0], BEAMS.size))
    _user_fused_kernel(table.kernel_table, poses, BEAMS, fused)
    direct = np.empty_like(fused)
    lookup_ranges_kernel(table.kernel_table, poses, BEAMS, direct)
    np.testing.assert_allclose(fused, direct, atol=1e-12)
    np.testing.assert_array_equal(direct, table.ranges(poses, BEAMS))
    inside = poses[:-1]  # lookup_cell's −1 (off the map) is for the caller to handle
    by_cell, by_row = np.empty((inside.shape[0], BEAMS.size)), np.empty((inside.shape[0], BEAMS.size))
    _user_cell_kernel(table.kernel_table, inside, BEAMS, by_cell, by_row)
    np.testing.assert_array_equal(by_cell, direct[:-1])
    np.testing.assert_array_equal(by_row, direct[:-1])
    args = table.kernel_table  # the vectorised lookup_cell agrees with it, off the map included
    expected_rows = [lookup_cell(args[1], args[3], args[4], args[5], x, y)[0] for x, y, _ in poses]
    np.testing.assert_array_equal(table.rows_of(poses), expected_rows)


def test_range_table_arrays_are_read_only_and_cached_by_map_content():
    path = BUILTIN_MAPS["lse-arena"]
    table = RangeTable.for_grid(load_map(path), MAX_RANGE)
    for array in (table.table, table.cell_index, table.inv_direction):
        assert not array.flags.writeable
        with pytest.raises(ValueError):
            array[0] = 0
    assert RangeTable.for_grid(load_map(path), MAX_RANGE) is table  # a fresh load, same content
    assert RangeTable.for_grid(load_map(path), MAX_RANGE, n_headings=180) is not table
    assert RangeTable.for_grid(load_map(path), 4.0) is not table
    assert table.table.dtype == np.uint16
    assert table.table.shape == (int((table.cell_index >= 0).sum()), 360)
    assert table.nbytes >= table.table.nbytes + table.cell_index.nbytes
    assert table.build_seconds > 0


def test_range_table_over_budget_names_the_map_the_size_and_the_remedy():
    grid = load_map(BUILTIN_MAPS["willow-garage-office"])
    with pytest.raises(ValueError, match=r"willow.*MiB.*n_headings") as raised:
        RangeTable.for_grid(grid, MAX_RANGE, memory_budget_bytes=10 * 2**20)
    assert "fewer heading bins" in str(raised.value)
    with pytest.raises(ValueError, match="n_headings"):
        RangeTable(BOX_BLOCKED, BOX_RES, BOX_ORIGIN, 5.0, n_headings=2)


def test_range_table_disk_cache_round_trip(tmp_path, monkeypatch):
    """A table kept on disk is mapped back identical and read-only; a damaged file is rebuilt."""
    from filters.maps import load_map
    from filters.raycast import RangeTable

    monkeypatch.setenv("COOPMCL_CACHE_DIR", str(tmp_path))
    grid = load_map(BUILTIN_MAPS["lse-arena"])
    RangeTable.clear_cache()
    built = RangeTable.for_grid(grid, 4.0, n_headings=90)
    assert built.source == "built"
    files = list((tmp_path / "range-tables").glob("*.npy"))
    assert len(files) == 1
    RangeTable.clear_cache()
    mapped = RangeTable.for_grid(grid, 4.0, n_headings=90)
    assert mapped.source == str(files[0])
    assert np.array_equal(mapped.table, built.table) and not mapped.table.flags.writeable
    poses = grid.sample_free_poses(np.random.default_rng(0), 50)
    angles = np.linspace(-np.pi / 2, np.pi / 2, 9)
    assert np.array_equal(mapped.ranges(poses, angles), built.ranges(poses, angles))
    np.save(files[0], np.zeros((3, 3), np.uint16))  # wrong shape: ignored and rebuilt
    RangeTable.clear_cache()
    rebuilt = RangeTable.for_grid(grid, 4.0, n_headings=90)
    assert rebuilt.source == "built" and np.array_equal(rebuilt.table, built.table)
    RangeTable.clear_cache()
