"""Occupied image areas by background subtraction (the paper's Section 3.2, Figure 4(b)).

A camera first learns its empty scene with OpenCV's MOG2 (or KNN) background model; afterwards
every frame's foreground — people, and the robot itself — marks where the camera's view of the
floor is blocked. Two things make this work on a real camera:

* **lighting**: a global brightness change would turn the whole image into "foreground". Each
  frame is first normalised by its gain relative to the learned scene (the ratio of median
  brightness, robust while foreground covers less than half the image);
* **the robot's own blob**: the robot is foreground too, but it must not count as an occluder of
  itself. The blob around the detected marker — the marker's pixels and the robot body's image
  below them — is removed, and what remains of a blob it touches (a person next to the robot)
  is kept.

The model is frozen after learning by default (``learning_rate_after=0``) so that a person who
stands still (the paper's occlusion experiment) does not melt into the background.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from filters.perception.marker import MarkerDetection, check_image


@dataclass(frozen=True)
class BackgroundConfig:
    method: str = "MOG2"
    history: int = 200
    var_threshold: float = 25.0
    learning_rate_after: float = 0.0
    min_blob_area_px: int = 40
    close_kernel_px: int = 5
    robot_to_marker_ratio: float = 2.2
    robot_body_drop: float = 1.3

    def __post_init__(self) -> None:
        if self.method not in ("MOG2", "KNN"):
            raise ValueError(f"background: method must be 'MOG2' or 'KNN', got {self.method!r}")
        if self.history < 1:
            raise ValueError(f"background: history must be >= 1, got {self.history}")
        if not self.var_threshold > 0:
            raise ValueError(f"background: var_threshold must be > 0, got {self.var_threshold}")
        if not 0.0 <= self.learning_rate_after <= 1.0:
            raise ValueError(f"background: learning_rate_after must be in [0, 1], got {self.learning_rate_after}")
        for name in ("min_blob_area_px", "close_kernel_px"):
            if getattr(self, name) < 0:
                raise ValueError(f"background: {name} must be >= 0, got {getattr(self, name)}")
        if self.robot_to_marker_ratio < 1.0 or self.robot_body_drop < 0.0:
            raise ValueError("background: robot_to_marker_ratio must be >= 1 and robot_body_drop >= 0")


class BackgroundModel:
    """Learns a camera's empty scene, then reports the occupied (foreground) pixels of a frame."""

    def __init__(self, image_shape: tuple[int, int], config: BackgroundConfig | None = None):
        self.config = config or BackgroundConfig()
        self.image_shape = tuple(image_shape)
        c = self.config
        if c.method == "MOG2":
            self._model = cv2.createBackgroundSubtractorMOG2(c.history, c.var_threshold, detectShadows=False)
        else:
            self._model = cv2.createBackgroundSubtractorKNN(c.history, 400.0, detectShadows=False)
        self._reference_brightness: float | None = None
        self._frames_learned = 0
        k = c.close_kernel_px
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) if k > 1 else None

    @property
    def ready(self) -> bool:
        return self._frames_learned > 0

    def learn(self, image: NDArray[np.uint8]) -> None:
        """Feed one frame of the empty scene (no people, no robot)."""
        check_image(image, self.image_shape, "background.learn")
        brightness = _median_brightness(image)
        n = self._frames_learned
        self._reference_brightness = brightness if n == 0 else (self._reference_brightness * n + brightness) / (n + 1)
        rate = 1.0 / (n + 1) if n < self.config.history else -1
        self._model.apply(image, learningRate=rate)
        self._frames_learned += 1

    def foreground(self, image: NDArray[np.uint8], marker: MarkerDetection | None = None) -> NDArray[np.bool_]:
        """Boolean mask of occupied pixels, the robot's own blob removed when ``marker`` is given."""
        check_image(image, self.image_shape, "background.foreground")
        if not self.ready:
            raise RuntimeError("background model: learn() the empty scene before asking for foreground")
        gain = _median_brightness(image) / max(self._reference_brightness, 1e-6)
        normalised = cv2.convertScaleAbs(image, alpha=1.0 / max(gain, 1e-3)) if abs(gain - 1.0) > 0.01 else image
        raw = self._model.apply(normalised, learningRate=self.config.learning_rate_after)
        mask = raw > 127
        if self._kernel is not None:
            mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, self._kernel).astype(bool)
        if marker is not None:
            mask &= ~self.robot_footprint(marker)
        return _drop_small_blobs(mask, self.config.min_blob_area_px)

    def robot_footprint(self, marker: MarkerDetection) -> NDArray[np.bool_]:
        """Image region of the robot below its detected marker: a capsule of the robot's apparent
        radius (the marker's radius scaled by robot/marker size) from the marker down by
        ``robot_body_drop`` apparent radii (cameras look down at the robot)."""
        h, w = self.image_shape
        marker_radius = float(np.sqrt(marker.area_px / np.pi))
        radius = max(2.0, self.config.robot_to_marker_ratio * marker_radius)
        top = marker.pixel
        bottom = top + np.array([0.0, self.config.robot_body_drop * radius])
        footprint = np.zeros((h, w), np.uint8)
        pts = np.round(np.array([top, bottom])).astype(np.int32)
        cv2.line(footprint, tuple(pts[0]), tuple(pts[1]), 1, thickness=max(1, round(2 * radius)))
        cv2.circle(footprint, tuple(pts[0]), round(radius), 1, -1)
        cv2.circle(footprint, tuple(pts[1]), round(radius), 1, -1)
        return footprint.astype(bool) | marker.mask


def _median_brightness(image: NDArray[np.uint8]) -> float:
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return float(np.median(grey[::2, ::2]))


def _drop_small_blobs(mask: NDArray[np.bool_], min_area: int) -> NDArray[np.bool_]:
    if min_area <= 1 or not mask.any():
        return mask
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(count, dtype=bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area
    return keep[labels]
