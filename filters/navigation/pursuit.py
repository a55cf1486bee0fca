"""Low-level steering: pure pursuit along a polyline, for the zig-zag driver, the scripted agents,
the world's scripted runs and the demo.

It turns "where am I, where should I go" into a (v, ω) command; *which* pose it is given (the
true one in the demo, the robot's estimate in an agent) is the caller's business.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass
class PurePursuit:
    """Follow a polyline of (x, y) waypoints at ``speed``, steering toward the point ``lookahead``
    metres ahead along the path; slows down and turns in place for sharp heading errors, so a
    differential-drive robot does not cut corners into walls."""

    waypoints: NDArray[np.float64]
    speed: float = 0.3
    lookahead: float = 0.5
    max_angular_speed: float = 1.2
    goal_tolerance: float = 0.15
    turn_in_place_above: float = math.radians(60.0)

    def __post_init__(self) -> None:
        pts = np.asarray(self.waypoints, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 1 or not np.all(np.isfinite(pts)):
            raise ValueError(f"waypoints must be a non-empty (K, 2) array of finite numbers, got shape {pts.shape}")
        for name in ("speed", "lookahead", "max_angular_speed", "goal_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"pure pursuit: {name} must be > 0, got {value!r}")
        self.waypoints = pts
        seg = np.diff(pts, axis=0)
        self._cumulative = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
        self._progress = 0.0

    @property
    def length(self) -> float:
        return float(self._cumulative[-1])

    @property
    def progress(self) -> float:
        """Arc length (m) along the path reached so far (it never decreases)."""
        return float(self._progress)

    def reset(self) -> None:
        self._progress = 0.0

    def done(self, pose: ArrayLike) -> bool:
        p = np.asarray(pose, dtype=np.float64)
        return bool(
            self._progress >= self.length - self.lookahead
            and math.hypot(p[0] - self.waypoints[-1, 0], p[1] - self.waypoints[-1, 1]) < self.goal_tolerance
        )

    def point_at(self, s: float) -> NDArray[np.float64]:
        """The path point at arc length ``s`` (clamped to the path's ends)."""
        s = min(max(s, 0.0), self.length)
        i = int(np.searchsorted(self._cumulative, s, side="right") - 1)
        i = min(i, len(self.waypoints) - 2) if len(self.waypoints) > 1 else 0
        if len(self.waypoints) == 1:
            return self.waypoints[0].copy()
        seg_len = self._cumulative[i + 1] - self._cumulative[i]
        t = 0.0 if seg_len == 0 else (s - self._cumulative[i]) / seg_len
        return self.waypoints[i] + t * (self.waypoints[i + 1] - self.waypoints[i])

    def _project(self, xy: NDArray[np.float64]) -> float:
        """Arc length of the closest path point, searched only a little ahead of the progress so
        that a path that passes the same place twice is followed in order."""
        if len(self.waypoints) == 1:
            return 0.0
        a, b = self.waypoints[:-1], self.waypoints[1:]
        ab = b - a
        denom = np.maximum((ab * ab).sum(axis=1), 1e-12)
        t = np.clip(((xy - a) * ab).sum(axis=1) / denom, 0.0, 1.0)
        closest = a + t[:, None] * ab
        dist = np.hypot(*(closest - xy).T)
        s = self._cumulative[:-1] + t * np.sqrt(denom)
        window = (s >= self._progress - 1e-9) & (s <= self._progress + 2.0 * self.lookahead + 1.0)
        if not np.any(window):
            return self._progress
        best = np.argmin(np.where(window, dist, np.inf))
        return float(s[best])

    def command(self, pose: ArrayLike) -> tuple[float, float]:
        """(v, ω) for the robot at ``pose`` (x, y, θ)."""
        p = np.asarray(pose, dtype=np.float64)
        self._progress = max(self._progress, self._project(p[:2]))
        if self.done(p):
            return 0.0, 0.0
        target = self.point_at(self._progress + self.lookahead)
        bearing = math.atan2(target[1] - p[1], target[0] - p[0])
        heading_error = math.remainder(bearing - p[2], 2.0 * math.pi)
        distance = math.hypot(target[0] - p[0], target[1] - p[1])
        if abs(heading_error) > self.turn_in_place_above:
            return 0.0, math.copysign(self.max_angular_speed, heading_error)
        # curvature of the arc through the target point: κ = 2·sin(α)/L
        curvature = 2.0 * math.sin(heading_error) / max(distance, 1e-6)
        v = self.speed * max(0.2, math.cos(heading_error))
        w = max(-self.max_angular_speed, min(self.max_angular_speed, v * curvature))
        return v, w
