"""Small worlds for the MCL tests: a box room with analytic expected ranges, a rectangle camera."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.maps import OccupancyGrid

RES = 0.05


def box_grid(width: float = 6.0, height: float = 4.0, res: float = RES, obstacles=()) -> OccupancyGrid:
    """A room ``width`` × ``height`` m with a one-cell wall all round; ``obstacles`` are
    (x0, y0, x1, y1) blocked rectangles."""
    rows, cols = round(height / res), round(width / res)
    data = np.zeros((rows, cols), dtype=np.int8)
    data[0, :] = data[-1, :] = 100
    data[:, 0] = data[:, -1] = 100
    for x0, y0, x1, y1 in obstacles:
        data[round(y0 / res):round(y1 / res), round(x0 / res):round(x1 / res)] = 100
    return OccupancyGrid(data=data, resolution=res, name="box")


class BoxRanges:
    """Exact expected ranges inside the free rectangle [x0, x1] × [y0, y1] (an empty box_grid)."""

    def __init__(self, x0: float, y0: float, x1: float, y1: float, max_range: float) -> None:
        self.bounds = (x0, y0, x1, y1)
        self.max_range = max_range

    @classmethod
    def for_box(cls, grid: OccupancyGrid, max_range: float) -> BoxRanges:
        r = grid.resolution
        return cls(r, r, grid.width_m - r, grid.height_m - r, max_range)

    def ranges(self, poses: ArrayLike, beam_angles: ArrayLike, out: NDArray[np.float64] | None = None):
        p = np.asarray(poses, dtype=np.float64)
        a = p[:, 2:3] + np.asarray(beam_angles)[None, :]
        c, s = np.cos(a), np.sin(a)
        x0, y0, x1, y1 = self.bounds
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(c > 0, (x1 - p[:, :1]) / c, np.where(c < 0, (x0 - p[:, :1]) / c, np.inf))
            ty = np.where(s > 0, (y1 - p[:, 1:2]) / s, np.where(s < 0, (y0 - p[:, 1:2]) / s, np.inf))
        result = np.minimum(np.minimum(tx, ty), self.max_range)
        if out is not None:
            out[...] = result
            return out
        return result


class RectangleCamera:
    """A camera that sees the axis-aligned floor rectangle [x0, x1] × [y0, y1], imaged linearly
    onto a ``width`` × ``height`` pixel image (column ∝ x, row ∝ y)."""

    def __init__(self, camera_id="cam0", rect=(1.0, 1.0, 3.0, 3.0), size=(100, 100), sigma=(0.15, 0.15),
                 p_detect=0.9, marker_height=0.4):
        self._id = camera_id
        self.rect = rect
        self._size = size
        self._sigma = sigma
        self._p = p_detect
        self._h = marker_height

    camera_id = property(lambda self: self._id)
    marker_height = property(lambda self: self._h)
    image_size = property(lambda self: self._size)
    detection_sigma = property(lambda self: self._sigma)
    detection_probability = property(lambda self: self._p)

    def _scale(self):
        x0, y0, x1, y1 = self.rect
        w, h = self._size
        return x0, y0, w / (x1 - x0), h / (y1 - y0)

    def world_to_pixel(self, xy):
        x0, y0, sx, sy = self._scale()
        p = np.asarray(xy, dtype=np.float64)
        return np.stack([(p[..., 0] - x0) * sx - 0.5, (p[..., 1] - y0) * sy - 0.5], axis=-1)

    def pixel_to_world(self, pixels):
        x0, y0, sx, sy = self._scale()
        p = np.asarray(pixels, dtype=np.float64)
        return np.stack([(p[..., 0] + 0.5) / sx + x0, (p[..., 1] + 0.5) / sy + y0], axis=-1)

    def sees(self, xy):
        x0, y0, x1, y1 = self.rect
        p = np.asarray(xy, dtype=np.float64)
        return (p[:, 0] >= x0) & (p[:, 0] < x1) & (p[:, 1] >= y0) & (p[:, 1] < y1)
