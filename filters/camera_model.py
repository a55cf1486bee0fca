"""Tsai's camera model, in the conventions of Reg Willson's reference implementation.

World point ``w`` → camera frame ``c = R·w + T`` (z along the optical axis, x to the image's
right, y down) → undistorted sensor point ``Xu = f·xc/zc``, ``Yu = f·yc/zc`` (mm) → distorted
``Xu = Xd·(1 + κ1·r²)``, ``r² = Xd² + Yd²`` → frame buffer ``Xf = sx·Xd/dpx + Cx``,
``Yf = Yd/dpy + Cy`` (pixels; pixel centres at integer coordinates, as in OpenCV), with
``dpx = dx·Ncx/Nfx`` and ``dpy = dy``. ``R = Rz(Rz)·Ry(Ry)·Rx(Rx)``.

Units: sensor quantities (f, dx, dy, Xd, Yd) in millimetres, κ1 in 1/mm²; world and ``T`` in
whatever unit the points use (metres in the simulator, often mm in calibration files).

The same class serves the simulator (holding a camera's *true* parameters) and the robot
(holding the parameters *it calibrated*); nothing here says which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.validation import finite, positive, real, validated


class PixelSizes:
    """The effective size of a frame-buffer pixel (mm) that Tsai's model derives from the sensor
    constants ``dx, dy, ncx, nfx``, for the classes that hold them."""

    dx: float
    dy: float
    ncx: float
    nfx: float

    @property
    def dpx(self) -> float:
        """Effective x size of a frame-buffer pixel (mm)."""
        return self.dx * self.ncx / self.nfx

    @property
    def dpy(self) -> float:
        return self.dy


@dataclass(frozen=True)
@validated(
    positive("f", "sx", "ncx", "nfx", "dx", "dy"),
    finite("kappa1", "cx", "cy"),
    real("width", "height", expected="a positive integer", ok=lambda v: v > 0 and v == int(v)),
)
class TsaiIntrinsics(PixelSizes):
    """Camera constants (``ncx, nfx, dx, dy``, image size) and intrinsic parameters
    (``f, kappa1, cx, cy, sx``)."""

    f: float
    kappa1: float
    cx: float
    cy: float
    sx: float = 1.0
    ncx: float = 320.0
    nfx: float = 320.0
    dx: float = 0.01
    dy: float = 0.01
    width: int = 320
    height: int = 240

    # --------------------------------------------------------------- sensor <-> pixels
    def distorted_to_pixels(self, xd: NDArray[np.float64], yd: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([self.sx * xd / self.dpx + self.cx, yd / self.dpy + self.cy], axis=-1)

    def pixels_to_distorted(self, pixels: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        p = np.asarray(pixels, dtype=np.float64)
        return (p[..., 0] - self.cx) * self.dpx / self.sx, (p[..., 1] - self.cy) * self.dpy

    def undistort(
        self, xd: NDArray[np.float64], yd: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Distorted → undistorted sensor coordinates (closed form)."""
        factor = 1.0 + self.kappa1 * (xd * xd + yd * yd)
        return xd * factor, yd * factor

    def distort(
        self, xu: NDArray[np.float64], yu: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Undistorted → distorted: solve ``κ1·Rd³ + Rd − Ru = 0`` for the radius by Newton's
        method (Willson solves the same cubic in closed form). Where the cubic has no positive
        root (strong negative κ1, far off-axis), the result is NaN."""
        ru = np.hypot(xu, yu)
        rd = ru.copy()
        k = self.kappa1
        for _ in range(20):
            g = k * rd**3 + rd - ru
            dg = 3.0 * k * rd**2 + 1.0
            step = g / dg
            rd = rd - step
            if np.all(np.abs(step) < 1e-12):
                break
        bad = ~np.isfinite(rd) | (rd < 0) | (np.abs(k * rd**3 + rd - ru) > 1e-9 * np.maximum(ru, 1.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(ru > 0, rd / np.where(ru > 0, ru, 1.0), 1.0)
        scale = np.where(bad, np.nan, scale)
        return xu * scale, yu * scale


def rotation_from_euler(rx: float, ry: float, rz: float) -> NDArray[np.float64]:
    """``R = Rz(rz)·Ry(ry)·Rx(rx)`` (Willson: r1 = cosRy·cosRz, r7 = −sinRy, r8 = cosRy·sinRx,
    r9 = cosRx·cosRy)."""
    sa, ca = math.sin(rx), math.cos(rx)
    sb, cb = math.sin(ry), math.cos(ry)
    sg, cg = math.sin(rz), math.cos(rz)
    return np.array(
        [
            [cb * cg, cg * sa * sb - ca * sg, sa * sg + ca * cg * sb],
            [cb * sg, sa * sb * sg + ca * cg, ca * sb * sg - cg * sa],
            [-sb, cb * sa, ca * cb],
        ]
    )


def euler_from_rotation(r: NDArray[np.float64]) -> tuple[float, float, float]:
    """Inverse of :func:`rotation_from_euler` (``Ry`` in [−π/2, π/2])."""
    ry = math.asin(float(np.clip(-r[2, 0], -1.0, 1.0)))
    rx = math.atan2(r[2, 1], r[2, 2])
    rz = math.atan2(r[1, 0], r[0, 0])
    return rx, ry, rz


@dataclass(frozen=True, eq=False)
class TsaiCamera:
    """A camera: intrinsics plus the world→camera transform ``c = R·w + T``."""

    intrinsics: TsaiIntrinsics
    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]

    def __post_init__(self) -> None:
        r = np.array(self.rotation, dtype=np.float64).reshape(3, 3)
        t = np.array(self.translation, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(r)) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise ValueError("camera: 'rotation' must be a proper rotation matrix")
        if not np.all(np.isfinite(t)):
            raise ValueError("camera: 'translation' must be finite")
        r.flags.writeable = False
        t.flags.writeable = False
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    # --------------------------------------------------------------- construction
    @classmethod
    def from_euler(
        cls, intrinsics: TsaiIntrinsics, rx: float, ry: float, rz: float, tx: float, ty: float, tz: float
    ) -> TsaiCamera:
        return cls(intrinsics, rotation_from_euler(rx, ry, rz), np.array([tx, ty, tz]))

    @classmethod
    def from_mount(
        cls,
        intrinsics: TsaiIntrinsics,
        position: ArrayLike,
        yaw: float,
        pitch: float,
        roll: float = 0.0,
    ) -> TsaiCamera:
        """A camera at world ``position`` looking along heading ``yaw`` (map frame), tilted
        ``pitch`` radians below the horizontal, rolled ``roll`` about its optical axis."""
        c = np.asarray(position, dtype=np.float64)
        forward = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch)])
        right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
        down = np.cross(forward, right)
        if roll:
            cr, sr = math.cos(roll), math.sin(roll)
            right, down = cr * right + sr * down, -sr * right + cr * down
        rotation = np.stack([right, down, forward])
        return cls(intrinsics, rotation, -rotation @ c)

    def with_intrinsics(self, **changes: float) -> TsaiCamera:
        return TsaiCamera(replace(self.intrinsics, **changes), self.rotation, self.translation)

    # --------------------------------------------------------------- properties
    @property
    def euler(self) -> tuple[float, float, float]:
        """(Rx, Ry, Rz) in radians."""
        return euler_from_rotation(self.rotation)

    @property
    def centre(self) -> NDArray[np.float64]:
        """The camera's optical centre in world coordinates."""
        return -self.rotation.T @ self.translation

    # --------------------------------------------------------------- projection
    def world_to_camera(self, points: ArrayLike) -> NDArray[np.float64]:
        p = np.asarray(points, dtype=np.float64)
        return p @ self.rotation.T + self.translation

    def project(self, points: ArrayLike) -> NDArray[np.float64]:
        """(…, 3) world points → (…, 2) pixels; NaN for points at or behind the camera plane."""
        c = self.world_to_camera(points)
        zc = c[..., 2]
        front = zc > 1e-9
        safe_z = np.where(front, zc, 1.0)
        xu = self.intrinsics.f * c[..., 0] / safe_z
        yu = self.intrinsics.f * c[..., 1] / safe_z
        xd, yd = self.intrinsics.distort(xu, yu)
        pixels = self.intrinsics.distorted_to_pixels(xd, yd)
        pixels[~front] = np.nan
        return pixels

    def pixel_rays(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """(…, 2) pixels → (…, 3) unit viewing directions in world coordinates."""
        xd, yd = self.intrinsics.pixels_to_distorted(pixels)
        xu, yu = self.intrinsics.undistort(xd, yd)
        d_cam = np.stack([xu, yu, np.full_like(xu, self.intrinsics.f)], axis=-1)
        d_world = d_cam @ self.rotation  # R^T · d for row vectors
        return d_world / np.linalg.norm(d_world, axis=-1, keepdims=True)

    def pixels_to_plane(self, pixels: ArrayLike, z: float = 0.0) -> NDArray[np.float64]:
        """(…, 2) pixels → (…, 2) world (x, y) where their rays meet the plane at height ``z``;
        NaN where a ray does not descend to that plane in front of the camera."""
        rays = self.pixel_rays(pixels)
        centre = self.centre
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (z - centre[2]) / rays[..., 2]
        s = np.where(s > 0, s, np.nan)
        return centre[:2] + s[..., None] * rays[..., :2]

    def in_image(self, pixels: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether pixels fall inside the image (centres at integers, edges at −0.5 … size−0.5)."""
        p = np.asarray(pixels, dtype=np.float64)
        w, h = self.intrinsics.width, self.intrinsics.height
        with np.errstate(invalid="ignore"):
            return (
                (p[..., 0] >= -0.5 + margin)
                & (p[..., 0] <= w - 0.5 - margin)
                & (p[..., 1] >= -0.5 + margin)
                & (p[..., 1] <= h - 0.5 - margin)
            )
