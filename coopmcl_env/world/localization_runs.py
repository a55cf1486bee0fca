"""Truth-side drivers for localization experiments: drive the simulated robot along a scripted
route (steered on its *true* pose), feed the robot's filter the world's messages, and score the
filter's estimate against the truth.

The filter never sees the truth: it only gets the messages of :meth:`World.step`, through the
robot's runtime (:class:`filters.runtime.RobotRuntime`), as in the envs. The truth
steers the robot (so the route does not depend on how well the filter is doing) and scores the
estimate. Used by the behaviour tests (``tests/test_mcl_behaviour.py``) and benchmarks.

Routes. :func:`plan_path` finds a short path on the map that keeps away from walls (Dijkstra,
:func:`filters.navigation.planner.grid_dijkstra`, on the 8-connected grid of cells with
clearance ≥ the robot's radius, each step's cost raised near walls so the path runs down the
middle of doors and corridors); :func:`office_route` chains such paths from any start pose into
the built-in office's hall (:data:`OFFICE_HALL_TOUR`) and then around it, over and over, so the
robot keeps moving for the whole run. The steering itself (pure pursuit) is passed in by the caller.

Scoring. :func:`settle_time` is the first scan time from which the estimate stays within the
bar until the end of the run — "converged and staying there" — or ``None``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coopmcl_env.world.simulator import World, WorldConfig
from filters.geometry import pose_errors
from filters.maps import OccupancyGrid
from filters.mcl.filter import UpdateResult
from filters.messages import LaserScan
from filters.navigation.planner import grid_dijkstra
from filters.runtime import RobotRuntime, RuntimeListener

__all__ = [
    "OFFICE_CORRIDOR",
    "OFFICE_HALL_TOUR",
    "LocalizationTrace",
    "LookAround",
    "drive_and_localize",
    "kidnap",
    "office_route",
    "office_world",
    "plan_path",
    "settle_time",
]

OFFICE_HALL_TOUR: tuple[tuple[float, float], ...] = (
    (19.5, 6.0),  # place C, inside the hall's door
    (23.6, 6.0),
    (23.6, 7.2),
    (18.0, 7.2),
    (18.0, 4.8),
    (23.6, 4.8),
    (23.6, 6.0),
)
"""A loop through the office's hall, starting at C: a rectangle in the band 4.8 m ≤ y ≤ 7.2 m
between the two hall walkers' routes (y = 4 and y = 8.2), so the robot does not meet them head
on; from it the laser sees the whole hall (pillar, desk, nook)."""

OFFICE_CORRIDOR: tuple[float, float, float, float] = (0.15, 5.1, 16.8, 6.9)
"""The office's corridor (x0, y0, x1, y1): entering it, the robot looks around once."""

SUCCESS_XY = 0.25
"""Position bar (m) of ROS 1 amcl's global-localization test."""
SUCCESS_THETA = 0.25
"""Heading bar (rad) of the same test."""


# ---------------------------------------------------------------------- routes
def plan_path(
    grid: OccupancyGrid,
    start_xy: ArrayLike,
    goal_xy: ArrayLike,
    min_clearance: float = 0.27,
    comfortable_clearance: float = 0.7,
    spacing: float = 0.25,
) -> NDArray[np.float64]:
    """A (K, 2) polyline from ``start_xy`` to ``goal_xy`` through cells with clearance ≥
    ``min_clearance``, preferring cells ``comfortable_clearance`` from walls; points every
    ``spacing`` m. Raises ``ValueError`` when the goal cannot be reached."""
    clearance = grid.distance.astype(np.float64)
    penalty = 4.0 * np.clip((comfortable_clearance - clearance) / comfortable_clearance, 0.0, None)
    cost = np.where(clearance >= min_clearance, 1.0 + penalty, np.inf)
    start_rc = grid.world_to_cell(np.asarray(start_xy, dtype=np.float64)[:2])
    goal_rc = grid.world_to_cell(np.asarray(goal_xy, dtype=np.float64)[:2])
    # A start or goal a little too close to a wall is still allowed as the path's end.
    for r, c in (start_rc, goal_rc):
        cost[r, c] = min(cost[r, c], 10.0) if grid.free[r, c] else cost[r, c]
    h, w = cost.shape
    dist = grid_dijkstra(cost, int(goal_rc[0]) * w + int(goal_rc[1]))[0].reshape(h, w)
    r, c = int(start_rc[0]), int(start_rc[1])
    if not math.isfinite(dist[r, c]):
        raise ValueError(
            f"plan_path: no path from {np.asarray(start_xy)[:2].tolist()} to "
            f"{np.asarray(goal_xy)[:2].tolist()} with clearance >= {min_clearance} m"
        )
    cells = [(r, c)]
    while (r, c) != (int(goal_rc[0]), int(goal_rc[1])):
        best = (dist[r, c], r, c)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and dist[rr, cc] < best[0]:
                    best = (dist[rr, cc], rr, cc)
        if (best[1], best[2]) == (r, c):
            break
        r, c = best[1], best[2]
        cells.append((r, c))
    xy = grid.cell_to_world(np.array(cells))
    step = max(1, round(spacing / grid.resolution))
    keep = list(range(0, len(xy), step))
    if keep[-1] != len(xy) - 1:
        keep.append(len(xy) - 1)
    return xy[keep]


def office_route(
    grid: OccupancyGrid, start_xy: ArrayLike, tour: Sequence[tuple[float, float]] = OFFICE_HALL_TOUR, laps: int = 4
) -> NDArray[np.float64]:
    """From ``start_xy`` out of its room, along the corridor into the hall (to C), then ``laps``
    times around the hall tour: one polyline for :class:`~filters.navigation.pursuit.PurePursuit`."""
    points = [np.asarray(start_xy, dtype=np.float64)[:2]]
    goals = [tour[0]] + [g for _ in range(laps) for g in tour[1:]]
    pieces = []
    for goal in goals:
        piece = plan_path(grid, points[-1], goal)
        pieces.append(piece if not pieces else piece[1:])
        points.append(piece[-1])
    return np.concatenate(pieces)


def office_world(people: bool = True) -> World:
    """The built-in office with simulated sensors, laser only (cameras off)."""
    from coopmcl_env.world.office import OFFICE_SCENARIO_PATH
    from coopmcl_env.world.scenario import load_scenario

    return World(load_scenario(OFFICE_SCENARIO_PATH), WorldConfig(camera_mode="geometric", cameras=(), people=people))


class LookAround:
    """Wrap a steering function ``steer(pose) -> (v, ω)``: turn one full circle in place at the
    start and the first time the true pose enters each of ``regions`` ((x0, y0, x1, y1)
    rectangles), else steer. A 180° laser sees all around only by turning: in the office this
    shows the robot the corridor's two different ends (a wall, the hall's door) that break the
    twin rooms' symmetry, instead of only what lies ahead."""

    def __init__(
        self,
        steer: Callable[[NDArray[np.float64]], tuple[float, float]],
        regions: Sequence[tuple[float, float, float, float]] = (),
        at_start: bool = True,
        angular_speed: float = 1.2,
        dt: float = 0.1,
    ) -> None:
        self.steer = steer
        self.regions = [tuple(map(float, r)) for r in regions]
        self.angular_speed = float(angular_speed)
        self._ticks_per_turn = math.ceil(2.0 * math.pi / (self.angular_speed * dt))
        self._turning = self._ticks_per_turn if at_start else 0
        self._inside = [False] * len(self.regions)
        self._first = True

    def __call__(self, pose: NDArray[np.float64]) -> tuple[float, float]:
        for i, (x0, y0, x1, y1) in enumerate(self.regions):
            inside = x0 <= pose[0] <= x1 and y0 <= pose[1] <= y1
            if inside and not self._inside[i] and not self._first:
                self._turning = self._ticks_per_turn
            self._inside[i] = self._inside[i] or inside
        self._first = False
        if self._turning > 0:
            self._turning -= 1
            return 0.0, self.angular_speed
        return self.steer(pose)


# ---------------------------------------------------------------------- driving and scoring
@dataclass
class LocalizationTrace:
    """Per laser scan: time (s), true pose, the filter's cluster estimate and weighted mean."""

    times: NDArray[np.float64]
    truth: NDArray[np.float64]
    cluster: NDArray[np.float64]
    mean: NDArray[np.float64]
    collisions: int

    @property
    def errors(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per scan, the cluster estimate's (position error m, |heading error| rad)."""
        return pose_errors(self.cluster, self.truth)

    @property
    def mean_errors(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per scan, the weighted mean's (position error m, |heading error| rad)."""
        return pose_errors(self.mean, self.truth)

    def within(self, xy: float = SUCCESS_XY, theta: float = SUCCESS_THETA) -> NDArray[np.bool_]:
        """Per scan, whether the cluster estimate is within ``xy`` m and ``theta`` rad of the truth."""
        position, heading = self.errors
        return (position < xy) & (heading < theta)


def drive_and_localize(
    world: World,
    mcl,
    steer: Callable[[NDArray[np.float64]], tuple[float, float]],
    duration: float,
    initial_messages: Sequence = (),
    time_offset: float = 0.0,
    on_scan: Callable[[World, object], None] | None = None,
) -> LocalizationTrace:
    """Drive for ``duration`` s with ``steer(true_pose) -> (v, ω)`` (e.g. the ``command`` of an
    :class:`filters.navigation.pursuit.PurePursuit` on :func:`office_route`),
    feeding every message (stamps shifted by ``time_offset``) to the robot; record each scan.

    ``mcl`` is a :class:`filters.mcl.CoopMCL`, already reset, fed through a
    :class:`filters.runtime.RobotRuntime`; ``initial_messages`` are those of the world's reset
    (its first scan). A robot blocked for three ticks backs off for 1.5 s
    and waits 2 s (people yield to the robot, so pushing into one would deadlock), then steers
    again.
    """
    collisions = 0
    trace = _ScanTrace(world, mcl, on_scan)
    robot = RobotRuntime(mcl, tuple(world.cameras), listener=trace)

    def feed(messages: Sequence) -> None:
        robot.receive([_shift(m, time_offset) for m in messages] if time_offset else messages)

    feed(initial_messages)
    start = world.time
    stuck = backing = waiting = 0
    while world.time - start < duration - 1e-9:
        # Unstick: a walker waits while the robot pushes toward them, so back off, then wait.
        if backing > 0:
            v, w = -0.15, 0.0
            backing -= 1
        elif waiting > 0:
            v, w = 0.0, 0.0
            waiting -= 1
        else:
            v, w = steer(world.true_pose)
        step = world.step(v, w)
        collisions += int(step.collided)
        stuck = stuck + 1 if step.collided else 0
        if stuck >= 3:
            backing, waiting, stuck = 15, 20, 0
        feed(step.messages)
    return LocalizationTrace(
        np.array(trace.times), np.array(trace.truth), np.array(trace.cluster), np.array(trace.mean), collisions
    )


class _ScanTrace(RuntimeListener):
    """Per scan, after the filter weighed it: its time, the true pose and the filter's estimates."""

    def __init__(self, world: World, mcl, on_scan: Callable[[World, object], None] | None) -> None:
        self.world, self.mcl, self.callback = world, mcl, on_scan
        self.times: list[float] = []
        self.truth: list[NDArray[np.float64]] = []
        self.cluster: list[NDArray[np.float64]] = []
        self.mean: list[NDArray[np.float64]] = []

    def on_scan(self, scan: LaserScan, result: UpdateResult) -> None:
        self.times.append(float(scan.stamp))
        self.truth.append(self.world.true_pose)
        self.cluster.append(self.mcl.estimate("cluster").mean)
        self.mean.append(self.mcl.estimate().mean)
        if self.callback is not None:
            self.callback(self.world, self.mcl)


def _shift(message, offset: float):
    """The message with every stamp moved by ``offset`` s (a kidnapping restarts the world clock)."""
    names = [n for n in ("stamp", "stamp_before", "arrival_stamp") if hasattr(message, n)]
    return replace(message, **{n: getattr(message, n) + offset for n in names})


def kidnap(world: World, rng: np.random.Generator, min_distance: float = 1.0) -> tuple[NDArray[np.float64], tuple]:
    """Carry the robot to a uniformly random free pose (clear of walls and people) at least
    ``min_distance`` m away, without
    telling its odometry; returns (new pose, the messages of the world's restart).

    The world is restarted there (:meth:`World.reset`), which restarts its clock and its
    odometry frame; the caller shifts later stamps by the time already elapsed. The filter sees
    only an ordinary odometry increment next — the kidnapping is invisible to it.
    """
    here = world.true_pose
    grid = world.grid
    clearance = world.config.robot.radius + grid.resolution
    for _ in range(1000):
        pose = grid.sample_free_poses(rng, 1, clearance=clearance)[0]
        if math.hypot(pose[0] - here[0], pose[1] - here[1]) < min_distance:
            continue
        try:  # the restart also puts the people back at their starts: the pose must clear them
            messages = world.reset(rng, pose)
        except ValueError:
            continue
        break
    else:
        raise RuntimeError(f"kidnap: no free pose at least {min_distance} m away on map {grid.name!r}")
    return pose, messages


def settle_time(times: NDArray[np.float64], ok: NDArray[np.bool_], start: float = 0.0) -> float | None:
    """Seconds after ``start`` from which ``ok`` holds at every later scan to the end of the run
    (``None`` if it does not hold at the last scan)."""
    sel = times >= start - 1e-9
    t, good = times[sel], ok[sel]
    if good.size == 0 or not good[-1]:
        return None
    bad = np.flatnonzero(~good)
    first = 0 if bad.size == 0 else int(bad[-1]) + 1
    return float(t[first] - start)
