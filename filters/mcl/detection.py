"""Camera evidence: the positive and the negative detection models (the paper's Sections 3.1, 3.2).

Positive (a camera saw the robot). The calibrated camera turns the marker pixel into a world
position r; the joint detection model says the robot is at r plus zero-mean Gaussian error with
standard deviations (σx, σy). Each particle at (x, y) is reweighted by

    p(r | x, y) = (1 − ε)·N(r_x; x, σx²)·N(r_y; y, σy²) + ε·u,

u = 1 / (free area of the map) — a uniform part, so that a single false detection (a person in a
red shirt) multiplies far particles by ε·u / peak instead of by 0, and the belief survives it.

Negative (a camera did not see the robot), the paper's T(r̄ | L, v, obs). A particle whose marker
the camera would see (in the image and in line of sight: ``camera.sees``) is multiplied by
1 − P_D — the detector misses a visible robot with that probability — *unless* its marker would
project onto a foreground pixel of the frame (background subtraction found something there: the
robot may be hidden behind it), in which case the evidence says nothing and it is left alone.
Particles out of view are left alone too. This is the "geometric inference" of the paper's
Figure 4(b): the occluded floor is exactly the set of floor points whose image falls on the
occupied part of the image.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from filters.mcl.camera_interface import CameraModel


def positive_detection_model(
    xy: NDArray[np.float64],
    detected_xy: NDArray[np.float64],
    sigma: tuple[float, float],
    epsilon: float,
    uniform_density: float,
) -> NDArray[np.float64]:
    """log p(r | particle) for particles at ``xy`` (N, 2) and a detected position ``detected_xy`` (2,)."""
    sx, sy = float(sigma[0]), float(sigma[1])
    ux = (xy[:, 0] - detected_xy[0]) / sx
    uy = (xy[:, 1] - detected_xy[1]) / sy
    log_gauss = -0.5 * (ux * ux + uy * uy) - math.log(2.0 * math.pi * sx * sy)
    return np.logaddexp(math.log1p(-epsilon) + log_gauss, math.log(epsilon * uniform_density))


def marker_occluded(
    xy: NDArray[np.float64], camera: CameraModel, foreground: NDArray[np.bool_] | None
) -> NDArray[np.bool_]:
    """(N,) whether each robot position's marker would fall on a foreground pixel."""
    out = np.zeros(xy.shape[0], dtype=bool)
    if foreground is None or xy.shape[0] == 0:
        return out
    pixels = np.asarray(camera.world_to_pixel(xy), dtype=np.float64)
    height, width = foreground.shape
    finite = np.all(np.isfinite(pixels), axis=1)
    col = np.full(xy.shape[0], -1, dtype=np.int64)
    row = np.full(xy.shape[0], -1, dtype=np.int64)
    col[finite] = np.rint(pixels[finite, 0]).astype(np.int64)
    row[finite] = np.rint(pixels[finite, 1]).astype(np.int64)
    inside = finite & (col >= 0) & (col < width) & (row >= 0) & (row < height)
    out[inside] = foreground[row[inside], col[inside]]
    return out


def negative_detection_model(
    xy: NDArray[np.float64],
    camera: CameraModel,
    foreground: NDArray[np.bool_] | None,
    detection_probability: float,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """log T(r̄ | particle) for particles at ``xy`` (N, 2), and the mask of particles it affects.

    ``foreground`` is the frame's occupied-pixel mask (``None``: no occlusion information).
    A camera model with a ``marker_view(xy, foreground)`` method (as
    :class:`filters.cameras.CalibratedCamera`) answers both questions — seen, and marker on a
    foreground pixel — in one compiled pass; any other goes through ``sees`` and
    :func:`marker_occluded`, with the same result.
    """
    marker_view = getattr(camera, "marker_view", None)
    if marker_view is not None:
        seen, occluded = marker_view(xy, foreground)
        affected = seen & ~occluded
    else:
        seen = np.asarray(camera.sees(xy), dtype=bool).reshape(-1)
        affected = seen.copy()
        if foreground is not None and seen.any() and seen.shape[0] == xy.shape[0]:
            affected[seen] = ~marker_occluded(xy[seen], camera, foreground)
    if seen.shape[0] != xy.shape[0]:
        raise ValueError(
            f"camera {camera.camera_id!r}: sees() returned {seen.shape[0]} values for {xy.shape[0]} points"
        )
    with np.errstate(divide="ignore"):
        log_miss = math.log1p(-detection_probability) if detection_probability < 1.0 else -math.inf
    log_t = np.where(affected, log_miss, 0.0)
    return log_t, affected
