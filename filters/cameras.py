"""The robot's calibrated model of one environmental camera (what the filter's camera updates use).

A :class:`CalibratedCamera` is built from what the robot itself measured: a Tsai calibration from
(floor point, marker pixel) pairs it collected while tracking its pose, the map it knows, and the
joint detection model it fitted (σx, σy, P_D). It never sees the camera's true parameters.

The marker plane. The robot pairs a marker pixel with its own (x, y); the marker sits ``h`` metres
above the floor, so the calibration points lie on the plane z = h, not on the floor. Tsai's
coplanar method needs z = 0, so the robot calibrates in a frame whose origin is raised to the
marker plane: a world point ``w`` has plane-frame coordinates ``w' = w − h·e_z``, and the method
returns ``c = R·w' + T'``. Substituting, ``c = R·w + (T' − h·R·e_z)``, i.e. the floor-frame camera
has the same R and ``T = T' − h·R[:, 2]`` (:func:`floor_frame_camera`). The stored calibration is
the plane-frame one (what Tsai's method produced, comparable with its reprojection errors); the
floor-frame camera is derived from it and the marker height on load.

Implements :class:`filters.mcl.camera_interface.CameraModel`:

* ``pixel_to_world``: back-projection of a marker pixel onto the plane z = h (undistorting with
  the calibrated κ1) — the robot position the detection implies;
* ``world_to_pixel``: projection of the robot's marker at (x, y, h);
* ``sees``: the marker would fall inside the image *and* the camera has line of sight to it on the
  map. The second part is the calibrated visible region at marker height
  (:func:`filters.visibility.visible_floor_mask`), computed once at construction and read-only.

Persistence: one small JSON per camera (:meth:`CalibratedCamera.save` / :meth:`CalibratedCamera.load`)
holding the calibration, σ, P_D, the false-detection rate ε (when fitted), the marker height, the
number of pairs, the errors measured and the provenance (seed, date, scenario) — the map is not
stored; the loader is handed it — and a checksum of all that (:func:`filters.cache.with_json_checksum`),
which loading verifies, so an edited or damaged file is refused by name instead of silently
changing the robot's cameras.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.cache import read_json_entry, write_json_entry
from filters.calibration.tsai import TsaiCalibration
from filters.camera_model import TsaiCamera
from filters.json_values import strict_json
from filters.maps import OccupancyGrid
from filters.visibility import visible_floor_mask

#: Written into every saved file so that a loader can refuse something else.
FILE_FORMAT = "coopmcl.calibrated_camera"
FILE_VERSION = 1


def floor_frame_camera(plane_camera: TsaiCamera, plane_height: float) -> TsaiCamera:
    """The floor-frame camera (``c = R·w + T``) of a camera calibrated on the plane z = ``plane_height``.

    The plane-frame camera maps ``w' = w − h·e_z`` by ``c = R·w' + T'``; hence ``T = T' − h·R·e_z``
    (the rotation is unchanged). ``plane_height = 0`` returns an equal camera.
    """
    h = float(plane_height)
    if not math.isfinite(h):
        raise ValueError(f"plane height must be finite, got {plane_height!r}")
    r = plane_camera.rotation
    return TsaiCamera(plane_camera.intrinsics, r, plane_camera.translation - h * r[:, 2])


@numba.njit(cache=True)
def _marker_view_kernel(
    xy: NDArray[np.float64],
    region: NDArray[np.bool_],
    grid_frame: NDArray[np.float64],
    camera: NDArray[np.float64],
    foreground: NDArray[np.bool_],
    seen: NDArray[np.bool_],
    occluded: NDArray[np.bool_],
    stop_at_first: bool = False,
) -> int:
    """:meth:`CalibratedCamera.sees` and, for the positions it sees, whether the marker's pixel
    (rounded to the nearest pixel centre) is set in ``foreground`` — one pass, no temporaries.

    ``grid_frame``: origin x, origin y, resolution; ``camera``: R (9, row-major), T (3), marker
    height, f, κ1, sx, dpx, dpy, cx, cy, width, height. The projection is
    :meth:`TsaiCamera.project`'s (the same formulas, Newton's method on the distortion cubic
    run per point to 1e-12 mm, the same no-root rule), so pixels agree with it to ~1e-12 px;
    only the comparisons against the image edges and the rounding to a pixel use them.
    ``foreground`` of shape (0, 0) means no occlusion information (``occluded`` stays False).
    Returns how many positions are seen; ``stop_at_first``: stop at the first one seen (the
    entries after it are left unset), for :meth:`CalibratedCamera.sees_any`.
    """
    n_seen = 0
    ox, oy, res = grid_frame[0], grid_frame[1], grid_frame[2]
    rows, cols = region.shape
    h = camera[12]
    f, kappa1, sx, dpx, dpy, cx, cy = camera[13], camera[14], camera[15], camera[16], camera[17], camera[18], camera[19]
    width, height = camera[20], camera[21]
    fg_rows, fg_cols = foreground.shape
    for n in range(xy.shape[0]):
        seen[n] = False
        occluded[n] = False
        x, y = xy[n, 0], xy[n, 1]
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        col = math.floor((x - ox) / res)
        row = math.floor((y - oy) / res)
        if not (0 <= row < rows and 0 <= col < cols) or not region[int(row), int(col)]:
            continue
        xc = camera[0] * x + camera[1] * y + camera[2] * h + camera[9]
        yc = camera[3] * x + camera[4] * y + camera[5] * h + camera[10]
        zc = camera[6] * x + camera[7] * y + camera[8] * h + camera[11]
        if not zc > 1e-9:
            continue
        xu = f * xc / zc
        yu = f * yc / zc
        ru = math.sqrt(xu * xu + yu * yu)
        rd = ru
        for _ in range(20):
            step = (kappa1 * rd * rd * rd + rd - ru) / (3.0 * kappa1 * rd * rd + 1.0)
            rd = rd - step
            if abs(step) < 1e-12:
                break
        if not (math.isfinite(rd) and rd >= 0.0) or abs(kappa1 * rd * rd * rd + rd - ru) > 1e-9 * max(ru, 1.0):
            continue
        scale = rd / ru if ru > 0.0 else 1.0
        u = sx * (xu * scale) / dpx + cx
        v = (yu * scale) / dpy + cy
        if not (-0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5):
            continue
        seen[n] = True
        n_seen += 1
        if stop_at_first:
            return n_seen
        pu = round(u)  # np.rint: halves to even, as marker_occluded rounds
        pv = round(v)
        if 0 <= pv < fg_rows and 0 <= pu < fg_cols:
            occluded[n] = foreground[int(pv), int(pu)]
    return n_seen


def _checked_false_detection_rate(camera_id: str, rate: float | None) -> float | None:
    """``rate`` as a float in [0, 1], or None (not fitted); a ``ValueError`` naming the camera otherwise."""
    if rate is None:
        return None
    value = float(rate)
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(
            f"calibrated camera {camera_id!r}: false_detection_rate must be None or in [0, 1], got {rate!r}"
        )
    return value


class CalibratedCamera:
    """The robot's model of one camera (a :class:`~filters.mcl.camera_interface.CameraModel`).

    Args:
        camera_id: the camera's id, as in the detections it sends.
        calibration: Tsai's result in the marker-plane frame (points (x, y, 0) = floor (x, y) at
            the marker height), see the module docstring.
        grid: the robot's map, for the line-of-sight part of :meth:`sees`.
        marker_height: height (m) of the marker's centre above the floor = the calibration plane.
        detection_sigma: (σx, σy) in metres of the joint detection model.
        detection_probability: P_D of the detector when the marker is visible.
        false_detection_rate: ε, the share of the camera's detections that are not the robot
            (fitted with σ; None: not fitted, as in models made before it was).
        n_pairs: number of (floor point, pixel) pairs the calibration used (for the record).
        errors: figures measured along the way (reprojection RMS, floor RMS, …), for the record.
        provenance: how this model was made (seed, date, scenario, command), for the record.
        visible_region: a precomputed visible region (bool, the map's shape) — only to skip the
            computation when the caller already has it for this very calibration.
    """

    def __init__(
        self,
        camera_id: str,
        calibration: TsaiCalibration,
        grid: OccupancyGrid,
        marker_height: float,
        detection_sigma: Sequence[float],
        detection_probability: float,
        *,
        false_detection_rate: float | None = None,
        n_pairs: int | None = None,
        errors: Mapping[str, Any] | None = None,
        provenance: Mapping[str, Any] | None = None,
        visible_region: NDArray[np.bool_] | None = None,
    ) -> None:
        if not isinstance(camera_id, str) or not camera_id:
            raise ValueError(f"calibrated camera: camera_id must be a non-empty string, got {camera_id!r}")
        if not isinstance(calibration, TsaiCalibration):
            raise ValueError(f"calibrated camera {camera_id!r}: calibration must be a TsaiCalibration")
        if not isinstance(grid, OccupancyGrid):
            raise ValueError(f"calibrated camera {camera_id!r}: grid must be an OccupancyGrid")
        h = float(marker_height)
        if not (math.isfinite(h) and h >= 0.0):
            raise ValueError(f"calibrated camera {camera_id!r}: marker_height must be >= 0 m, got {marker_height!r}")
        sigma = tuple(float(s) for s in detection_sigma)
        if len(sigma) != 2 or not all(math.isfinite(s) and s > 0 for s in sigma):
            raise ValueError(
                f"calibrated camera {camera_id!r}: detection_sigma must be two positive numbers, "
                f"got {detection_sigma!r}"
            )
        p_d = float(detection_probability)
        if not (math.isfinite(p_d) and 0.0 <= p_d <= 1.0):
            raise ValueError(
                f"calibrated camera {camera_id!r}: detection_probability must be in [0, 1], "
                f"got {detection_probability!r}"
            )
        self._false_rate = _checked_false_detection_rate(camera_id, false_detection_rate)
        self._id = camera_id
        self._calibration = calibration
        self._grid = grid
        self._h = h
        self._sigma = (sigma[0], sigma[1])
        self._p_d = p_d
        self._camera = floor_frame_camera(calibration.camera, h)
        self.n_pairs = int(calibration.n_points if n_pairs is None else n_pairs)
        self.errors: dict[str, Any] = dict(errors or {})
        self.provenance: dict[str, Any] = dict(provenance or {})
        if visible_region is None:
            region = visible_floor_mask(self._camera, grid, h)
        else:
            region = np.array(visible_region, dtype=bool, copy=True)
            if region.shape != grid.shape:
                raise ValueError(
                    f"calibrated camera {camera_id!r}: visible_region has shape {region.shape}, the map {grid.shape}"
                )
        region.flags.writeable = False
        self._region = region
        cam = self._camera
        intr = cam.intrinsics
        self._grid_frame = np.array([grid.origin[0], grid.origin[1], grid.resolution], dtype=np.float64)
        self._kernel_camera = np.array(
            [
                *cam.rotation.ravel(),
                *cam.translation,
                h,
                intr.f,
                intr.kappa1,
                intr.sx,
                intr.dpx,
                intr.dpy,
                intr.cx,
                intr.cy,
                intr.width,
                intr.height,
            ],
            dtype=np.float64,
        )
        self._no_foreground = np.zeros((0, 0), dtype=bool)

    # ------------------------------------------------------------------ CameraModel
    @property
    def camera_id(self) -> str:
        return self._id

    @property
    def marker_height(self) -> float:
        return self._h

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        intr = self._camera.intrinsics
        return int(intr.width), int(intr.height)

    @property
    def detection_sigma(self) -> tuple[float, float]:
        return self._sigma

    @property
    def detection_probability(self) -> float:
        return self._p_d

    @property
    def false_detection_rate(self) -> float | None:
        """ε: the share of this camera's detections that are not the robot (None: not fitted)."""
        return self._false_rate

    def pixel_to_world(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """(…, 2) marker pixels → (…, 2) robot (x, y): the pixel's ray meets the marker plane there.
        NaN for non-finite pixels and rays that do not come down to the plane."""
        p = np.asarray(pixels, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise ValueError(f"camera {self._id!r}: pixels must have shape (..., 2), got {p.shape}")
        with np.errstate(invalid="ignore"):
            return self._camera.pixels_to_plane(p, z=self._h)

    def world_to_pixel(self, xy: ArrayLike) -> NDArray[np.float64]:
        """(…, 2) robot (x, y) → (…, 2) pixels of its marker (at the marker height); NaN behind the camera."""
        p = np.asarray(xy, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise ValueError(f"camera {self._id!r}: xy must have shape (..., 2), got {p.shape}")
        points = np.concatenate([p, np.full((*p.shape[:-1], 1), self._h)], axis=-1)
        with np.errstate(invalid="ignore"):
            return self._camera.project(points)

    def in_image(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """(…, 2) robot positions → whether the marker would project inside the image."""
        return self._camera.in_image(self.world_to_pixel(xy))

    def sees(self, xy: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(N, 2) → (N,): marker inside the image and the position's cell in the visible region."""
        return self.marker_view(xy)[0]

    def sees_any(self, xy: NDArray[np.float64]) -> bool:
        """``sees(xy).any()``, stopping at the first position seen: the filter asks it of every
        particle set before a "not seen" report."""
        p = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        scratch = np.empty(p.shape[0], dtype=bool)  # the per-position answers, unread: one array for both
        return _marker_view_kernel(p, self._region, self._grid_frame, self._kernel_camera, self._no_foreground,
                                   scratch, scratch, True) > 0

    def marker_view(
        self, xy: ArrayLike, foreground: NDArray[np.bool_] | None = None
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """(N, 2) robot positions → ((N,) :meth:`sees`, (N,) whether the marker of a seen
        position falls on a set pixel of the (height, width) ``foreground`` mask — what
        :func:`filters.mcl.detection.marker_occluded` says — False without a mask), in one
        compiled pass: the negative detection update's question for every particle."""
        p = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        seen = np.empty(p.shape[0], dtype=bool)
        occluded = np.empty(p.shape[0], dtype=bool)
        mask = self._no_foreground if foreground is None else np.ascontiguousarray(foreground, dtype=bool)
        _marker_view_kernel(p, self._region, self._grid_frame, self._kernel_camera, mask, seen, occluded)
        return seen, occluded

    # ------------------------------------------------------------------ more of the model
    @property
    def visible_region(self) -> NDArray[np.bool_]:
        """(H, W) read-only mask of the map cells where the calibrated camera would see the marker."""
        return self._region

    @property
    def visible_floor_area(self) -> float:
        """Area (m²) of :attr:`visible_region`: where a detection of this camera can put the robot."""
        return float(np.count_nonzero(self._region)) * self._grid.resolution**2

    @property
    def camera(self) -> TsaiCamera:
        """The calibrated camera in the floor frame (``c = R·w + T``, w on the map, z up)."""
        return self._camera

    @property
    def calibration(self) -> TsaiCalibration:
        """Tsai's result in the marker-plane frame (see the module docstring)."""
        return self._calibration

    @property
    def grid(self) -> OccupancyGrid:
        return self._grid

    def with_detection_model(
        self,
        detection_sigma: Sequence[float],
        detection_probability: float,
        errors: Mapping[str, Any] | None = None,
        provenance: Mapping[str, Any] | None = None,
        false_detection_rate: float | None = None,
    ) -> CalibratedCamera:
        """The same calibration with a (newly fitted) joint detection model; the visible region is
        reused. ``errors`` / ``provenance`` are merged into the current ones; the false-detection
        rate is kept unless one is given."""
        return CalibratedCamera(
            self._id,
            self._calibration,
            self._grid,
            self._h,
            detection_sigma,
            detection_probability,
            false_detection_rate=self._false_rate if false_detection_rate is None else false_detection_rate,
            n_pairs=self.n_pairs,
            errors={**self.errors, **dict(errors or {})},
            provenance={**self.provenance, **dict(provenance or {})},
            visible_region=self._region,
        )

    def __repr__(self) -> str:
        return (
            f"CalibratedCamera({self._id!r}, f={self._camera.intrinsics.f:.4g} mm, "
            f"sigma=({self._sigma[0]:.3f}, {self._sigma[1]:.3f}) m, P_D={self._p_d:.3f}, "
            f"pairs={self.n_pairs}, visible cells={int(self._region.sum())})"
        )

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-friendly data (the map and the visible region are not included; the
        false-detection rate only when it was fitted, so older files read and write unchanged)."""
        data = {
            "format": FILE_FORMAT,
            "version": FILE_VERSION,
            "camera_id": self._id,
            "marker_height": self._h,
            "calibration_frame": "marker_plane",
            "calibration": self._calibration.to_dict(),
            "detection_sigma": [self._sigma[0], self._sigma[1]],
            "detection_probability": self._p_d,
            "n_pairs": self.n_pairs,
            "errors": strict_json(self.errors),
            "provenance": strict_json(self.provenance),
        }
        if self._false_rate is not None:
            data["false_detection_rate"] = self._false_rate
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], grid: OccupancyGrid) -> CalibratedCamera:
        """Inverse of :meth:`to_dict`, on the robot's map ``grid``; a wrong or incomplete dict is a
        ``ValueError`` naming the problem."""
        if not isinstance(data, Mapping):
            raise ValueError(f"calibrated camera: expected a mapping, got {type(data).__name__}")
        if data.get("format") != FILE_FORMAT:
            raise ValueError(f"calibrated camera: 'format' must be {FILE_FORMAT!r}, got {data.get('format')!r}")
        if data.get("version") != FILE_VERSION:
            raise ValueError(f"calibrated camera: unsupported version {data.get('version')!r} (this is {FILE_VERSION})")
        if data.get("calibration_frame", "marker_plane") != "marker_plane":
            raise ValueError(f"calibrated camera: unknown calibration_frame {data.get('calibration_frame')!r}")
        try:
            camera_id = data["camera_id"]
            calibration = TsaiCalibration.from_dict(data["calibration"])
            marker_height = float(data["marker_height"])
            sigma = [float(s) for s in data["detection_sigma"]]
            p_d = float(data["detection_probability"])
            false_rate = data.get("false_detection_rate")
            false_rate = None if false_rate is None else float(false_rate)
        except KeyError as err:
            raise ValueError(f"calibrated camera: missing key {err.args[0]!r}") from None
        except (TypeError, ValueError) as err:
            raise ValueError(f"calibrated camera: bad value ({err})") from None
        n_pairs = data.get("n_pairs")
        if n_pairs is not None and (isinstance(n_pairs, bool) or not isinstance(n_pairs, int) or n_pairs < 0):
            raise ValueError(f"calibrated camera: 'n_pairs' must be an integer >= 0, got {n_pairs!r}")
        for key in ("errors", "provenance"):
            if not isinstance(data.get(key) or {}, Mapping):
                raise ValueError(f"calibrated camera: {key!r} must be a mapping, got {data.get(key)!r}")
        return cls(
            camera_id,
            calibration,
            grid,
            marker_height,
            sigma,
            p_d,
            false_detection_rate=false_rate,
            n_pairs=n_pairs,
            errors=data.get("errors") or {},
            provenance=data.get("provenance") or {},
        )

    def save(self, path: str | Path) -> Path:
        """Write the model as one small JSON file with its checksum, atomically; returns the path."""
        return write_json_entry(Path(path), self.to_dict())

    @classmethod
    def load(cls, path: str | Path, grid: OccupancyGrid, *, require_checksum: bool = False) -> CalibratedCamera:
        """Read a file written by :meth:`save`; every problem is a ``ValueError`` naming the file.

        A file whose content does not match its recorded checksum is refused (to accept a hand
        edit, delete its ``checksum`` field); one without a checksum is accepted unless
        ``require_checksum`` (the caches require one)."""
        path = Path(path)
        data, problem = read_json_entry(path, required=require_checksum)
        if data is None:
            problem = problem or "cannot read the calibrated camera (no such file)"
            if "does not match its checksum" in problem and not require_checksum:
                problem += "; to accept a hand edit, delete its 'checksum' field"
            raise ValueError(f"{path}: {problem}")
        try:
            return cls.from_dict(data, grid)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None
