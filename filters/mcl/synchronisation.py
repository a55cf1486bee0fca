"""Applying late camera detections at the time their frame was taken.

A networked camera's frame reaches the robot ~100 ms after it was taken; at 0.3 m/s and while
turning, the robot has moved 3 cm and more since. The filter's particles are poses *now*; the
detection is about the pose *then*. With the odometry between the two (kept here, a short
history of odometry poses) each particle's hypothetical pose at the frame's stamp is

    x_then = x_now ⊕ (odom_now⁻¹ ⊕ odom_then),

i.e. the particle moved back by the odometry since the stamp; the detection is evaluated there
and its likelihood multiplies the particle's current weight (the paper's "tight
synchronisation"). Odometry noise over 100 ms is small next to σ ≈ 15 cm, so the
deterministic carry is enough.
"""

from __future__ import annotations

import logging
from collections import deque

import numpy as np
from numpy.typing import NDArray

from filters.geometry import compose, compose_each, relative, wrap_angle

log = logging.getLogger(__name__)


class OdometryHistory:
    """Odometry poses with their stamps over the last ``duration`` seconds, chained so that a gap
    or reset of the odometry frame between increments does not corrupt the relative motion."""

    def __init__(self, duration: float) -> None:
        self.duration = float(duration)
        self._stamps: deque[float] = deque()
        self._poses: deque[NDArray[np.float64]] = deque()
        # motion_back_to(stamp) of the history as it is now: the cameras' frames of one tick
        # share their stamp, so the second asks for the same delta. Dropped on every change.
        self._back_to: dict[float, NDArray[np.float64]] = {}

    def clear(self) -> None:
        self._stamps.clear()
        self._poses.clear()
        self._back_to.clear()

    @property
    def latest_stamp(self) -> float | None:
        return self._stamps[-1] if self._stamps else None

    @property
    def earliest_stamp(self) -> float | None:
        """The oldest stamp the history can place a detection at (None before the first increment)."""
        return self._stamps[0] if self._stamps else None

    @property
    def latest_pose(self) -> NDArray[np.float64] | None:
        """The newest (chained) odometry pose, None before the first increment."""
        return self._poses[-1] if self._poses else None

    def add(
        self, stamp_before: float, pose_before: NDArray[np.float64], stamp: float, pose: NDArray[np.float64]
    ) -> None:
        """Append one increment (its poses in the odometry frame)."""
        self._back_to.clear()
        if not self._stamps:
            self._stamps.append(float(stamp_before))
            self._poses.append(np.asarray(pose_before, dtype=np.float64).copy())
        if stamp < self._stamps[-1]:
            log.warning("odometry increment stamped %.3f s is older than the last one (%.3f s); history reset",
                        stamp, self._stamps[-1])
            self.clear()
            self._stamps.append(float(stamp_before))
            self._poses.append(np.asarray(pose_before, dtype=np.float64).copy())
        step = relative(pose_before, pose)
        self._stamps.append(float(stamp))
        self._poses.append(compose(self._poses[-1], step))
        while len(self._stamps) > 2 and self._stamps[1] < stamp - self.duration:
            self._stamps.popleft()
            self._poses.popleft()

    def pose_at(self, stamp: float) -> NDArray[np.float64]:
        """Odometry pose at ``stamp``, linearly interpolated; clamped to the history's span."""
        stamps = np.fromiter(self._stamps, dtype=np.float64, count=len(self._stamps))
        if stamp <= stamps[0]:
            if stamp < stamps[0] - 1e-9:
                log.debug("detection stamped %.3f s is older than the odometry history (from %.3f s)", stamp, stamps[0])
            return self._poses[0]
        if stamp >= stamps[-1]:
            return self._poses[-1]
        i = int(np.searchsorted(stamps, stamp, side="right"))
        t0, t1 = stamps[i - 1], stamps[i]
        a, b = self._poses[i - 1], self._poses[i]
        f = (stamp - t0) / (t1 - t0) if t1 > t0 else 1.0
        out = a + f * (b - a)
        out[2] = wrap_angle(a[2] + f * wrap_angle(b[2] - a[2]))
        return out

    def motion_since(self, stamp: float) -> NDArray[np.float64]:
        """The delta odom(stamp)⁻¹ ⊕ odom_now: compose a pose at ``stamp`` with it to carry it to now."""
        if not self._stamps:
            return np.zeros(3)
        return relative(self.pose_at(stamp), self._poses[-1])

    def motion_back_to(self, stamp: float) -> NDArray[np.float64]:
        """The delta odom_now⁻¹ ⊕ odom(stamp): compose a current pose with it to get the pose at ``stamp``."""
        if not self._stamps:
            return np.zeros(3)
        delta = self._back_to.get(stamp)
        if delta is None:
            delta = relative(self._poses[-1], self.pose_at(stamp))
            delta.flags.writeable = False
            self._back_to[stamp] = delta
        return delta


def poses_at_stamp(poses: NDArray[np.float64], history: OdometryHistory, stamp: float) -> NDArray[np.float64]:
    """Each particle's hypothetical pose at ``stamp`` (see module docstring)."""
    return carried_by(poses, history.motion_back_to(stamp))


def carried_by(poses: NDArray[np.float64], delta: NDArray[np.float64]) -> NDArray[np.float64]:
    """``poses`` each moved by the robot-frame motion ``delta`` (the poses themselves for none)."""
    if not delta.any():
        return poses
    return compose_each(poses, delta)
