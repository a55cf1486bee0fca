"""People who walk about the office: obstacles for the robot and the laser, occluders for cameras.

Each person walks a polyline route at a walking speed with a little random jitter, either round
and round (``"loop"``: the last waypoint joins the first) or back and forth (``"pingpong"``),
optionally pausing at each waypoint. A route of one point is a person standing still. People
are upright cylinders (radius, height) wearing a shirt colour for the cameras.

Interaction, kept deliberately simple: a person *yields* to the robot — they wait while their
next position would bring their disc within ``yield_margin`` of the robot's disc — and never
push it. People walk through each other (routes that cross make them overlap briefly, which only
the renderer sees). A walker of a back-and-forth route who has waited ``patience_s`` turns back
the way they came (a robot that waits for them to pass would otherwise wait for ever, as they
wait for it); a robot parked on a loop keeps its walker waiting until it leaves.

Shirt colours avoid the magenta/purple hues of the robot's marker (BGR (255, 0, 255)), so that a
camera's marker detector never mistakes a shirt for the robot; an explicit colour in that band is
refused.

The route centre line is checked against the map (waypoints and the segments between them must
lie on free cells); the clearance of the body to walls is the scenario author's business.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
from typing import Any

import cv2
import numpy as np
from numba import njit
from numpy.typing import NDArray

from filters.geometry import all_finite
from filters.maps import OccupancyGrid

__all__ = ["MARKER_BGR", "MODES", "PALETTE_BGR", "People", "PersonSpec", "is_marker_like"]

KernelPeople = tuple[NDArray[np.float64], NDArray[np.float64]]
"""People as one argument of a compiled kernel (the laser's and the robot's): ``(positions (P, 2),
radii (P,))``."""

MARKER_BGR = (255, 0, 255)
"""The robot's marker colour (magenta), which no shirt may resemble."""

MODES = ("loop", "pingpong")

PALETTE_BGR: tuple[tuple[int, int, int], ...] = (
    (40, 40, 200),  # red
    (200, 120, 30),  # blue
    (60, 160, 60),  # green
    (30, 170, 230),  # orange-yellow
    (90, 90, 90),  # dark grey
    (200, 200, 60),  # teal
    (40, 90, 150),  # brown
    (230, 230, 230),  # white
    (140, 60, 20),  # navy
    (70, 200, 200),  # khaki
    (30, 30, 30),  # black
    (160, 200, 120),  # pale green
)
"""Shirt colours (BGR) given to people without an explicit colour, in order of the person index."""

# OpenCV hue runs 0..179: magenta is 150, violet/purple about 125..145, magenta-pink up to 170;
# beyond that, crimson (about 175) reads as red.
_MARKER_HUE_BAND = (120, 170)
_MARKER_MIN_SATURATION = 60
_MARKER_MIN_VALUE = 50


def is_marker_like(colour_bgr: Sequence[int]) -> bool:
    """Whether a BGR colour lies in the magenta/purple band a marker detector could accept."""
    pixel = np.array([[colour_bgr]], dtype=np.uint8)
    hue, saturation, value = (int(c) for c in cv2.cvtColor(pixel, cv2.COLOR_BGR2HSV)[0, 0])
    return (
        _MARKER_HUE_BAND[0] <= hue <= _MARKER_HUE_BAND[1]
        and saturation >= _MARKER_MIN_SATURATION
        and value >= _MARKER_MIN_VALUE
    )


@dataclass(frozen=True)
class PersonSpec:
    """One walker: route waypoints (x, y) in metres, and how they walk it.

    ``start_offset`` is the arc length (m) along the walking cycle where the person starts (taken
    modulo the cycle); ``pause_s`` the wait at every waypoint they reach; ``colour`` a BGR shirt
    colour or ``None`` for the palette entry of the person's index.
    """

    route: tuple[tuple[float, float], ...]
    speed: float = 0.7
    radius: float = 0.22
    height: float = 1.75
    mode: str = "loop"
    start_offset: float = 0.0
    pause_s: float = 0.0
    colour: tuple[int, int, int] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "route", _check_route(self.route))
        _check_number("speed", self.speed, minimum=0.0)
        _check_number("radius", self.radius, minimum=0.0, strict=True)
        _check_number("height", self.height, minimum=0.0, strict=True)
        _check_number("start_offset", self.start_offset, minimum=0.0)
        _check_number("pause_s", self.pause_s, minimum=0.0)
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.colour is not None:
            object.__setattr__(self, "colour", _check_colour(self.colour))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> PersonSpec:
        """Build from a scenario-file mapping; unknown keys are refused (no silent typos)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{', '.join(unknown)}: unknown field(s); expected some of {', '.join(sorted(known))}")
        if "route" not in data:
            raise ValueError("route is required")
        return cls(**dict(data))


def _check_number(name: str, value: Any, minimum: float, strict: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if value < minimum or (strict and value == minimum):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {minimum:g}, got {value!r}")


def _check_route(route: Any) -> tuple[tuple[float, float], ...]:
    try:
        points = np.asarray(route, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"route must be a list of (x, y) waypoints, got {route!r}") from exc
    if points.ndim == 1 and points.shape == (2,):
        raise ValueError(f"route must be a list of (x, y) waypoints (wrap a single point in a list), got {route!r}")
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 1:
        raise ValueError(f"route must be a list of at least one (x, y) waypoint, got {route!r}")
    if not np.isfinite(points).all():
        raise ValueError(f"route waypoints must be finite, got {route!r}")
    return tuple((float(x), float(y)) for x, y in points)


def _check_colour(colour: Any) -> tuple[int, int, int]:
    if (
        not isinstance(colour, (tuple, list, np.ndarray))
        or len(colour) != 3
        or not all(isinstance(c, (int, np.integer)) and not isinstance(c, bool) and 0 <= c <= 255 for c in colour)
    ):
        raise ValueError(f"colour must be a BGR triple of integers 0..255 or None, got {colour!r}")
    bgr = (int(colour[0]), int(colour[1]), int(colour[2]))
    if is_marker_like(bgr):
        raise ValueError(f"colour {bgr} is too close to the robot's magenta marker {MARKER_BGR}")
    return bgr


def _cycle_polyline(spec: PersonSpec) -> NDArray[np.float64]:
    """The closed walking cycle as vertices: loop p0..pK-1,p0; pingpong p0..pK-1..p0."""
    points = np.asarray(spec.route, dtype=np.float64)
    if len(points) == 1:
        return points
    if spec.mode == "loop":
        return np.vstack([points, points[:1]])
    return np.vstack([points, points[-2::-1]])


# ---------------------------------------------------------------------- compiled walking kernel
WalkRoutes = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]
"""Every person's walking cycle, padded to the longest: ``(vertices (P, M, 2), cumulative arc
length (P, M), vertex count (P,))``."""

WalkerTraits = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]
"""What stays fixed about each walker: ``(speeds, pauses, radii, turns_back)``, all (P,)."""

WalkState = tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]
]
"""What :func:`_walk` advances in place: ``(arc, pause_left, positions (P, 2), headings, waited)``."""

@njit(cache=True)
def _locate(
    vertices: NDArray[np.float64], cumulative: NDArray[np.float64], n_vertices: int, s: float
) -> tuple[float, float, int]:
    """Position at arc length ``s`` and the index of the segment it is on (arriving segment at a
    vertex; segment 0 at the start). Zero-length segments are skipped."""
    seg = 0
    while seg < n_vertices - 2 and cumulative[seg + 1] < s:
        seg += 1
    while seg > 0 and cumulative[seg + 1] - cumulative[seg] <= 0.0:
        seg -= 1
    length = cumulative[seg + 1] - cumulative[seg]
    frac = 0.0 if length <= 0.0 else min(max((s - cumulative[seg]) / length, 0.0), 1.0)
    x = vertices[seg, 0] + frac * (vertices[seg + 1, 0] - vertices[seg, 0])
    y = vertices[seg, 1] + frac * (vertices[seg + 1, 1] - vertices[seg, 1])
    return x, y, seg


@njit(cache=True)
def _walk(
    routes: WalkRoutes,
    walkers: WalkerTraits,
    state: WalkState,
    speed_factor: NDArray[np.float64],
    patience: float,
    dt: float,
    robot: tuple[float, float, float],
) -> None:
    """Advance every person by ``dt`` in place (``state``), their speeds scaled by ``speed_factor``.

    ``robot`` is ``(robot_x, robot_y, robot_reach)``, ``robot_reach < 0`` meaning no robot. A
    person whose step would end with their disc within ``radii + robot_reach`` of the robot
    centre, and not farther from it than now, waits; one who ``turns_back`` (a back-and-forth
    cycle p0 … pK … p0, where arc s and cycle − s are the same place) and has waited
    ``patience`` s goes on from cycle − s: back the way they came.
    """
    vertices, cumulative, n_vertices = routes
    speeds, pauses, radii, turns_back = walkers
    arc, pause_left, positions, headings, waited = state
    robot_x, robot_y, robot_reach = robot
    for i in range(arc.shape[0]):
        m = n_vertices[i]
        cycle = cumulative[i, m - 1]
        walk_time = dt
        if pause_left[i] > 0.0:
            used = min(pause_left[i], dt)
            pause_left[i] -= used
            walk_time = dt - used
        distance = speeds[i] * speed_factor[i] * walk_time
        if m < 2 or cycle <= 0.0 or distance <= 0.0:
            continue
        s = arc[i]
        new_s = s + distance
        new_pause = 0.0
        if pauses[i] > 0.0:
            # the first vertex strictly ahead of s (the cycle's end vertex is the start vertex)
            k = 1
            while k < m - 1 and cumulative[i, k] <= s:
                k += 1
            if new_s >= cumulative[i, k]:
                # stop on the waypoint; the rest of this step already counts towards the pause
                leftover = walk_time * (new_s - cumulative[i, k]) / distance
                new_s = cumulative[i, k]
                new_pause = max(pauses[i] - leftover, 0.0)
        if new_s >= cycle:
            new_s -= cycle * math.floor(new_s / cycle)
        x, y, seg = _locate(vertices[i], cumulative[i], m, new_s)
        if robot_reach >= 0.0:
            reach = radii[i] + robot_reach
            gap_new = math.hypot(x - robot_x, y - robot_y)
            gap_now = math.hypot(positions[i, 0] - robot_x, positions[i, 1] - robot_y)
            if gap_new < reach and gap_new <= gap_now:
                waited[i] += walk_time
                if turns_back[i] and waited[i] >= patience:
                    arc[i] = cycle - s
                    headings[i] = math.atan2(-math.sin(headings[i]), -math.cos(headings[i]))
                    waited[i] = 0.0
                continue
        waited[i] = 0.0
        dx = vertices[i, seg + 1, 0] - vertices[i, seg, 0]
        dy = vertices[i, seg + 1, 1] - vertices[i, seg, 1]
        if dx != 0.0 or dy != 0.0:
            headings[i] = math.atan2(dy, dx)
        arc[i] = new_s
        positions[i, 0] = x
        positions[i, 1] = y
        pause_left[i] = max(pause_left[i], new_pause)


class People:
    """The walkers of a scenario, advanced in lock-step with the robot.

    ``specs`` are :class:`PersonSpec`, mappings with its fields (a scenario file's entries), or
    any dataclass with those fields (such as the scenario module's walker records).

    Arrays, one row per person: ``positions (P, 2)``, ``headings (P,)`` (direction of travel),
    ``radii (P,)``, ``heights (P,)``, ``colours (P, 3)`` uint8 BGR. The position arrays returned
    are copies; the constant ones are read-only.

    ``speed_jitter`` is the relative standard deviation of each step's walking speed (drawn
    afresh every step, truncated at zero speed); ``yield_margin`` the clearance (m) a person keeps
    from the robot's disc; ``random_start`` draws each person's start uniformly along their cycle
    at :meth:`reset` instead of using ``start_offset``; ``patience_s`` how long a walker of a
    back-and-forth route waits for the robot before turning back.
    """

    def __init__(
        self,
        specs: Sequence[PersonSpec | Mapping[str, Any] | Any],
        grid: OccupancyGrid,
        speed_jitter: float = 0.05,
        yield_margin: float = 0.1,
        random_start: bool = False,
        patience_s: float = 3.0,
    ) -> None:
        _check_number("people.speed_jitter", speed_jitter, minimum=0.0)
        _check_number("people.yield_margin", yield_margin, minimum=0.0)
        _check_number("people.patience_s", patience_s, minimum=0.0)
        self.patience_s = float(patience_s)
        if not isinstance(random_start, bool):
            raise ValueError(f"people.random_start must be True or False, got {random_start!r}")
        self.speed_jitter = float(speed_jitter)
        self.yield_margin = float(yield_margin)
        self.random_start = random_start
        self.specs: tuple[PersonSpec, ...] = tuple(_as_spec(i, spec) for i, spec in enumerate(specs))
        for i, spec in enumerate(self.specs):
            _check_route_on_map(i, spec, grid)

        n = len(self.specs)
        polylines = [_cycle_polyline(spec) for spec in self.specs]
        max_vertices = max((len(p) for p in polylines), default=1)
        self._vertices = np.zeros((n, max_vertices, 2))
        self._cumulative = np.zeros((n, max_vertices))
        self._n_vertices = np.zeros(n, dtype=np.int64)
        for i, poly in enumerate(polylines):
            m = len(poly)
            self._vertices[i, :m] = poly
            self._cumulative[i, 1:m] = np.cumsum(np.hypot(*np.diff(poly, axis=0).T))
            self._n_vertices[i] = m
        self._cycle = self._cumulative[np.arange(n), self._n_vertices - 1] if n else np.zeros(0)
        self._speeds = np.array([s.speed for s in self.specs], dtype=np.float64)
        self._pauses = np.array([s.pause_s for s in self.specs], dtype=np.float64)
        self.radii = _readonly(np.array([s.radius for s in self.specs], dtype=np.float64))
        self.heights = _readonly(np.array([s.height for s in self.specs], dtype=np.float64))
        colours = [
            s.colour if s.colour is not None else PALETTE_BGR[i % len(PALETTE_BGR)] for i, s in enumerate(self.specs)
        ]
        self.colours = _readonly(np.array(colours, dtype=np.uint8).reshape(n, 3))

        self._turns_back = np.array([s.mode == "pingpong" and len(s.route) > 1 for s in self.specs], dtype=bool)
        self._arc = np.zeros(n)
        self._pause_left = np.zeros(n)
        self._waited = np.zeros(n)
        self._positions = np.zeros((n, 2))
        self._headings = np.zeros(n)
        self._start_arc = np.array(
            [s.start_offset % c if c > 0 else 0.0 for s, c in zip(self.specs, self._cycle, strict=True)]
        )
        self._place(self._start_arc)
        self._routes: WalkRoutes = (self._vertices, self._cumulative, self._n_vertices)
        self._walkers: WalkerTraits = (self._speeds, self._pauses, self.radii, self._turns_back)
        self._state: WalkState = (self._arc, self._pause_left, self._positions, self._headings, self._waited)

    def __len__(self) -> int:
        return len(self.specs)

    @property
    def positions(self) -> NDArray[np.float64]:
        return self._positions.copy()

    @property
    def headings(self) -> NDArray[np.float64]:
        return self._headings.copy()

    @property
    def cycle_lengths(self) -> NDArray[np.float64]:
        """Arc length (m) of each person's walking cycle (0 for a person standing still)."""
        return self._cycle.copy()

    def reset(self, rng: np.random.Generator) -> None:
        """Put everyone back at their start (random along the cycle if ``random_start``)."""
        start = self._start_arc
        if self.random_start:
            start = rng.random(len(self)) * self._cycle
        self._pause_left[:] = 0.0
        self._waited[:] = 0.0
        self._place(start)

    def step(
        self,
        dt: float,
        rng: np.random.Generator,
        robot_xy: NDArray[np.float64] | None = None,
        robot_radius: float = 0.0,
    ) -> None:
        """Walk everyone for ``dt`` seconds, yielding to the robot disc at ``robot_xy``.

        Draws exactly ``len(self)`` standard normals from ``rng`` per call, whatever happens.
        """
        _check_number("dt", dt, minimum=0.0, strict=True)
        _check_number("robot_radius", robot_radius, minimum=0.0)
        if robot_xy is None:
            self.step_checked(float(dt), rng, 0.0, 0.0, None)
            return
        rxy = np.asarray(robot_xy, dtype=np.float64)
        if rxy.ndim != 1 or rxy.shape[0] not in (2, 3) or not all_finite(rxy):
            raise ValueError(f"robot_xy must be a finite (x, y) or pose, got {robot_xy!r}")
        self.step_checked(float(dt), rng, float(rxy[0]), float(rxy[1]), float(robot_radius))

    def step_checked(
        self, dt: float, rng: np.random.Generator, robot_x: float, robot_y: float, robot_radius: float | None
    ) -> None:
        """:meth:`step` with its arguments already checked — the simulator's tick: ``dt`` > 0,
        the robot's finite position as two floats and its radius >= 0 (None: no robot to yield
        to)."""
        factor = np.maximum(1.0 + self.speed_jitter * rng.standard_normal(len(self)), 0.0)
        if robot_radius is None:
            rx, ry, reach = 0.0, 0.0, -1.0
        else:
            rx, ry, reach = robot_x, robot_y, robot_radius + self.yield_margin
        _walk(self._routes, self._walkers, self._state, factor, self.patience_s, float(dt), (rx, ry, reach))

    def _place(self, arc: NDArray[np.float64]) -> None:
        self._arc[:] = arc
        for i in range(len(self)):
            m = int(self._n_vertices[i])
            if m < 2:
                self._positions[i] = self._vertices[i, 0]
                self._headings[i] = 0.0
                continue
            x, y, seg = _locate(self._vertices[i], self._cumulative[i], m, float(arc[i]))
            self._positions[i] = (x, y)
            d = self._vertices[i, seg + 1] - self._vertices[i, seg]
            self._headings[i] = math.atan2(d[1], d[0]) if (d != 0.0).any() else 0.0


def _as_spec(index: int, spec: PersonSpec | Mapping[str, Any]) -> PersonSpec:
    if isinstance(spec, PersonSpec):
        return spec
    if is_dataclass(spec) and not isinstance(spec, type):
        # e.g. a scenario's own walker record with the same fields
        spec = {f.name: getattr(spec, f.name) for f in fields(spec)}
    if not isinstance(spec, Mapping):
        raise ValueError(f"people[{index}]: expected a PersonSpec or a mapping, got {type(spec).__name__}")
    try:
        return PersonSpec.from_mapping(spec)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"people[{index}].{exc}") from exc


def _check_route_on_map(index: int, spec: PersonSpec, grid: OccupancyGrid) -> None:
    points = np.asarray(spec.route, dtype=np.float64)
    blocked = grid.is_blocked(points)
    if np.any(blocked):
        k = int(np.argmax(blocked))
        raise ValueError(
            f"people[{index}].route: waypoint {k} {spec.route[k]} lies in a blocked cell of map {grid.name!r}"
        )
    poly = _cycle_polyline(spec)
    step = 0.25 * grid.resolution
    for k in range(len(poly) - 1):
        a, b = poly[k], poly[k + 1]
        n = max(2, math.ceil(float(np.hypot(*(b - a))) / step) + 1)
        samples = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        if np.any(grid.is_blocked(samples)):
            raise ValueError(
                f"people[{index}].route: the leg from {tuple(a.tolist())} to {tuple(b.tolist())} "
                f"crosses a blocked cell of map {grid.name!r}"
            )


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a.flags.writeable = False
    return a
