"""Occupied image areas by background subtraction (the paper's Section 3.2, Figure 4(b)).

A camera first learns its empty scene with OpenCV's MOG2 (or KNN) background model; afterwards
every frame's foreground — people, and the robot itself — marks where the camera's view of the
floor is blocked. Three things make this work on a camera whose light changes:

* **lighting as a gain field**. A lamp or a cloud multiplies every pixel by a gain, and daylight
  from a window adds a slow gradient across the image; without compensation a 20 % brighter
  frame is "all foreground". Each frame's gain relative to the learned scene is estimated as a
  *plane* over the image, ``g(u, v) = a + b·u + c·v``, fitted to the ratio of the frame's
  brightness to the reference's on a sparse grid of pixels with two rounds of outlier rejection
  (people and the robot are outliers, so they do not bias it while they cover less than about
  half of the image). The frame is divided by that field before MOG2 sees it. A single global
  ratio (``lighting="global"``) leaves the gradient's few percent in the corners, which MOG2
  then reports as foreground on bright walls; ``train/bench_perception.py`` compares them;
* **saturation**. A brighter frame clips bright walls at 255, and dividing a clipped pixel by the
  gain makes it darker than the scene. A channel that is clipped in the frame *and* would be
  clipped if the reference were lit by the same field is consistent with the background: it is
  replaced by the reference before the comparison;
* **the robot's own blob**. The robot is foreground too, but it must not count as an occluder of
  itself. Its silhouette is predicted from the detected marker alone — the marker is a disk of
  known radius on top of a cylinder of known radius and height, so the marker's image ellipse
  gives the scale (its semi-major axis) and the viewing elevation (the ratio of its axes, the
  foreshortening of a horizontal disk), and the robot is the body's top ellipse swept down the
  image by the body's apparent height. Inside that silhouette, foreground pixels that look like
  the robot (its dark grey, or the marker) are removed; a person in front of the robot (coloured
  clothes, skin) and what remains of a blob the silhouette touches (a person beside the robot)
  are kept. A marker cut by the image border gives no reliable ellipse: then the foreground blobs
  touching the marker are dropped as a whole.

The models are frozen after learning by default (``learning_rate_after=0``): a person who stands
still (the paper's occlusion experiment) must not melt into the background.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from filters.perception.marker import MarkerDetection, check_image
from filters.validation import at_most, not_below, one_of, plain, positive, validated

LIGHTING_MODES = ("plane", "global", "none")


@dataclass(frozen=True)
@validated(
    positive("body_radius", "body_height", "marker_radius", "max_chroma", "max_value"),
    at_most("marker_radius", "body_radius"),
)
class RobotShape:
    """The robot as its team knows it: an upright cylinder (dimensions in m) with a flat, round
    marker centred on its top, painted dark grey. Used to predict its silhouette around the marker
    and, inside that silhouette, to tell its own pixels (grey: chroma max−min of B, G, R at most
    ``max_chroma``, and no brighter than ``max_value``, both at the learned scene's average
    lighting) from those of a person standing in front of it (clothes and skin are coloured or
    brighter; only dark grey clothes are lost there)."""

    body_radius: float = 0.25
    body_height: float = 0.36
    marker_radius: float = 0.10
    max_chroma: float = 15.0
    max_value: float = 125.0


@dataclass(frozen=True)
@validated(
    one_of("method", choices=("MOG2", "KNN")),
    one_of("lighting", choices=LIGHTING_MODES),
    not_below("history", minimum=1),
    plain("var_threshold", expected="> 0", ok=lambda v: v > 0),
    plain("learning_rate_after", expected="in [0, 1]", ok=lambda v: 0.0 <= v <= 1.0),
    not_below("min_blob_area_px", "open_kernel_px", "close_kernel_px", "silhouette_margin_px", minimum=0),
    plain("silhouette_scale", expected=">= 1", ok=lambda v: v >= 1.0),
)
class BackgroundConfig:
    """``method`` MOG2 or KNN; ``history`` frames averaged while learning; ``var_threshold`` the
    MOG2 squared-Mahalanobis threshold; ``lighting`` how the gain is compensated
    (``"plane"``, ``"global"`` or ``"none"``); ``min_blob_area_px`` smaller foreground blobs are
    noise; ``open_kernel_px``/``close_kernel_px`` the morphology that removes speckle and closes
    gaps; ``silhouette_margin_px`` and ``silhouette_scale`` how generously the robot's predicted
    silhouette is cut out (perspective and ellipse-fit error)."""

    method: str = "MOG2"
    history: int = 200
    var_threshold: float = 16.0
    learning_rate_after: float = 0.0
    lighting: str = "plane"
    min_blob_area_px: int = 30
    open_kernel_px: int = 3
    close_kernel_px: int = 5
    silhouette_margin_px: int = 2
    silhouette_scale: float = 1.12
    robot: RobotShape = field(default_factory=RobotShape)


class BackgroundModel:
    """Learns a camera's empty scene, then reports the occupied (foreground) pixels of a frame.

    ``learn(image)`` for frames without people and robot (lighting may vary), then
    ``foreground(image, marker)`` per frame."""

    _GRID_STEP = 6  # gain fitted on every 6th pixel in each direction: 2120 samples at 320×240

    def __init__(self, image_shape: tuple[int, int], config: BackgroundConfig | None = None):
        if len(image_shape) != 2 or min(image_shape) <= 0:
            raise ValueError(f"background: image_shape must be (H, W) with H, W > 0, got {image_shape!r}")
        self.config = config or BackgroundConfig()
        self.image_shape = (int(image_shape[0]), int(image_shape[1]))
        c = self.config
        if c.method == "MOG2":
            self._model = cv2.createBackgroundSubtractorMOG2(c.history, c.var_threshold, detectShadows=False)
        else:
            self._model = cv2.createBackgroundSubtractorKNN(c.history, 400.0, detectShadows=False)
        h, w = self.image_shape
        self._reference: NDArray[np.float32] | None = None  # mean normalised empty frame (H, W, 3)
        self._reference_count: NDArray[np.float32] | None = None
        self._reference_u8: NDArray[np.uint8] | None = None
        self._reference_grid: NDArray[np.float32] | None = None  # its brightness on the gain-fit grid
        self._gain_sum = 1.0  # learning frames' gains relative to the first: the reference's scale
        self._frames_learned = 0
        step = self._GRID_STEP
        v, u = np.mgrid[step // 2 : h : step, step // 2 : w : step]
        self._grid_rc = (slice(step // 2, h, step), slice(step // 2, w, step))
        # Design matrix of the gain plane on the sample grid, image coordinates scaled to [-1, 1].
        self._grid_design = np.stack([np.ones(u.size), _unit_coord(u.ravel(), w), _unit_coord(v.ravel(), h)], axis=1)
        self._u_full = _unit_coord(np.arange(w), w).astype(np.float32)[None, :]
        self._v_full = _unit_coord(np.arange(h), h).astype(np.float32)[:, None]
        self._open = _disk(c.open_kernel_px)
        self._close = _disk(c.close_kernel_px)
        self._margin = _disk(2 * c.silhouette_margin_px + 1) if c.silhouette_margin_px > 0 else None

    @property
    def ready(self) -> bool:
        """Whether the empty scene has been learned (at least one frame)."""
        return self._frames_learned > 0

    @property
    def frames_learned(self) -> int:
        return self._frames_learned

    @property
    def _mean_relative_gain(self) -> float:
        """Mean gain of the learning frames relative to the reference (the first one's lighting)."""
        return self._gain_sum / max(self._frames_learned, 1)

    # ------------------------------------------------------------------ learning
    def learn(self, image: NDArray[np.uint8]) -> None:
        """Feed one frame of the empty scene (no people, no robot); its lighting may differ from
        the others', it is normalised to the reference's first."""
        check_image(image, self.image_shape, "background.learn")
        frame = image.astype(np.float32)
        if self._reference is None:
            self._reference = frame.copy()
            self._reference_count = np.ones((*self.image_shape, 3), np.float32)
            normalised = image
        else:
            gains = self.gain_field(image)
            self._gain_sum += float(np.median(gains))
            normalised_f = frame / gains[..., None]
            usable = ((image < 254) & (image > 1)).astype(np.float32)  # clipped channels say nothing
            self._reference_count += usable
            self._reference += usable * (normalised_f - self._reference) / self._reference_count
            normalised = self._normalise(image, gains)
        self._reference_u8 = np.clip(self._reference + 0.5, 0, 255).astype(np.uint8)
        rows, cols = self._grid_rc
        self._reference_grid = _grey(self._reference[rows, cols]).ravel()
        n = self._frames_learned
        rate = 1.0 / (n + 1) if n < self.config.history else 1.0 / self.config.history
        self._model.apply(normalised, learningRate=rate)
        self._frames_learned += 1

    # ------------------------------------------------------------------ per frame
    def gain_field(self, image: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(H, W) gain of ``image`` relative to the learned scene (1 where it is lit alike)."""
        c0, c1, c2 = self.gain_plane(image)
        return np.maximum(c0 + c1 * self._u_full + c2 * self._v_full, np.float32(1e-3))

    def gain_plane(self, image: NDArray[np.uint8]) -> tuple[np.float32, np.float32, np.float32]:
        """The fitted gain plane's coefficients (a, b, c), float32, of ``g = max(a + b·u + c·v,
        10⁻³)`` over the image coordinates scaled to [-1, 1]: :meth:`gain_field` without the
        (H, W) array. A global gain is (g₀, 0, 0) (always above the floor: the ratios it is the
        median of are at least 4/250), no compensation (1, 0, 0)."""
        check_image(image, self.image_shape, "background.gain_field")
        one, zero = np.float32(1.0), np.float32(0.0)
        if self._reference is None or self.config.lighting == "none":
            return one, zero, zero
        rows, cols = self._grid_rc
        frame = _grey(image[rows, cols].astype(np.float32)).ravel()
        reference = self._reference_grid
        valid = (reference > 15.0) & (frame > 4.0) & (frame < 250.0) & (reference < 250.0)
        if np.count_nonzero(valid) < 12:
            return one, zero, zero
        ratio = frame / np.maximum(reference, 1.0)
        g0 = float(np.median(ratio[valid]))
        if self.config.lighting == "global":
            return np.float32(g0), zero, zero
        inliers = valid & (np.abs(ratio / g0 - 1.0) < 0.15)
        coef = np.array([g0, 0.0, 0.0])
        for _ in range(2):
            if np.count_nonzero(inliers) < 12:
                break
            design = self._grid_design[inliers]
            coef = np.linalg.solve(design.T @ design, ratio[inliers] @ design)
            residual = ratio - self._grid_design @ coef
            spread = 1.4826 * float(np.median(np.abs(residual[inliers]))) + 1e-3
            inliers = valid & (np.abs(residual) < 3.0 * spread)
        return np.float32(coef[0]), np.float32(coef[1]), np.float32(coef[2])

    def foreground(self, image: NDArray[np.uint8], marker: MarkerDetection | None = None) -> NDArray[np.bool_]:
        """Boolean (H, W) mask of occupied pixels — people and anything else that is not the
        learned scene — with the robot's own silhouette removed when its ``marker`` is given."""
        check_image(image, self.image_shape, "background.foreground")
        if not self.ready:
            raise RuntimeError("background model: learn() the empty scene before asking for foreground")
        c = self.config
        normalised = self._normalise_by_plane(image, self.gain_plane(image))
        raw = self._model.apply(normalised, learningRate=c.learning_rate_after)
        mask = cv2.threshold(raw, 127, 1, cv2.THRESH_BINARY)[1]
        if self._open is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        if self._close is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close)
        if marker is not None and marker.touches_border:
            # A marker cut by the image border gives no trustworthy ellipse, so no silhouette:
            # drop the foreground blobs it touches (a person merged with them goes too).
            mask = _without_blobs_touching(mask, marker)
        elif marker is not None:
            silhouette = self.robot_silhouette(marker)
            x, y, w, h = cv2.boundingRect(silhouette.astype(np.uint8))
            box = (slice(y, y + h), slice(x, x + w))
            mask[box][silhouette[box] & self._robot_like(normalised[box], marker, (x, y))] = 0
            if self._open is not None:  # slivers of the robot's outline left by the prediction
                mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        return _solid_blobs(mask, c.min_blob_area_px)

    def robot_silhouette(self, marker: MarkerDetection) -> NDArray[np.bool_]:
        """Image region of the robot predicted from its detected marker (see the module text):
        the top ellipse (the marker's ellipse scaled by body/marker radius) and the bottom
        ellipse (the same, moved down the image by the body's apparent height), their convex
        hull, grown by ``silhouette_margin_px``; plus the marker's own pixels."""
        c = self.config
        shape = c.robot
        major, minor = marker.axes
        major = max(major, 0.5)
        minor = float(np.clip(minor, 0.05 * major, major))
        scale = c.silhouette_scale * shape.body_radius / shape.marker_radius
        # A horizontal disk seen at elevation e is foreshortened by sin(e) across its minor axis.
        sin_elevation = minor / major
        cos_elevation = math.sqrt(max(0.0, 1.0 - sin_elevation**2))
        height_px = c.silhouette_scale * major * (shape.body_height / shape.marker_radius) * cos_elevation
        down = np.array([-math.sin(marker.angle), math.cos(marker.angle)])  # the minor axis direction
        if down[1] < 0:
            down = -down
        top = np.asarray(marker.pixel, dtype=np.float64)
        bottom = top + height_px * down
        axes = (max(1, round(scale * major)), max(1, round(scale * minor)))
        angle_deg = round(math.degrees(marker.angle))
        outline = [cv2.ellipse2Poly((round(p[0]), round(p[1])), axes, angle_deg, 0, 360, 15) for p in (top, bottom)]
        hull = cv2.convexHull(np.concatenate(outline).astype(np.int32))
        silhouette = np.zeros(self.image_shape, np.uint8)
        cv2.fillConvexPoly(silhouette, hull, 1)
        if self._margin is not None:
            silhouette = cv2.dilate(silhouette, self._margin)
        x, y, w, h = marker.bbox
        silhouette[y : y + h, x : x + w] |= marker.roi_mask
        return silhouette.astype(bool)

    # ------------------------------------------------------------------ internals
    def _robot_like(
        self, normalised: NDArray[np.uint8], marker: MarkerDetection, offset: tuple[int, int]
    ) -> NDArray[np.bool_]:
        """Pixels of a window (top-left ``offset`` in the frame) of the gain-normalised frame
        whose colour could be the robot's: its grey body, or its marker (the detected blob grown
        by two pixels, for blended edges)."""
        shape = self.config.robot
        # The reference is lit like the first learning frame; the average learning frame is
        # brighter by the mean relative gain, so thresholds at average lighting scale down by it.
        to_reference = 1.0 / self._mean_relative_gain
        bright = normalised.max(axis=2)
        chroma = bright - normalised.min(axis=2)
        grey = (chroma <= shape.max_chroma * to_reference) & (bright <= shape.max_value * to_reference)
        near_marker = np.zeros(normalised.shape[:2], np.uint8)
        x, y, w, h = marker.bbox
        x, y = x - offset[0], y - offset[1]
        x0, y0 = max(x, 0), max(y, 0)
        x1, y1 = min(x + w, near_marker.shape[1]), min(y + h, near_marker.shape[0])
        if x1 > x0 and y1 > y0:
            near_marker[y0:y1, x0:x1] = marker.roi_mask[y0 - y : y1 - y, x0 - x : x1 - x]
        near_marker = cv2.dilate(near_marker, np.ones((5, 5), np.uint8))
        return grey | near_marker.astype(bool)

    def _normalise(self, image: NDArray[np.uint8], gains: NDArray[np.float32]) -> NDArray[np.uint8]:
        """``image`` / gain field (uint8, rounded and saturated), with channels clipped both in
        the frame and in the reference lit by the same field replaced by the reference: they are
        consistent with the background, whatever the division makes of them."""
        inverse = 1.0 / gains
        normalised = cv2.multiply(image, cv2.merge([inverse, inverse, inverse]), dtype=cv2.CV_8U)
        extreme = np.flatnonzero((image >= 254) | (image <= 1))  # usually few: index them
        if extreme.size and self._reference is not None:
            lit = self._reference.reshape(-1)[extreme] * gains.reshape(-1)[extreme // 3]
            bright = image.reshape(-1)[extreme] >= 254
            consistent = np.where(bright, lit >= 246.0, lit <= 6.0)
            chosen = extreme[consistent]
            normalised.reshape(-1)[chosen] = self._reference_u8.reshape(-1)[chosen]
        return normalised

    def _normalise_by_plane(
        self, image: NDArray[np.uint8], plane: tuple[np.float32, np.float32, np.float32]
    ) -> NDArray[np.uint8]:
        """:meth:`_normalise` by the gain field of ``plane`` (:meth:`gain_plane`), bit for bit,
        in one compiled pass (:func:`_normalise_kernel`)."""
        h, w = self.image_shape
        out = np.empty((h, w, 3), np.uint8)
        reference, reference_u8 = self._reference, self._reference_u8
        if reference is None or reference_u8 is None:
            reference, reference_u8 = np.zeros((0, 0, 3), np.float32), np.zeros((0, 0, 3), np.uint8)
        _normalise_kernel(image, *plane, self._u_full[0], self._v_full[:, 0], reference, reference_u8, out)
        return out


@numba.njit(cache=True)
def _normalise_kernel(
    image: NDArray[np.uint8], a: np.float32, b: np.float32, c: np.float32, u: NDArray[np.float32],
    v: NDArray[np.float32], reference: NDArray[np.float32], reference_u8: NDArray[np.uint8], out: NDArray[np.uint8],
) -> None:
    """``out`` = ``image`` / max(a + b·u + c·v, 10⁻³), rounded half to even and saturated, with
    the clipped channels consistent with the reference (an empty ``reference``: none) replaced
    by it — :meth:`BackgroundModel._normalise` of :meth:`BackgroundModel.gain_field`, in float32
    as numpy and ``cv2.multiply`` compute it. Fused, row by row over flat B, G, R runs (so the
    division loop vectorises), because the (H, W) gain, its inverse and their 3-channel merge
    took more of a frame's time than everything else outside MOG2."""
    height, width = image.shape[0], image.shape[1]
    row_len = 3 * width
    src = image.reshape((height, row_len))
    dst = out.reshape((height, row_len))
    has_reference = reference.shape[0] > 0
    lit_ref = reference.reshape((reference.shape[0], 3 * reference.shape[1]))
    ref_u8 = reference_u8.reshape((reference_u8.shape[0], 3 * reference_u8.shape[1]))
    floor = np.float32(1e-3)
    column = np.empty(width, np.float32)
    for j in range(width):
        column[j] = a + b * u[j]
    gains = np.empty(row_len, np.float32)
    inverse = np.empty(row_len, np.float32)
    for i in range(height):
        row = c * v[i]
        for j in range(width):
            g = column[j] + row
            g = floor if g < floor else g  # np.maximum's (NaN stays NaN)
            inv = np.float32(1.0) / g
            for ch in range(3):
                gains[3 * j + ch] = g
                inverse[3 * j + ch] = inv
        s = src[i]
        d = dst[i]
        for k in range(row_len):
            d[k] = np.uint8(min(max(np.rint(np.float32(s[k]) * inverse[k]), np.float32(0.0)), np.float32(255.0)))
        if has_reference:
            for k in range(row_len):
                x = s[k]
                if x >= 254 or x <= 1:
                    lit = lit_ref[i, k] * gains[k]
                    if (lit >= 246.0) if x >= 254 else (lit <= 6.0):
                        d[k] = ref_u8[i, k]


def _without_blobs_touching(mask: NDArray[np.uint8], marker: MarkerDetection) -> NDArray[np.uint8]:
    """``mask`` without its 8-connected blobs that touch the marker's blob grown by 3 pixels."""
    seeds = np.zeros(mask.shape, np.uint8)
    x, y, w, h = marker.bbox
    seeds[y : y + h, x : x + w] = marker.roi_mask
    seeds = cv2.dilate(seeds, np.ones((7, 7), np.uint8))
    _, labels = cv2.connectedComponents(mask | seeds, connectivity=8)
    touched = np.unique(labels[seeds.astype(bool)])
    return np.where(np.isin(labels, touched[touched > 0]), 0, mask).astype(np.uint8)


def _unit_coord(index: NDArray[np.int64], size: int) -> NDArray[np.float64]:
    """Pixel index → [-1, 1] across the image (a well-conditioned plane fit)."""
    return (2.0 * np.asarray(index, dtype=np.float64) - (size - 1)) / max(size - 1, 1)


def _grey(bgr: NDArray[np.float32]) -> NDArray[np.float32]:
    return 0.114 * bgr[..., 0] + 0.587 * bgr[..., 1] + 0.299 * bgr[..., 2]


def _disk(size: int) -> NDArray[np.uint8] | None:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)) if size > 1 else None


def _solid_blobs(mask: NDArray[np.uint8], min_area: int) -> NDArray[np.bool_]:
    """Blobs of at least ``min_area`` pixels with their holes filled: a person is solid, and a
    hole (a shirt that happens to match the wall behind it) would open a false gap in the
    occluded floor behind them."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros(mask.shape, np.uint8)
    keep = [contour for contour in contours if cv2.contourArea(contour) + 0.5 * len(contour) >= min_area]
    if keep:
        cv2.drawContours(out, keep, -1, 1, thickness=cv2.FILLED)
    return out.astype(bool)
