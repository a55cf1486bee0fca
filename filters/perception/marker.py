"""Finding the robot's coloured marker in a camera image (the paper's Section 3.1.2).

The paper filters by colour, then thresholds for the marker's characteristic colour. Here:

1. HSV thresholds around the marker's hue with a saturation floor and a low brightness floor.
   Hue and saturation are ratios of the colour channels, so a global lighting gain or a slow
   light gradient leaves them almost unchanged; brightness is only required to be high enough for
   the hue to be meaningful (sensor noise makes the hue of dark pixels random);
2. connected components of the candidate pixels, computed only inside the bounding box of the
   candidates (the marker is small, so this is a few hundred pixels instead of the whole frame);
3. size and shape checks per component: area within bounds and the *ellipse fill* — the area
   divided by the area of the ellipse with the same second moments, ≈ 1 for a filled ellipse
   whatever its orientation. The marker is a flat disk on the robot's axis, so its image is an
   ellipse for every heading of the robot, and the check is heading-invariant;
4. the centroid of the best component with sub-pixel precision: a colour-weighted centroid over
   the blob grown by one pixel, so that edge pixels blended with the robot's top (a real camera's
   blur) count by how magenta they are; and a confidence in (0, 1] from size, shape and colour.

Its cost per frame is measured by ``train/bench_perception.py`` (``coopmcl bench sensors``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from filters.validation import not_below, plain, together, validated


@dataclass(frozen=True)
@validated(
    plain("hue_center", expected="in [0, 180)", ok=lambda v: 0.0 <= v < 180.0),
    plain("hue_tolerance", expected="in (0, 90)", ok=lambda v: 0.0 < v < 90.0),
    plain("min_saturation", "min_value", expected="in [0, 255]", ok=lambda v: 0 <= v <= 255),
    together(
        "min_area_px", "max_area_px",
        expected="1 <= min_area_px <= max_area_px",
        ok=lambda config: 1 <= config.min_area_px <= config.max_area_px,
    ),
    together(
        "min_ellipse_fill", "max_ellipse_fill",
        expected="0 < min_ellipse_fill <= 1 <= max_ellipse_fill",
        ok=lambda config: 0.0 < config.min_ellipse_fill <= 1.0 <= config.max_ellipse_fill,
    ),
    not_below("max_axis_ratio", minimum=1.0),
)
class MarkerDetectorConfig:
    """Colour thresholds (OpenCV HSV: hue 0..179, saturation and value 0..255) and blob checks.

    Defaults suit a saturated magenta marker (hue 150), the colour the robot's team glued on. The
    hue window (±12) leaves room both for the hue drift of a lit, noisy marker (about ±2) and for
    violet or crimson clothes just outside the band a scenario may not use (hue < 120 or > 170).
    """

    hue_center: float = 150.0
    hue_tolerance: float = 12.0
    min_saturation: int = 100
    min_value: int = 40
    min_area_px: int = 6
    max_area_px: int = 4000
    min_ellipse_fill: float = 0.6
    max_ellipse_fill: float = 1.4
    max_axis_ratio: float = 8.0


@dataclass(frozen=True)
class MarkerDetection:
    """A found marker.

    ``pixel`` is the sub-pixel centroid (Xf, Yf) (pixel centres at integers, as in OpenCV);
    ``area_px`` the blob's pixel count; ``confidence`` in (0, 1]; ``axes`` the semi-major and
    semi-minor axes (px) of the blob's moment ellipse and ``angle`` the major axis' direction
    (radians, image x towards image y) — the marker's apparent size and foreshortening, from which
    the robot's own silhouette is predicted (:mod:`filters.perception.background`);
    ``bbox`` (x, y, w, h) and ``roi_mask`` the blob's pixels inside that box; ``touches_border``
    when the blob reaches the image's edge — the marker is probably cut, its centroid biased
    towards the inside by up to its radius, so calibration should skip such detections (their
    confidence is halved).
    """

    pixel: NDArray[np.float64]
    area_px: int
    confidence: float
    axes: tuple[float, float]
    angle: float
    bbox: tuple[int, int, int, int]
    roi_mask: NDArray[np.bool_]
    touches_border: bool = False

    def mask(self, image_shape: tuple[int, int]) -> NDArray[np.bool_]:
        """The blob as a full-frame boolean mask of ``image_shape`` (H, W)."""
        full = np.zeros(tuple(image_shape), dtype=bool)
        x, y, w, h = self.bbox
        full[y : y + h, x : x + w] = self.roi_mask
        return full


def check_image(image: object, expected_shape: tuple[int, int] | None = None, what: str = "image") -> NDArray[np.uint8]:
    """Validate a camera image before any OpenCV call, so that a wrong input fails with a message
    that says what was expected instead of an OpenCV assertion or a silent wrong answer.

    Expected: a non-empty ``uint8`` BGR array of shape (H, W, 3), of size ``expected_shape`` (H, W)
    when given. Returns the image unchanged; raises ``ValueError``.
    """
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{what}: expected a numpy uint8 BGR image of shape (H, W, 3), got {type(image).__name__}")
    if image.size == 0:
        raise ValueError(f"{what}: the image is empty (shape {image.shape}); expected a uint8 BGR image (H, W, 3)")
    if image.dtype != np.uint8:
        raise ValueError(f"{what}: expected dtype uint8 (OpenCV BGR, 0..255), got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{what}: expected a 3-channel BGR image of shape (H, W, 3), got shape {image.shape}")
    if expected_shape is not None and image.shape[:2] != tuple(expected_shape):
        raise ValueError(
            f"{what}: expected an image of {expected_shape[1]}x{expected_shape[0]} pixels (W x H), "
            f"got {image.shape[1]}x{image.shape[0]}"
        )
    return image


class MarkerDetector:
    """Colour-blob marker detector; ``detect(image)`` returns a :class:`MarkerDetection` or
    ``None`` ("no robot in this frame"). ``image_shape`` (H, W), when given, is enforced."""

    def __init__(self, config: MarkerDetectorConfig | None = None, image_shape: tuple[int, int] | None = None):
        self.config = config or MarkerDetectorConfig()
        if image_shape is not None and (len(image_shape) != 2 or min(image_shape) <= 0):
            raise ValueError(f"marker detector: image_shape must be (H, W) with H, W > 0, got {image_shape!r}")
        self.image_shape = None if image_shape is None else (int(image_shape[0]), int(image_shape[1]))
        c = self.config
        lo, hi = c.hue_center - c.hue_tolerance, c.hue_center + c.hue_tolerance
        # Hue is circular (0..179): a window across 0 becomes two ranges.
        if lo < 0 or hi >= 180:
            lo_w, hi_w = lo % 180.0, hi % 180.0
            self._hue_ranges = [(0.0, hi_w), (lo_w, 179.0)]
        else:
            self._hue_ranges = [(lo, hi)]
        self._bounds = [
            (np.array([math.ceil(a), c.min_saturation, c.min_value]), np.array([math.floor(b), 255, 255]))
            for a, b in self._hue_ranges
        ]

    def candidates(self, hsv: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Binary (0/255) mask of pixels within the colour thresholds."""
        lo, hi = self._bounds[0]
        mask = cv2.inRange(hsv, lo, hi)
        for lo, hi in self._bounds[1:]:
            mask |= cv2.inRange(hsv, lo, hi)
        return mask

    def colour_score(self, hsv: NDArray[np.uint8]) -> NDArray[np.float32]:
        """Per-pixel membership in [0, 1]: 1 for a pixel well inside the thresholds, falling
        linearly to 0 at the hue window's edge and below the saturation floor; used as the
        weight of the sub-pixel centroid."""
        c = self.config
        hue = hsv[..., 0].astype(np.float32)
        hue_distance = np.abs((hue - c.hue_center + 90.0) % 180.0 - 90.0)
        hue_score = np.clip(2.0 * (1.0 - hue_distance / c.hue_tolerance), 0.0, 1.0)
        floor = 0.5 * c.min_saturation
        sat_score = np.clip((hsv[..., 1].astype(np.float32) - floor) / max(c.min_saturation - floor, 1.0), 0.0, 1.0)
        val_score = (hsv[..., 2] >= c.min_value).astype(np.float32)
        return hue_score * sat_score * val_score

    def detect(self, image: NDArray[np.uint8]) -> MarkerDetection | None:
        """The marker in ``image`` (BGR uint8), or ``None`` when no blob passes the checks."""
        c = self.config
        check_image(image, self.image_shape, "marker detector")
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        candidates = self.candidates(hsv)
        points = cv2.findNonZero(candidates)
        if points is None or points.shape[0] < c.min_area_px:
            return None
        x0, y0, w, h = cv2.boundingRect(points)
        roi = candidates[y0 : y0 + h, x0 : x0 + w]
        _, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(roi, 8, cv2.CV_32S, cv2.CCL_GRANA)
        areas = stats[1:, cv2.CC_STAT_AREA]
        order = np.flatnonzero((areas >= c.min_area_px) & (areas <= c.max_area_px))
        best_label, best_score = 0, -1.0
        for index in order:  # components, not pixels: a handful
            label = int(index) + 1
            bx, by, bw, bh = (int(v) for v in stats[label, :4])
            blob = (labels[by : by + bh, bx : bx + bw] == label).astype(np.uint8)
            shape = _ellipse_shape(cv2.moments(blob, binaryImage=True))
            if shape is None:
                continue
            fill, major, minor, _ = shape
            if not (c.min_ellipse_fill <= fill <= c.max_ellipse_fill) or major > c.max_axis_ratio * max(minor, 0.5):
                continue
            score = float(areas[index]) * min(fill, 1.0 / fill)  # big and elliptic wins
            if score > best_score:
                best_label, best_score = label, score
        if best_label == 0:
            return None
        return self._measure(hsv, labels, stats, best_label, (x0, y0), image.shape[:2])

    def _measure(
        self,
        hsv: NDArray[np.uint8],
        labels: NDArray[np.int32],
        stats: NDArray[np.int32],
        label: int,
        offset: tuple[int, int],
        image_hw: tuple[int, int],
    ) -> MarkerDetection | None:
        """Sub-pixel centroid, ellipse and confidence of component ``label`` of the ROI."""
        c = self.config
        bx, by, bw, bh = (int(v) for v in stats[label, :4])
        blob = labels[by : by + bh, bx : bx + bw] == label
        gx, gy = offset[0] + bx, offset[1] + by  # the blob's box in the frame
        # Grow by one pixel (clipped to the frame): edge pixels that are partly marker join in.
        ex0, ey0 = max(gx - 1, 0), max(gy - 1, 0)
        ex1, ey1 = min(gx + bw + 1, image_hw[1]), min(gy + bh + 1, image_hw[0])
        grown = np.zeros((ey1 - ey0, ex1 - ex0), dtype=np.uint8)
        grown[gy - ey0 : gy - ey0 + bh, gx - ex0 : gx - ex0 + bw] = blob
        grown = cv2.dilate(grown, np.ones((3, 3), np.uint8))
        scores = self.colour_score(hsv[ey0:ey1, ex0:ex1])
        weights = scores * grown
        moments = cv2.moments(weights)
        if moments["m00"] <= 0:
            return None
        pixel = np.array([ex0 + moments["m10"] / moments["m00"], ey0 + moments["m01"] / moments["m00"]])
        shape = _ellipse_shape(moments)
        area = int(stats[label, cv2.CC_STAT_AREA])
        if shape is None:
            fill, major, minor, angle = 1.0, math.sqrt(area / math.pi), math.sqrt(area / math.pi), 0.0
        else:
            fill, major, minor, angle = shape
        size_score = min(1.0, area / (3.0 * c.min_area_px))
        shape_score = min(fill, 1.0 / fill)
        colour = float(scores[gy - ey0 : gy - ey0 + bh, gx - ex0 : gx - ex0 + bw][blob].mean())
        touches_border = gx == 0 or gy == 0 or gx + bw == image_hw[1] or gy + bh == image_hw[0]
        confidence = size_score * shape_score * max(colour, 0.05) * (0.5 if touches_border else 1.0)
        confidence = float(np.clip(confidence, 1e-3, 1.0))
        return MarkerDetection(
            pixel=pixel,
            area_px=area,
            confidence=confidence,
            axes=(float(major), float(minor)),
            angle=float(angle),
            bbox=(gx, gy, bw, bh),
            roi_mask=blob,
            touches_border=bool(touches_border),
        )


def _ellipse_shape(moments: dict[str, float]) -> tuple[float, float, float, float] | None:
    """(fill, semi-major, semi-minor, angle) of the ellipse with a blob's second moments.

    A filled ellipse with semi-axes a, b has central moments μ20, μ02 = m00·(a², b²)/4 along its
    axes, so a = 2·√λ1, b = 2·√λ2 of the normalised covariance; ``fill`` = m00 / (π·a·b) is 1 for
    a filled ellipse and heading-free (rotation-invariant), < 1 for rings and ragged shapes."""
    m00 = moments["m00"]
    if m00 <= 0:
        return None
    cxx, cyy, cxy = moments["mu20"] / m00, moments["mu02"] / m00, moments["mu11"] / m00
    half_trace = 0.5 * (cxx + cyy)
    spread = math.sqrt(max(0.25 * (cxx - cyy) ** 2 + cxy * cxy, 0.0))
    lam1, lam2 = half_trace + spread, half_trace - spread
    # A pixel is a unit square (variance 1/12 per axis): keep 1-pixel-thin blobs finite.
    lam1, lam2 = lam1 + 1.0 / 12.0, lam2 + 1.0 / 12.0
    major, minor = 2.0 * math.sqrt(lam1), 2.0 * math.sqrt(max(lam2, 1e-9))
    angle = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)
    return m00 / (math.pi * major * minor), major, minor, angle
