"""Occupancy-grid maps in the ROS ``map_server`` format.

The map is the one piece of the world a real robot legitimately knows, so it lives with the
robot's estimator; the simulator uses the very same grid as its truth.

A map is a YAML file (``image``, ``resolution``, ``origin``, ``negate``, ``occupied_thresh``,
``free_thresh``, optional ``mode``: ``trinary`` | ``scale`` | ``raw``) beside a PGM or PNG image,
read with the semantics of ROS 2's ``map_io``:

* ``p = (255 - v) / 255`` for a pixel value ``v`` (``p = v / 255`` when ``negate`` is 1);
* ``trinary``: ``p > occupied_thresh`` → occupied (100), ``p < free_thresh`` → free (0), else
  unknown (-1);
* ``scale``: as trinary, but values in between keep a graded occupancy ``1..99``;
* ``raw``: the pixel value *is* the occupancy value (0..100), anything above 100 is unknown.

One deliberate departure: in ``trinary`` mode a pixel of exactly 205 — what ``map_saver`` writes
for unknown — is always unknown. Strict thresholding reads it as free whenever ``free_thresh``
exceeds 0.196 (nav2's own ``depot.yaml`` says 0.25), turning unexplored space into floor; nav2
fixed its saver for this in PR #5278.

**What blocks.** For the laser and the robot a cell blocks unless it is *free*: occupied and
unknown cells both stop a ray and a robot. This is what ROS 1 amcl's ray caster does, and it is
what makes the Willow Garage map usable: most of its walls are drawn in mid-grey (p between the
two thresholds), which trinary semantics call "unknown"; under this rule they are walls, not
holes. ``occupied`` (strictly above the threshold) is kept separately for statistics and saving.

Cells are indexed ``[row, col]`` with row 0 at the map origin's ``y`` (the image is flipped on
load, as ``map_server`` does), so ``col = floor((x - origin_x) / resolution)`` and
``row = floor((y - origin_y) / resolution)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from filters.yaml_file import read_yaml

MODES = ("trinary", "scale", "raw")
UNKNOWN = -1
FREE = 0
OCCUPIED = 100
TRINARY_UNKNOWN_PIXEL = 205

KernelGrid = tuple[NDArray[np.bool_], float, float, float]
"""The map as one argument of a compiled kernel: ``(blocked, origin_x, origin_y, resolution)``."""


class MapFileError(ValueError):
    """A map file is missing or malformed; the message names the file and the field."""


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """An occupancy grid: ``data[row, col]`` in ``{-1} ∪ [0, 100]`` (nav_msgs/OccupancyGrid values).

    ``free_thresh`` and ``occupied_thresh`` (as probabilities) classify graded values. Derived
    arrays (``free``, ``blocked``, ``distance``) are computed once and read-only.
    """

    data: NDArray[np.int8]
    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)
    occupied_thresh: float = 0.65
    free_thresh: float = 0.25
    name: str = "map"
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.ndim != 2 or data.size == 0:
            raise ValueError(f"map {self.name!r}: data must be a non-empty 2-D array, got shape {data.shape}")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"map {self.name!r}: resolution must be a positive number, got {self.resolution!r}")
        if not 0.0 <= self.free_thresh < self.occupied_thresh <= 1.0:
            raise ValueError(
                f"map {self.name!r}: need 0 <= free_thresh < occupied_thresh <= 1, "
                f"got free_thresh={self.free_thresh}, occupied_thresh={self.occupied_thresh}"
            )
        if data.min() < -1 or data.max() > 100:
            raise ValueError(f"map {self.name!r}: cell values must be -1 (unknown) or 0..100")
        frozen = np.array(data, dtype=np.int8, copy=True)
        frozen.flags.writeable = False
        object.__setattr__(self, "data", frozen)
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        object.__setattr__(self, "resolution", float(self.resolution))

    # ------------------------------------------------------------------ derived, read-only
    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape  # type: ignore[return-value]

    @property
    def width_m(self) -> float:
        return self.shape[1] * self.resolution

    @property
    def height_m(self) -> float:
        return self.shape[0] * self.resolution

    @cached_property
    def free(self) -> NDArray[np.bool_]:
        """Cells known to be free: ``0 <= value < free_thresh * 100``."""
        return _readonly((self.data >= 0) & (self.data < self.free_thresh * 100.0))

    @cached_property
    def occupied(self) -> NDArray[np.bool_]:
        """Cells strictly above the occupied threshold."""
        return _readonly(self.data > self.occupied_thresh * 100.0)

    @cached_property
    def unknown(self) -> NDArray[np.bool_]:
        return _readonly(~self.free & ~self.occupied)

    @cached_property
    def blocked(self) -> NDArray[np.bool_]:
        """Cells that stop a laser beam and the robot: everything not known to be free."""
        return _readonly(~self.free)

    @cached_property
    def kernel_grid(self) -> KernelGrid:
        """``(blocked, origin_x, origin_y, resolution)``, built once: what the compiled kernels
        that walk the map (ray casts, collisions, lines of sight) take as their one grid argument."""
        blocked = np.ascontiguousarray(self.blocked, dtype=np.bool_)
        return blocked, self.origin[0], self.origin[1], self.resolution

    @cached_property
    def distance(self) -> NDArray[np.float32]:
        """Metres from each cell centre to the nearest blocked cell centre (0 on blocked cells).

        Cells outside the map count as blocked, so the map border is a wall.
        """
        padded = np.pad(self.free, 1, constant_values=False).astype(np.uint8)
        dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
        return _readonly((dist * self.resolution).astype(np.float32))

    @cached_property
    def surface(self) -> NDArray[np.bool_]:
        """Blocked cells next to a free cell (8-neighbourhood): the surfaces a laser in free
        space can actually hit — a wall's face, not the unexplored space behind it."""
        free = self.free.astype(np.uint8)
        near_free = cv2.dilate(free, np.ones((3, 3), np.uint8), borderValue=0).astype(bool)
        return _readonly(self.blocked & near_free)

    @cached_property
    def surface_distance(self) -> NDArray[np.float32]:
        """Metres from each cell centre to the nearest :attr:`surface` cell centre. Unlike
        :attr:`distance` it grows again *behind* a wall, so a beam end point that overshoots a
        wall into unknown space is scored as the miss it is (the likelihood field uses it)."""
        not_surface = (~self.surface).astype(np.uint8)
        if not_surface.all():
            return _readonly(np.full(self.shape, np.inf, dtype=np.float32))
        dist = cv2.distanceTransform(not_surface, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        return _readonly((dist * self.resolution).astype(np.float32))

    # ------------------------------------------------------------------ transforms
    def world_to_cell(self, xy: ArrayLike) -> NDArray[np.int64]:
        """(…, 2) world points → (…, 2) integer ``(row, col)``; may lie outside the grid."""
        p = np.asarray(xy, dtype=np.float64)
        col = np.floor((p[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((p[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return np.stack([row, col], axis=-1)

    def cell_to_world(self, rc: ArrayLike) -> NDArray[np.float64]:
        """(…, 2) ``(row, col)`` → (…, 2) world coordinates of the cell centres."""
        c = np.asarray(rc, dtype=np.float64)
        x = self.origin[0] + (c[..., 1] + 0.5) * self.resolution
        y = self.origin[1] + (c[..., 0] + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def in_bounds(self, rc: ArrayLike) -> NDArray[np.bool_]:
        c = np.asarray(rc)
        return (c[..., 0] >= 0) & (c[..., 0] < self.shape[0]) & (c[..., 1] >= 0) & (c[..., 1] < self.shape[1])

    def is_blocked(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether world points fall in a blocked cell (outside the map counts as blocked)."""
        rc = self.world_to_cell(xy)
        inside = self.in_bounds(rc)
        out = np.ones(rc.shape[:-1], dtype=bool)
        out[inside] = self.blocked[rc[inside][:, 0], rc[inside][:, 1]]
        return out

    def clearance(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Distance (m) from world points to the nearest blocked cell, 0 outside the map."""
        rc = self.world_to_cell(xy)
        inside = self.in_bounds(rc)
        out = np.zeros(rc.shape[:-1], dtype=np.float64)
        out[inside] = self.distance[rc[inside][:, 0], rc[inside][:, 1]]
        return out

    def sample_free_poses(self, rng: np.random.Generator, n: int, clearance: float = 0.0) -> NDArray[np.float64]:
        """``n`` poses uniform over free cells whose centre is at least ``clearance`` m from any
        blocked cell, uniform within the cell and in heading."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        rows, cols = self._free_cells(float(clearance))
        if rows.size == 0:
            raise ValueError(f"map {self.name!r} has no free cell with clearance >= {clearance} m")
        pick = rng.integers(0, rows.size, size=n)
        jitter = rng.random((n, 2))
        poses = np.empty((n, 3))
        poses[:, 0] = self.origin[0] + (cols[pick] + jitter[:, 0]) * self.resolution
        poses[:, 1] = self.origin[1] + (rows[pick] + jitter[:, 1]) * self.resolution
        poses[:, 2] = rng.uniform(-np.pi, np.pi, size=n)
        return poses

    def _free_cells(self, clearance: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(rows, cols) of the free cells with at least ``clearance``, found once per clearance
        (recovery samples free poses often; a scan of the whole grid each time is wasted)."""
        cache = self.__dict__.setdefault("_free_cells_cache", {})
        if clearance not in cache:
            rows, cols = np.nonzero(self.free & (self.distance >= clearance))
            cache[clearance] = (_readonly(rows), _readonly(cols))
        return cache[clearance]

    # ------------------------------------------------------------------ I/O
    @classmethod
    def from_yaml(cls, path: str | Path) -> OccupancyGrid:
        """Read a ``map_server`` YAML and its image. Errors name the file and the field."""
        return load_map(path)

    def to_yaml(self, path: str | Path, mode: str = "trinary") -> Path:
        """Write ``<path>`` (YAML) and a PGM beside it. Returns the YAML path."""
        return save_map(self, path, mode=mode)


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a.flags.writeable = False
    return a


# ---------------------------------------------------------------------- reading
_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


def load_map(path: str | Path) -> OccupancyGrid:
    """Read a ROS ``map_server`` map (YAML + PGM/PNG)."""
    yaml_path = Path(path)
    meta = read_yaml(yaml_path, MapFileError, "map YAML file")
    if not isinstance(meta, dict):
        raise MapFileError(f"{yaml_path}: expected a mapping with fields {', '.join(_REQUIRED)}")
    missing = [k for k in _REQUIRED if k not in meta]
    if missing:
        raise MapFileError(f"{yaml_path}: missing field(s) {', '.join(missing)}")

    def number(key: str) -> float:
        value = meta[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise MapFileError(f"{yaml_path}: field '{key}' must be a finite number, got {value!r}")
        return float(value)

    resolution = number("resolution")
    if resolution <= 0:
        raise MapFileError(f"{yaml_path}: field 'resolution' must be positive, got {resolution}")
    occupied_thresh, free_thresh = number("occupied_thresh"), number("free_thresh")
    for key, value in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if not 0.0 <= value <= 1.0:
            raise MapFileError(f"{yaml_path}: field '{key}' must be in [0, 1], got {value}")
    if free_thresh >= occupied_thresh:
        raise MapFileError(
            f"{yaml_path}: field 'free_thresh' ({free_thresh}) must be below 'occupied_thresh' ({occupied_thresh})"
        )
    negate = meta["negate"]
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapFileError(f"{yaml_path}: field 'negate' must be 0 or 1, got {negate!r}")
    origin = meta["origin"]
    if (
        not isinstance(origin, (list, tuple))
        or len(origin) != 3
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in origin)
    ):
        raise MapFileError(f"{yaml_path}: field 'origin' must be a list [x, y, yaw] of numbers, got {origin!r}")
    if abs(float(origin[2])) > 1e-9:
        raise MapFileError(
            f"{yaml_path}: field 'origin' has yaw {origin[2]}; rotated maps are not supported (yaw must be 0)"
        )
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise MapFileError(f"{yaml_path}: field 'mode' must be one of {', '.join(MODES)}, got {mode!r}")
    image_name = meta["image"]
    if not isinstance(image_name, str) or not image_name:
        raise MapFileError(f"{yaml_path}: field 'image' must be a file name, got {image_name!r}")
    image_path = (yaml_path.parent / image_name) if not Path(image_name).is_absolute() else Path(image_name)
    if not image_path.is_file():
        raise MapFileError(f"{yaml_path}: field 'image' names {image_path}, which does not exist")
    image = cv2.imread(str(image_path), cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise MapFileError(f"{yaml_path}: field 'image': {image_path} is not a readable PGM/PNG image")
    if image.dtype != np.uint8:
        raise MapFileError(f"{yaml_path}: field 'image': {image_path} must be 8-bit, got {image.dtype}")

    data = pixels_to_occupancy(
        image, mode=mode, negate=bool(negate), occupied_thresh=occupied_thresh, free_thresh=free_thresh
    )
    return OccupancyGrid(
        data=np.flipud(data),
        resolution=resolution,
        origin=(float(origin[0]), float(origin[1])),
        occupied_thresh=occupied_thresh,
        free_thresh=free_thresh,
        name=yaml_path.stem,
        source=str(yaml_path),
    )


def pixels_to_occupancy(
    image: NDArray[np.uint8], mode: str, negate: bool, occupied_thresh: float, free_thresh: float
) -> NDArray[np.int8]:
    """Image rows top-first → occupancy values (same row order), with ROS 2 ``map_io`` semantics."""
    alpha = None
    if image.ndim == 3:
        if image.shape[2] == 4:
            alpha = image[:, :, 3]
        grey = image[:, :, :3].astype(np.float64).mean(axis=2)
    else:
        grey = image.astype(np.float64)
    if mode == "raw":
        raw = grey.round().astype(np.int64)
        return np.where(raw > 100, UNKNOWN, raw).astype(np.int8)
    p = grey / 255.0 if negate else (255.0 - grey) / 255.0
    out = np.full(p.shape, UNKNOWN, dtype=np.int8)
    out[p > occupied_thresh] = OCCUPIED
    out[p < free_thresh] = FREE
    if mode == "trinary" and image.ndim == 2:
        # map_saver writes unknown as 205 whatever free_thresh it records; with the common
        # free_thresh 0.25 strict thresholding reads those cells as free (nav2 PR #5278).
        out[image == TRINARY_UNKNOWN_PIXEL] = UNKNOWN
    if mode == "scale":
        between = (p >= free_thresh) & (p <= occupied_thresh)
        graded = 1.0 + 98.0 * (p - free_thresh) / (occupied_thresh - free_thresh)
        out[between] = np.round(graded[between]).astype(np.int8)
        if alpha is not None:
            out[alpha < 255] = UNKNOWN
    return out


# ---------------------------------------------------------------------- writing
def save_map(grid: OccupancyGrid, path: str | Path, mode: str = "trinary") -> Path:
    """Write ``grid`` as ``map_server`` files: ``path`` (YAML) and ``path`` with ``.pgm``.

    ``trinary`` writes free as 254, occupied as 0 and unknown as 205 (``map_saver``'s values) with
    the fixed thresholds 0.65 / 0.196 that read them back correctly; ``scale`` keeps graded values
    too, each written as a pixel that reads back to exactly that value.
    """
    if mode not in ("trinary", "scale"):
        raise ValueError(f"mode must be 'trinary' or 'scale' for saving, got {mode!r}")
    yaml_path = Path(path)
    image_path = yaml_path.with_suffix(".pgm")
    image = np.full(grid.shape, TRINARY_UNKNOWN_PIXEL, dtype=np.uint8)
    if mode == "trinary":
        occupied_thresh, free_thresh = 0.65, 0.196
        image[grid.free] = 254
        image[grid.occupied] = 0
    else:
        occupied_thresh, free_thresh = grid.occupied_thresh, grid.free_thresh
        pixel_values = np.arange(256, dtype=np.uint8)
        read_back = pixels_to_occupancy(pixel_values[None, :], "scale", False, occupied_thresh, free_thresh)[0]
        for value in np.unique(grid.data):
            if value == UNKNOWN:
                continue
            matches = np.nonzero(read_back == value)[0]
            if matches.size == 0:
                raise ValueError(f"map {grid.name!r}: occupancy value {value} has no scale-mode pixel")
            image[grid.data == value] = matches[matches.size // 2]
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(image_path), np.flipud(image)):
        raise OSError(f"{image_path}: could not write the map image")
    meta = {
        "image": image_path.name,
        "mode": mode,
        "resolution": grid.resolution,
        "origin": [grid.origin[0], grid.origin[1], 0.0],
        "negate": 0,
        "occupied_thresh": occupied_thresh,
        "free_thresh": free_thresh,
    }
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return yaml_path
