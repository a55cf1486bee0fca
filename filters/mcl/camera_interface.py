"""What the filter needs from a camera model: the robot's *calibrated* view of one camera.

The real implementation (Tsai calibration, visible floor region clipped by line of sight, fitted
σ and detection probability) lives with the camera pipeline; the filter depends only on this
Protocol, so tests use simple stand-ins (e.g. a camera that sees an axis-aligned rectangle).

Conventions: pixels are (Xf, Yf) = (column, row) with pixel centres at integers, as OpenCV and
:mod:`filters.camera_model`; world points are map-frame (x, y) of the *robot* (the model accounts
for the marker's height above the floor).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray


@runtime_checkable
class CameraModel(Protocol):
    """The robot's model of one environmental camera."""

    @property
    def camera_id(self) -> str:
        """Matches :attr:`filters.messages.CameraDetection.camera_id`."""
        ...

    @property
    def marker_height(self) -> float:
        """Height (m) of the robot's marker above the floor, used by the projections."""
        ...

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels; a detection's foreground mask has shape (height, width)."""
        ...

    @property
    def detection_sigma(self) -> tuple[float, float]:
        """(σx, σy) in metres of the joint detection model (zero-mean Gaussian position error)."""
        ...

    @property
    def detection_probability(self) -> float:
        """P_D: probability that the detector reports the robot when its marker is visible."""
        ...

    def pixel_to_world(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """(…, 2) marker pixels → (…, 2) robot (x, y) in the map; NaN where undefined."""
        ...

    def world_to_pixel(self, xy: ArrayLike) -> NDArray[np.float64]:
        """(…, 2) robot (x, y) → (…, 2) pixels where its marker would appear; NaN behind the camera."""
        ...

    def sees(self, xy: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(N, 2) robot positions → (N,) whether the marker would be in the image *and* in line of
        sight on the map (the calibrated visible floor region)."""
        ...
