"""What a wall-mounted camera can see of the floor.

One function serves three users: the simulator (the *true* visible region, from the true
camera), automatic camera placement (does a candidate mount overlook enough floor?), and the
robot (its negative-information model, from the camera *it calibrated*). All of them ask the
same question — which floor cells does this camera image with nothing in the way — so they
share one answer.

A cell is visible when (1) it is free, (2) its centre, raised to ``height``, projects inside the
image, and (3) the straight 2-D segment on the map from the camera's floor position to that
centre crosses only free cells. Walls are taken to be full height, so a 2-D line of sight is the
whole occlusion test; the cell holding the camera itself is never tested, because a camera is
mounted *on* a wall and its floor position may round into the wall cell.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.camera_model import TsaiCamera
from filters.maps import KernelGrid, OccupancyGrid
from filters.raycast import traversal_start

# Border samples per image side when bounding the floor footprint; the footprint's edges are
# curves (radial distortion), so the bounding box is padded by a few cells as well.
_BORDER_SAMPLES = 64
_BBOX_PAD_CELLS = 3


@numba.njit(cache=True)
def _segments_clear(
    grid: KernelGrid, from_xy: NDArray[np.float64], to_xy: NDArray[np.float64], mount_cells: int = 0
) -> NDArray[np.bool_]:
    """Amanatides–Woo traversal of every cell each segment crosses; cells outside the grid block.

    The start cell is skipped (the camera's mount), and, when it is blocked or off the map, so
    are up to ``mount_cells`` blocked or off-map cells right after it (the rest of the wall the
    mount is in); the end cell is tested.
    """
    blocked, origin_x, origin_y, resolution = grid
    rows, cols = blocked.shape
    n = to_xy.shape[0]
    out = np.ones(n, dtype=np.bool_)
    for i in range(n):
        if from_xy.shape[0] == 1:
            gx0 = (from_xy[0, 0] - origin_x) / resolution
            gy0 = (from_xy[0, 1] - origin_y) / resolution
        else:
            gx0 = (from_xy[i, 0] - origin_x) / resolution
            gy0 = (from_xy[i, 1] - origin_y) / resolution
        gx1 = (to_xy[i, 0] - origin_x) / resolution
        gy1 = (to_xy[i, 1] - origin_y) / resolution
        col = math.floor(gx0)
        row = math.floor(gy0)
        end_col = math.floor(gx1)
        end_row = math.floor(gy1)
        dx = gx1 - gx0
        dy = gy1 - gy0
        step_c, t_max_x, t_delta_x = traversal_start(gx0, col, dx)
        step_r, t_max_y, t_delta_y = traversal_start(gy0, row, dy)
        steps = abs(end_col - col) + abs(end_row - row)
        # a start in a free cell has no mount to get out of (a camera facing its own wall)
        inside = row < 0 or row >= rows or col < 0 or col >= cols or blocked[row, col]
        in_mount = 0 if inside else mount_cells
        for _ in range(steps):
            if t_max_x < t_max_y:
                col += step_c
                t_max_x += t_delta_x
            else:
                row += step_r
                t_max_y += t_delta_y
            if row < 0 or row >= rows or col < 0 or col >= cols or blocked[row, col]:
                if in_mount < mount_cells:
                    # still in the wall the start is mounted in (or beyond the map's edge, for a
                    # camera on the outer wall whose estimated centre lies just outside the map)
                    in_mount += 1
                    continue
                out[i] = False
                break
            in_mount = mount_cells  # out of the mount: every blocked cell from here on blocks
    return out


def line_of_sight(
    grid: OccupancyGrid, from_xy: ArrayLike, to_xy: ArrayLike, mount_depth: float = 0.0
) -> NDArray[np.bool_]:
    """Whether the straight segment from ``from_xy`` (2,) — or one start per target, (N, 2) — to
    each of ``to_xy`` (N, 2) crosses only free cells, not counting the cell holding the start
    nor — when that cell is blocked or off the map — the blocked or off-map cells within
    ``mount_depth`` metres through which the segment leaves it.

    Why the start is exempt: cameras are mounted on walls; their floor position may lie in the
    wall cell they hang on — and a *calibrated* camera's position, a few centimetres off the
    true one, may lie a cell or two deeper in the wall or just beyond the map's edge (on the nav2
    warehouse's 3 cm cells, one camera's estimated centre, 5 cm off, lay two cells outside the
    map and saw no floor at all). Otherwise cells outside the map block.
    """
    if not (math.isfinite(mount_depth) and mount_depth >= 0.0):
        raise ValueError(f"line_of_sight: mount_depth must be a finite number >= 0, got {mount_depth!r}")
    targets = np.ascontiguousarray(np.asarray(to_xy, dtype=np.float64).reshape(-1, 2))
    starts = np.ascontiguousarray(np.asarray(from_xy, dtype=np.float64).reshape(-1, 2))
    if starts.shape[0] not in (1, targets.shape[0]):
        raise ValueError(f"from_xy must be one point or one per target, got {starts.shape[0]} for {targets.shape[0]}")
    if targets.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    if not (np.all(np.isfinite(targets)) and np.all(np.isfinite(starts))):
        raise ValueError("line_of_sight: points must be finite")
    return _segments_clear(grid.kernel_grid, starts, targets, math.floor(mount_depth / grid.resolution + 1e-9))


def _footprint_cell_box(camera: TsaiCamera, grid: OccupancyGrid, height: float) -> tuple[int, int, int, int]:
    """Row/col bounds (inclusive start, exclusive end) of the image's footprint on the plane at
    ``height``, so that only cells near the footprint are projected. The whole grid when some
    border ray does not come down to the plane (a camera looking at the horizon)."""
    w, h = camera.intrinsics.width, camera.intrinsics.height
    u = np.linspace(-0.5, w - 0.5, _BORDER_SAMPLES)
    v = np.linspace(-0.5, h - 0.5, _BORDER_SAMPLES)
    border = np.concatenate(
        [
            np.stack([u, np.full_like(u, -0.5)], axis=1),
            np.stack([u, np.full_like(u, h - 0.5)], axis=1),
            np.stack([np.full_like(v, -0.5), v], axis=1),
            np.stack([np.full_like(v, w - 0.5), v], axis=1),
        ]
    )
    ground = camera.pixels_to_plane(border, z=height)
    rows, cols = grid.shape
    if not np.all(np.isfinite(ground)):
        return 0, rows, 0, cols
    lo = grid.world_to_cell(ground.min(axis=0))
    hi = grid.world_to_cell(ground.max(axis=0))
    r0 = int(np.clip(lo[0] - _BBOX_PAD_CELLS, 0, rows))
    r1 = int(np.clip(hi[0] + _BBOX_PAD_CELLS + 1, 0, rows))
    c0 = int(np.clip(lo[1] - _BBOX_PAD_CELLS, 0, cols))
    c1 = int(np.clip(hi[1] + _BBOX_PAD_CELLS + 1, 0, cols))
    return r0, r1, c0, c1


#: How deep (m) in the wall it hangs on a camera's centre may lie: a calibrated centre is a few
#: centimetres off the true one (see :func:`line_of_sight`).
CAMERA_MOUNT_DEPTH = 0.15


def visible_floor_mask(
    camera: TsaiCamera, grid: OccupancyGrid, height: float = 0.0, mount_depth: float = CAMERA_MOUNT_DEPTH
) -> NDArray[np.bool_]:
    """(H, W) mask of the free cells whose centre at ``height`` the camera images unobstructed.

    ``height`` > 0 asks where a point at that height (e.g. the robot's marker) would be seen;
    ``mount_depth``: the wall cells right at the camera's centre that do not obstruct
    (:func:`line_of_sight`).
    """
    if not math.isfinite(height):
        raise ValueError(f"height must be finite, got {height!r}")
    mask = np.zeros(grid.shape, dtype=bool)
    r0, r1, c0, c1 = _footprint_cell_box(camera, grid, height)
    if r0 >= r1 or c0 >= c1:
        return mask
    free_rows, free_cols = np.nonzero(grid.free[r0:r1, c0:c1])
    if free_rows.size == 0:
        return mask
    free_rows += r0
    free_cols += c0
    centres = grid.cell_to_world(np.stack([free_rows, free_cols], axis=1))
    points = np.concatenate([centres, np.full((centres.shape[0], 1), float(height))], axis=1)
    in_view = camera.in_image(camera.project(points))
    if not np.any(in_view):
        return mask
    seen = line_of_sight(grid, camera.centre[:2], centres[in_view], mount_depth)
    mask[free_rows[in_view][seen], free_cols[in_view][seen]] = True
    return mask
