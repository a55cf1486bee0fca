"""The simulated robot: a differential-drive base like a Pioneer 3-DX, on the true map.

This is the *truth* side of the simulation. The robot's estimator never reads the pose produced
here; it only sees the odometry and sensor messages derived from it.

Kinematics: a command ``(v, w)`` held for ``dt`` moves the robot along an exact circular arc
(the unicycle model); ``w = 0`` is the straight-line limit, ``v = 0`` a turn on the spot.

Collisions: the robot is a disc of ``radius``. The arc is cut into sub-steps of at most half a
map cell, so that no wall can be jumped over, and the disc is tested *exactly* against each
blocked cell's square (closest point of the square to the disc centre), against people's discs,
and against the outside of the map, which counts as blocked. The move stops at the last sub-step
that is free, and is then reported as a collision. A disc is rotation-invariant, so turning on
the spot never collides.

Between two sub-steps the swept disc is covered by the two end discs except for thin lenses of
depth ``s²/(8·radius)`` (``s`` the sub-step length): at most 1.25 mm for 0.1 m cells and a
0.25 m robot, far below a cell, so a corner can be grazed but never passed through.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from coopmcl_env.world.people import KernelPeople
from filters.geometry import all_finite, wrap_angle_compiled
from filters.maps import KernelGrid, OccupancyGrid
from filters.validation import at_most, positive, validated

__all__ = ["DiffDriveRobot", "RobotConfig", "StepResult"]


@dataclass(frozen=True)
@validated(
    positive("radius", "default_speed", "max_linear_speed", "max_angular_speed", "dt"),
    at_most("default_speed", "max_linear_speed"),
    owner="robot",
)
class RobotConfig:
    """Geometry and limits of a Pioneer 3-DX-like base.

    ``max_linear_speed`` and ``max_angular_speed`` bound ``|v|`` and ``|w|`` (reverse driving is
    allowed); a command beyond them is an error, not silently clipped — use :meth:`saturate`
    when clipping is what the caller wants.
    """

    radius: float = 0.25
    default_speed: float = 0.3
    max_linear_speed: float = 0.75
    max_angular_speed: float = 1.75
    dt: float = 0.1

    def check_command(self, v: float, w: float) -> None:
        """Raise ``ValueError`` naming the offending command if ``(v, w)`` is not allowed."""
        for name, value, limit, setting in (
            ("v", v, self.max_linear_speed, "max_linear_speed"),
            ("w", w, self.max_angular_speed, "max_angular_speed"),
        ):
            if not math.isfinite(value):
                raise ValueError(f"command {name} must be finite, got {value!r}")
            if abs(value) > limit:
                raise ValueError(f"command {name}={value!r} exceeds robot.{setting}={limit} (call saturate() to clip)")

    def saturate(self, v: float, w: float) -> tuple[float, float]:
        """Clip a command into the limits, for callers (e.g. policies) that want clipping."""
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f"command must be finite, got v={v!r}, w={w!r}")
        v_sat = min(max(float(v), -self.max_linear_speed), self.max_linear_speed)
        w_sat = min(max(float(w), -self.max_angular_speed), self.max_angular_speed)
        return v_sat, w_sat


@dataclass(frozen=True)
class StepResult:
    """Outcome of one control step: the new true pose, whether the move was cut short by a
    collision, and the arc length actually driven (metres, >= 0)."""

    pose: NDArray[np.float64]
    collided: bool
    travelled: float


# ---------------------------------------------------------------------- compiled kernels
@njit(cache=True)
def _disc_hits_grid(x: float, y: float, radius: float, grid: KernelGrid) -> bool:
    """Exact test: does the open disc overlap a blocked cell square, or the outside of the map?"""
    blocked, ox, oy, res = grid
    n_rows, n_cols = blocked.shape
    r2 = radius * radius
    col_lo = math.floor((x - radius - ox) / res)
    col_hi = math.floor((x + radius - ox) / res)
    row_lo = math.floor((y - radius - oy) / res)
    row_hi = math.floor((y + radius - oy) / res)
    for row in range(row_lo, row_hi + 1):
        y0 = oy + row * res
        dy = max(y0 - y, 0.0, y - (y0 + res))
        dy2 = dy * dy
        if dy2 >= r2:
            continue
        row_inside = 0 <= row < n_rows
        for col in range(col_lo, col_hi + 1):
            x0 = ox + col * res
            dx = max(x0 - x, 0.0, x - (x0 + res))
            if dx * dx + dy2 < r2 and (not row_inside or col < 0 or col >= n_cols or blocked[row, col]):
                return True
    return False


@njit(cache=True)
def _disc_hits_people(x: float, y: float, radius: float, people: KernelPeople) -> bool:
    people_xy, people_r = people
    for i in range(people_xy.shape[0]):
        reach = radius + people_r[i]
        dx = x - people_xy[i, 0]
        dy = y - people_xy[i, 1]
        if dx * dx + dy * dy < reach * reach:
            return True
    return False


@njit(cache=True)
def _discs_collide(xy: NDArray[np.float64], radius: float, grid: KernelGrid, people: KernelPeople) -> NDArray[np.bool_]:
    out = np.empty(xy.shape[0], dtype=np.bool_)
    for i in range(xy.shape[0]):
        x = xy[i, 0]
        y = xy[i, 1]
        out[i] = _disc_hits_people(x, y, radius, people) or _disc_hits_grid(x, y, radius, grid)
    return out


@njit(cache=True)
def _arc_pose(x: float, y: float, theta: float, v: float, w: float, t: float) -> tuple[float, float, float]:
    """Exact unicycle motion for time ``t``: chord of length ``v·t·sinc(w·t/2)`` at the mean heading.

    The chord form is the closed-form arc written so that it stays accurate as ``w → 0``.
    """
    turn = w * t
    half = 0.5 * turn
    sinc = math.sin(half) / half if abs(half) > 1e-6 else 1.0 - half * half / 6.0
    chord = v * t * sinc
    heading = theta + half
    return x + chord * math.cos(heading), y + chord * math.sin(heading), theta + turn


@njit(cache=True)
def _integrate(
    x: float,
    y: float,
    theta: float,
    v: float,
    w: float,
    dt: float,
    n_sub: int,
    radius: float,
    grid: KernelGrid,
    people: KernelPeople,
) -> tuple[float, float, float, int]:
    """Walk the arc sub-step by sub-step; return the last free pose and how many sub-steps it took.

    Each sub-step pose is computed from the start pose (no accumulated rounding), so an
    unobstructed step ends exactly on the closed-form pose. People already overlapping the start
    disc (e.g. one placed there at reset) only block sub-steps that bring the robot closer to them,
    so the robot can always back away.
    """
    people_xy, people_r = people
    n_people = people_xy.shape[0]
    start_gap = np.empty(n_people)
    for i in range(n_people):
        start_gap[i] = math.hypot(x - people_xy[i, 0], y - people_xy[i, 1])
    best_x, best_y, best_theta = x, y, theta
    moves = v != 0.0
    for k in range(1, n_sub + 1):
        nx, ny, nth = _arc_pose(x, y, theta, v, w, dt * k / n_sub)
        if moves:
            if _disc_hits_grid(nx, ny, radius, grid):
                return best_x, best_y, wrap_angle_compiled(best_theta), k - 1
            for i in range(n_people):
                reach = radius + people_r[i]
                gap = math.hypot(nx - people_xy[i, 0], ny - people_xy[i, 1])
                if gap < reach and (start_gap[i] >= reach or gap < start_gap[i]):
                    return best_x, best_y, wrap_angle_compiled(best_theta), k - 1
        best_x, best_y, best_theta = nx, ny, nth
    return best_x, best_y, wrap_angle_compiled(best_theta), n_sub


_NO_PEOPLE_XY = np.zeros((0, 2))
_NO_PEOPLE_R = np.zeros(0)


class DiffDriveRobot:
    """A differential-drive robot on an occupancy grid (the simulator's truth).

    ``step`` integrates one command over ``config.dt`` and never leaves the robot's disc
    overlapping a blocked cell, the outside of the map, or a person.

    >>> from filters.maps import OccupancyGrid
    >>> grid = OccupancyGrid(np.zeros((100, 100), dtype=np.int8), resolution=0.1)
    >>> robot = DiffDriveRobot(grid)
    >>> robot.step(np.array([5.0, 5.0, 0.0]), 0.3, 0.0).pose.round(3).tolist()
    [5.03, 5.0, 0.0]
    """

    def __init__(self, grid: OccupancyGrid, config: RobotConfig | None = None) -> None:
        self.grid = grid
        self.config = config if config is not None else RobotConfig()
        self._grid = grid.kernel_grid
        self._max_substep = 0.5 * float(grid.resolution)

    # ------------------------------------------------------------------ commands
    def saturate(self, v: float, w: float) -> tuple[float, float]:
        """Clip ``(v, w)`` into the configured limits (see :meth:`RobotConfig.saturate`)."""
        return self.config.saturate(v, w)

    def n_substeps(self, v: float) -> int:
        """Sub-steps used for linear speed ``v``: arc pieces of at most half a cell."""
        length = abs(float(v)) * self.config.dt
        return max(1, math.ceil(length / self._max_substep - 1e-12))

    # ------------------------------------------------------------------ motion
    def step(
        self,
        pose: ArrayLike,
        v: float,
        w: float,
        people_xy: ArrayLike | None = None,
        people_radius: ArrayLike | float | None = None,
    ) -> StepResult:
        """Drive command ``(v, w)`` (m/s, rad/s) for one ``dt`` from ``pose``; stop short on contact.

        ``pose`` must itself be collision-free with the map (a robot inside a wall means a bug
        upstream, so it is an error rather than something to recover from).
        """
        x, y, theta = _check_pose(pose)
        v, w = float(v), float(w)
        self.config.check_command(v, w)
        pxy, pr = self._people_arrays(people_xy, people_radius)
        if _disc_hits_grid(x, y, self.config.radius, self._grid):
            raise ValueError(f"pose {[x, y, theta]} overlaps a blocked cell or the outside of the map")
        return self.step_checked(x, y, theta, v, w, pxy, pr)

    def step_checked(
        self, x: float, y: float, theta: float, v: float, w: float,
        people_xy: NDArray[np.float64], people_radius: NDArray[np.float64],
    ) -> StepResult:
        """:meth:`step` with its arguments already checked — the simulator's tick, whose pose
        is the robot's own last result and whose people are the crowd's own arrays: a free pose
        as three floats, an allowed float command, people as C-contiguous float64 (P, 2) and
        (P,) arrays of finite positions and radii >= 0."""
        n_sub = self.n_substeps(v)
        nx, ny, nth, done = _integrate(
            x, y, theta, v, w, self.config.dt, n_sub, self.config.radius, self._grid, (people_xy, people_radius)
        )
        travelled = abs(v) * self.config.dt * done / n_sub
        return StepResult(pose=np.array([nx, ny, nth]), collided=done < n_sub, travelled=travelled)

    # ------------------------------------------------------------------ queries
    def is_free(
        self,
        pose_or_xy: ArrayLike,
        people_xy: ArrayLike | None = None,
        people_radius: ArrayLike | float | None = None,
    ) -> bool:
        """Whether the robot disc at this position (a pose's heading is irrelevant) is clear."""
        p = np.asarray(pose_or_xy, dtype=np.float64)
        if p.shape not in ((2,), (3,)) or not np.isfinite(p).all():
            raise ValueError(f"pose_or_xy must be a finite (x, y) or (x, y, theta), got {p!r}")
        return not bool(self.disc_collides(p[None, :2], people_xy, people_radius)[0])

    def disc_collides(
        self,
        xy: ArrayLike,
        people_xy: ArrayLike | None = None,
        people_radius: ArrayLike | float | None = None,
    ) -> NDArray[np.bool_]:
        """For (N, 2) centres, whether the robot disc there overlaps the map (or people)."""
        pts = np.ascontiguousarray(np.asarray(xy, dtype=np.float64))
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"xy must have shape (N, 2), got {pts.shape}")
        pxy, pr = self._people_arrays(people_xy, people_radius)
        return _discs_collide(pts, self.config.radius, self._grid, (pxy, pr))

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _people_arrays(
        people_xy: ArrayLike | None, people_radius: ArrayLike | float | None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if people_xy is None:
            if people_radius is not None and np.size(people_radius) > 0 and np.ndim(people_radius) > 0:
                raise ValueError("people_radius given without people_xy")
            return _NO_PEOPLE_XY, _NO_PEOPLE_R
        pxy = np.ascontiguousarray(np.asarray(people_xy, dtype=np.float64).reshape(-1, 2))
        if people_radius is None:
            raise ValueError("people_radius is required with people_xy (a number or one per person)")
        pr = np.asarray(people_radius, dtype=np.float64)
        if pr.ndim == 0:
            pr = np.full(pxy.shape[0], float(pr))
        if pr.shape != (pxy.shape[0],):
            raise ValueError(f"people_radius must be a number or have shape ({pxy.shape[0]},), got {pr.shape}")
        if not (all_finite(pxy) and all_finite(pr) and (pr >= 0).all()):
            raise ValueError("people_xy must be finite and people_radius finite and >= 0")
        return pxy, np.ascontiguousarray(pr)


def _check_pose(pose: ArrayLike) -> tuple[float, float, float]:
    p = np.asarray(pose, dtype=np.float64)
    if p.shape != (3,) or not all_finite(p):
        raise ValueError(f"pose must be a finite (x, y, theta), got {pose!r}")
    return float(p[0]), float(p[1]), float(p[2])
