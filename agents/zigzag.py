"""The scripted zig-zag calibrator (the paper's Figure 2): drive a boustrophedon through a camera's view.

Why a zig-zag: Tsai's coplanar calibration needs floor points spread over the camera's view (points
on one line are degenerate), and the robot does not know where the view is — only that the camera
has started to see it. So, from its *estimated* pose only:

1. **approach**: follow an approach path (e.g. the scenario's path toward the camera), ping-pong,
   until the camera first detects the robot;
2. **sweep**: straight legs ``spacing`` (~0.45 m) apart, parallel to the heading at the first
   detection, around the first detections. A leg runs along the free interval of its line (clipped
   on the map with ``clearance``) and ends early once the detections stop for ``exit_distance``
   (the robot has left the view); the next leg is the neighbouring line, reached by a half-circle
   turn of radius spacing/2 (gentle, at reduced speed, so that odometry error stays small). A leg
   with no detection at all after legs with detections (or two empty legs) means that side of the
   view is done: the sweep flips to the other side of its first leg. When both sides are done, a
   new sweep starts **perpendicular** to the last one, centred on the part of the view that is
   least represented in the image (the image cell with the fewest pairs, mapped to the floor by a
   homography fitted to the pairs so far — steering only, no calibration), so that the pairs
   spread over the image as well as over the floor;
3. **done** when the collector is full: stop.

Interface for the agents layer: ``reset()``, then ``command(estimated_pose, detected) -> (v, ω)``
each tick. ``detected`` says whether the camera being calibrated reported the marker in a frame
that arrived this tick. The :class:`~filters.calibration.self_calibration.PairCollector`, when
given, tells when to stop and where pairs are still missing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.control import PurePursuit
from filters.calibration.self_calibration import PairCollector
from filters.maps import OccupancyGrid

_SAMPLE_STEP = 0.05  # m, along a leg's line when clipping it to free space
_STALL_TICKS = 50  # commands without 3 cm of progress: the robot is stuck, re-plan
_SNAP_DISTANCE = 0.75  # m: a sweep centre further than this from every detection is moved onto one


@dataclass
class ZigZagConfig:
    """Geometry and speeds of the sweep (metres, m/s, rad/s)."""

    spacing: float = 0.45
    leg_half_length: float = 3.5
    min_leg_length: float = 0.9
    clearance: float = 0.38
    exit_distance: float = 0.5
    speed: float = 0.3
    max_angular_speed: float = 0.9
    lookahead: float = 0.35
    max_legs_per_side: int = 10
    confirm_detections: int = 3
    confirm_window: int = 10
    lost_distance: float = 8.0

    def __post_init__(self) -> None:
        for name in (
            "spacing",
            "leg_half_length",
            "min_leg_length",
            "clearance",
            "exit_distance",
            "speed",
            "max_angular_speed",
            "lookahead",
            "lost_distance",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"zig-zag: {name} must be > 0, got {value!r}")
        if int(self.max_legs_per_side) != self.max_legs_per_side or self.max_legs_per_side < 1:
            raise ValueError(f"zig-zag: max_legs_per_side must be an integer >= 1, got {self.max_legs_per_side!r}")
        if not 1 <= int(self.confirm_detections) <= int(self.confirm_window):
            raise ValueError(
                "zig-zag: need 1 <= confirm_detections <= confirm_window, got "
                f"{self.confirm_detections!r}, {self.confirm_window!r}"
            )


@dataclass
class _Sweep:
    origin: NDArray[np.float64]
    along: NDArray[np.float64]
    across: NDArray[np.float64]
    side: int = 1
    sides_done: set[int] = field(default_factory=set)
    extent: dict[int, int] = field(default_factory=dict)  # side -> furthest leg index reached
    side_had_detection: dict[int, bool] = field(default_factory=dict)
    empty_in_a_row: int = 0
    legs_on_side: int = 0
    s_detected: list[float] = field(default_factory=lambda: [math.inf, -math.inf])  # along-leg range seen


class ZigZagCalibrator:
    """Scripted calibration driver for one camera (see the module docstring).

    Args:
        grid: the robot's map (legs are clipped to its free space with clearance).
        approach_path: (K, 2) waypoints toward the camera, followed (back and forth) until the
            first detection; ``None``: wait in place (turning slowly) until a detection.
        collector: the pair collector being filled (optional): ``full`` stops the robot, its
            pairs steer later sweeps toward image cells still lacking pairs.
        config: :class:`ZigZagConfig`.
        robot_radius: for the straight-line check of transitions (the robot is a disc).
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        approach_path: ArrayLike | None = None,
        collector: PairCollector | None = None,
        config: ZigZagConfig | None = None,
        robot_radius: float = 0.25,
    ) -> None:
        self.grid = grid
        self.config = config if config is not None else ZigZagConfig()
        self.collector = collector
        self._robot_clearance = robot_radius + 0.03
        self._approach_points = None if approach_path is None else np.asarray(approach_path, dtype=np.float64)
        if self._approach_points is not None and (
            self._approach_points.ndim != 2 or self._approach_points.shape[1] != 2
        ):
            raise ValueError(f"zig-zag: approach_path must be (K, 2), got shape {self._approach_points.shape}")
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the approach phase (call at the start of each episode)."""
        self.phase = "approach"
        self._approach: PurePursuit | None = None  # planned from the first pose seen (see _approach_command)
        self._approach_reversed = False
        self._history: list[NDArray[np.float64]] = []
        self._sweep: _Sweep | None = None
        self._sweeps = 0
        self._leg_index = 0
        self._leg_dir = 1
        self._leg_pursuit: PurePursuit | None = None
        self._leg_interval: tuple[float, float] = (0.0, 0.0)
        self._leg_detected = False
        self._since_detection = 0.0
        self._last_xy: NDArray[np.float64] | None = None
        self._recent: list[bool] = []
        self._lost = 0.0
        self._last_detection: NDArray[np.float64] | None = None
        self._detections: list[NDArray[np.float64]] = []
        self.legs_driven = 0

    @property
    def done(self) -> bool:
        return self.phase == "done"

    @property
    def sweeps(self) -> int:
        return self._sweeps

    # ------------------------------------------------------------------ the policy
    def command(
        self, estimated_pose: ArrayLike, detected: bool, collector_full: bool | None = None
    ) -> tuple[float, float]:
        """(v, ω) for this tick from the robot's estimated pose and whether the camera saw it."""
        c = self.config
        pose = np.asarray(estimated_pose, dtype=np.float64).reshape(3)
        full = collector_full if collector_full is not None else (self.collector is not None and self.collector.full)
        step = 0.0 if self._last_xy is None else float(np.hypot(*(pose[:2] - self._last_xy)))
        self._last_xy = pose[:2].copy()
        self._recent = [*self._recent[-(c.confirm_window - 1) :], bool(detected)]
        self._history = [*self._history[-(_STALL_TICKS - 1) :], pose[:2].copy()]
        stalled = len(self._history) == _STALL_TICKS and float(np.hypot(*(self._history[-1] - self._history[0]))) < 0.03
        if stalled:
            self._history = []
        if full:
            self.phase = "done"
        if self.phase == "done":
            return 0.0, 0.0
        if detected:
            self._detections.append(pose[:2].copy())
            self._last_detection = pose[:2].copy()
            self._lost = 0.0
        else:
            self._lost += step
        if self.phase == "approach":
            if stalled:
                self._back_to_approach(pose)  # stuck (against a person, a wall): re-plan
            # A single detection may be false (a magenta shirt): wait for a few in a row.
            if sum(self._recent) < c.confirm_detections:
                return self._approach_command(pose)
            self.phase = "sweep"
            along = np.array([math.cos(pose[2]), math.sin(pose[2])])
            if not self._start_sweep(pose, pose[:2].copy(), along):
                self._back_to_approach(pose)
                return self._approach_command(pose)
        s_here = float((pose[:2] - self._sweep.origin) @ self._sweep.along)
        if detected:
            self._leg_detected = True
            self._since_detection = 0.0
            self._sweep.side_had_detection[self._sweep.side] = True
            rng = self._sweep.s_detected
            rng[0], rng[1] = min(rng[0], s_here), max(rng[1], s_here)
        else:
            self._since_detection += step
        if self._lost > c.lost_distance:
            # Lost the camera (or the sweep was started by false detections): search again.
            self._back_to_approach(pose)
            return self._approach_command(pose)
        assert self._leg_pursuit is not None
        # Left the view: detections stopped on this leg, or (an empty leg) the robot is past the
        # along-leg range where this sweep saw it.
        lo_seen, hi_seen = self._sweep.s_detected
        past = (self._leg_dir > 0 and s_here > hi_seen + c.exit_distance) or (
            self._leg_dir < 0 and s_here < lo_seen - c.exit_distance
        )
        left_view = self._since_detection > c.exit_distance and (self._leg_detected or past)
        leg_over = stalled or left_view or self._leg_pursuit.done(pose) or self._leg_finished(pose)
        if leg_over and not self._next_leg(pose):
            self._back_to_approach(pose)
            return self._approach_command(pose)
        return self._leg_pursuit.command(pose)

    # ------------------------------------------------------------------ approach
    def _back_to_approach(self, pose: NDArray[np.float64]) -> None:
        self.phase = "approach"
        self._recent = []
        self._leg_pursuit = None
        if self._approach_points is not None:
            # Resume the approach path from its point nearest the robot.
            pts = self._approach_points
            i = int(np.argmin(np.hypot(*(pts - pose[:2]).T)))
            route = plan_route(self.grid, pose[:2], pts[i], self.config.clearance)
            head = np.asarray(route if route is not None else [pose[:2]], dtype=np.float64)
            self._approach = self._pursuit(np.vstack([head, pts[i:]]), approach=True)
            self._approach_reversed = False

    def _approach_command(self, pose: NDArray[np.float64]) -> tuple[float, float]:
        if self._approach_points is None:
            return 0.0, 0.3  # look around in place until a camera reports the robot
        if self._approach is None:
            self._back_to_approach(pose)
        if self._approach.done(pose):
            pts = self._approach_points[::-1] if not self._approach_reversed else self._approach_points
            self._approach_reversed = not self._approach_reversed
            self._approach = self._pursuit(np.vstack([pose[:2], pts]), approach=True)
        return self._approach.command(pose)

    # ------------------------------------------------------------------ sweeps and legs
    def _start_sweep(self, pose: NDArray[np.float64], origin: NDArray[np.float64], along: NDArray[np.float64]) -> bool:
        along = along / np.linalg.norm(along)
        across = np.array([-along[1], along[0]])
        self._sweep = _Sweep(origin=np.asarray(origin, dtype=np.float64), along=along, across=across)
        self._sweeps += 1
        # First leg: the line nearest the robot; then toward the sweep's origin first.
        offset = float((pose[:2] - origin) @ across)
        self._leg_index = round(offset / self.config.spacing)
        self._sweep.side = -1 if self._leg_index > 0 else 1
        self._sweep.extent = {1: self._leg_index, -1: self._leg_index}
        heading = np.array([math.cos(pose[2]), math.sin(pose[2])])
        self._leg_dir = 1 if heading @ along >= 0 else -1
        self._leg_detected = True  # the sweep starts in view
        if self._plan_leg(pose, first=True):
            return True
        self._leg_detected = False
        return self._next_leg(pose)

    def _leg_finished(self, pose: NDArray[np.float64]) -> bool:
        """Past the leg's end along its direction (the pursuit may lag behind at a wall)."""
        s = float((pose[:2] - self._sweep.origin) @ self._sweep.along)
        lo, hi = self._leg_interval
        return (self._leg_dir > 0 and s >= hi - 0.05) or (self._leg_dir < 0 and s <= lo + 0.05)

    def _next_leg(self, pose: NDArray[np.float64], depth: int = 0) -> bool:
        """Choose and plan the next leg after the current one; a new sweep when both sides of
        this one are done. False when nothing can be planned (caller goes back to searching)."""
        sweep = self._sweep
        c = self.config
        for _ in range(2 * c.max_legs_per_side + 2):
            sweep.empty_in_a_row = 0 if self._leg_detected else sweep.empty_in_a_row + 1
            exhausted = (
                (not self._leg_detected and sweep.side_had_detection.get(sweep.side, False))
                or sweep.empty_in_a_row >= 2
                or sweep.legs_on_side >= c.max_legs_per_side
            )
            if exhausted:
                sweep.sides_done.add(sweep.side)
                if -sweep.side in sweep.sides_done:
                    return depth < 3 and self._new_perpendicular_sweep(pose, depth + 1)
                sweep.side = -sweep.side
                sweep.empty_in_a_row = 0
                sweep.legs_on_side = 0
                self._leg_index = sweep.extent[sweep.side] + sweep.side
            else:
                self._leg_index += sweep.side
            if sweep.side > 0:
                sweep.extent[1] = max(sweep.extent[1], self._leg_index)
            else:
                sweep.extent[-1] = min(sweep.extent[-1], self._leg_index)
            sweep.legs_on_side += 1
            self._leg_dir = -self._leg_dir
            if self._plan_leg(pose, first=False):
                return True
            self._leg_detected = False  # a blocked line counts as an empty leg
        return depth < 3 and self._new_perpendicular_sweep(pose, depth + 1)

    def _new_perpendicular_sweep(self, pose: NDArray[np.float64], depth: int) -> bool:
        """Both sides done: sweep again across the last one, centred where pairs are missing."""
        along = self._sweep.across.copy()
        origin = self._coverage_target(pose)
        if origin is None:
            origin = np.mean(self._detections[-400:], axis=0) if self._detections else self._sweep.origin
        elif self._detections:
            # The homography extrapolates: a least-covered image cell can map to floor the camera
            # sees only through a door (camera 1's view reaches into room S2), where a sweep
            # finds almost nothing. Keep the new sweep on floor where the robot was detected.
            seen = np.asarray(self._detections[-400:])
            gap = np.hypot(*(seen - origin).T)
            if float(gap.min()) > _SNAP_DISTANCE:
                origin = seen[int(np.argmin(gap))]
        self._leg_pursuit = None
        along2 = along
        if self._free_interval_for(origin, along) is None:
            along2 = self._sweep.along.copy()  # the line across does not fit: keep the direction
        return self._start_sweep(pose, origin, along2) if depth < 3 else False

    def _free_interval_for(self, origin: NDArray[np.float64], along: NDArray[np.float64]) -> tuple[float, float] | None:
        saved = self._sweep
        self._sweep = _Sweep(origin=origin, along=along, across=np.array([-along[1], along[0]]))
        try:
            return self._free_interval(0.0, 0.0)
        finally:
            self._sweep = saved

    def _plan_leg(self, pose: NDArray[np.float64], first: bool) -> bool:
        """Plan leg ``_leg_index`` in direction ``_leg_dir``; False when its line is blocked.

        The leg's free interval is the one nearest the last detection (not the robot, which may
        have left the view through a door), and the robot is routed around walls to its start
        when the straight way is blocked."""
        c = self.config
        sweep = self._sweep
        d = self._leg_index * c.spacing
        s_robot = float((pose[:2] - sweep.origin) @ sweep.along)
        ref = self._last_detection if self._last_detection is not None else pose[:2]
        interval = self._free_interval(d, float((ref - sweep.origin) @ sweep.along))
        if interval is None:
            return False
        lo, hi = interval
        self._leg_interval = interval
        s_start = min(max(s_robot, lo), hi)
        s_end = hi if self._leg_dir > 0 else lo
        if abs(s_end - s_start) < c.min_leg_length:
            # Too little left ahead: run the leg the other way.
            self._leg_dir = -self._leg_dir
            s_end = hi if self._leg_dir > 0 else lo
        start = sweep.origin + s_start * sweep.along + d * sweep.across
        end = sweep.origin + s_end * sweep.along + d * sweep.across
        points = [pose[:2]]
        if not self._segment_clear(pose[:2], start):
            route = plan_route(self.grid, pose[:2], start, self.config.clearance)
            if route is None:
                return False
            points.extend(route[1:-1])
        elif not first:
            points.extend(self._turn(pose[:2], start))
        points.extend([start, end])
        self._leg_pursuit = self._pursuit(np.array(points))
        self._leg_detected = False
        self._since_detection = 0.0
        self.legs_driven += 1
        return True

    def _segment_clear(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
        """Whether the robot can drive straight from a to b (disc clearance sampled along it)."""
        n = max(2, math.ceil(float(np.hypot(*(b - a))) / _SAMPLE_STEP) + 1)
        pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        return bool(np.all(self.grid.clearance(pts) >= self._robot_clearance))

    def _turn(self, here: NDArray[np.float64], start: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """Waypoints of a gentle half-circle from ``here`` onto the next leg's line (bulging
        forward, in the old leg's direction), or a straight line when the lateral jump is long
        (a flip to the other side of the sweep)."""
        sweep = self._sweep
        lateral = float((start - here) @ sweep.across)
        if abs(lateral) > 1.5 * self.config.spacing:
            return [here + 0.5 * (start - here)]
        radius = 0.5 * abs(lateral)
        centre = here + 0.5 * lateral * sweep.across
        forward = -self._leg_dir * sweep.along  # the old leg's direction (the new one is reversed)
        angles = np.linspace(0.0, math.pi, 7)[1:-1]
        side = math.copysign(1.0, lateral)
        return [centre - side * radius * math.cos(a) * sweep.across + radius * math.sin(a) * forward for a in angles]

    def _free_interval(self, d: float, s_near: float) -> tuple[float, float] | None:
        """The free interval (with clearance, shortened by the turn radius) of the line at offset
        ``d`` containing the free sample nearest ``s_near``; None when too short."""
        c = self.config
        sweep = self._sweep
        s = np.arange(-c.leg_half_length, c.leg_half_length + 1e-9, _SAMPLE_STEP)
        pts = sweep.origin + s[:, None] * sweep.along + d * sweep.across
        ok = self.grid.clearance(pts) >= c.clearance
        if not np.any(ok):
            return None
        idx = np.flatnonzero(ok)
        i = int(idx[np.argmin(np.abs(s[idx] - s_near))])
        j0 = i
        while j0 > 0 and ok[j0 - 1]:
            j0 -= 1
        j1 = i
        while j1 < len(s) - 1 and ok[j1 + 1]:
            j1 += 1
        margin = 0.5 * c.spacing
        lo, hi = s[j0] + margin, s[j1] - margin
        if hi - lo < c.min_leg_length:
            return None
        return float(lo), float(hi)

    def _coverage_target(self, pose: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """Floor point of the least-covered image cell nearest the robot, via a pixel→floor
        homography fitted to the pairs so far (None without enough pairs or when it fails)."""
        col = self.collector
        if col is None or col.n < 8 or col.coverage >= 1.0 or self._sweeps % 2 == 0:
            return None
        world, pixels = col.world, col.pixels
        h = _homography(pixels, world)
        if h is None:
            return None
        width, height = col.image_size
        cols, rows = col.coverage_grid
        cells = col.least_covered_cells()
        centres = np.stack([(cells[:, 1] + 0.5) * width / cols - 0.5, (cells[:, 0] + 0.5) * height / rows - 0.5], 1)
        floor = _apply_homography(h, centres)
        ok = np.all(np.isfinite(floor), axis=1)
        ok[ok] &= self.grid.clearance(floor[ok]) >= self.config.clearance
        if not np.any(ok):
            return None
        floor = floor[ok]
        return floor[np.argmin(np.hypot(*(floor - pose[:2]).T))]

    def _pursuit(self, points: NDArray[np.float64], approach: bool = False) -> PurePursuit:
        c = self.config
        pts = np.asarray(points, dtype=np.float64)
        keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-6])
        pts = pts[keep]
        if len(pts) == 1:
            pts = np.vstack([pts, pts])
        return PurePursuit(
            pts,
            speed=c.speed,
            lookahead=0.5 if approach else c.lookahead,
            max_angular_speed=c.max_angular_speed,
        )


def plan_route(
    grid: OccupancyGrid, start: ArrayLike, goal: ArrayLike, clearance: float, cell: float = 0.1
) -> NDArray[np.float64] | None:
    """Shortest 8-connected route (a wavefront on a ``cell``-metre grid of the cells with at least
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
        dist = _wavefront(ok, g_rc)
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


def _wavefront(ok: NDArray[np.bool_], goal: tuple[int, int]) -> NDArray[np.float64]:
    """Grid distance (8-connected, diagonal √2) to ``goal`` over the cells ``ok`` (inf elsewhere)."""
    dist = np.full(ok.shape, np.inf)
    dist[goal] = 0.0
    padded = np.full((ok.shape[0] + 2, ok.shape[1] + 2), np.inf)
    for _ in range(4 * sum(ok.shape)):
        padded[1:-1, 1:-1] = dist
        best = dist.copy()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr == 0 and dc == 0:
                    continue
                step = math.sqrt(2.0) if dr and dc else 1.0
                shifted = padded[1 + dr : 1 + dr + ok.shape[0], 1 + dc : 1 + dc + ok.shape[1]] + step
                np.minimum(best, shifted, out=best)
        best[~ok] = np.inf
        if np.array_equal(best, dist):
            break
        dist = best
    return dist


def _homography(src: NDArray[np.float64], dst: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Direct linear transform (normalised) of src → dst planar points; None if degenerate."""

    def normaliser(p: NDArray[np.float64]) -> NDArray[np.float64]:
        m = p.mean(axis=0)
        s = math.sqrt(2.0) / max(float(np.mean(np.hypot(*(p - m).T))), 1e-9)
        return np.array([[s, 0, -s * m[0]], [0, s, -s * m[1]], [0, 0, 1]])

    ts, td = normaliser(src), normaliser(dst)
    a = np.c_[src, np.ones(len(src))] @ ts.T
    b = np.c_[dst, np.ones(len(dst))] @ td.T
    zeros = np.zeros((len(a), 3))
    rows1 = np.hstack([a, zeros, -b[:, [0]] * a])
    rows2 = np.hstack([zeros, a, -b[:, [1]] * a])
    _, sv, vt = np.linalg.svd(np.vstack([rows1, rows2]))
    if sv[-2] < 1e-9:
        return None
    h = np.linalg.inv(td) @ vt[-1].reshape(3, 3) @ ts
    return h / h[2, 2] if abs(h[2, 2]) > 1e-12 else None


def _apply_homography(h: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    q = np.c_[p, np.ones(len(p))] @ h.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, [2]]
