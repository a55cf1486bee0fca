"""Sensor messages: everything the robot receives, each stamped with the time it was *taken*.

These are the only inputs of the robot's estimator (with the robot's own models: the map, the
calibrated cameras, the fitted detection model). The simulator produces them; a real robot or a
log reader could produce them equally well. None of them carries ground truth.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from filters.geometry import odometry_to_rot_trans_rot


@dataclass(frozen=True)
class LaserScan:
    """A planar range scan, beams from ``angle_min`` counter-clockwise by ``angle_increment``.

    ``ranges`` are metres; a reading of ``range_max`` means "no return" (a max-range reading).
    """

    stamp: float
    angle_min: float
    angle_increment: float
    range_max: float
    ranges: NDArray[np.float64]

    @property
    def angles(self) -> NDArray[np.float64]:
        """Beam angles in the robot frame (radians)."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))


@dataclass(frozen=True)
class OdometryIncrement:
    """Two successive poses of the robot's odometry frame (dead reckoning), as wheel encoders give.

    The odometry frame drifts away from the map frame; only the *relative* motion between the two
    poses means anything, which is how the odometry motion model uses it.
    """

    stamp_before: float
    stamp: float
    pose_before: NDArray[np.float64]
    pose: NDArray[np.float64]

    def rot_trans_rot(self) -> tuple[float, float, float]:
        """The increment as (rot1, trans, rot2)."""
        return odometry_to_rot_trans_rot(self.pose_before, self.pose)


@dataclass(frozen=True)
class CameraFrame:
    """An image from an environmental camera: BGR uint8, taken at ``stamp``, received at
    ``arrival_stamp`` (networked cameras deliver late)."""

    camera_id: str
    stamp: float
    arrival_stamp: float
    image: NDArray[np.uint8]


@dataclass(frozen=True)
class CameraDetection:
    """What a camera's detector reports for one frame.

    ``marker_pixel`` is the marker centroid (Xf, Yf) in pixels, or ``None`` when no robot was seen.
    ``foreground`` is the boolean image mask of occupied (foreground) pixels found by background
    subtraction, the robot's own blob excluded; ``None`` means "no occlusion information". A
    source may defer the mask's work by giving a function of no arguments that returns it:
    read it through :meth:`foreground_mask`, which calls that function once, on first use.
    """

    camera_id: str
    stamp: float
    arrival_stamp: float
    marker_pixel: NDArray[np.float64] | None
    confidence: float = 0.0
    foreground: NDArray[np.bool_] | Callable[[], NDArray[np.bool_]] | None = field(default=None, repr=False)

    @property
    def detected(self) -> bool:
        return self.marker_pixel is not None

    def foreground_mask(self) -> NDArray[np.bool_] | None:
        """The foreground mask (None: no occlusion information), computed now if it was deferred."""
        mask = self.foreground
        if callable(mask):
            mask = mask()
            object.__setattr__(self, "foreground", mask)  # frozen, but the value is the same mask
        return mask
