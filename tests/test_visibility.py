"""Camera visibility: line of sight on the map and the visible floor mask, each checked against an
independent brute-force computation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopmcl_env.world.office import build_office_grid, office_intrinsics
from filters.camera_model import TsaiCamera
from filters.maps import OccupancyGrid
from filters.visibility import line_of_sight, visible_floor_mask


def _crossed_cells(grid: OccupancyGrid, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Every (row, col) the segment p→q passes through, from where it crosses grid lines: the
    parameters of all crossings split the segment into pieces, each inside one cell."""
    g0 = (p - np.asarray(grid.origin)) / grid.resolution
    g1 = (q - np.asarray(grid.origin)) / grid.resolution
    ts = [0.0, 1.0]
    for axis in (0, 1):
        if g1[axis] != g0[axis]:
            lo, hi = sorted((g0[axis], g1[axis]))
            lines = np.arange(math.floor(lo) + 1, math.ceil(hi))
            ts.extend(((lines - g0[axis]) / (g1[axis] - g0[axis])).tolist())
    ts = np.unique(np.clip(ts, 0.0, 1.0))
    mids = (ts[:-1] + ts[1:]) / 2.0
    cells = np.floor(g0 + mids[:, None] * (g1 - g0)).astype(int)
    return cells[:, ::-1]  # (col, row) → (row, col)


def _brute_line_of_sight(grid: OccupancyGrid, p: np.ndarray, q: np.ndarray) -> bool:
    start = np.floor((p - np.asarray(grid.origin)) / grid.resolution).astype(int)[::-1]
    for row, col in _crossed_cells(grid, p, q):
        if row == start[0] and col == start[1]:
            continue
        if not (0 <= row < grid.shape[0] and 0 <= col < grid.shape[1]) or grid.blocked[row, col]:
            return False
    return True


def _random_grid(seed: int) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    data = np.where(rng.random((45, 60)) < 0.08, 100, 0).astype(np.int8)
    return OccupancyGrid(data=data, resolution=0.1, origin=(-1.3, 2.2), name=f"random{seed}")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_line_of_sight_matches_brute_force_on_random_grids(seed):
    grid = _random_grid(seed)
    rng = np.random.default_rng(100 + seed)
    lo = np.array(grid.origin) - 0.3
    hi = np.array(grid.origin) + np.array([grid.width_m, grid.height_m]) + 0.3
    starts = rng.uniform(lo, hi, size=(400, 2))
    ends = rng.uniform(lo, hi, size=(400, 2))
    fast = line_of_sight(grid, starts, ends)
    slow = np.array([_brute_line_of_sight(grid, p, q) for p, q in zip(starts, ends, strict=True)])
    assert np.array_equal(fast, slow)
    assert 0 < fast.sum() < fast.size  # both answers occur


def test_line_of_sight_rules():
    data = np.zeros((10, 10), dtype=np.int8)
    data[:, 5] = 100  # a wall at x in [0.5, 0.6)
    grid = OccupancyGrid(data=data, resolution=0.1)
    # across the wall: blocked; along one side: clear
    assert line_of_sight(grid, (0.15, 0.5), [(0.85, 0.5), (0.15, 0.95)]).tolist() == [False, True]
    # the start cell is the mount and never blocks, even inside the wall
    assert line_of_sight(grid, (0.55, 0.5), [(0.85, 0.5), (0.15, 0.5)]).tolist() == [True, True]
    # a blocked end cell blocks; leaving the map blocks
    assert line_of_sight(grid, (0.15, 0.5), [(0.55, 0.5), (0.15, 1.5)]).tolist() == [False, False]
    assert line_of_sight(grid, (0.15, 0.5), np.zeros((0, 2))).shape == (0,)
    with pytest.raises(ValueError, match="finite"):
        line_of_sight(grid, (0.15, 0.5), [(np.nan, 0.5)])
    with pytest.raises(ValueError, match="mount_depth"):
        line_of_sight(grid, (0.15, 0.5), [(0.15, 0.6)], mount_depth=-0.1)


def test_line_of_sight_ignores_the_wall_a_camera_is_mounted_in_and_nothing_more():
    data = np.zeros((10, 10), dtype=np.int8)
    data[:, 3:6] = 100  # a wall three cells thick, x in [0.3, 0.6)
    data[:, 8] = 100  # and another at x in [0.8, 0.9)
    grid = OccupancyGrid(data=data, resolution=0.1)
    mount, floor, behind = (0.35, 0.5), (0.75, 0.5), (0.95, 0.5)
    # a centre in the wall's first cell: the two wall cells after it block, unless within mount_depth
    assert line_of_sight(grid, mount, [floor]).tolist() == [False]
    assert line_of_sight(grid, mount, [floor], mount_depth=0.1).tolist() == [False]
    assert line_of_sight(grid, mount, [floor, behind], mount_depth=0.2).tolist() == [True, False]
    # the mount's allowance is for a start inside a wall only, not for a wall met later
    assert line_of_sight(grid, (0.65, 0.5), [behind], mount_depth=0.15).tolist() == [False]
    assert line_of_sight(grid, (0.25, 0.5), [floor], mount_depth=0.5).tolist() == [False]
    # a centre just beyond the map's edge (a camera on the outer wall)
    edge = OccupancyGrid(data=np.zeros((10, 10), dtype=np.int8), resolution=0.1)
    assert line_of_sight(edge, (0.5, -0.15), [(0.5, 0.5)]).tolist() == [False]
    assert line_of_sight(edge, (0.5, -0.15), [(0.5, 0.5)], mount_depth=0.15).tolist() == [True]


def _office_camera(x: float, y: float, z: float, yaw_deg: float, pitch_deg: float) -> TsaiCamera:
    return TsaiCamera.from_mount(
        office_intrinsics(161.0, 119.5), (x, y, z), math.radians(yaw_deg), math.radians(pitch_deg)
    )


@pytest.mark.parametrize(
    ("camera", "height"),
    [
        (_office_camera(6.15, 6.98, 2.8, -20.0, 50.0), 0.0),
        (_office_camera(23.3, 8.78, 2.7, -145.0, 48.0), 0.0),
        (_office_camera(10.0, 6.0, 2.9, 90.0, 20.0), 0.0),  # shallow: looks through a door into a room
        (_office_camera(6.15, 6.98, 2.8, -20.0, 50.0), 0.45),  # where a marker 0.45 m up is seen
    ],
)
def test_visible_floor_mask_agrees_with_an_independent_check(camera, height):
    grid = build_office_grid()
    mask = visible_floor_mask(camera, grid, height=height)
    assert mask.shape == grid.shape and mask.dtype == bool
    assert not np.any(mask & grid.blocked)
    rng = np.random.default_rng(7)
    # random cells: half anywhere, half near the visible region so both answers are well sampled
    anywhere = np.stack([rng.integers(0, grid.shape[0], 1500), rng.integers(0, grid.shape[1], 1500)], axis=1)
    seen_rows, seen_cols = np.nonzero(mask)
    pick = rng.integers(0, seen_rows.size, 1500)
    near = np.stack([seen_rows[pick], seen_cols[pick]], axis=1) + rng.integers(-6, 7, (1500, 2))
    cells = np.clip(np.concatenate([anywhere, near]), 0, np.array(grid.shape) - 1)
    centres = grid.cell_to_world(cells)
    pixels = camera.project(np.concatenate([centres, np.full((len(centres), 1), height)], axis=1))
    expected = np.array(
        [
            bool(grid.free[r, c]) and bool(camera.in_image(px)) and _brute_line_of_sight(grid, camera.centre[:2], xy)
            for (r, c), px, xy in zip(cells, pixels, centres, strict=True)
        ]
    )
    assert np.array_equal(mask[cells[:, 0], cells[:, 1]], expected)
    assert expected.sum() > 300 and (~expected).sum() > 300


def test_visible_floor_mask_is_empty_when_nothing_below_is_in_view():
    grid = build_office_grid()
    looking_up = _office_camera(5.6, 6.98, 2.8, -15.0, -30.0)
    assert not visible_floor_mask(looking_up, grid).any()
    # points at the camera's own height lie on the horizon, above a camera pitched down 48°
    assert not visible_floor_mask(_office_camera(5.6, 6.98, 2.8, -15.0, 48.0), grid, height=2.8).any()
    # a camera facing its own wall (no door in front) sees nothing behind it
    facing_wall = _office_camera(3.0, 6.98, 2.8, 90.0, 45.0)
    assert not visible_floor_mask(facing_wall, grid).any()


def test_visible_floor_mask_is_fast_enough_for_camera_placement():
    import time

    grid = build_office_grid()
    camera = _office_camera(5.6, 6.98, 2.8, -15.0, 48.0)
    visible_floor_mask(camera, grid)  # compile
    start = time.perf_counter()
    for _ in range(10):
        visible_floor_mask(camera, grid)
    assert (time.perf_counter() - start) / 10 < 0.05
