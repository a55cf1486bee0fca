"""Self-calibration as the robot does it (the paper's Sections 3.1.1–3.1.3).

The robot knows its pose (position tracking with laser MCL) but not the camera. While it drives
through the camera's view, each frame in which the detector finds the marker gives a pair
(the robot's *estimated* (x, y) at the frame's stamp, the marker pixel). Four pieces:

* :class:`PoseSynchroniser` — a frame reaches the robot ``latency`` seconds after it was taken;
  the estimate at arrival is carried back to the frame's stamp with the odometry in between
  (the paper's "tight synchronisation"; the odometry bookkeeping is
  :class:`filters.mcl.synchronisation.OdometryHistory`);
* :class:`PairCollector` — keeps a pair only at least ``min_spacing`` (0.2 m) from the last kept
  one, until ``target`` (200); tracks how the pairs spread over the image (a 4×4 grid of image
  cells) and refuses to calibrate from pairs that lie on one line ("drive a zig-zag");
* :func:`calibrate_marker_plane` — Tsai's coplanar method needs z = 0 but the pairs lie on the
  marker plane z = h: the robot's (x, y) are used as plane-frame points (x, y, 0), and the
  result is a camera ``c = R·w' + T'`` with ``w' = w − h·e_z``. The floor-frame camera is
  ``c = R·w + T`` with ``T = T' − h·R·e_z`` (:func:`filters.cameras.floor_frame_camera`);
  :class:`filters.cameras.CalibratedCamera` stores the plane-frame result with h and applies
  the shift;
* the joint detection model — :func:`fit_detection_model` (σx, σy of a zero-mean Gaussian by
  maximum likelihood, σ² = mean(e²)), :func:`fit_false_detection_rate` (ε, the share of
  detections that are not the robot: the weight of a uniform part beside that Gaussian, by EM)
  and :class:`DetectionProbabilityEstimator` (P_D = detections / frames in which the calibrated
  model says the marker is visible, frames with the marker's predicted pixel on foreground —
  occluded — left out).

Everything here reads messages and the robot's own estimates only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.calibration.tsai import (
    MIN_POINTS_COPLANAR,
    MIN_POINTS_FULL,
    CalibrationInputError,
    CameraConstants,
    CameraConstantsLike,
    TsaiCalibration,
    calibrate_coplanar,
)
from filters.camera_model import TsaiIntrinsics
from filters.geometry import compose
from filters.mcl.camera_interface import CameraModel
from filters.mcl.detection import marker_occluded
from filters.mcl.synchronisation import OdometryHistory
from filters.messages import OdometryIncrement

#: The paper's rule: pairs at least this far apart (m) from the last kept one …
MIN_PAIR_SPACING = 0.2
#: … until this many.
TARGET_PAIRS = 200
#: Image cells (columns, rows) over which the spread of the pairs is tracked.
COVERAGE_GRID = (4, 4)
#: Pairs whose world points have a minor-axis standard deviation below this (m), or below this
#: fraction of the major-axis one, lie on a line as far as Tsai's method is concerned.
MIN_SPREAD_M = 0.05
MIN_SPREAD_RATIO = 0.05
#: Pairs further than this (m) from the RANSAC homography of the rest are gross errors.
HOMOGRAPHY_GATE_M = 0.15

#: σ and P_D the robot assumes for a freshly calibrated camera before it has fitted its own (the
#: paper's 15 cm): they only serve the provisional model between calibration and fitting.
PROVISIONAL_SIGMA = (0.15, 0.15)
PROVISIONAL_P_D = 0.9


def data_sheet_constants(intrinsics: TsaiIntrinsics) -> CameraConstants:
    """What the robot knows of a camera before calibrating it: the data sheet's sensor constants
    and the nominal image centre — not the true principal point, which calibration estimates."""
    width, height = intrinsics.width, intrinsics.height
    return CameraConstants(
        ncx=intrinsics.ncx,
        nfx=intrinsics.nfx,
        dx=intrinsics.dx,
        dy=intrinsics.dy,
        sx=intrinsics.sx,
        width=width,
        height=height,
        cx=(width - 1) / 2.0,
        cy=(height - 1) / 2.0,
    )



# ======================================================================================
# Synchronisation
# ======================================================================================
class PoseSynchroniser:
    """The robot's estimated pose at a past stamp, from its estimate now and the odometry since.

    ``x_then = x_now ⊕ (odom_now⁻¹ ⊕ odom_then)`` — the same carry the filter applies to its
    particles (:func:`filters.mcl.synchronisation.poses_at_stamp`), here for one pose. Feed every
    odometry increment with :meth:`add_odometry`; ask :meth:`pose_at` when a frame arrives.
    """

    def __init__(self, duration: float = 2.0) -> None:
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"synchroniser: duration must be > 0 s, got {duration!r}")
        self._history = OdometryHistory(duration)

    def clear(self) -> None:
        self._history.clear()

    def add_odometry(self, increment: OdometryIncrement) -> None:
        self._history.add(increment.stamp_before, increment.pose_before, increment.stamp, increment.pose)

    @property
    def latest_stamp(self) -> float | None:
        return self._history.latest_stamp

    def pose_at(self, stamp: float, current_pose: ArrayLike) -> NDArray[np.float64]:
        """The pose at ``stamp`` given the estimate ``current_pose`` at the latest odometry stamp."""
        if not math.isfinite(float(stamp)):
            raise ValueError(f"synchroniser: stamp must be finite, got {stamp!r}")
        pose = np.asarray(current_pose, dtype=np.float64).reshape(3)
        return compose(pose, self._history.motion_back_to(float(stamp)))

    def carry_forward(self, stamp: float, xy_then: ArrayLike, current_pose: ArrayLike) -> NDArray[np.float64]:
        """A position measured at ``stamp`` (e.g. a detection-implied robot position) moved to now
        by the odometry since then: the robot's displacement since ``stamp`` is added to it."""
        p = np.asarray(xy_then, dtype=np.float64).reshape(2)
        now = np.asarray(current_pose, dtype=np.float64).reshape(3)
        then = self.pose_at(stamp, now)
        return p + (now[:2] - then[:2])


# ======================================================================================
# Pair collection
# ======================================================================================
class PairCollector:
    """(world xy, pixel) pairs for one camera, kept at least ``min_spacing`` apart, up to ``target``.

    Why the spacing: consecutive frames of a slow robot are nearly the same point; 200 distinct
    points spread over the view constrain the calibration, 200 copies of ten do not.
    """

    def __init__(
        self,
        image_size: tuple[int, int],
        target: int = TARGET_PAIRS,
        min_spacing: float = MIN_PAIR_SPACING,
        coverage_grid: tuple[int, int] = COVERAGE_GRID,
    ) -> None:
        width, height = (int(v) for v in image_size)
        if width <= 0 or height <= 0:
            raise ValueError(f"pair collector: image_size must be (width, height) > 0, got {image_size!r}")
        if int(target) != target or target < MIN_POINTS_COPLANAR:
            raise ValueError(f"pair collector: target must be an integer >= {MIN_POINTS_COPLANAR}, got {target!r}")
        if not (math.isfinite(min_spacing) and min_spacing >= 0):
            raise ValueError(f"pair collector: min_spacing must be >= 0 m, got {min_spacing!r}")
        cols, rows = (int(v) for v in coverage_grid)
        if cols < 1 or rows < 1:
            raise ValueError(f"pair collector: coverage_grid must be >= (1, 1), got {coverage_grid!r}")
        self.image_size = (width, height)
        self.target = int(target)
        self.min_spacing = float(min_spacing)
        self.coverage_grid = (cols, rows)
        self._world: list[NDArray[np.float64]] = []
        self._pixels: list[NDArray[np.float64]] = []
        self._stamps: list[float] = []
        self._counts = np.zeros((rows, cols), dtype=np.int64)
        self.offered = 0
        self.rejected: tuple[int, ...] = ()

    def reset(self) -> None:
        self._world.clear()
        self._pixels.clear()
        self._stamps.clear()
        self._counts[:] = 0
        self.offered = 0

    # ------------------------------------------------------------------ collecting
    def offer(self, world_xy: ArrayLike, pixel: ArrayLike, stamp: float = math.nan) -> bool:
        """Consider one pair; returns whether it was kept. Non-finite values are an error (a NaN
        pixel is a detector bug, not a pair to skip silently)."""
        w = np.asarray(world_xy, dtype=np.float64).reshape(-1)
        p = np.asarray(pixel, dtype=np.float64).reshape(-1)
        if w.shape != (2,) or p.shape != (2,):
            raise ValueError(f"pair collector: expected world (x, y) and pixel (Xf, Yf), got {w.shape} and {p.shape}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(p))):
            raise ValueError(f"pair collector: non-finite pair (world {w.tolist()}, pixel {p.tolist()})")
        self.offered += 1
        if self.full:
            return False
        if self._world and math.hypot(*(w - self._world[-1])) < self.min_spacing:
            return False
        self._world.append(w)
        self._pixels.append(p)
        self._stamps.append(float(stamp))
        r, c = self._cell(p)
        if r is not None:
            self._counts[r, c] += 1
        return True

    def _cell(self, pixel: NDArray[np.float64]) -> tuple[int | None, int]:
        width, height = self.image_size
        cols, rows = self.coverage_grid
        u = (pixel[0] + 0.5) / width
        v = (pixel[1] + 0.5) / height
        if not (0.0 <= u <= 1.0 and 0.0 <= v <= 1.0):
            return None, 0
        return min(int(v * rows), rows - 1), min(int(u * cols), cols - 1)

    # ------------------------------------------------------------------ state
    @property
    def n(self) -> int:
        return len(self._world)

    @property
    def full(self) -> bool:
        return self.n >= self.target

    @property
    def world(self) -> NDArray[np.float64]:
        """(N, 2) robot (x, y) estimates of the kept pairs."""
        return np.array(self._world, dtype=np.float64).reshape(-1, 2)

    @property
    def pixels(self) -> NDArray[np.float64]:
        """(N, 2) marker pixels of the kept pairs."""
        return np.array(self._pixels, dtype=np.float64).reshape(-1, 2)

    @property
    def stamps(self) -> NDArray[np.float64]:
        return np.array(self._stamps, dtype=np.float64)

    @property
    def cell_counts(self) -> NDArray[np.int64]:
        """(rows, cols) number of kept pairs per image cell."""
        return self._counts.copy()

    @property
    def coverage(self) -> float:
        """Fraction of the image cells holding at least one pair."""
        return float(np.count_nonzero(self._counts)) / self._counts.size

    def least_covered_cells(self) -> NDArray[np.int64]:
        """(K, 2) (row, col) of the image cells with the fewest pairs — where to drive next."""
        low = self._counts.min()
        return np.argwhere(self._counts == low)

    def spread(self) -> dict[str, float]:
        """How the pairs spread: world std along the major and minor axes (m), image coverage."""
        w = self.world
        if len(w) < 2:
            return {"major_std_m": 0.0, "minor_std_m": 0.0, "image_coverage": self.coverage}
        sv = np.linalg.svd(w - w.mean(axis=0), compute_uv=False) / math.sqrt(len(w))
        return {"major_std_m": float(sv[0]), "minor_std_m": float(sv[-1]), "image_coverage": self.coverage}

    def summary(self) -> dict[str, Any]:
        return {
            "pairs": self.n,
            "offered": self.offered,
            "min_spacing_m": self.min_spacing,
            **self.spread(),
            "cell_counts": self._counts.tolist(),
        }

    # ------------------------------------------------------------------ calibrating
    def check_ready(self, allow_partial: bool = False, full_optimisation: bool = False) -> None:
        """Raise :class:`CalibrationInputError` with what to do when the pairs cannot calibrate."""
        needed = MIN_POINTS_FULL if full_optimisation else MIN_POINTS_COPLANAR
        if self.n < needed:
            raise CalibrationInputError(
                f"only {self.n} pairs collected, Tsai's method needs at least {needed} "
                f"(and the protocol {self.target}): keep driving through the camera's view"
            )
        if not allow_partial and not self.full:
            raise CalibrationInputError(
                f"only {self.n} of the {self.target} pairs collected: keep driving through the camera's view "
                "(or pass allow_partial=True)"
            )
        spread = self.spread()
        if spread["minor_std_m"] < MIN_SPREAD_M or spread["minor_std_m"] < MIN_SPREAD_RATIO * spread["major_std_m"]:
            raise CalibrationInputError(
                f"the {self.n} pairs lie (nearly) on one line (spread across it {spread['minor_std_m']:.3f} m, "
                f"along it {spread['major_std_m']:.3f} m): a coplanar calibration needs points spread over the "
                "floor — drive a zig-zag through the camera's view"
            )

    def calibrate(
        self,
        constants: CameraConstantsLike,
        full_optimisation: bool = False,
        allow_partial: bool = False,
        **tsai_options: Any,
    ) -> TsaiCalibration:
        """Tsai's coplanar calibration of the kept pairs, in the marker-plane frame (see
        :func:`calibrate_marker_plane`). Refuses (``CalibrationInputError``) too few pairs or
        pairs on a line, with a message saying what to do."""
        self.check_ready(allow_partial=allow_partial, full_optimisation=full_optimisation)
        keep = self.consistent_pairs()
        self.rejected = tuple(int(i) for i in np.flatnonzero(~keep))
        needed = MIN_POINTS_FULL if full_optimisation else MIN_POINTS_COPLANAR
        if keep.sum() < max(needed, 0.8 * self.n):
            raise CalibrationInputError(
                f"only {int(keep.sum())} of {self.n} pairs agree on one pixel→floor mapping: the detections are "
                "not of one camera's view of the robot (false detections? a lost pose estimate?)"
            )
        return calibrate_marker_plane(
            self.world[keep], self.pixels[keep], constants, full=full_optimisation, **tsai_options
        )

    def consistent_pairs(self, threshold_m: float = HOMOGRAPHY_GATE_M) -> NDArray[np.bool_]:
        """(N,) pairs consistent with one pixel→floor homography (RANSAC, ``threshold_m``).

        Why: Tsai's linear stage is least squares; one false detection (a random pixel paired
        with the robot's position) can flip its solution. A plane-to-plane homography is the
        camera without distortion — a few centimetres off at most — so it gates gross errors
        without judging the fine ones, which Tsai's own outlier handling then sees."""
        if self.n < 8:
            return np.ones(self.n, dtype=bool)
        _, mask = cv2.findHomography(self.pixels, self.world, cv2.RANSAC, threshold_m, maxIters=2000, confidence=0.999)
        if mask is None:
            return np.ones(self.n, dtype=bool)
        return mask.ravel().astype(bool)


def calibrate_marker_plane(
    world_xy: ArrayLike, pixels: ArrayLike, constants: CameraConstantsLike, full: bool = False, **tsai_options: Any
) -> TsaiCalibration:
    """Tsai's coplanar calibration of marker pixels against the robot's (x, y), in the marker-plane
    frame: the points (x, y, 0) are the marker's centre h above the floor point (x, y). Build a
    :class:`filters.cameras.CalibratedCamera` with that h to get the floor-frame camera
    (``T = T' − h·R·e_z``)."""
    world = np.asarray(world_xy, dtype=np.float64)
    if world.ndim != 2 or world.shape[1] != 2:
        raise CalibrationInputError(f"calibration points must be (N, 2) robot positions, got shape {world.shape}")
    return calibrate_coplanar(world, pixels, constants, full=full, **tsai_options)


# ======================================================================================
# The joint detection model
# ======================================================================================
def fit_detection_model(camera_estimates: ArrayLike, robot_estimates: ArrayLike) -> tuple[float, float]:
    """(σx, σy) of the zero-mean Gaussian ``camera − robot`` by maximum likelihood: σ² = mean(e²).

    Zero mean is the model the filter uses; :func:`detection_error_summary` reports the mean
    error as a check that it holds (a mean far from zero is a calibration bias).
    """
    e = _errors(camera_estimates, robot_estimates)
    sigma = np.sqrt(np.mean(e * e, axis=0))
    if not np.all(sigma > 0):
        raise ValueError("detection model: the errors are all zero; σ would be 0")
    return float(sigma[0]), float(sigma[1])


def fit_false_detection_rate(
    camera_estimates: ArrayLike,
    robot_estimates: ArrayLike,
    sigma: tuple[float, float],
    uniform_density: float,
    iterations: int = 500,
    tolerance: float = 1e-10,
) -> tuple[float, tuple[float, float]]:
    """(ε, (σx, σy)) of the mixture ``(1 − ε)·N(e; 0, diag σ²) + ε·u`` of the errors
    ``e = camera − robot`` by maximum likelihood (EM from ``sigma``): ε is the share of the
    detections that are not the robot — false detections — which the positive update's uniform
    part stands for, σ the Gaussian's spread with them weighed out. ``uniform_density`` u (1/m²)
    is one over the area the outliers spread over (the camera's visible floor)."""
    cam = np.asarray(camera_estimates, dtype=np.float64).reshape(-1, 2)
    rob = np.asarray(robot_estimates, dtype=np.float64).reshape(-1, 2)
    if cam.shape != rob.shape or len(cam) < 2:
        raise ValueError(
            f"false-detection rate: need as many camera as robot estimates (at least 2), got {len(cam)} and {len(rob)}"
        )
    sx, sy = (float(v) for v in sigma)
    if not (math.isfinite(sx) and math.isfinite(sy) and sx > 0 and sy > 0):
        raise ValueError(f"false-detection rate: sigma must be two positive numbers, got {sigma!r}")
    if not (math.isfinite(uniform_density) and uniform_density > 0):
        raise ValueError(f"false-detection rate: uniform_density must be > 0, got {uniform_density!r}")
    e = cam - rob
    if not np.all(np.isfinite(e)):
        raise ValueError("false-detection rate: non-finite estimates")
    squared = e * e
    epsilon = 0.5
    for _ in range(int(iterations)):
        gauss = np.exp(-0.5 * (squared[:, 0] / sx**2 + squared[:, 1] / sy**2)) / (2.0 * math.pi * sx * sy)
        outlier = epsilon * uniform_density
        share = outlier / (outlier + (1.0 - epsilon) * gauss)  # each detection's outlier responsibility
        inlier = 1.0 - share
        weight = float(inlier.sum())
        updated = float(share.mean())
        if weight > 0:
            sx = max(math.sqrt(float(inlier @ squared[:, 0]) / weight), 1e-6)
            sy = max(math.sqrt(float(inlier @ squared[:, 1]) / weight), 1e-6)
        converged = abs(updated - epsilon) < tolerance
        epsilon = updated
        if converged:
            break
    return epsilon, (sx, sy)


def detection_error_summary(camera_estimates: ArrayLike, robot_estimates: ArrayLike) -> dict[str, float]:
    """σx, σy (ML, zero mean), the mean error per axis, its standard deviation and the RMS norm."""
    e = _errors(camera_estimates, robot_estimates)
    sx, sy = fit_detection_model(camera_estimates, robot_estimates)
    return {
        "n": len(e),
        "sigma_x": sx,
        "sigma_y": sy,
        "mean_x": float(e[:, 0].mean()),
        "mean_y": float(e[:, 1].mean()),
        "std_x": float(e[:, 0].std()),
        "std_y": float(e[:, 1].std()),
        "rms_m": float(np.sqrt(np.mean(np.sum(e * e, axis=1)))),
    }


def _errors(camera_estimates: ArrayLike, robot_estimates: ArrayLike) -> NDArray[np.float64]:
    cam = np.asarray(camera_estimates, dtype=np.float64).reshape(-1, 2)
    rob = np.asarray(robot_estimates, dtype=np.float64).reshape(-1, 2)
    if cam.shape != rob.shape:
        raise ValueError(f"detection model: {len(cam)} camera estimates but {len(rob)} robot estimates")
    if len(cam) < 2:
        raise ValueError(f"detection model: need at least 2 detections to fit σ, got {len(cam)}")
    e = cam - rob
    if not np.all(np.isfinite(e)):
        bad = np.flatnonzero(~np.all(np.isfinite(e), axis=1))
        raise ValueError(f"detection model: non-finite estimates at rows {bad[:10].tolist()}")
    return e


@dataclass
class DetectionProbabilityEstimator:
    """P_D = detections / frames in which the robot's calibrated model says the marker is visible
    at the robot's estimated position, leaving out frames where the predicted marker pixel lies on
    foreground (occluded: a miss there says nothing about the detector)."""

    frames: int = 0
    detections: int = 0
    occluded: int = 0
    not_visible: int = 0

    def add(
        self,
        camera: CameraModel,
        robot_xy: ArrayLike,
        detected: bool,
        foreground: NDArray[np.bool_] | None = None,
    ) -> bool:
        """Count one frame; returns whether it counted toward P_D."""
        xy = np.asarray(robot_xy, dtype=np.float64).reshape(1, 2)
        if not bool(camera.sees(xy)[0]):
            self.not_visible += 1
            return False
        if foreground is not None and bool(marker_occluded(xy, camera, np.asarray(foreground, dtype=bool))[0]):
            self.occluded += 1
            return False
        self.frames += 1
        self.detections += int(bool(detected))
        return True

    @property
    def value(self) -> float:
        """The estimate; NaN before any counted frame."""
        return self.detections / self.frames if self.frames else math.nan

    def interval(self, z: float = 1.96) -> tuple[float, float]:
        """Wilson score interval (≈95 % for z = 1.96)."""
        n = self.frames
        if n == 0:
            return math.nan, math.nan
        p = self.value
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return max(0.0, centre - half), min(1.0, centre + half)

    def summary(self) -> dict[str, Any]:
        lo, hi = self.interval()
        return {
            "detection_probability": self.value,
            "interval95": [lo, hi],
            "frames_visible": self.frames,
            "detections": self.detections,
            "frames_occluded": self.occluded,
            "frames_not_visible": self.not_visible,
        }


def coverage_of(pixels: ArrayLike, image_size: Sequence[int], grid: tuple[int, int] = COVERAGE_GRID) -> float:
    """Fraction of a (cols, rows) grid of image cells holding at least one of ``pixels``."""
    p = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    width, height = int(image_size[0]), int(image_size[1])
    cols, rows = grid
    u = (p[:, 0] + 0.5) / width
    v = (p[:, 1] + 0.5) / height
    ok = (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
    c = np.minimum((u[ok] * cols).astype(int), cols - 1)
    r = np.minimum((v[ok] * rows).astype(int), rows - 1)
    counts = np.zeros((rows, cols), dtype=np.int64)
    np.add.at(counts, (r, c), 1)
    return float(np.count_nonzero(counts)) / counts.size
