"""Grid planning on the robot's map: one compiled Dijkstra (:func:`grid_dijkstra`) and the planners
built on it.

:func:`grid_dijkstra` searches the 8-connected grid of a per-cell cost array (cost per cell
length, ``inf``: impassable), an edge costing its length times the mean of its two cells' costs.
Its options cover what the callers need: the length of a diagonal step (√2 for distances, 1 for
a count of steps), whether a diagonal step may pass between two impassable cells, a cost bound
and a set of cells at which to stop. It returns the cost-to-come, each cell's predecessor and
the settling order (so that properties of the path to every cell can be propagated in one pass:
:func:`propagate_any`).

* :class:`CostGrid` — the map at 0.1 m with the robot's clearance: cells closer to a wall than
  the robot's radius are impassable, cells within a comfort margin cost more (the planner keeps
  off the walls but can still leave a spot a hypothesis puts next to one).
* :func:`plan_route` — the shortest route between two points through cells with a clearance.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.maps import OccupancyGrid

# The eight neighbours of a cell, in the order the search relaxes them.
_NEIGHBOUR_ROWS = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
_NEIGHBOUR_COLS = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)
_DIAGONAL = (_NEIGHBOUR_ROWS != 0) & (_NEIGHBOUR_COLS != 0)
_NO_STOP = np.zeros(0, dtype=np.bool_)


@numba.njit(cache=True)
def _dijkstra_kernel(cost, start, dr, dc, step, max_cost, cut_corners, stop_at):  # pragma: no cover - compiled
    rows, cols = cost.shape
    n = rows * cols
    dist = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    count = 0
    dist[start] = 0.0
    heap = [(0.0, start)]
    while len(heap) > 0:
        d, idx = heapq.heappop(heap)
        if d > dist[idx]:
            continue
        if d > max_cost:
            break
        order[count] = idx
        count += 1
        if stop_at.size > 0 and stop_at[idx]:
            break
        r = idx // cols
        c = idx - r * cols
        for k in range(8):
            rr = r + dr[k]
            cc = c + dc[k]
            if rr < 0 or rr >= rows or cc < 0 or cc >= cols:
                continue
            cell_cost = cost[rr, cc]
            if not np.isfinite(cell_cost):
                continue
            if (
                not cut_corners
                and dr[k] != 0
                and dc[k] != 0
                and not (np.isfinite(cost[r, cc]) and np.isfinite(cost[rr, c]))
            ):
                continue  # no diagonal squeeze between two impassable cells
            nd = d + step[k] * 0.5 * (cost[r, c] + cell_cost)
            j = rr * cols + cc
            if nd < dist[j]:
                dist[j] = nd
                parent[j] = idx
                heapq.heappush(heap, (nd, j))
    return dist, parent, order[:count]


def grid_dijkstra(
    cost: NDArray[np.float64],
    start: int,
    diagonal_step: float = math.sqrt(2.0),
    cut_corners: bool = True,
    max_cost: float = math.inf,
    stop_at: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """Shortest paths from flat cell ``start`` over the 8-connected grid of ``cost`` (rows, cols).

    A step to a neighbour costs its length (1 along a row or column, ``diagonal_step`` diagonally)
    times the mean cost of the two cells; cells of infinite cost are never entered, and with
    ``cut_corners`` False neither is a diagonal step between two of them. The search ends at the
    first cell beyond ``max_cost`` or after settling a cell of ``stop_at`` (flat mask). Returns
    flat (cost-to-come, predecessor (−1: none), settling order); unsettled cells keep their
    tentative cost (inf when never reached)."""
    grid_cost = np.ascontiguousarray(cost, dtype=np.float64)
    step = np.where(_DIAGONAL, float(diagonal_step), 1.0)
    stop = _NO_STOP if stop_at is None else np.ascontiguousarray(stop_at, dtype=np.bool_).reshape(-1)
    if stop.size not in (0, grid_cost.size):
        raise ValueError(f"grid_dijkstra: stop_at must have {grid_cost.size} cells, got {stop.size}")
    return _dijkstra_kernel(
        grid_cost, int(start), _NEIGHBOUR_ROWS, _NEIGHBOUR_COLS, step, float(max_cost), bool(cut_corners), stop
    )


@numba.njit(cache=True)
def _propagate_any_kernel(flags, parent, order, out):  # pragma: no cover - compiled
    for i in range(order.shape[0]):
        j = order[i]
        p = parent[j]
        out[j] = flags[j] or (p >= 0 and out[p])


def propagate_any(flags: NDArray[np.bool_], parent: NDArray[np.int64], order: NDArray[np.int64]) -> NDArray[np.bool_]:
    """(n,) whether any cell on the Dijkstra path from the start to each cell has ``flags`` set
    (one pass in settling order: a cell's predecessor is settled before it)."""
    out = np.zeros(flags.shape[0], dtype=np.bool_)
    _propagate_any_kernel(np.ascontiguousarray(flags, dtype=np.bool_), parent, order, out)
    return out


@dataclass
class ShortestPaths:
    """One Dijkstra search on a :class:`CostGrid` (flat cell indices)."""

    grid: CostGrid
    start: int
    dist: NDArray[np.float64]  # (n,) cost-to-come, ~metres (inf: unreachable)
    parent: NDArray[np.int64]
    order: NDArray[np.int64]

    def path_to(self, goal: int) -> NDArray[np.float64]:
        """(K, 2) world waypoints from the start cell to ``goal`` (empty if unreachable)."""
        if not np.isfinite(self.dist[goal]):
            return np.zeros((0, 2))
        cells = [goal]
        while cells[-1] != self.start and self.parent[cells[-1]] >= 0:
            cells.append(int(self.parent[cells[-1]]))
        return self.grid.centres_flat[np.asarray(cells[::-1])]


class CostGrid:
    """The robot's map at ``cell`` metres for planning (see the module docstring).

    Cells whose clearance (distance to the nearest blocked map cell) is below ``radius`` are
    impassable; between ``radius`` and ``comfort`` the cost per metre rises linearly to
    ``1 + penalty`` at the wall side, so that paths keep to the middle of corridors and doors.
    """

    def __init__(
        self, grid: OccupancyGrid, radius: float = 0.25, comfort: float = 0.6, penalty: float = 4.0, cell: float = 0.1
    ) -> None:
        stride = max(1, round(cell / grid.resolution))
        self.map = grid
        self.stride = stride
        self.resolution = grid.resolution * stride
        clearance = np.asarray(grid.distance, dtype=np.float64)
        self.clearance = clearance[stride // 2 :: stride, stride // 2 :: stride]
        self.shape = self.clearance.shape
        rows, cols = self.shape
        near = np.clip((comfort - self.clearance) / max(comfort - radius, 1e-6), 0.0, 1.0)
        cost = 1.0 + penalty * near
        cost[self.clearance < radius] = np.inf
        self.cost = np.ascontiguousarray(cost)
        self.cost.flags.writeable = False
        r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        # the centre of planning cell (r, c) is that of map cell (stride//2 + r·stride, stride//2 + c·stride)
        self.centres = np.stack(
            [
                grid.origin[0] + (stride // 2 + c * stride + 0.5) * grid.resolution,
                grid.origin[1] + (stride // 2 + r * stride + 0.5) * grid.resolution,
            ],
            axis=-1,
        )
        self.centres_flat = self.centres.reshape(-1, 2)
        self.passable = np.isfinite(self.cost).reshape(-1)

    def lattice(self, spacing: float) -> NDArray[np.int64]:
        """Flat indices of the passable cells on a lattice of about ``spacing`` metres (the
        candidate targets and poses the planners weigh)."""
        step = max(1, round(spacing / self.resolution))
        on = np.zeros(self.shape, dtype=bool)
        on[step // 2 :: step, step // 2 :: step] = True
        return np.flatnonzero(on.reshape(-1) & self.passable)

    def cell_of(self, xy: ArrayLike) -> NDArray[np.int64]:
        """Flat index of the planning cell holding each point (clipped to the map)."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        res = self.map.resolution
        col = np.floor((p[:, 0] - self.map.origin[0]) / res / self.stride).astype(np.int64)
        row = np.floor((p[:, 1] - self.map.origin[1]) / res / self.stride).astype(np.int64)
        rows, cols = self.shape
        return np.clip(row, 0, rows - 1) * cols + np.clip(col, 0, cols - 1)

    def nearest_passable(self, xy: ArrayLike) -> int:
        """The passable cell nearest to ``xy`` (a hypothesis may sit closer to a wall than the
        robot's radius; the plan starts from the nearest cell it could be in)."""
        i = int(self.cell_of(xy)[0])
        if self.passable[i]:
            return i
        cand = np.flatnonzero(self.passable)
        p = np.asarray(xy, dtype=np.float64).reshape(-1)[:2]
        return int(cand[np.argmin(np.hypot(*(self.centres_flat[cand] - p).T))])

    def dijkstra(self, start_xy: ArrayLike, max_cost: float = math.inf) -> ShortestPaths:
        """Shortest paths from the passable cell nearest ``start_xy`` to every cell."""
        start = self.nearest_passable(start_xy)
        dist, parent, order = grid_dijkstra(
            self.cost, start, cut_corners=False, max_cost=float(max_cost) / self.resolution
        )
        return ShortestPaths(self, start, dist * self.resolution, parent, order)


def thin_path(points: NDArray[np.float64], spacing: float = 0.3) -> NDArray[np.float64]:
    """Every ~``spacing`` metres of a dense cell path, keeping both ends."""
    if len(points) <= 2:
        return points
    keep = max(1, round(spacing / max(float(np.hypot(*(points[1] - points[0]))), 1e-6)))
    idx = np.unique(np.r_[np.arange(0, len(points), keep), len(points) - 1])
    return points[idx]


def plan_route(
    grid: OccupancyGrid, start: ArrayLike, goal: ArrayLike, clearance: float, cell: float = 0.1
) -> NDArray[np.float64] | None:
    """Shortest 8-connected route (on a ``cell``-metre grid of the cells with at least
    ``clearance`` to any wall) from start to goal, as (K, 2) waypoints thinned to ~0.3 m; None
    when the goal is unreachable. Why: pure pursuit alone drives straight into a wall when the
    goal is behind one (e.g. back to the approach path from a room the sweep strayed into)."""
    stride = max(1, round(cell / grid.resolution))
    free = grid.distance[stride // 2 :: stride, stride // 2 :: stride]
    res = grid.resolution * stride
    origin = np.array(grid.origin) + grid.resolution * (stride // 2 + 0.5) - 0.5 * res
    rows, cols = free.shape

    def to_cell(p: ArrayLike) -> tuple[int, int]:
        q = (np.asarray(p, dtype=np.float64) - origin) / res
        return int(np.clip(np.floor(q[1]), 0, rows - 1)), int(np.clip(np.floor(q[0]), 0, cols - 1))

    s_rc, g_rc = to_cell(start), to_cell(goal)
    ok = None
    for c in (clearance, 0.8 * clearance, 0.3):  # relax near the ends (start may hug a wall)
        ok = free >= c
        ok[s_rc] = ok[g_rc] = True
        dist = grid_dijkstra(np.where(ok, 1.0, np.inf), g_rc[0] * cols + g_rc[1])[0].reshape(rows, cols)
        if np.isfinite(dist[s_rc]):
            break
    else:
        return None
    path = [s_rc]
    r, c = s_rc
    offsets = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
    for _ in range(rows * cols):
        if (r, c) == g_rc:
            break
        best = min(
            ((dist[r + dr, c + dc], r + dr, c + dc) for dr, dc in offsets if 0 <= r + dr < rows and 0 <= c + dc < cols),
            key=lambda t: t[0],
        )
        r, c = best[1], best[2]
        path.append((r, c))
    rc = np.array(path, dtype=np.float64)
    xy = np.stack([origin[0] + (rc[:, 1] + 0.5) * res, origin[1] + (rc[:, 0] + 0.5) * res], axis=1)
    keep = max(1, round(0.3 / res))
    xy = np.vstack([np.asarray(start, dtype=np.float64), xy[1:-1:keep], np.asarray(goal, dtype=np.float64)])
    return xy
