"""The likelihood-field range model (Probabilistic Robotics Table 6.3), on ``grid.surface_distance``.

A beam's end point is projected into the map; its likelihood depends only on the distance d from
the end point to the nearest obstacle *surface* — a blocked cell next to free space. (Distance to
any blocked cell would score an end point deep in the unexplored space behind a wall as a perfect
hit; amcl avoids it by using occupied cells only, which would lose the Willow map's mid-grey
walls.)

    p(z | x) = z_hit·N(d; 0, σ_hit²) + z_rand / z_max_range          for z < z_max_range − w
    p(z | x) = z_max / w + z_rand / z_max_range                       for z in the max-range bin

N(d; 0, σ²) is the *one-dimensional* Gaussian density, so that where a beam meets the nearest
surface at right angles (d = |z − z*| along the beam) the hit part integrates to 1 over z, like
the beam model's; the max-range bin of width w plays the point mass, as in the beam model, and
carries no information about the pose (Thrun skips these beams; we add their constant, so that
the returned value is a proper log-density). Distances are capped at
``likelihood_field_max_distance`` (end points off the map get the cap).

The ``z_short`` weight of the beam model has no counterpart here: it is folded into ``z_hit``
(z_hit + z_short), so the same config serves both models.

Fast path: log(z_hit·N(d) + z_rand/z_max_range) is precomputed once per map and parameters into
a read-only float32 grid; one compiled loop per particle rotates the beam end points (one
cos/sin per particle) and sums grid reads.
"""

from __future__ import annotations

import hashlib
import math
import threading
from typing import Any, ClassVar

import numba
import numpy as np
from numpy.typing import NDArray

from filters.maps import OccupancyGrid


class LikelihoodField:
    """log(z_hit·N(d; 0, σ²) + z_rand/z_max_range) on every cell of a map, read-only, cached."""

    _cache: ClassVar[dict[tuple[Any, ...], LikelihoodField]] = {}
    _lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(
        self, grid: OccupancyGrid, z_hit: float, z_rand: float, sigma_hit: float, max_range: float, max_distance: float
    ) -> None:
        self.resolution = float(grid.resolution)
        self.origin = (float(grid.origin[0]), float(grid.origin[1]))
        self.max_range = float(max_range)
        d = np.minimum(np.asarray(grid.surface_distance, dtype=np.float64), max_distance)
        floor = z_rand / max_range
        density = z_hit * np.exp(-0.5 * (d / sigma_hit) ** 2) / (math.sqrt(2.0 * math.pi) * sigma_hit) + floor
        with np.errstate(divide="ignore"):
            log_field = np.log(density).astype(np.float32)
            off_map = math.log(
                z_hit * math.exp(-0.5 * (max_distance / sigma_hit) ** 2) / (math.sqrt(2.0 * math.pi) * sigma_hit)
                + floor
            ) if (z_hit > 0 or floor > 0) else -math.inf
        log_field.flags.writeable = False
        self.log_field: NDArray[np.float32] = log_field
        self.off_map_log: float = off_map

    @classmethod
    def for_grid(
        cls, grid: OccupancyGrid, z_hit: float, z_rand: float, sigma_hit: float, max_range: float, max_distance: float
    ) -> LikelihoodField:
        """Build once per map content and parameters, then share."""
        blocked = np.ascontiguousarray(grid.blocked)
        digest = hashlib.blake2b(blocked.tobytes(), digest_size=16).hexdigest()
        key = (digest, blocked.shape, grid.resolution, grid.origin, z_hit, z_rand, sigma_hit, max_range, max_distance)
        with cls._lock:
            cached = cls._cache.get(key)
        if cached is not None:
            return cached
        field = cls(grid, z_hit, z_rand, sigma_hit, max_range, max_distance)
        with cls._lock:
            return cls._cache.setdefault(key, field)


@numba.njit(cache=True)
def _likelihood_field_kernel(
    log_field, off_map_log, origin_x, origin_y, inv_resolution,
    poses, laser_x, laser_y, laser_theta, end_x, end_y, use, constant, tempering, out,
):
    """end_x, end_y: beam end points in the laser frame; use[b] False for max-range beams."""
    height, width = log_field.shape
    for n in range(poses.shape[0]):
        c = math.cos(poses[n, 2])
        s = math.sin(poses[n, 2])
        x = poses[n, 0] + c * laser_x - s * laser_y
        y = poses[n, 1] + s * laser_x + c * laser_y
        cl = math.cos(poses[n, 2] + laser_theta)
        sl = math.sin(poses[n, 2] + laser_theta)
        acc = constant
        for b in range(end_x.shape[0]):
            if not use[b]:
                continue
            gx = (x + cl * end_x[b] - sl * end_y[b] - origin_x) * inv_resolution
            gy = (y + sl * end_x[b] + cl * end_y[b] - origin_y) * inv_resolution
            if 0.0 <= gx < width and 0.0 <= gy < height:
                acc += log_field[int(gy), int(gx)]
            else:
                acc += off_map_log
        out[n] = tempering * acc


def likelihood_field_range_finder_model(
    field: LikelihoodField,
    poses: NDArray[np.float64],
    z: NDArray[np.float64],
    beam_angles: NDArray[np.float64],
    z_max: float,
    z_rand: float,
    max_range_bin: float,
    tempering: float = 1.0,
    laser_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> NDArray[np.float64]:
    """log p(scan | pose) for every particle under the likelihood field, shape (N,)."""
    zc = np.clip(np.asarray(z, dtype=np.float64), 0.0, field.max_range)
    is_max = zc >= field.max_range - max_range_bin
    n_max = int(is_max.sum())
    max_density = z_max / max_range_bin + z_rand / field.max_range
    constant = n_max * math.log(max_density) if n_max else 0.0
    angles = np.asarray(beam_angles, dtype=np.float64)
    end_x = np.ascontiguousarray(zc * np.cos(angles))
    end_y = np.ascontiguousarray(zc * np.sin(angles))
    p = np.ascontiguousarray(poses, dtype=np.float64)
    out = np.empty(p.shape[0])
    _likelihood_field_kernel(
        field.log_field, field.off_map_log, field.origin[0], field.origin[1], 1.0 / field.resolution,
        p, *laser_pose, end_x, end_y, np.ascontiguousarray(~is_max), constant, float(tempering), out,
    )
    return out
