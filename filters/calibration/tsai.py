"""Tsai's coplanar camera calibration (Tsai 1987), in the conventions of Willson's implementation.

Why this method: the paper's robot calibrates each wall camera itself from floor points (z = 0)
it drove over, paired with the pixels where the camera saw its marker. Tsai's coplanar method
needs only one such planar "view", known pixel constants (``ncx, nfx, dx, dy``, ``sx``) and a
guess of the image centre, and it models the one distortion term cheap wall cameras need (κ1).

Camera model (see :mod:`filters.camera_model`): ``c = R·w + T``; ``Xu = f·xc/zc``,
``Yu = f·yc/zc``; ``Xu = Xd·(1 + κ1·r²)`` with ``r² = Xd² + Yd²``; ``Xf = sx·Xd/dpx + Cx``,
``Yf = Yd/dpy + Cy``; ``R = Rz·Ry·Rx``.

The algorithm, as :func:`calibrate_coplanar` runs it:

a. pixels → distorted sensor coordinates ``(Xd, Yd)`` with the known ``Cx, Cy, sx, dpx, dpy``;
b. the radial alignment constraint ``Xd/Yd = xc/yc`` (independent of f, Tz and κ1) is linear in
   ``U = (r1/Ty, r2/Ty, Tx/Ty, r4/Ty, r5/Ty)``: solve it by least squares;
c. ``|Ty|`` from the 2×2 block ``[[U1, U2], [U4, U5]]`` (closed form, degenerate cases
   included), the sign of ``Ty`` from points far from the image centre, then ``r1 … r9`` and
   ``Tx`` (the rotation completed by orthonormality, its sign chosen so that f > 0);
d. ``f`` and ``Tz`` by linear least squares with κ1 = 0;
e. ``f``, ``Tz``, ``κ1`` refined by Levenberg–Marquardt on the pixel reprojection error;
f. optionally (``full=True``) all of ``R, T, f, κ1, Cx, Cy`` refined together;
g. outliers dropped (robust threshold on the reprojection error) and the fit repeated;
h. Willson's degeneracy — the world origin near the camera's ``yc = 0`` plane makes ``Ty ≈ 0``
   and ``U`` blow up — avoided by moving the world origin (and scale) to a well-conditioned
   place before solving and mapping the result back.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.camera_model import PixelSizes, TsaiCamera, TsaiIntrinsics, rotation_from_euler

#: The linear stage has 5 unknowns and one equation a point; the basic refinement has 8
#: unknowns (R, T, f, κ1) and two equations a point, so 5 points suffice for both.
MIN_POINTS_COPLANAR = 5
#: The full optimisation has 10 unknowns (R, T, f, κ1, Cx, Cy): 5 points would fit it exactly,
#: so at least one more is required to leave any redundancy.
MIN_POINTS_FULL = 6
#: The coplanar method separates f from Tz only through perspective foreshortening: below this
#: angle between the image plane and the floor the two are not separable (Tsai advises ≥ 30°).
MIN_TILT_DEG = 5.0
#: Automatic outlier threshold: this many robust standard deviations of the pixel residuals…
OUTLIER_SIGMAS = 4.0
#: …but never below this many pixels (so that noise-free data keeps all its points).
MIN_OUTLIER_THRESHOLD_PX = 1.0
#: Rayleigh median of the 2-D error norm in units of the per-axis σ: sqrt(2·ln 2).
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))


class CalibrationInputError(ValueError):
    """Bad calibration input. ``reason`` says what is wrong; ``rows`` (0-based) says where, so
    that a caller that read the points from a file can name its line numbers instead."""

    def __init__(self, reason: str, rows: tuple[int, ...] = ()) -> None:
        self.reason = reason
        self.rows = tuple(int(r) for r in rows)
        super().__init__(f"{reason} (rows {_format_rows(self.rows)}, 0-based)" if self.rows else reason)


class CameraConstantsLike(Protocol):
    """What the calibration needs to know in advance (a :class:`TsaiIntrinsics` qualifies; its
    f and κ1 are ignored, its cx, cy are the image centre the basic method keeps fixed)."""

    ncx: float
    nfx: float
    dx: float
    dy: float
    cx: float
    cy: float
    sx: float
    width: int
    height: int


@dataclass(frozen=True)
class CameraConstants(PixelSizes):
    """Known camera constants (Willson's ``Ncx, Nfx, dx, dy``, ``sx``, image size) and the image
    centre ``cx, cy`` (pixels, pixel centres at integers). Defaults: a 320×240 camera with
    0.01 mm square pixels, ``sx = 1`` and the centre at ((W−1)/2, (H−1)/2)."""

    ncx: float = 320.0
    nfx: float = 320.0
    dx: float = 0.01
    dy: float = 0.01
    cx: float = 159.5
    cy: float = 119.5
    sx: float = 1.0
    width: int = 320
    height: int = 240

    def __post_init__(self) -> None:
        self.intrinsics(f=1.0, kappa1=0.0)  # validates through TsaiIntrinsics

    def intrinsics(self, f: float, kappa1: float, cx: float | None = None, cy: float | None = None) -> TsaiIntrinsics:
        return _intrinsics_from(self, f, kappa1, cx, cy)


@dataclass(frozen=True, eq=False)
class TsaiCalibration:
    """The result of :func:`calibrate_coplanar`: the calibrated camera and how well it fits.

    Reprojection errors are Euclidean pixel distances per point (as Willson and OpenCV report
    them), over the points *used*: for per-axis Gaussian noise σ their RMS is about σ·√2.
    """

    camera: TsaiCamera
    mean_px: float
    rms_px: float
    max_px: float
    n_points: int
    dropped: tuple[int, ...] = ()
    full: bool = False
    outlier_threshold_px: float | None = None

    # -- Tsai's parameter names ---------------------------------------------------------
    @property
    def f(self) -> float:
        return self.camera.intrinsics.f

    @property
    def kappa1(self) -> float:
        return self.camera.intrinsics.kappa1

    @property
    def Cx(self) -> float:  # noqa: N802 (Tsai's names)
        return self.camera.intrinsics.cx

    @property
    def Cy(self) -> float:  # noqa: N802 (Tsai's names)
        return self.camera.intrinsics.cy

    @property
    def Tx(self) -> float:  # noqa: N802 (Tsai's names)
        return float(self.camera.translation[0])

    @property
    def Ty(self) -> float:  # noqa: N802 (Tsai's names)
        return float(self.camera.translation[1])

    @property
    def Tz(self) -> float:  # noqa: N802 (Tsai's names)
        return float(self.camera.translation[2])

    @property
    def Rx(self) -> float:  # noqa: N802 (Tsai's names)
        return self.camera.euler[0]

    @property
    def Ry(self) -> float:  # noqa: N802 (Tsai's names)
        return self.camera.euler[1]

    @property
    def Rz(self) -> float:  # noqa: N802 (Tsai's names)
        return self.camera.euler[2]

    @property
    def n_used(self) -> int:
        return self.n_points - len(self.dropped)

    @property
    def n_dropped(self) -> int:
        return len(self.dropped)

    # -- serialisation --------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain floats, ints, bools and lists only (JSON and YAML friendly)."""
        intr = self.camera.intrinsics
        return {
            "f": self.f,
            "kappa1": self.kappa1,
            "Tx": self.Tx,
            "Ty": self.Ty,
            "Tz": self.Tz,
            "Rx": self.Rx,
            "Ry": self.Ry,
            "Rz": self.Rz,
            "Cx": self.Cx,
            "Cy": self.Cy,
            "sx": intr.sx,
            "ncx": intr.ncx,
            "nfx": intr.nfx,
            "dx": intr.dx,
            "dy": intr.dy,
            "width": intr.width,
            "height": intr.height,
            "mean_px": self.mean_px,
            "rms_px": self.rms_px,
            "max_px": self.max_px,
            "n_points": self.n_points,
            "dropped": list(self.dropped),
            "full": self.full,
            "outlier_threshold_px": self.outlier_threshold_px,
            # The matrix too: Euler angles lose the Rx/Rz split near Ry = ±90° (gimbal lock).
            "rotation": self.camera.rotation.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TsaiCalibration:
        """Inverse of :meth:`to_dict` (``rotation`` optional: without it R comes from Rx, Ry,
        Rz); a missing or non-numeric key is a ``ValueError``."""
        try:
            intr = TsaiIntrinsics(
                f=float(data["f"]),
                kappa1=float(data["kappa1"]),
                cx=float(data["Cx"]),
                cy=float(data["Cy"]),
                sx=float(data["sx"]),
                ncx=float(data["ncx"]),
                nfx=float(data["nfx"]),
                dx=float(data["dx"]),
                dy=float(data["dy"]),
                width=int(data["width"]),
                height=int(data["height"]),
            )
            translation = np.array([float(data[k]) for k in ("Tx", "Ty", "Tz")])
            if data.get("rotation") is not None:
                rotation = np.array(data["rotation"], dtype=np.float64).reshape(3, 3)
            else:
                rotation = rotation_from_euler(*(float(data[k]) for k in ("Rx", "Ry", "Rz")))
            camera = TsaiCamera(intr, rotation, translation)
            threshold = data.get("outlier_threshold_px")
            return cls(
                camera=camera,
                mean_px=float(data["mean_px"]),
                rms_px=float(data["rms_px"]),
                max_px=float(data["max_px"]),
                n_points=int(data["n_points"]),
                dropped=tuple(int(i) for i in data.get("dropped", ())),
                full=bool(data.get("full", False)),
                outlier_threshold_px=None if threshold is None else float(threshold),
            )
        except KeyError as err:
            raise ValueError(f"Tsai calibration: missing key {err.args[0]!r}") from None
        except (TypeError, ValueError) as err:
            raise ValueError(f"Tsai calibration: bad value ({err})") from None


# ======================================================================================
# The calibration
# ======================================================================================
def calibrate_coplanar(
    world: ArrayLike,
    pixels: ArrayLike,
    constants: CameraConstantsLike,
    full: bool = False,
    reject_outliers: bool = True,
    outlier_threshold_px: float | None = None,
    max_outlier_fraction: float = 0.2,
    max_rounds: int = 10,
) -> TsaiCalibration:
    """Calibrate a camera from coplanar world points (z = 0) and their pixels (Tsai 1987).

    ``world`` is (N, 2) or (N, 3) with z = 0 (any unit; T comes out in it), ``pixels`` (N, 2)
    in the frame buffer (pixel centres at integers). ``constants`` gives ``ncx, nfx, dx, dy, sx``,
    the image size and the image centre ``cx, cy`` (kept fixed unless ``full``).

    Steps (a)–(e) of the module docstring always run; ``full=True`` adds (f). With
    ``reject_outliers`` the fit is repeated on the points whose reprojection error is at most
    ``outlier_threshold_px`` (default: ``max(4·σ̂, 1 px)`` with σ̂ a robust per-axis noise
    estimate from the median residual) until the set of inliers stops changing, at most
    ``max_rounds`` fits. A dropped point may come back when a later fit explains it. If more
    than ``max_outlier_fraction`` of the points would be dropped, the model itself does not fit
    (typically a wrong image centre or wrong pixel constants): that is an error, not a result
    with a flattering RMS over the few points left.

    Raises :class:`CalibrationInputError` (a ``ValueError``) on: mismatched shapes, NaN/inf
    values (naming the rows), z ≠ 0, too few points, collinear points, a floor that passes
    through the camera or is nearly parallel to the image plane, and outlier rejection that
    would leave too few points.
    """
    world_xy, image = _validated_points(world, pixels)
    template = _intrinsics_from(constants, f=1.0, kappa1=0.0)
    min_points = MIN_POINTS_FULL if full else MIN_POINTS_COPLANAR
    if len(world_xy) < min_points:
        method = "the full optimisation" if full else "Tsai's coplanar method"
        raise CalibrationInputError(
            f"{method} needs at least {min_points} points, got {len(world_xy)}"
            + ("" if full else " (5 unknowns in the linear stage: r1/Ty, r2/Ty, Tx/Ty, r4/Ty, r5/Ty)")
        )
    _check_not_collinear(world_xy, image)

    inliers = np.ones(len(world_xy), dtype=bool)
    threshold: float | None = None
    for _ in range(max(1, max_rounds)):
        camera = _fit(world_xy[inliers], image[inliers], template, full)
        errors = _reprojection_errors(camera, world_xy, image)
        if not reject_outliers:
            break
        threshold = (
            outlier_threshold_px
            if outlier_threshold_px is not None
            else _robust_threshold(camera, world_xy[inliers], image[inliers])
        )
        new_inliers = errors <= threshold
        _check_inliers(new_inliers, threshold, max_outlier_fraction, min_points)
        if np.array_equal(new_inliers, inliers):
            break
        inliers = new_inliers
    else:
        # The inlier set still changed on the last round: fit once more on the final set.
        camera = _fit(world_xy[inliers], image[inliers], template, full)
        errors = _reprojection_errors(camera, world_xy, image)

    used = errors[inliers]
    return TsaiCalibration(
        camera=camera,
        mean_px=float(np.mean(used)),
        rms_px=float(np.sqrt(np.mean(used**2))),
        max_px=float(np.max(used)),
        n_points=len(world_xy),
        dropped=tuple(int(i) for i in np.flatnonzero(~inliers)),
        full=full,
        outlier_threshold_px=threshold,
    )


def _check_inliers(inliers: NDArray[np.bool_], threshold: float, max_outlier_fraction: float, min_points: int) -> None:
    """Refuse an outlier rejection that drops too many points: the model itself does not fit."""
    n, n_out = len(inliers), int(np.sum(~inliers))
    if n_out > max_outlier_fraction * n:
        raise CalibrationInputError(
            f"{n_out} of {n} points have reprojection errors above {threshold:.3g} px, more than "
            f"the {max_outlier_fraction:.0%} allowed as outliers: the points do not fit this camera model "
            "(wrong image centre or pixel constants? try the full optimisation)"
        )
    if n - n_out < min_points:
        raise CalibrationInputError(
            f"outlier rejection (threshold {threshold:.3g} px) leaves {n - n_out} of "
            f"{n} points, fewer than the {min_points} needed; the points do not fit one camera"
        )


def reprojection_errors(camera: TsaiCamera, world: ArrayLike, pixels: ArrayLike) -> NDArray[np.float64]:
    """Per-point Euclidean distance (pixels) between observed and projected pixels."""
    world_xy, image = _validated_points(world, pixels)
    return _reprojection_errors(camera, world_xy, image)


# ======================================================================================
# Steps
# ======================================================================================
def _fit(world_xy: NDArray[np.float64], image: NDArray[np.float64], template: TsaiIntrinsics, full: bool) -> TsaiCamera:
    """Steps (a)–(f) on one set of points; returns the camera in the caller's world frame."""
    # (h) Work in a world frame whose origin is where Ty cannot vanish and whose unit is the
    #     points' spread: w_n = (w − origin)/scale. Camera coordinates scale by 1/scale, which
    #     leaves every projection unchanged, so f, κ1, R are the same in both frames.
    xd, yd = template.pixels_to_distorted(image)  # (a)
    origin = _well_conditioned_origin(world_xy, yd)
    scale = float(np.sqrt(np.mean(np.sum((world_xy - world_xy.mean(axis=0)) ** 2, axis=1))))
    world_n = (world_xy - origin) / scale

    u = _solve_radial_alignment(world_n, xd, yd)  # (b)
    rotation, tx, ty = _rotation_and_txy(u, world_n, xd, yd)  # (c)
    f, tz, rotation = _approximate_f_and_tz(rotation, tx, ty, world_n, xd, yd)  # (d)
    _check_tilt(rotation)

    # params: rotation increment ω (3), Tx, Ty, Tz, f, κ1, Cx, Cy — about the linear R.
    params = np.array([0.0, 0.0, 0.0, tx, ty, tz, f, 0.0, template.cx, template.cy])
    typical = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, f, 1.0 / _max_r2(xd, yd), 1.0, 1.0])

    def residuals_for(free: NDArray[np.int_]) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
        def residuals(batch: NDArray[np.float64]) -> NDArray[np.float64]:
            full_batch = np.repeat(params[None, :], len(batch), axis=0)
            full_batch[:, free] = batch
            return (_project(full_batch, rotation, world_n, template) - image).reshape(len(batch), -1)

        return residuals

    free = np.array([5, 6, 7])  # (e) Tz, f, κ1
    params[free] = _levenberg_marquardt(residuals_for(free), params[free], typical[free])
    if full:  # (f) everything but the known constants
        free = np.arange(10)
        params[free] = _levenberg_marquardt(residuals_for(free), params[free], typical[free])

    rotation = _rodrigues(params[None, :3])[0] @ rotation
    if params[6] <= 0:
        raise CalibrationInputError("degenerate geometry: the refinement drove f to a non-positive value")
    intrinsics = _replace_intrinsics(template, f=params[6], kappa1=params[7], cx=params[8], cy=params[9])
    # Back to the caller's frame: c = scale·(R·w_n + T_n) = R·w + (scale·T_n − R·origin).
    origin3 = np.array([origin[0], origin[1], 0.0])
    translation = scale * params[3:6] - rotation @ origin3
    return TsaiCamera(intrinsics, rotation, translation)


def _well_conditioned_origin(world_xy: NDArray[np.float64], yd: NDArray[np.float64]) -> NDArray[np.float64]:
    """(h) A world origin with |Ty| well away from 0: the mean of the points imaged farthest
    from the image's horizontal centre line on one side. yc is linear in the world point, so
    the origin's yc (its Ty) is the mean of those points' yc, all of one sign and large."""
    k = max(1, len(yd) // 5)
    order = np.argsort(yd)
    low, high = order[:k], order[-k:]
    group = high if abs(yd[high].mean()) >= abs(yd[low].mean()) else low
    return world_xy[group].mean(axis=0)


def _solve_radial_alignment(
    world_n: NDArray[np.float64], xd: NDArray[np.float64], yd: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(b) ``Xd·(r4·xw + r5·yw + Ty) = Yd·(r1·xw + r2·yw + Tx)``, divided by Ty:
    ``[Yd·xw, Yd·yw, Yd, −Xd·xw, −Xd·yw]·U = Xd``. Columns are normalised before the solve so
    that the rank test does not depend on units."""
    xw, yw = world_n[:, 0], world_n[:, 1]
    design = np.stack([yd * xw, yd * yw, yd, -xd * xw, -xd * yw], axis=1)
    norms = np.linalg.norm(design, axis=0)
    if np.any(norms == 0):
        raise CalibrationInputError("degenerate geometry: the radial alignment equations have an all-zero column")
    singular = np.linalg.svd(design / norms, compute_uv=False)
    if singular[-1] < 1e-9 * singular[0]:
        raise CalibrationInputError(
            "degenerate geometry: the radial alignment equations are rank deficient "
            "(points collinear, or the floor plane passes through the camera)"
        )
    solution, *_ = np.linalg.lstsq(design / norms, xd, rcond=None)
    return solution / norms


def _rotation_and_txy(
    u: NDArray[np.float64], world_n: NDArray[np.float64], xd: NDArray[np.float64], yd: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float, float]:
    """(c) |Ty|, its sign, then R and Tx.

    With C = [[U1, U2], [U4, U5]] = [[r1, r2], [r4, r5]]/Ty, Sr = ΣC² and D = det C, Tsai gives
    ``Ty² = (Sr − √(Sr² − 4D²)) / (2D²)``, and when a row or column of C is zero,
    ``Ty² = 1/(sum of squares of the other two)``. The rationalised form
    ``Ty² = 2/(Sr + √(Sr² − 4D²))`` equals the first and reduces to the second (D = 0), with no
    0/0 as D → 0, so one expression covers every case.
    """
    u1, u2, u3, u4, u5 = u
    sr = u1 * u1 + u2 * u2 + u4 * u4 + u5 * u5
    det = u1 * u5 - u4 * u2
    ty = math.sqrt(2.0 / (sr + math.sqrt(max(sr * sr - 4.0 * det * det, 0.0))))

    # Sign of Ty: with the right sign, (xc, yc) computed from it points the same way as
    # (Xd, Yd) for every point. Tsai tests one point far from the image centre; summing
    # Xd·xc + Yd·yc over all points is the same test weighted towards the far points and not
    # at the mercy of a single bad one.
    xw, yw = world_n[:, 0], world_n[:, 1]
    xc = (u1 * xw + u2 * yw + u3) * ty
    yc = (u4 * xw + u5 * yw + 1.0) * ty
    if np.sum(xd * xc + yd * yc) < 0:
        ty = -ty
    r1, r2, tx, r4, r5 = u1 * ty, u2 * ty, u3 * ty, u4 * ty, u5 * ty

    # Complete the rotation: unit rows give |r3|, |r6|; orthogonal rows give the sign of r3·r6;
    # the third row is the cross product. The overall sign of (r3, r6) is fixed in step (d).
    r3 = math.sqrt(max(1.0 - r1 * r1 - r2 * r2, 0.0))
    r6 = -math.copysign(1.0, r1 * r4 + r2 * r5) * math.sqrt(max(1.0 - r4 * r4 - r5 * r5, 0.0))
    row1, row2 = np.array([r1, r2, r3]), np.array([r4, r5, r6])
    rotation = _nearest_rotation(np.stack([row1, row2, np.cross(row1, row2)]))
    return rotation, float(tx), float(ty)


def _approximate_f_and_tz(
    rotation: NDArray[np.float64],
    tx: float,
    ty: float,
    world_n: NDArray[np.float64],
    xd: NDArray[np.float64],
    yd: NDArray[np.float64],
) -> tuple[float, float, NDArray[np.float64]]:
    """(d) With κ1 = 0, ``Yd·(r7·xw + r8·yw + Tz) = f·yc`` and likewise for x (sx is known, so
    both rows are usable): linear in (f, Tz). If f < 0 the rotation's sign was wrong: flip
    r3, r6, r7, r8 (R → D·R·D, D = diag(1, 1, −1)), which negates f and Tz."""
    w_xy = np.stack([world_n[:, 0], world_n[:, 1], np.zeros(len(world_n))], axis=1)
    cam = w_xy @ rotation.T
    xc, yc, depth_part = cam[:, 0] + tx, cam[:, 1] + ty, cam[:, 2]
    design = np.concatenate([np.stack([xc, -xd], axis=1), np.stack([yc, -yd], axis=1)])
    rhs = np.concatenate([xd * depth_part, yd * depth_part])
    (f, tz), *_ = np.linalg.lstsq(design, rhs, rcond=None)
    if f < 0:
        flip = np.diag([1.0, 1.0, -1.0])
        rotation, f, tz = flip @ rotation @ flip, -f, -tz
    return float(f), float(tz), rotation


def _check_tilt(rotation: NDArray[np.float64]) -> None:
    """The angle between the image plane and the floor is the angle between the optical axis
    (row 3 of R in world coordinates) and the floor's normal."""
    tilt = math.degrees(math.acos(min(1.0, abs(float(rotation[2, 2])))))
    if tilt < MIN_TILT_DEG:
        raise CalibrationInputError(
            f"degenerate geometry: the floor is within {tilt:.1f}° of parallel to the image plane "
            f"(need ≥ {MIN_TILT_DEG:g}°, ideally ≥ 30°), so f and Tz cannot be separated by the coplanar method"
        )


def _robust_threshold(camera: TsaiCamera, world_xy: NDArray[np.float64], image: NDArray[np.float64]) -> float:
    """(g) ``max(OUTLIER_SIGMAS·σ̂, MIN_OUTLIER_THRESHOLD_PX)``, σ̂ = median error / √(2 ln 2)
    (the median of a Rayleigh-distributed 2-D error is σ·√(2 ln 2))."""
    sigma = float(np.median(_reprojection_errors(camera, world_xy, image))) / _RAYLEIGH_MEDIAN
    return max(OUTLIER_SIGMAS * sigma, MIN_OUTLIER_THRESHOLD_PX)


# ======================================================================================
# Numerics
# ======================================================================================
def _project(
    params: NDArray[np.float64],
    base_rotation: NDArray[np.float64],
    world_n: NDArray[np.float64],
    template: TsaiIntrinsics,
) -> NDArray[np.float64]:
    """The camera model for a batch of parameter vectors (B, 10) → pixels (B, N, 2); NaN where
    a point is behind the camera or the distortion has no solution. Same maths as
    :meth:`TsaiCamera.project`, vectorised over B for the finite-difference Jacobian."""
    rotation = _rodrigues(params[:, :3]) @ base_rotation  # (B, 3, 3)
    cam = np.einsum("bij,nj->bni", rotation[:, :, :2], world_n) + params[:, None, 3:6]
    f, kappa, cx, cy = (params[:, i, None] for i in (6, 7, 8, 9))
    with np.errstate(divide="ignore", invalid="ignore"):
        zc = np.where(cam[..., 2] > 0, cam[..., 2], np.nan)
        xu, yu = f * cam[..., 0] / zc, f * cam[..., 1] / zc
    # Undistorted → distorted: Xd = s·Xu with κ1·ru²·s³ + s − 1 = 0 (the model's cubic in the
    # radius, written for the scale s so that ru = 0 needs no special case). Newton from s = 1.
    a = kappa * (xu * xu + yu * yu)
    s = np.ones_like(a)
    for _ in range(50):
        step = (a * s**3 + s - 1.0) / (3.0 * a * s * s + 1.0)
        s = s - step
        if not np.any(np.abs(step) > 1e-15):
            break
    s = np.where((s > 0) & (np.abs(a * s**3 + s - 1.0) < 1e-9), s, np.nan)
    xf = template.sx * s * xu / template.dpx + cx
    yf = s * yu / template.dpy + cy
    return np.stack([xf, yf], axis=-1)


def _levenberg_marquardt(
    residuals: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    x0: NDArray[np.float64],
    typical: NDArray[np.float64],
    max_iterations: int = 200,
) -> NDArray[np.float64]:
    """Minimise ``‖r(x)‖²``. ``residuals`` maps a batch (B, P) to (B, M). The Jacobian is by
    central differences (steps 1e-6·typical, one batched call); the damping is Marquardt's
    ``λ·diag(JᵀJ)``, so the iteration does not care about the parameters' units."""
    x = np.array(x0, dtype=np.float64)
    r = residuals(x[None])[0]
    cost = float(r @ r)
    if not math.isfinite(cost):
        raise CalibrationInputError("degenerate geometry: the initial estimate puts points behind the camera")
    steps = 1e-6 * typical
    lam = 1e-3
    for _ in range(max_iterations):
        probes = np.concatenate([x + np.diag(steps), x - np.diag(steps)])
        r_probes = residuals(probes)
        jac = ((r_probes[: len(x)] - r_probes[len(x) :]) / (2.0 * steps[:, None])).T  # (M, P)
        if not np.all(np.isfinite(jac)):
            break  # at the edge of the model's domain: keep the last good estimate
        normal = jac.T @ jac
        gradient = jac.T @ r
        damping = np.diag(np.diag(normal) + 1e-300)
        improved = False
        for _ in range(30):
            try:
                delta = np.linalg.solve(normal + lam * damping, -gradient)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            r_new = residuals((x + delta)[None])[0]
            cost_new = float(r_new @ r_new)
            if math.isfinite(cost_new) and cost_new <= cost:
                improved = True
                break
            lam *= 10.0
        if not improved:
            break
        x, r, decrease, cost = x + delta, r_new, cost - cost_new, cost_new
        lam = max(lam / 10.0, 1e-12)
        if decrease <= 1e-15 * cost or np.all(np.abs(delta) <= 1e-12 * typical):
            break
    return x


def _rodrigues(omega: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vectors (B, 3) → matrices (B, 3, 3): I + a·K + b·K², K = [ω]×, with
    a = sin θ/θ and b = (1 − cos θ)/θ² (Taylor series near θ = 0)."""
    theta2 = np.sum(omega * omega, axis=1)
    theta = np.sqrt(theta2)
    small = theta2 < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = np.zeros((len(omega), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -omega[:, 2], omega[:, 1], -omega[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = omega[:, 2], -omega[:, 1], omega[:, 0]
    return np.eye(3) + a[:, None, None] * k + b[:, None, None] * (k @ k)


def _nearest_rotation(matrix: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation closest in Frobenius norm (SVD), so that noise cannot leave R non-orthonormal."""
    u, _, vt = np.linalg.svd(matrix)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


def _max_r2(xd: NDArray[np.float64], yd: NDArray[np.float64]) -> float:
    return max(float(np.max(xd * xd + yd * yd)), 1e-12)


# ======================================================================================
# Input checks and small helpers
# ======================================================================================
def _validated_points(world: ArrayLike, pixels: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    try:
        world_arr = np.asarray(world, dtype=np.float64)
        image = np.asarray(pixels, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise CalibrationInputError(f"points must be numeric arrays ({err})") from None
    if world_arr.ndim != 2 or world_arr.shape[1] not in (2, 3):
        raise CalibrationInputError(f"world points must have shape (N, 2) or (N, 3), got {world_arr.shape}")
    if image.ndim != 2 or image.shape[1] != 2:
        raise CalibrationInputError(f"pixels must have shape (N, 2), got {image.shape}")
    if len(world_arr) != len(image):
        raise CalibrationInputError(f"{len(world_arr)} world points but {len(image)} pixels")
    bad_world = np.flatnonzero(~np.all(np.isfinite(world_arr), axis=1))
    if bad_world.size:
        raise CalibrationInputError("world points contain NaN or inf", tuple(bad_world))
    bad_pixels = np.flatnonzero(~np.all(np.isfinite(image), axis=1))
    if bad_pixels.size:
        raise CalibrationInputError("pixels contain NaN or inf", tuple(bad_pixels))
    if world_arr.shape[1] == 3:
        extent = max(1.0, float(np.max(np.abs(world_arr[:, :2]), initial=0.0)))
        off_plane = np.flatnonzero(np.abs(world_arr[:, 2]) > 1e-9 * extent)
        if off_plane.size:
            raise CalibrationInputError(
                "the coplanar method needs every world point on the plane z = 0, but some have z ≠ 0",
                tuple(off_plane),
            )
    return np.ascontiguousarray(world_arr[:, :2]), image


def _check_not_collinear(world_xy: NDArray[np.float64], image: NDArray[np.float64]) -> None:
    for what, points, cause in (
        ("world points", world_xy, ""),
        ("pixels", image, " (the floor plane passes through the camera's centre)"),
    ):
        centred = points - points.mean(axis=0)
        singular = np.linalg.svd(centred, compute_uv=False)
        if singular[0] == 0 or singular[1] < 1e-6 * singular[0]:
            raise CalibrationInputError(f"all {what} are collinear{cause}: the plane's geometry is undetermined")


def _reprojection_errors(
    camera: TsaiCamera, world_xy: NDArray[np.float64], image: NDArray[np.float64]
) -> NDArray[np.float64]:
    world3 = np.concatenate([world_xy, np.zeros((len(world_xy), 1))], axis=1)
    errors = np.linalg.norm(camera.project(world3) - image, axis=1)
    return np.where(np.isfinite(errors), errors, np.inf)


def _intrinsics_from(
    constants: CameraConstantsLike, f: float, kappa1: float, cx: float | None = None, cy: float | None = None
) -> TsaiIntrinsics:
    return TsaiIntrinsics(
        f=float(f),
        kappa1=float(kappa1),
        cx=float(constants.cx if cx is None else cx),
        cy=float(constants.cy if cy is None else cy),
        sx=float(constants.sx),
        ncx=float(constants.ncx),
        nfx=float(constants.nfx),
        dx=float(constants.dx),
        dy=float(constants.dy),
        width=int(constants.width),
        height=int(constants.height),
    )


def _replace_intrinsics(template: TsaiIntrinsics, f: float, kappa1: float, cx: float, cy: float) -> TsaiIntrinsics:
    return _intrinsics_from(template, f=float(f), kappa1=float(kappa1), cx=float(cx), cy=float(cy))


def _format_rows(rows: tuple[int, ...], limit: int = 10) -> str:
    shown = ", ".join(str(r) for r in rows[:limit])
    return shown + (f", … ({len(rows)} in all)" if len(rows) > limit else "")

