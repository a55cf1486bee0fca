"""The simulated 2D laser, like the Pioneer 3-DX's SICK LMS: 181 beams over 180°, 8 m.

True ranges are exact: the map by grid traversal (:func:`filters.raycast.cast_rays`' kernel) and
the people, upright cylinders, by analytic ray–circle intersection. The noise is the beam model's
mixture (Probabilistic Robotics, 6.3), so the robot's filter, which assumes that model, faces the
errors it expects — each with its own configurable weight:

* **hit** (weight ``1 − p_short − p_max − p_rand``): the true range plus Gaussian noise
  ``sigma_hit``; a beam with nothing within ``max_range`` reports ``max_range`` (no return);
* **short** (``p_short``): an unexpected obstacle — exponential with rate ``lambda_short``,
  truncated at the true range;
* **max** (``p_max``): a failed return, reported as exactly ``max_range``;
* **random** (``p_rand``): uniform in ``[0, max_range)``.

Readings are clipped into ``[0, max_range]``, as a physical sensor reports them. Every draw
comes from the ``numpy.random.Generator`` passed to :meth:`LaserSimulator.scan` (two calls per
scan); the per-beam work runs in one compiled kernel, so a scan costs tens of microseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coopmcl_env.world.people import KernelPeople
from filters.geometry import all_finite
from filters.maps import KernelGrid, OccupancyGrid
from filters.messages import LaserScan
from filters.raycast import cast_ray_one
from filters.validation import finite, integer_at_least, positive, probability, real, together, validated

__all__ = ["LaserConfig", "LaserSimulator"]

_EMPTY_XY = np.zeros((0, 2), dtype=np.float64)
_EMPTY_R = np.zeros(0, dtype=np.float64)
_EMPTY_XY.flags.writeable = False
_EMPTY_R.flags.writeable = False

KernelBeamNoise = tuple[float, float, float, float, float, float]
"""The beam model's mixture as one argument of :func:`_beam_noise_kernel`:
``(max_range, sigma_hit, p_short, lambda_short, p_max, p_rand)``."""


@dataclass(frozen=True)
@validated(
    integer_at_least("n_beams", minimum=2),
    real("fov", expected="a number in (0, 2π]", ok=lambda v: 0.0 < v <= 2.0 * math.pi),
    positive("max_range", expected="a positive number (m)"),
    real("sigma_hit", expected="a number >= 0 (m)", ok=lambda v: v >= 0.0),
    positive("lambda_short", expected="a positive rate (1/m)"),
    positive("rate_hz", expected="a positive rate (Hz)"),
    finite("mount_x", expected="a finite offset (m)"),
    probability("p_short", "p_max", "p_rand"),
    together(
        "p_short", "p_max", "p_rand",
        expected="p_short + p_max + p_rand <= 1 (the rest is the hit weight)",
        ok=lambda laser: laser.p_short + laser.p_max + laser.p_rand <= 1.0,
    ),
    owner="laser",
)
class LaserConfig:
    """Settings of the simulated laser (SI units). Validated on construction; nothing is clamped.

    ``mount_x`` is the laser's offset ahead of the robot's centre along its heading (m).
    """

    n_beams: int = 181
    fov: float = math.pi
    max_range: float = 8.0
    sigma_hit: float = 0.02
    p_short: float = 0.02
    lambda_short: float = 1.0
    p_max: float = 0.01
    p_rand: float = 0.01
    rate_hz: float = 10.0
    mount_x: float = 0.0

    @property
    def p_hit(self) -> float:
        """Weight of the Gaussian hit component: what the failure modes leave."""
        return 1.0 - self.p_short - self.p_max - self.p_rand

    @property
    def angle_min(self) -> float:
        return -0.5 * self.fov

    @property
    def angle_increment(self) -> float:
        return self.fov / (self.n_beams - 1)

    @property
    def beam_angles(self) -> NDArray[np.float64]:
        """Beam angles in the robot frame, from −fov/2 counter-clockwise to +fov/2."""
        return self.angle_min + self.angle_increment * np.arange(self.n_beams)

    @property
    def period(self) -> float:
        """Seconds between scans."""
        return 1.0 / self.rate_hz


# ---------------------------------------------------------------------- compiled kernels
@numba.njit(cache=True)
def _true_ranges_kernel(
    grid: KernelGrid,
    x: float,
    y: float,
    theta: float,
    beam_angles: NDArray[np.float64],
    max_range: float,
    people: KernelPeople,
    out: NDArray[np.float64],
) -> None:
    """Noise-free ranges: the map's ray cast, shortened by the nearest person the beam meets.

    A person is a disc of centre c and radius ρ; a beam p + t·d (|d| = 1) meets its circle at
    ``t = b ± sqrt(b² − |c − p|² + ρ²)`` with ``b = d·(c − p)``; the near root counts when
    positive. A laser inside a disc reads 0 (it is looking at the inside of an obstacle).
    """
    people_xy, people_radius = people
    for i in range(beam_angles.shape[0]):
        angle = theta + beam_angles[i]
        r = cast_ray_one(grid, x, y, angle, max_range)
        dx = math.cos(angle)
        dy = math.sin(angle)
        for j in range(people_xy.shape[0]):
            cx = people_xy[j, 0] - x
            cy = people_xy[j, 1] - y
            rho = people_radius[j]
            c_sq = cx * cx + cy * cy - rho * rho
            if c_sq <= 0.0:
                r = 0.0
                break
            b = dx * cx + dy * cy
            if b <= 0.0:
                continue
            disc = b * b - c_sq
            if disc < 0.0:
                continue
            t = b - math.sqrt(disc)
            if t < r:
                r = t
        out[i] = r


@numba.njit(cache=True)
def _beam_noise_kernel(
    true_ranges: NDArray[np.float64],
    uniforms: NDArray[np.float64],
    normals: NDArray[np.float64],
    noise: KernelBeamNoise,
    out: NDArray[np.float64],
) -> None:
    """One reading per beam from the mixture ``noise``: ``uniforms[0]`` picks the component (max,
    random, short, hit in that order of the unit interval), ``uniforms[1]`` draws the random or
    short value, ``normals`` the hit noise."""
    max_range, sigma_hit, p_short, lambda_short, p_max, p_rand = noise
    edge_max = p_max
    edge_rand = edge_max + p_rand
    edge_short = edge_rand + p_short
    for i in range(true_ranges.shape[0]):
        z = true_ranges[i]
        pick = uniforms[0, i]
        if pick < edge_max:
            reading = max_range
        elif pick < edge_rand:
            reading = uniforms[1, i] * max_range
        elif pick < edge_short:
            # Inverse CDF of the exponential truncated to [0, z]: -ln(1 - u(1 - e^{-λz})) / λ.
            reading = -math.log1p(-uniforms[1, i] * -math.expm1(-lambda_short * z)) / lambda_short
        elif z >= max_range:
            reading = max_range
        else:
            reading = z + sigma_hit * normals[i]
        out[i] = min(max(reading, 0.0), max_range)


@numba.njit(cache=True)
def _true_ranges_batch_kernel(
    grid: KernelGrid,
    poses: NDArray[np.float64],
    beam_angles: NDArray[np.float64],
    max_range: float,
    people_xy: NDArray[np.float64],
    people_radius: NDArray[np.float64],
    people_offsets: NDArray[np.int64],
    out: NDArray[np.float64],
) -> None:  # pragma: no cover - compiled
    """:func:`_true_ranges_kernel` for many lasers in one call: laser ``e`` at ``poses[e]`` among
    the people ``people_offsets[e]:people_offsets[e + 1]``, its ranges into ``out[e]``."""
    for e in range(poses.shape[0]):
        a = people_offsets[e]
        b = people_offsets[e + 1]
        _true_ranges_kernel(grid, poses[e, 0], poses[e, 1], poses[e, 2], beam_angles, max_range,
                            (people_xy[a:b], people_radius[a:b]), out[e])


def true_ranges_batch(
    lasers: list[LaserSimulator],
    poses: list[tuple[float, float, float]],
    people: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
) -> NDArray[np.float64]:
    """Noise-free ranges (E, n_beams) of many lasers of one configuration and map, laser ``e``
    on a robot at ``poses[e]`` among ``people[e]`` ((P, 2) positions, (P,) radii, checked as
    :meth:`LaserSimulator.scan_checked` takes them), in one compiled pass: row ``e`` is
    exactly ``lasers[e]``'s own true ranges."""
    first = lasers[0]
    count = len(lasers)
    laser_poses = np.empty((count, 3))
    mount = first.config.mount_x
    for e, (x, y, theta) in enumerate(poses):
        if mount:
            x, y = x + mount * math.cos(theta), y + mount * math.sin(theta)
        laser_poses[e] = (x, y, theta)
    offsets = np.zeros(count + 1, dtype=np.int64)
    for e, (xy, _) in enumerate(people):
        offsets[e + 1] = offsets[e] + xy.shape[0]
    if offsets[-1]:
        people_xy = np.concatenate([xy for xy, _ in people])
        people_radius = np.concatenate([r for _, r in people])
    else:
        people_xy, people_radius = _EMPTY_XY, _EMPTY_R
    out = np.empty((count, first.config.n_beams))
    _true_ranges_batch_kernel(first._grid, laser_poses, first.beam_angles, float(first.config.max_range), people_xy,
                              people_radius, offsets, out)
    return out


# ---------------------------------------------------------------------- the simulator
class LaserSimulator:
    """Scans of a laser on a robot in ``grid``, with people in the way.

    >>> from filters.maps import load_map  # doctest: +SKIP
    >>> laser = LaserSimulator(load_map("office.yaml"), LaserConfig())  # doctest: +SKIP
    >>> scan = laser.scan(np.array([2.0, 6.0, 0.0]), 0.0, np.random.default_rng(0))  # doctest: +SKIP
    """

    def __init__(self, grid: OccupancyGrid, config: LaserConfig | None = None) -> None:
        self.grid = grid
        self.config = config if config is not None else LaserConfig()
        if not isinstance(self.config, LaserConfig):
            raise ValueError(f"laser config must be a LaserConfig, got {type(self.config).__name__}")
        self._grid = grid.kernel_grid
        cfg = self.config
        self._beam_noise: KernelBeamNoise = (
            float(cfg.max_range), float(cfg.sigma_hit), float(cfg.p_short), float(cfg.lambda_short),
            float(cfg.p_max), float(cfg.p_rand),
        )
        beam_angles = self.config.beam_angles
        beam_angles.flags.writeable = False
        self.beam_angles: NDArray[np.float64] = beam_angles

    def laser_pose(self, pose: ArrayLike) -> NDArray[np.float64]:
        """The laser's pose in the map for the robot at ``pose`` (the mount offset applied)."""
        x, y, theta = self._check_pose(pose)
        mount = self.config.mount_x
        return np.array([x + mount * math.cos(theta), y + mount * math.sin(theta), theta])

    def true_ranges(
        self,
        pose: ArrayLike,
        people_xy: ArrayLike = _EMPTY_XY,
        people_radius: ArrayLike = _EMPTY_R,
    ) -> NDArray[np.float64]:
        """Noise-free ranges (n_beams,) for the robot at ``pose`` with people (P, 2) of radii (P,)."""
        x, y, theta = self._check_pose(pose)
        return self._true_ranges(x, y, theta, *self._check_people(people_xy, people_radius))

    def scan(
        self,
        pose: ArrayLike,
        stamp: float,
        rng: np.random.Generator,
        people_xy: ArrayLike = _EMPTY_XY,
        people_radius: ArrayLike = _EMPTY_R,
    ) -> LaserScan:
        """A noisy scan taken at time ``stamp`` by the robot at true ``pose`` (x, y, θ)."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if isinstance(stamp, bool) or not isinstance(stamp, Real) or not math.isfinite(stamp):
            raise ValueError(f"stamp must be a finite time in seconds, got {stamp!r}")
        x, y, theta = self._check_pose(pose)
        return self.scan_checked(x, y, theta, float(stamp), rng, *self._check_people(people_xy, people_radius))

    def scan_checked(
        self, x: float, y: float, theta: float, stamp: float, rng: np.random.Generator,
        people_xy: NDArray[np.float64], people_radius: NDArray[np.float64],
    ) -> LaserScan:
        """:meth:`scan` with its arguments already checked — the simulator's tick: a finite
        pose as three floats, a finite float stamp, the episode's generator, and people as
        C-contiguous float64 (P, 2) and (P,) arrays of finite positions and radii > 0."""
        return self.scan_from_truth(self._true_ranges(x, y, theta, people_xy, people_radius), stamp, rng)

    def scan_from_truth(self, truth: NDArray[np.float64], stamp: float, rng: np.random.Generator) -> LaserScan:
        """The noisy scan of :meth:`scan_checked` from its true ranges (n_beams,), computed
        already (:func:`true_ranges_batch`): the same draws from ``rng``."""
        cfg = self.config
        uniforms = rng.random((2, cfg.n_beams))
        normals = rng.standard_normal(cfg.n_beams)
        ranges = np.empty(cfg.n_beams, dtype=np.float64)
        _beam_noise_kernel(truth, uniforms, normals, self._beam_noise, ranges)
        ranges.flags.writeable = False
        return LaserScan(
            stamp=stamp,
            angle_min=cfg.angle_min,
            angle_increment=cfg.angle_increment,
            range_max=float(cfg.max_range),
            ranges=ranges,
        )

    # ------------------------------------------------------------------ internals
    def _true_ranges(
        self, x: float, y: float, theta: float, people_xy: NDArray[np.float64], people_radius: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        mount = self.config.mount_x
        if mount:
            x, y = x + mount * math.cos(theta), y + mount * math.sin(theta)
        out = np.empty(self.config.n_beams, dtype=np.float64)
        _true_ranges_kernel(
            self._grid, x, y, theta, self.beam_angles, float(self.config.max_range), (people_xy, people_radius), out
        )
        return out

    @staticmethod
    def _check_pose(pose: ArrayLike) -> tuple[float, float, float]:
        p = np.asarray(pose, dtype=np.float64)
        if p.shape != (3,) or not all_finite(p):
            raise ValueError(f"pose must be a finite (x, y, theta), got {pose!r}")
        return float(p[0]), float(p[1]), float(p[2])

    @staticmethod
    def _check_people(
        people_xy: ArrayLike, people_radius: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        xy = np.ascontiguousarray(people_xy, dtype=np.float64)
        radius = np.ascontiguousarray(people_radius, dtype=np.float64)
        if xy.size == 0 and radius.size == 0:
            return _EMPTY_XY, _EMPTY_R
        if xy.ndim != 2 or xy.shape[1] != 2 or radius.shape != (xy.shape[0],):
            raise ValueError(
                f"people_xy must have shape (P, 2) and people_radius shape (P,), got {xy.shape} and {radius.shape}"
            )
        if not (all_finite(xy) and all_finite(radius) and (radius > 0).all()):
            raise ValueError("people_xy must be finite and people_radius finite and positive")
        return xy, radius
