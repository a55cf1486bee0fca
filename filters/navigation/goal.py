"""Driving to one goal point of the map frame on the robot's own models: pure pursuit along the
straight segment, or along a route planned on the robot's map when that segment crosses a wall
there, every forward command checked by the laser shield on the latest scans.

Which pose it steers from is the caller's business (the filter's estimate, or one carried forward
with the odometry); nothing here reads the truth.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.maps import OccupancyGrid
from filters.messages import LaserScan
from filters.navigation.planner import CostGrid, thin_path
from filters.navigation.pursuit import PurePursuit
from filters.navigation.shield import LaserShield, ShieldedCommands


class GoalDriver:
    """Steers toward one goal at a time and says whether it is reached or the shield blocks it.

    :meth:`start` fixes the goal and the route to it from a start pose: the straight segment
    when the robot's map (a :class:`CostGrid` whose cells closer than ``clearance`` to a wall are
    impassable) leaves it free, else the
    shortest route on that grid; a goal the grid cannot stand the robot on keeps the straight
    segment, and the shield ends the drive at the wall. :meth:`command` is pure pursuit along the
    route, slowed near the goal so that the shield's projection of it stops there, and checked
    by the shield; a refused command is tried slower, then replaced by a turn in place toward
    the route (or by standing still when the route is straight ahead). :attr:`refused` counts
    the ticks since a forward command last passed.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        shield: LaserShield,
        clearance: float,
        speed: float,
        turn_rate: float,
        tolerance: float,
        lookahead: float = 0.5,
        min_speed: float = 0.05,
    ) -> None:
        for name, value in (("speed", speed), ("turn_rate", turn_rate), ("tolerance", tolerance)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"GoalDriver: {name} must be > 0, got {value!r}")
        self.costs = CostGrid(grid, radius=clearance)
        self.clearance = float(clearance)
        self.shield = shield
        self.speed = float(speed)
        self.turn_rate = float(turn_rate)
        self.tolerance = float(tolerance)
        self.lookahead = float(lookahead)
        self.min_speed = min(float(min_speed), self.speed)
        self.goal = np.zeros(2)
        self.planned = False
        self.refused = 0
        self._pursuit: PurePursuit | None = None
        self._shielded = ShieldedCommands(shield)

    def start(self, pose: ArrayLike, goal: ArrayLike) -> None:
        """Drive from ``pose`` (x, y, θ) to ``goal`` (x, y), both in the map frame."""
        start = np.asarray(pose, dtype=np.float64)[:2].copy()
        self.goal = np.asarray(goal, dtype=np.float64)[:2].copy()
        route = None if self.segment_clear(start, self.goal) else self.route(start, self.goal)
        self.planned = route is not None
        waypoints = np.vstack([start, self.goal]) if route is None else route
        self._pursuit = PurePursuit(
            waypoints,
            speed=self.speed,
            lookahead=self.lookahead,
            max_angular_speed=self.turn_rate,
            goal_tolerance=self.tolerance,
        )
        self.refused = 0

    def segment_clear(self, start: NDArray[np.float64], goal: NDArray[np.float64]) -> bool:
        """Whether the grid lets the robot drive straight from ``start`` to ``goal``. The cells
        within the robot's clearance of the start are not asked: a robot next to a wall is
        standing where the grid would not put it, and may still drive away from it."""
        length = float(np.hypot(*(goal - start)))
        n = max(2, math.ceil(length / (0.5 * self.costs.resolution)) + 1)
        s = np.linspace(0.0, 1.0, n)
        points = start + s[:, None] * (goal - start)
        ahead = s * length > self.clearance
        return bool(np.all(self.costs.passable[self.costs.cell_of(points[ahead])]))

    def route(self, start: NDArray[np.float64], goal: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """(K, 2) waypoints from ``start`` to ``goal`` on the grid (thinned, both ends exact);
        None when the goal's cell is impassable or unreachable."""
        goal_cell = int(self.costs.cell_of(goal)[0])
        if not self.costs.passable[goal_cell]:
            return None
        cells = self.costs.dijkstra(start).path_to(goal_cell)
        if len(cells) == 0:
            return None
        inner = thin_path(cells)[1:-1]
        return np.vstack([start, inner, goal]) if len(inner) else np.vstack([start, goal])

    def reached(self, pose: ArrayLike) -> bool:
        """Whether ``pose`` is at the goal (within the tolerance, at the route's end)."""
        return self._pursuit is not None and self._pursuit.done(pose)

    def command(self, pose: ArrayLike, scans: Sequence[LaserScan | None]) -> tuple[float, float]:
        """The (v, ω) for the robot at ``pose`` (x, y, θ), safe against ``scans``."""
        if self._pursuit is None:
            raise RuntimeError("GoalDriver.command() called before start()")
        p = np.asarray(pose, dtype=np.float64)
        v, w = self._pursuit.command(p)
        if v <= 0.0:  # turning in place (or at the goal): the shield always lets it pass
            return v, w
        remaining = max(
            float(np.hypot(*(self.goal - p[:2]))), self._pursuit.length - self._pursuit.progress
        )
        scale = min(1.0, max(remaining / self.shield.horizon, self.min_speed) / v)
        slowed = self._shielded.slowed(v * scale, w * scale, scans)
        if slowed is not None:
            self.refused = 0
            return slowed
        self.refused += 1
        if abs(w) > 0.05 * self.turn_rate:
            return 0.0, math.copysign(0.5 * self.turn_rate, w)
        return 0.0, 0.0
