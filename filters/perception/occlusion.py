"""From occupied pixels to the occluded floor: geometric inference with a camera model (Section 3.2).

A point of the world is hidden from a camera exactly when the camera's pixel for that point shows
something in front of it. A floor point (z = 0) can only be seen *through* what stands in front
of it — the ray ends at the floor — so when background subtraction marks its pixel as foreground
the point is hidden: the floor under and behind the person, as the camera sees it (Figure 4(b)).

Which height? The negative update asks "would the camera have seen the robot's *marker* if the
robot were here?", so for particles the point to test is the marker's centre at the marker height
(``occluded(xy, foreground, camera, height=marker_height)``): if its pixel is foreground, the
marker may be behind a person and the missing detection says nothing. (If the person were behind
the marker instead, the marker would have been seen over them and detected; so "foreground at
the marker's pixel" is the right test whichever is nearer.) The marker is a disk, not a point:
``margin_px`` dilates the foreground by about the marker's image radius, so a marker that would
be *partly* hidden — and perhaps not detected — counts as occluded too. The floor region at
z = 0 (:func:`occluded_floor_region` with ``height=0``) is what the simulator's truth
(``SimCamera.occluded_floor_region``) defines and what a map display shows; the marker-height
region is the one the filter should use, and it lies a little nearer the camera.

Projection of every cell centre of a grid is done once per (camera, grid, height, image size) and
cached read-only (:func:`floor_projection`); a frame then costs one gather over the grid.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.maps import OccupancyGrid


@runtime_checkable
class ProjectsPoints(Protocol):
    """What occlusion inference needs of a camera model: world points (…, 3) → pixels (…, 2),
    NaN where a point does not project (behind the camera). :class:`filters.camera_model.TsaiCamera`
    (true or calibrated) is one."""

    def project(self, points: ArrayLike) -> NDArray[np.float64]: ...


@dataclass(frozen=True, eq=False)
class FloorProjection:
    """Where each grid cell's centre, lifted to ``height``, lands in an image of ``image_shape``:
    ``flat_index`` (rows, cols) is ``row·W + col`` of the nearest pixel, or ``H·W`` (one past
    the end: "outside the image") — so that a mask padded with one ``False`` answers by a gather."""

    flat_index: NDArray[np.int64]
    image_shape: tuple[int, int]
    height: float

    def lookup(self, foreground: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(rows, cols) whether each cell's point lands on a foreground pixel."""
        padded = np.concatenate([np.asarray(foreground, dtype=bool).ravel(), [False]])
        return padded[self.flat_index]


_CACHE: OrderedDict[tuple[int, int, float, tuple[int, int]], tuple[object, object, FloorProjection]] = OrderedDict()
_CACHE_SIZE = 16


def pixel_flat_index(pixels: NDArray[np.float64], image_shape: tuple[int, int]) -> NDArray[np.int64]:
    """(…, 2) pixels → (…,) flat index of the nearest pixel centre, ``H·W`` outside the image
    or for NaN (pixel centres at integers, edges at −0.5 … size − 0.5, as OpenCV)."""
    h, w = image_shape
    p = np.asarray(pixels, dtype=np.float64)
    finite = np.all(np.isfinite(p), axis=-1)
    safe = np.where(finite[..., None], p, -1.0)
    col = np.floor(safe[..., 0] + 0.5).astype(np.int64)
    row = np.floor(safe[..., 1] + 0.5).astype(np.int64)
    inside = finite & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    return np.where(inside, row * w + col, h * w)


def floor_projection(
    camera: ProjectsPoints, grid: OccupancyGrid, height: float, image_shape: tuple[int, int]
) -> FloorProjection:
    """The (cached, read-only) projection of all of ``grid``'s cell centres at ``height``.

    Cached by the identity of ``camera`` and ``grid`` (both immutable; the cache holds them, so an
    identity is never reused while its entry lives) and the values of ``height`` and
    ``image_shape``; least recently used entries beyond 16 are dropped."""
    if len(image_shape) != 2 or min(image_shape) <= 0:
        raise ValueError(f"occlusion: image_shape must be (H, W) with H, W > 0, got {image_shape!r}")
    key = (id(camera), id(grid), float(height), (int(image_shape[0]), int(image_shape[1])))
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit[2]
    rows, cols = grid.shape
    r, c = np.mgrid[0:rows, 0:cols]
    xy = grid.cell_to_world(np.stack([r.ravel(), c.ravel()], axis=-1))
    points = np.column_stack([xy, np.full(xy.shape[0], float(height))])
    flat = pixel_flat_index(np.asarray(camera.project(points)), key[3]).reshape(rows, cols)
    flat.flags.writeable = False
    projection = FloorProjection(flat, key[3], float(height))
    _CACHE[key] = (camera, grid, projection)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return projection


def occlusion_mask(foreground: NDArray[np.bool_], margin_px: int = 0) -> NDArray[np.bool_]:
    """``foreground`` dilated by a disk of radius ``margin_px`` (0: unchanged): the pixels near
    which a marker of that image radius would be at least partly hidden."""
    mask = _check_mask(foreground)
    if margin_px < 0:
        raise ValueError(f"occlusion: margin_px must be >= 0, got {margin_px}")
    if margin_px == 0 or not mask.any():
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin_px + 1, 2 * margin_px + 1))
    return cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)


def occluded_floor_region(
    foreground: NDArray[np.bool_],
    camera: ProjectsPoints,
    grid: OccupancyGrid,
    visible: NDArray[np.bool_],
    height: float = 0.0,
    margin_px: int = 0,
) -> NDArray[np.bool_]:
    """(rows, cols) cells of ``visible`` (the camera's visible floor region over ``grid``) whose
    point at ``height`` projects onto the (``margin_px``-dilated) ``foreground``: where the camera
    cannot currently see. ``height=0``: the floor itself; the marker height: where a robot would
    have its marker hidden (see the module text)."""
    mask = occlusion_mask(foreground, margin_px)
    visible = np.asarray(visible, dtype=bool)
    if visible.shape != grid.shape:
        raise ValueError(f"occlusion: visible region has shape {visible.shape}, the grid {grid.shape}")
    projection = floor_projection(camera, grid, height, mask.shape)
    return visible & projection.lookup(mask)


def occluded(
    xy: ArrayLike, foreground: NDArray[np.bool_], camera: ProjectsPoints, height: float, margin_px: int = 0
) -> NDArray[np.bool_]:
    """(N,) whether the point at ``height`` above each (x, y) of ``xy`` (N, 2) — a particle's
    marker, with ``height`` the marker height — projects onto the (dilated) foreground. Points
    outside the image are not occluded (the camera would not see them anyway)."""
    points_xy = np.asarray(xy, dtype=np.float64)
    if points_xy.ndim != 2 or points_xy.shape[1] != 2:
        raise ValueError(f"occlusion: xy must have shape (N, 2), got {points_xy.shape}")
    mask = occlusion_mask(foreground, margin_px)
    points = np.column_stack([points_xy, np.full(points_xy.shape[0], float(height))])
    flat = pixel_flat_index(np.asarray(camera.project(points)), mask.shape)
    return np.concatenate([mask.ravel(), [False]])[flat]


def _check_mask(foreground: object) -> NDArray[np.bool_]:
    if not isinstance(foreground, np.ndarray) or foreground.ndim != 2 or foreground.size == 0:
        shape = getattr(foreground, "shape", None)
        raise ValueError(f"occlusion: foreground must be a non-empty 2-D (H, W) mask, got shape {shape}")
    if foreground.dtype != np.bool_:
        raise ValueError(f"occlusion: foreground must be a boolean mask, got dtype {foreground.dtype}")
    return foreground
