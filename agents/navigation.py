"""Navigation on the robot's own models, shared by the scripted agents.

* :class:`LaserShield` — the reactive safety layer: which commands would bring the robot (a
  disc) within a margin of a point of the *current laser scan* within a short horizon. It needs
  no pose at all, so it protects a robot whose belief is still wrong; every belief-driven agent
  drives through it (a collision it could have avoided is one the scan showed coming).
* :class:`CostGrid` — the map at 0.1 m with the robot's clearance: cells closer to a wall than
  the robot's radius are impassable, cells within a comfort margin cost more (the planner keeps
  off the walls but can still leave a spot a hypothesis puts next to one). :meth:`CostGrid.dijkstra`
  is a compiled heap Dijkstra (8-connected), returning the cost-to-come, the predecessor of each
  cell and the settling order (so that properties of the path to every cell can be propagated in
  one pass: :func:`propagate_any`).
* :func:`hypotheses` — the belief's modes: particles grouped around the heaviest bins, the
  hypotheses a target-point planner tries to tell apart.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.maps import OccupancyGrid
from filters.messages import LaserScan

_DR = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
_DC = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)
_STEP = np.array([math.sqrt(2.0), 1.0, math.sqrt(2.0), 1.0, 1.0, math.sqrt(2.0), 1.0, math.sqrt(2.0)])


# ---------------------------------------------------------------------- reactive safety
@dataclass
class LaserShield:
    """Collision check of (v, ω) commands against the latest scan (robot frame, no pose needed).

    A command is unsafe when the robot, driving it for ``horizon`` seconds (sampled every
    ``sample_s``), would come within ``radius + margin`` of a scan point. Turning in place
    cannot bring a disc closer to a wall, so it is always allowed; when the robot is already too
    close, only commands that bring it no closer to the nearest point (or turn in place) pass.
    Returns from inside the robot's own body (under half its radius) are ignored.
    """

    radius: float = 0.25
    margin: float = 0.04
    horizon: float = 1.0
    sample_s: float = 0.1
    max_points: float = 3.0

    def points(self, scans: LaserScan | Sequence[LaserScan | None] | None) -> NDArray[np.float64]:
        """(P, 2) returns within ``max_points`` m of one scan or of several recent ones, in the
        robot frame (a few ticks of scans together: a person right at the robot flickers in and
        out of a single scan)."""
        if scans is None:
            return np.zeros((0, 2))
        if isinstance(scans, LaserScan):
            scans = [scans]
        out = [np.zeros((0, 2))]
        for scan in scans:
            if scan is None:
                continue
            r = denoised_ranges(scan)
            a = scan.angle_min + scan.angle_increment * np.arange(r.size)
            # Returns from within half the robot's radius come from inside its own body: sensor
            # artefacts, not obstacles. Kept, a stray 1 cm reading became the distance "not to get
            # closer than" and cleared a command that drove into the wall beside it.
            keep = np.isfinite(r) & (r < min(scan.range_max - 1e-6, self.max_points)) & (r >= 0.5 * self.radius)
            out.append(np.stack([r[keep] * np.cos(a[keep]), r[keep] * np.sin(a[keep])], axis=1))
        return np.concatenate(out)

    def safe(self, commands: ArrayLike, scan: LaserScan | Sequence[LaserScan | None] | None) -> NDArray[np.bool_]:
        """(K,) whether each (v, ω) of ``commands`` (K, 2) is safe against the scan(s)."""
        cmd = np.atleast_2d(np.asarray(commands, dtype=np.float64))
        pts = self.points(scan)
        if pts.shape[0] == 0:
            return np.ones(cmd.shape[0], dtype=bool)
        t = np.arange(1, round(self.horizon / self.sample_s) + 1) * self.sample_s  # (T,)
        v, w = cmd[:, :1], cmd[:, 1:]
        th = w * t  # (K, T)
        small = np.abs(w) < 1e-6
        safe_w = np.where(small, 1.0, w)
        x = np.where(small, v * t, v / safe_w * np.sin(th))
        y = np.where(small, 0.0, v / safe_w * (1.0 - np.cos(th)))
        d2 = (x[:, :, None] - pts[None, None, :, 0]) ** 2 + (y[:, :, None] - pts[None, None, :, 1]) ** 2
        reach = self.radius + self.margin
        now = float(np.min(pts[:, 0] ** 2 + pts[:, 1] ** 2))
        worst = d2.min(axis=(1, 2))
        ok = worst >= reach * reach
        # Already inside the margin: a command is fine if it does not get any closer.
        if now < reach * reach:
            ok |= worst >= now - 1e-9
        ok |= np.abs(cmd[:, 0]) < 1e-9
        return ok

    def open_side(self, scan: LaserScan | None) -> float:
        """+1 to turn left, −1 to turn right: toward the side with more free range."""
        if scan is None:
            return 1.0
        r = denoised_ranges(scan)
        a = scan.angle_min + scan.angle_increment * np.arange(r.size)
        return 1.0 if float(r[a > 0].sum()) >= float(r[a < 0].sum()) else -1.0


def denoised_ranges(scan: LaserScan) -> NDArray[np.float64]:
    """The scan's ranges (clipped to ``range_max``) with isolated readings removed: the median of
    each beam and its two neighbours. A laser's random and short readings come one beam at a
    time, while a wall or a person within a few metres spans many beams at 1° spacing; without
    this the shield would stop for phantom obstacles every few scans."""
    r = np.minimum(np.asarray(scan.ranges, dtype=np.float64), scan.range_max)
    if r.size < 3:
        return r
    padded = np.r_[r[0], r, r[-1]]
    return np.median(np.stack([padded[:-2], padded[1:-1], padded[2:]]), axis=0)


# ---------------------------------------------------------------------- path planning
@numba.njit(cache=True)
def _dijkstra_kernel(cost, start, dr, dc, step, max_cost):  # pragma: no cover - compiled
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
            if dr[k] != 0 and dc[k] != 0 and not (np.isfinite(cost[r, cc]) and np.isfinite(cost[rr, c])):
                continue  # no diagonal squeeze between two impassable cells
            nd = d + step[k] * 0.5 * (cost[r, c] + cell_cost)
            j = rr * cols + cc
            if nd < dist[j]:
                dist[j] = nd
                parent[j] = idx
                heapq.heappush(heap, (nd, j))
    return dist, parent, order[:count]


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
        dist, parent, order = _dijkstra_kernel(self.cost, start, _DR, _DC, _STEP, float(max_cost) / self.resolution)
        return ShortestPaths(self, start, dist * self.resolution, parent, order)


def thin_path(points: NDArray[np.float64], spacing: float = 0.3) -> NDArray[np.float64]:
    """Every ~``spacing`` metres of a dense cell path, keeping both ends."""
    if len(points) <= 2:
        return points
    keep = max(1, round(spacing / max(float(np.hypot(*(points[1] - points[0]))), 1e-6)))
    idx = np.unique(np.r_[np.arange(0, len(points), keep), len(points) - 1])
    return points[idx]


# ---------------------------------------------------------------------- belief modes
@dataclass(frozen=True)
class Hypotheses:
    """The belief's modes: (K, 3) mean poses, (K,) masses (summing to ≤ 1), (N,) the mode of
    each particle (−1: in none of the K)."""

    poses: NDArray[np.float64]
    mass: NDArray[np.float64]
    labels: NDArray[np.int64]


def hypotheses(
    particles: NDArray[np.float64],
    weights: NDArray[np.float64],
    max_modes: int = 8,
    radius: float = 1.0,
    heading: float = math.radians(45.0),
    min_mass: float = 0.01,
) -> Hypotheses:
    """Greedy mode seeking: repeatedly take the heaviest ``radius``-metre × 45° bin of the
    particles not yet assigned, gather the unassigned particles within ``radius`` and
    ``heading`` of its weighted mean, and call them one hypothesis — up to ``max_modes``
    modes of at least ``min_mass``. Vectorised over particles; K iterations."""
    w = np.asarray(weights, dtype=np.float64)
    w = w / max(float(w.sum()), 1e-300)
    xy, th = particles[:, :2], particles[:, 2]
    labels = np.full(particles.shape[0], -1, dtype=np.int64)
    n_theta = max(1, round(2 * math.pi / heading))
    bx = np.floor(xy[:, 0] / radius).astype(np.int64)
    by = np.floor(xy[:, 1] / radius).astype(np.int64)
    bt = np.floor((th + math.pi) / (2 * math.pi) * n_theta).astype(np.int64) % n_theta
    key = (bx - bx.min()) * 1_000_003 + (by - by.min()) * 97 + bt
    poses, mass = [], []
    for k in range(max_modes):
        free = labels < 0
        if not free.any():
            break
        uniq, inv = np.unique(key[free], return_inverse=True)
        bin_mass = np.bincount(inv, weights=w[free], minlength=uniq.size)
        best = uniq[int(np.argmax(bin_mass))]
        seed = free & (key == best)
        centre = _mean_pose(particles[seed], w[seed])
        near = free & (np.hypot(*(xy - centre[:2]).T) <= radius) & (np.abs(_wrap(th - centre[2])) <= heading)
        m = float(w[near].sum())
        if m < min_mass:
            break
        centre = _mean_pose(particles[near], w[near])
        labels[near] = k
        poses.append(centre)
        mass.append(m)
    if not poses:
        return Hypotheses(np.zeros((0, 3)), np.zeros(0), labels)
    return Hypotheses(np.array(poses), np.array(mass), labels)


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.remainder(a + math.pi, 2.0 * math.pi) - math.pi


def _mean_pose(poses: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    s = max(float(w.sum()), 1e-300)
    x, y = (w @ poses[:, :2]) / s
    th = math.atan2(float(w @ np.sin(poses[:, 2])), float(w @ np.cos(poses[:, 2])))
    return np.array([x, y, th])
