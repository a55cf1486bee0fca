"""Ray casting on an occupancy grid: exact grid traversal, a brute-force reference, and the
particle filter's precomputed expected-range table.

Who uses what
-------------
* :func:`cast_rays` — exact Amanatides–Woo traversal (compiled with numba). The simulator's laser
  uses it for the *true* ranges, and :class:`RangeTable` uses it to fill its table.
* :func:`cast_rays_reference` — a deliberately naive, independent pure-numpy sampler. Only tests
  and benchmarks use it, to check :func:`cast_rays` and to say how much faster it is.
* :class:`RangeTable` — the filter's expected-range backend: ranges precomputed from every free
  cell's centre for ``n_headings`` headings, looked up in a compiled kernel.

Why a table and not ray marching in the filter
----------------------------------------------
The filter's targets are 2,000 particles × 60 beams in about 1 ms, and 100,000 × 60 at 10 Hz or
better on one shared core: 1.2e8 and 6e7 expected ranges per second. Exact traversal costs one
step per cell crossed — an 8 m beam on a 5 cm grid crosses up to 160 cells — which is far too
slow for that; a table lookup costs one read per beam whatever the range, and the 60 beams of a
particle read one table row (one cell) that stays in cache (``train/bench_laser.py`` measures
both; the figures are in ``docs/speed.md``). The price is build time and memory, paid once per
map and cached, and an error set by the cell and heading quantisation, which a face correction
(see :func:`lookup_range_one`) keeps to a small fraction of a cell (``tests/test_raycast.py``).

Grid convention: ``blocked[row, col]``, row 0 at ``origin[1]``; a cell covers
``[origin + col·res, origin + (col+1)·res) × [origin + row·res, …)``. Outside the map counts as
blocked, so every ray ends at the latest on the map's border.
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from typing import Any, ClassVar

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.cache import cached_array, user_cache_dir
from filters.maps import KernelGrid

__all__ = [
    "RANGE_LEVELS",
    "KernelRangeTable",
    "RangeTable",
    "cast_ray_one",
    "cast_rays",
    "cast_rays_reference",
    "lookup_cell",
    "lookup_range_in_cell",
    "lookup_range_one",
    "lookup_ranges_kernel",
    "range_in_row",
    "traversal_start",
]

DEFAULT_MEMORY_BUDGET_BYTES = 1 << 30
#: Bump whenever the table's encoding or build changes: cached files of older formats are ignored.
RANGE_TABLE_FORMAT = 1
"""Largest table :class:`RangeTable` builds unless told otherwise (1 GiB)."""

_TWO_PI = 2.0 * math.pi

KernelRangeTable = tuple[NDArray[np.uint16], NDArray[np.int32], NDArray[np.float64], float, float, float, float]
"""A :class:`RangeTable` as one argument of a compiled kernel (:attr:`RangeTable.kernel_table`):
``(table, cell_index, inv_direction, origin_x, origin_y, resolution, max_range)``."""


# ====================================================================== exact traversal
@numba.njit(cache=True, inline="always")
def traversal_start(g: float, cell: int, d: float) -> tuple[int, float, float]:
    """Amanatides–Woo set-up along one grid axis, in cell units, for a ray at grid coordinate
    ``g`` (in cell ``cell``) moving ``d`` per unit of the ray parameter: the cell step (±1, 0 for
    a ray parallel to the axis), the parameter at the first cell boundary and between two."""
    if d > 0.0:
        return 1, (cell + 1.0 - g) / d, 1.0 / d
    if d < 0.0:
        return -1, (g - cell) / -d, -1.0 / d
    return 0, math.inf, math.inf


@numba.njit(cache=True, inline="always")
def _cast_ray_with_face(grid: KernelGrid, x: float, y: float, angle: float, max_range: float) -> tuple[float, int]:
    """Amanatides–Woo traversal: (distance, face). ``face`` says which cell face the ray hit:
    0 a vertical one (constant x), 1 a horizontal one (constant y), -1 none (start blocked or off
    the map, max range, or non-finite input)."""
    blocked, origin_x, origin_y, resolution = grid
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(angle)):
        return math.nan, -1
    height, width = blocked.shape
    gx = (x - origin_x) / resolution
    gy = (y - origin_y) / resolution
    if not (0.0 <= gx < width and 0.0 <= gy < height):
        return 0.0, -1
    col = math.floor(gx)
    row = math.floor(gy)
    if blocked[row, col]:
        return 0.0, -1
    dx = math.cos(angle)
    dy = math.sin(angle)
    # t is the distance along the ray in cell units; t_next_* the distance to the next vertical /
    # horizontal cell boundary, t_delta_* the distance between two of them.
    step_col, t_next_x, t_delta_x = traversal_start(gx, col, dx)
    step_row, t_next_y, t_delta_y = traversal_start(gy, row, dy)
    t_limit = max_range / resolution
    while True:
        if t_next_x < t_next_y:
            t = t_next_x
            col += step_col
            t_next_x += t_delta_x
            face = 0
        else:
            t = t_next_y
            row += step_row
            t_next_y += t_delta_y
            face = 1
        if t >= t_limit:
            return max_range, -1
        if col < 0 or col >= width or row < 0 or row >= height or blocked[row, col]:
            return min(t * resolution, max_range), face


@numba.njit(cache=True, inline="always")
def cast_ray_one(grid: KernelGrid, x: float, y: float, angle: float, max_range: float) -> float:
    """Distance from (x, y) along ``angle`` to the first blocked cell's boundary (Amanatides–Woo)
    on ``grid`` (:attr:`filters.maps.OccupancyGrid.kernel_grid`).

    A numba function, callable from other compiled kernels. Returns 0 if the start is blocked or
    off the map, ``max_range`` if nothing is hit before it, NaN for a non-finite input. Where the
    ray passes exactly through a cell corner it steps in y first (a measure-zero case).
    """
    return _cast_ray_with_face(grid, x, y, angle, max_range)[0]


@numba.njit(cache=True)
def _cast_rays_serial(grid, xs, ys, angles, max_range, out):
    for i in range(xs.shape[0]):
        out[i] = cast_ray_one(grid, xs[i], ys[i], angles[i], max_range)


@numba.njit(cache=True, parallel=True)
def _cast_rays_parallel(grid, xs, ys, angles, max_range, out):
    for i in numba.prange(xs.shape[0]):
        out[i] = cast_ray_one(grid, xs[i], ys[i], angles[i], max_range)


def _check_grid_args(
    blocked: ArrayLike, resolution: float, origin: tuple[float, float], max_range: float
) -> NDArray[np.bool_]:
    grid = np.ascontiguousarray(blocked, dtype=np.bool_)
    if grid.ndim != 2 or grid.size == 0:
        raise ValueError(f"blocked must be a non-empty 2-D array, got shape {grid.shape}")
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a positive number, got {resolution!r}")
    if len(origin) < 2 or not all(math.isfinite(float(v)) for v in origin[:2]):
        raise ValueError(f"origin must be a finite (x, y), got {origin!r}")
    if not (math.isfinite(max_range) and max_range > 0):
        raise ValueError(f"max_range must be a positive number, got {max_range!r}")
    return grid


def _ray_arrays(xs: ArrayLike, ys: ArrayLike, angles: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    bx, by, ba = np.broadcast_arrays(
        np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64), np.asarray(angles, dtype=np.float64)
    )
    return tuple(np.ascontiguousarray(a).reshape(-1) for a in (bx, by, ba))


def cast_rays(
    blocked: NDArray[np.bool_],
    resolution: float,
    origin: tuple[float, float],
    xs: ArrayLike,
    ys: ArrayLike,
    angles: ArrayLike,
    max_range: float,
    *,
    parallel: bool = False,
) -> NDArray[np.float64]:
    """Exact distances (m) from each start (xs[i], ys[i]) along angles[i] to the first blocked
    cell's boundary, capped at ``max_range``.

    ``xs``, ``ys``, ``angles`` broadcast against each other (e.g. one start, many angles); the
    result is flat, shape (M,). 0 where the start is blocked or off the map; NaN for non-finite
    inputs. ``parallel=True`` spreads the rays over numba's threads (worth it for 1e5+ rays).
    """
    grid = _check_grid_args(blocked, resolution, origin, max_range)
    x, y, a = _ray_arrays(xs, ys, angles)
    out = np.empty(x.shape[0], dtype=np.float64)
    kernel = _cast_rays_parallel if parallel else _cast_rays_serial
    kernel((grid, float(origin[0]), float(origin[1]), float(resolution)), x, y, a, float(max_range), out)
    return out


# ====================================================================== brute-force reference
def cast_rays_reference(
    blocked: NDArray[np.bool_],
    resolution: float,
    origin: tuple[float, float],
    xs: ArrayLike,
    ys: ArrayLike,
    angles: ArrayLike,
    max_range: float,
    step_fraction: float = 1.0 / 50.0,
) -> NDArray[np.float64]:
    """The same quantity as :func:`cast_rays`, by brute force: sample each ray every
    ``step_fraction × resolution`` metres and report the first sample that falls in a blocked
    (or off-map) cell. Shares no code with :func:`cast_rays`, so the two check each other.

    Error: the result overshoots by less than one step; a ray that clips a cell's corner by less
    than a step misses that cell. Slow by design — tests and benchmarks only.
    """
    grid = _check_grid_args(blocked, resolution, origin, max_range)
    x, y, a = _ray_arrays(xs, ys, angles)
    height, width = grid.shape
    step = resolution * step_fraction
    t = np.arange(0.0, max_range + step, step)
    out = np.empty(x.shape[0], dtype=np.float64)
    chunk = max(1, 2_000_000 // t.size)
    for start in range(0, x.shape[0], chunk):
        sl = slice(start, start + chunk)
        px = x[sl, None] + t[None, :] * np.cos(a[sl, None])
        py = y[sl, None] + t[None, :] * np.sin(a[sl, None])
        col = np.floor((px - origin[0]) / resolution)
        row = np.floor((py - origin[1]) / resolution)
        inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        hit = ~inside
        hit[inside] = grid[row[inside].astype(np.intp), col[inside].astype(np.intp)]
        any_hit = hit.any(axis=1)
        first = np.argmax(hit, axis=1)
        out[sl] = np.where(any_hit, np.minimum(t[first], max_range), max_range)
    finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(a)
    out[~finite] = np.nan
    return out


# ====================================================================== the expected-range table
RANGE_LEVELS = 32767
"""Ranges are stored in 15 bits: ``max_range`` is level 32767 (0.24 mm steps at 8 m)."""


@numba.njit(cache=True, parallel=True)
def _build_table(
    grid: KernelGrid,
    free_cells: tuple[NDArray[np.int64], NDArray[np.int64]],
    heading_angles: NDArray[np.float64],
    max_range: float,
    table: NDArray[np.uint16],
) -> None:
    """Fill ``table[i, k]`` with ``level << 1 | face`` for the ray from the centre of free cell i
    (``free_cells``: their rows and columns) at ``heading_angles[k]`` (level = range / quantum;
    face 1 = the ray hit a horizontal face)."""
    _, origin_x, origin_y, resolution = grid
    rows, cols = free_cells
    inv_quantum = RANGE_LEVELS / max_range
    for i in numba.prange(rows.shape[0]):
        x = origin_x + (cols[i] + 0.5) * resolution
        y = origin_y + (rows[i] + 0.5) * resolution
        for k in range(heading_angles.shape[0]):
            r, face = _cast_ray_with_face(grid, x, y, heading_angles[k], max_range)
            level = min(int(r * inv_quantum + 0.5), RANGE_LEVELS)
            table[i, k] = (level << 1) | (1 if face == 1 else 0)


@numba.njit(cache=True, inline="always")
def _heading_bin(bin_position: float, n_headings: int) -> int:
    """Nearest heading bin of ``bin_position`` (heading in bins, +0.5 already added), in
    [0, n_headings); avoids the integer division of ``%`` for headings within one turn."""
    k = math.floor(bin_position)
    if k < 0:
        k += n_headings
    elif k >= n_headings:
        k -= n_headings
    if k < 0 or k >= n_headings:
        k %= n_headings
    return k


@numba.njit(cache=True, inline="always")
def _decode(code: int, offset_x: float, offset_y: float, inv_direction: NDArray[np.float64], k: int,
            quantum: float, max_range: float) -> float:
    """Range from a table code, shifted from the cell centre by (offset_x, offset_y) along the
    stored ray's hit face (branch-free: the face bit selects the offset and 1/cos or 1/sin)."""
    level = code >> 1
    if level >= RANGE_LEVELS:
        return max_range
    face = code & 1
    # unsigned indices: numba then skips the negative-index wrap-around test of every access
    r = level * quantum - (offset_x + face * (offset_y - offset_x)) * inv_direction[np.uint64(k), np.uint64(face)]
    return min(max(r, 0.0), max_range)


@numba.njit(cache=True, inline="always")
def lookup_range_one(range_table: KernelRangeTable, x: float, y: float, heading: float) -> float:
    """Expected range (m) of one beam from (x, y) along world ``heading``, from the table.

    A numba function meant to be called inside the filter's own fused kernel (e.g. expected range
    and beam-model likelihood in one loop, without an (N, B) intermediate). ``range_table`` is
    :attr:`RangeTable.kernel_table`. 0 for a blocked or off-map position, NaN for a non-finite
    heading. (:func:`lookup_ranges_kernel` does the same, with the cell lookup hoisted out of the
    beam loop.)

    The stored ray starts at the cell centre; the ray from (x, y) is that ray shifted by the
    offset from the centre. The table records which axis-aligned face the stored ray hit, so the
    range is moved to where the shifted ray meets that face's line — exact while both rays hit
    the same face; it cuts the median error about tenfold (see the tests).
    """
    table, cell_index, inv_direction, origin_x, origin_y, resolution, max_range = range_table
    index, offset_x, offset_y = lookup_cell(cell_index, origin_x, origin_y, resolution, x, y)
    if index < 0:
        return 0.0
    if not math.isfinite(heading):
        return math.nan
    n_headings = table.shape[1]
    k = _heading_bin(heading * (n_headings / (2.0 * math.pi)) + 0.5, n_headings)
    return _decode(np.int64(table[index, k]), offset_x, offset_y, inv_direction, k, max_range / RANGE_LEVELS, max_range)


@numba.njit(cache=True, inline="always")
def lookup_cell(
    cell_index: NDArray[np.int32], origin_x: float, origin_y: float, resolution: float, x: float, y: float
) -> tuple[int, float, float]:
    """The table row of the cell containing (x, y) and the offset (m) from that cell's centre:
    ``(index, offset_x, offset_y)``, index −1 for a blocked or off-map position. The per-particle
    half of :func:`lookup_range_one`, for kernels that read many beams from one pose (pass the
    result to :func:`lookup_range_in_cell`)."""
    gx = (x - origin_x) / resolution
    gy = (y - origin_y) / resolution
    height, width = cell_index.shape
    if not (0.0 <= gx < width and 0.0 <= gy < height):
        return -1, 0.0, 0.0
    col = int(gx)
    row = int(gy)
    return int(cell_index[row, col]), (gx - col - 0.5) * resolution, (gy - row - 0.5) * resolution


@numba.njit(cache=True, inline="always")
def lookup_range_in_cell(range_table: KernelRangeTable, cell: tuple[int, float, float], bin_position: float) -> float:
    """Expected range (m) of one beam from ``cell``, what :func:`lookup_cell` found (its index
    ≥ 0), the beam's world heading given in heading bins plus one half: ``heading · n_headings /
    2π + 0.5`` (callers add the robot-frame beam offsets in bins). Same value as
    :func:`lookup_range_one`."""
    table, _, inv_direction, _, _, _, max_range = range_table
    index, offset_x, offset_y = cell
    return range_in_row(table[np.uint64(index)], inv_direction, max_range / RANGE_LEVELS, max_range, offset_x,
                        offset_y, bin_position)


@numba.njit(cache=True, inline="always")
def range_in_row(
    codes: NDArray[np.uint16],
    inv_direction: NDArray[np.float64],
    quantum: float,
    max_range: float,
    offset_x: float,
    offset_y: float,
    bin_position: float,
) -> float:
    """Expected range (m) of one beam from a cell's row of codes (``table[index]`` for the cell
    :func:`lookup_cell` found), as :func:`lookup_range_in_cell` gives it, with the row and the
    range quantum (``max_range / RANGE_LEVELS``) taken out of the beam loop by the caller."""
    k = _heading_bin(bin_position, codes.shape[0])
    return _decode(np.int64(codes[np.uint64(k)]), offset_x, offset_y, inv_direction, k, quantum, max_range)


@numba.njit(cache=True)
def lookup_ranges_kernel(
    range_table: KernelRangeTable,
    poses: NDArray[np.float64],
    beam_angles: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """``out[n, b]`` = expected range for particle ``poses[n]`` (laser at the pose) and beam
    ``beam_angles[b]`` (robot frame); the compiled body of :meth:`RangeTable.ranges`. Same
    values as :func:`lookup_range_one`, the cell found once per particle."""
    table, cell_index, inv_direction, origin_x, origin_y, resolution, max_range = range_table
    n_headings = table.shape[1]
    bins_per_radian = n_headings / (2.0 * math.pi)
    quantum = max_range / RANGE_LEVELS
    for n in range(poses.shape[0]):
        index, offset_x, offset_y = lookup_cell(cell_index, origin_x, origin_y, resolution, poses[n, 0], poses[n, 1])
        theta = poses[n, 2]
        if index < 0 or not math.isfinite(theta):
            fill = 0.0 if index < 0 else math.nan
            for b in range(beam_angles.shape[0]):
                out[n, b] = fill
            continue
        base = theta * bins_per_radian + 0.5
        for b in range(beam_angles.shape[0]):
            k = _heading_bin(base + beam_angles[b] * bins_per_radian, n_headings)
            out[n, b] = _decode(
                np.int64(table[index, k]), offset_x, offset_y, inv_direction, k, quantum, max_range
            )


def _check_n_headings(n_headings: object) -> int:
    if isinstance(n_headings, bool) or not isinstance(n_headings, (int, np.integer)) or n_headings < 4:
        raise ValueError(f"n_headings must be an integer >= 4, got {n_headings!r}")
    return int(n_headings)


def _check_budget(name: str, shape: tuple[int, int], n_free: int, n_headings: int, memory_budget_bytes: int) -> None:
    estimated = RangeTable.estimate_nbytes(shape, n_free, n_headings)
    if estimated > memory_budget_bytes:
        per_heading = n_free * 2
        fitting = (memory_budget_bytes - (estimated - n_free * n_headings * 2)) // max(per_heading, 1)
        raise ValueError(
            f"RangeTable for map {name!r} ({shape[1]}×{shape[0]} cells, {n_free:,} free) would need "
            f"{estimated / 2**20:,.1f} MiB with n_headings={n_headings}, over the memory budget of "
            f"{memory_budget_bytes / 2**20:,.1f} MiB: use fewer heading bins (at most {max(int(fitting), 0)} fit) "
            f"or raise memory_budget_bytes"
        )


def _table_key(
    blocked: NDArray[np.bool_], resolution: float, origin: tuple[float, float], max_range: float, n_headings: int
) -> str:
    """Content hash naming a table on disk: the map's blocked cells, its frame, the parameters
    and the format version."""
    digest = hashlib.blake2b(digest_size=16)
    digest.update(np.ascontiguousarray(blocked).tobytes())
    digest.update(repr((blocked.shape, resolution, origin, max_range, n_headings, RANGE_TABLE_FORMAT)).encode())
    return digest.hexdigest()


class RangeTable:
    """Precomputed expected ranges over (free cell, heading bin), for the particle filter.

    ``table[i, k]`` (uint16, read-only) encodes the ray from the centre of free cell ``i`` at
    heading ``2π·k / n_headings``: ``level << 1 | face``, the range being ``level × quantum`` with
    ``quantum = max_range / 32767`` (0.24 mm at 8 m; level 32767 means max range, no hit) and
    ``face`` 1 if the ray ended on a horizontal cell face, 0 on a vertical one.
    ``cell_index[row, col]`` (int32, read-only) maps a cell to its table row, -1 for blocked cells.

    A query takes the cell containing the pose and the nearest heading bin, and shifts the stored
    range to the pose's offset from the cell centre (see :func:`lookup_range_one`). What remains
    is where the shifted ray would hit something else (an obstacle's edge, a grazing wall, and the
    heading bin): measured in ``tests/test_raycast.py`` and ``train/bench_laser.py``.

    Build one per map with :meth:`for_grid`, which caches by map content and parameters; the
    arrays are never written after the build (``flags.writeable = False``), so a cached table
    cannot be corrupted by a caller.
    """

    _cache: ClassVar[dict[tuple[Any, ...], RangeTable]] = {}
    _cache_lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(
        self,
        blocked: NDArray[np.bool_],
        resolution: float,
        origin: tuple[float, float],
        max_range: float,
        n_headings: int = 360,
        *,
        memory_budget_bytes: int = DEFAULT_MEMORY_BUDGET_BYTES,
        name: str = "map",
        disk_cache: bool = False,
    ) -> None:
        grid = _check_grid_args(blocked, resolution, origin, max_range)
        n_headings = _check_n_headings(n_headings)
        free_rows, free_cols = np.nonzero(~grid)
        _check_budget(name, grid.shape, int(free_rows.size), n_headings, memory_budget_bytes)
        self.name = name
        self.resolution = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))
        self.max_range = float(max_range)
        self.n_headings = n_headings
        self.quantum = self.max_range / RANGE_LEVELS
        heading_angles = np.arange(n_headings) * (_TWO_PI / n_headings)
        # 1/cos and 1/sin of each bin heading (0 where the ray is parallel to that face, which
        # it then cannot hit): the lookup's face correction multiplies instead of dividing.
        direction = np.stack([np.cos(heading_angles), np.sin(heading_angles)], axis=1)
        inv_direction = np.zeros_like(direction)
        np.divide(1.0, direction, out=inv_direction, where=np.abs(direction) > 1e-9)
        inv_direction.flags.writeable = False
        self.inv_direction: NDArray[np.float64] = inv_direction
        started = time.perf_counter()
        cell_index = np.full(grid.shape, -1, dtype=np.int32)
        cell_index[free_rows, free_cols] = np.arange(free_rows.size, dtype=np.int32)
        table_shape = (free_rows.size, n_headings)

        def build() -> NDArray[np.uint16]:
            built = np.empty(table_shape, dtype=np.uint16)
            _build_table(
                (grid, self.origin[0], self.origin[1], self.resolution),
                (free_rows.astype(np.int64), free_cols.astype(np.int64)),
                heading_angles, self.max_range, built,
            )
            return built

        #: Where the table came from: ``"built"`` or the cache file it was mapped from.
        self.source = "built"
        if disk_cache:
            key = _table_key(grid, self.resolution, self.origin, self.max_range, n_headings)
            disk_path = user_cache_dir() / "range-tables" / f"{key}.npy"
            table, mapped = cached_array(disk_path, key, table_shape, np.dtype(np.uint16), build)
            if mapped:
                self.source = str(disk_path)
        else:
            table = build()
        self.build_seconds = time.perf_counter() - started
        if table.flags.writeable:
            table.flags.writeable = False
        cell_index.flags.writeable = False
        self.table: NDArray[np.uint16] = table
        self.cell_index: NDArray[np.int32] = cell_index
        #: The table as the one argument of :func:`lookup_range_one` and :func:`lookup_ranges_kernel`.
        self.kernel_table: KernelRangeTable = (
            table, cell_index, inv_direction, self.origin[0], self.origin[1], self.resolution, self.max_range,
        )

    # ------------------------------------------------------------------ construction, cache
    @staticmethod
    def estimate_nbytes(shape: tuple[int, int], n_free: int, n_headings: int) -> int:
        """Bytes of the table (uint16 per free cell and heading) plus the cell index (int32)."""
        return n_free * n_headings * 2 + shape[0] * shape[1] * 4 + n_headings * 16

    @classmethod
    def for_grid(
        cls,
        grid: Any,
        max_range: float,
        n_headings: int = 360,
        *,
        memory_budget_bytes: int = DEFAULT_MEMORY_BUDGET_BYTES,
        disk_cache: bool = True,
    ) -> RangeTable:
        """The table for an :class:`~filters.maps.OccupancyGrid` (anything with ``blocked``,
        ``resolution``, ``origin``), built once per map content and parameters and shared.

        The key hashes the blocked cells' bytes, so two grids loaded from the same file share a
        table and an edited map gets its own. With ``disk_cache`` (the default) the table is also
        kept in the user cache (:func:`filters.cache.user_cache_dir`) and memory-mapped by later
        processes — vectorised envs and experiment workers then skip the seconds-long build. A
        cached file is used only when its bytes match its checksum (:func:`filters.cache.cached_array`:
        a damaged one is rebuilt with a warning naming it), and concurrent processes build it once.
        """
        blocked = np.ascontiguousarray(grid.blocked, dtype=np.bool_)
        name = getattr(grid, "name", "map")
        n_headings = _check_n_headings(n_headings)
        # The budget is checked even for a cached table, so the answer never depends on history.
        _check_budget(name, blocked.shape, int(blocked.size - np.count_nonzero(blocked)), int(n_headings),
                      memory_budget_bytes)
        digest = hashlib.blake2b(blocked.tobytes(), digest_size=16).hexdigest()
        key = (
            digest, blocked.shape, float(grid.resolution), float(grid.origin[0]), float(grid.origin[1]),
            float(max_range), int(n_headings),
        )
        with cls._cache_lock:
            cached = cls._cache.get(key)
        if cached is not None:
            return cached
        table = cls(
            blocked, grid.resolution, grid.origin, max_range, n_headings,
            memory_budget_bytes=memory_budget_bytes, name=name, disk_cache=disk_cache,
        )
        with cls._cache_lock:
            return cls._cache.setdefault(key, table)

    @classmethod
    def clear_cache(cls) -> None:
        """Forget every cached table (they are freed once no filter holds them)."""
        with cls._cache_lock:
            cls._cache.clear()

    # ------------------------------------------------------------------ queries
    @property
    def nbytes(self) -> int:
        """Memory held by the table and the cell index."""
        return int(self.table.nbytes + self.cell_index.nbytes + self.inv_direction.nbytes)

    def rows_of(self, xy: ArrayLike) -> NDArray[np.intp]:
        """(N,) table row of each (N, ≥2) position's cell, −1 for a blocked or off-map one: the
        vectorised :func:`lookup_cell`."""
        p = np.asarray(xy, dtype=np.float64)
        col = np.floor((p[:, 0] - self.origin[0]) / self.resolution)
        row = np.floor((p[:, 1] - self.origin[1]) / self.resolution)
        height, width = self.cell_index.shape
        inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        rows = np.where(inside, row, 0).astype(np.intp)
        cols = np.where(inside, col, 0).astype(np.intp)
        return np.where(inside, self.cell_index[rows, cols], -1).astype(np.intp)

    def ranges(
        self, poses: ArrayLike, beam_angles: ArrayLike, out: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """(N, B) expected ranges for particles ``poses`` (N, 3), laser at the pose, beams at
        ``beam_angles`` (B,) in the robot frame. Particles in blocked or off-map cells get 0.

        ``out`` (float64, C-contiguous, (N, B)) lets the filter reuse its buffer.
        """
        p = np.ascontiguousarray(poses, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"poses must have shape (N, 3), got {p.shape}")
        beams = np.ascontiguousarray(beam_angles, dtype=np.float64).reshape(-1)
        shape = (p.shape[0], beams.shape[0])
        if out is None:
            out = np.empty(shape, dtype=np.float64)
        elif out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous float64 array of shape {shape}")
        lookup_ranges_kernel(self.kernel_table, p, beams, out)
        return out

    def __repr__(self) -> str:
        return (
            f"RangeTable({self.name!r}, {self.table.shape[0]:,} free cells × {self.n_headings} headings, "
            f"max_range={self.max_range} m, {self.nbytes / 2**20:.1f} MiB, built in {self.build_seconds:.2f} s)"
        )
