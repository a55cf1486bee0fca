"""Finding the robot's coloured marker in a camera image (the paper's Section 3.1.2).

The paper filters by colour, then thresholds for the marker's characteristic colour. Here:

1. HSV thresholds tuned to the marker's hue, with a saturation floor (saturation, unlike
   brightness, is nearly unchanged by a global lighting gain) and a low brightness floor;
2. a morphological opening removes isolated noisy pixels;
3. connected components, each checked for size and shape (area within bounds, fill ratio of its
   bounding box, aspect ratio — the marker is a disk, seen as an ellipse);
4. the centroid of the best component with sub-pixel precision: a weighted centroid where each
   pixel near the blob counts by how well its colour matches (so edge pixels that are partly
   marker count partly), and a confidence from the blob's size and shape.

The detector works for any robot heading because the marker is a disk on the robot's axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class MarkerDetectorConfig:
    """Colour thresholds (OpenCV HSV: hue 0..179) and blob checks. Defaults suit the magenta
    marker coopmcl's simulator renders (hue ≈ 150)."""

    hue_center: float = 150.0
    hue_tolerance: float = 14.0
    min_saturation: int = 110
    min_value: int = 50
    min_area_px: int = 6
    max_area_px: int = 4000
    min_fill_ratio: float = 0.45
    max_aspect_ratio: float = 4.0
    opening_kernel_px: int = 2

    def __post_init__(self) -> None:
        if not 0.0 <= self.hue_center < 180.0:
            raise ValueError(f"marker detector: hue_center must be in [0, 180), got {self.hue_center}")
        if not 0.0 < self.hue_tolerance < 90.0:
            raise ValueError(f"marker detector: hue_tolerance must be in (0, 90), got {self.hue_tolerance}")
        for name in ("min_saturation", "min_value"):
            if not 0 <= getattr(self, name) <= 255:
                raise ValueError(f"marker detector: {name} must be in [0, 255], got {getattr(self, name)}")
        if not 1 <= self.min_area_px <= self.max_area_px:
            raise ValueError(
                f"marker detector: need 1 <= min_area_px <= max_area_px, got {self.min_area_px}, {self.max_area_px}"
            )
        if not 0.0 < self.min_fill_ratio <= 1.0:
            raise ValueError(f"marker detector: min_fill_ratio must be in (0, 1], got {self.min_fill_ratio}")
        if self.max_aspect_ratio < 1.0:
            raise ValueError(f"marker detector: max_aspect_ratio must be >= 1, got {self.max_aspect_ratio}")
        if self.opening_kernel_px < 0:
            raise ValueError(f"marker detector: opening_kernel_px must be >= 0, got {self.opening_kernel_px}")


@dataclass(frozen=True)
class MarkerDetection:
    """A found marker: centroid (Xf, Yf) in pixels, area in pixels, confidence in (0, 1], and the
    blob's pixel mask (for keeping the robot out of the background model)."""

    pixel: NDArray[np.float64]
    area_px: int
    confidence: float
    mask: NDArray[np.bool_]


def check_image(image: object, expected_shape: tuple[int, int] | None = None, what: str = "image") -> NDArray[np.uint8]:
    """Validate a camera image: a non-empty uint8 BGR array (H, W, 3), of ``expected_shape``
    (H, W) when given. Returns it unchanged; raises ``ValueError`` saying what is wrong."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{what}: expected a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise ValueError(f"{what}: the image is empty (shape {image.shape})")
    if image.dtype != np.uint8:
        raise ValueError(f"{what}: expected dtype uint8 (OpenCV BGR), got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{what}: expected a BGR image of shape (H, W, 3), got {image.shape}")
    if expected_shape is not None and image.shape[:2] != tuple(expected_shape):
        raise ValueError(
            f"{what}: expected size {expected_shape[1]}x{expected_shape[0]}, got {image.shape[1]}x{image.shape[0]}"
        )
    return image


class MarkerDetector:
    """Colour-blob marker detector; ``detect(image)`` returns a :class:`MarkerDetection` or ``None``."""

    def __init__(self, config: MarkerDetectorConfig | None = None, image_shape: tuple[int, int] | None = None):
        self.config = config or MarkerDetectorConfig()
        self.image_shape = image_shape
        k = self.config.opening_kernel_px
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) if k > 0 else None

    def colour_score(self, hsv: NDArray[np.uint8]) -> NDArray[np.float32]:
        """Per-pixel membership in [0, 1]: 1 well inside the thresholds, falling linearly to 0 at
        the hue tolerance and below the saturation floor."""
        c = self.config
        hue = hsv[..., 0].astype(np.float32)
        hue_distance = np.abs((hue - c.hue_center + 90.0) % 180.0 - 90.0)
        hue_score = np.clip(1.5 - hue_distance / c.hue_tolerance, 0.0, 1.0)
        sat_score = np.clip((hsv[..., 1].astype(np.float32) - 0.6 * c.min_saturation) / (0.4 * c.min_saturation), 0, 1)
        val_score = (hsv[..., 2] >= c.min_value).astype(np.float32)
        return hue_score * sat_score * val_score

    def detect(self, image: NDArray[np.uint8]) -> MarkerDetection | None:
        c = self.config
        check_image(image, self.image_shape)
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        lo_hue, hi_hue = c.hue_center - c.hue_tolerance, c.hue_center + c.hue_tolerance
        mask = _hue_band(hsv[..., 0], lo_hue, hi_hue)
        mask &= (hsv[..., 1] >= c.min_saturation) & (hsv[..., 2] >= c.min_value)
        binary = mask.astype(np.uint8)
        if self._kernel is not None:
            binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, self._kernel)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
        if count <= 1:
            return None
        areas = stats[1:, cv2.CC_STAT_AREA]
        widths = stats[1:, cv2.CC_STAT_WIDTH]
        heights = stats[1:, cv2.CC_STAT_HEIGHT]
        fill = areas / np.maximum(widths * heights, 1)
        aspect = np.maximum(widths, heights) / np.maximum(np.minimum(widths, heights), 1)
        ok = (areas >= c.min_area_px) & (areas <= c.max_area_px) & (fill >= c.min_fill_ratio)
        ok &= aspect <= c.max_aspect_ratio
        if not np.any(ok):
            return None
        best = 1 + int(np.argmax(np.where(ok, areas, -1)))
        x, y, w, h = (int(v) for v in stats[best, :4])
        # Sub-pixel centroid: colour-weighted over the blob grown by one pixel.
        x0, y0 = max(x - 2, 0), max(y - 2, 0)
        x1, y1 = min(x + w + 2, image.shape[1]), min(y + h + 2, image.shape[0])
        blob = labels[y0:y1, x0:x1] == best
        grown = cv2.dilate(blob.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        weights = self.colour_score(hsv[y0:y1, x0:x1]) * grown
        total = float(weights.sum())
        ys, xs = np.mgrid[y0:y1, x0:x1]
        centroid = np.array([(weights * xs).sum() / total, (weights * ys).sum() / total])
        area = int(stats[best, cv2.CC_STAT_AREA])
        size_score = min(1.0, area / (4.0 * c.min_area_px))
        shape_score = min(1.0, float(fill[best - 1]) / (math.pi / 4.0))
        full_mask = labels == best
        return MarkerDetection(pixel=centroid, area_px=area, confidence=size_score * shape_score, mask=full_mask)


def _hue_band(hue: NDArray[np.uint8], lo: float, hi: float) -> NDArray[np.bool_]:
    """Hue within [lo, hi] on OpenCV's circular 0..179 scale."""
    h = hue.astype(np.int16)
    lo_w, hi_w = lo % 180.0, hi % 180.0
    if lo_w <= hi_w:
        return (h >= lo_w) & (h <= hi_w)
    return (h >= lo_w) | (h <= hi_w)
