"""Benchmarks of the laser and the ray-casting backends, for ``coopmcl bench sensors|filter``.

Everything is measured in one run on the same map and the same rays, after a warm-up call (so no
numba compilation is timed), as the median of ``repeats`` repetitions — the machine is shared,
and a median shrugs off the repetitions another process interrupted.

Run ``python -m train.bench_laser`` for a table.
"""

from __future__ import annotations

import math
import statistics
from typing import Any

import numpy as np

from coopmcl_env.assets import BUILTIN_MAPS
from coopmcl_env.world.laser import LaserConfig, LaserSimulator
from filters.maps import OccupancyGrid, load_map
from filters.raycast import RangeTable, cast_rays, cast_rays_reference
from train.timing import median_seconds, row

SCAN_TARGET_PER_S = 5_000.0
FILTER_BEAMS = 60


def bench_map() -> OccupancyGrid:
    """The built-in office."""
    return load_map(BUILTIN_MAPS["office"])


def bench_laser(
    repeats: int = 5,
    build_repeats: int = 3,
    grid: OccupancyGrid | None = None,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Rows ``{name, value, unit, comparison}``: scans/s of the simulated laser, rays/s of
    :func:`cast_rays` against :func:`cast_rays_reference` on the same rays, the
    :class:`RangeTable`'s build time, memory, accuracy and lookup rays/s."""
    if repeats < 1 or build_repeats < 1:
        raise ValueError(f"repeats and build_repeats must be >= 1, got {repeats} and {build_repeats}")
    grid = grid if grid is not None else bench_map()
    rng = np.random.default_rng(seed)
    config = LaserConfig()
    rows: list[dict[str, Any]] = []
    where = f"map {grid.name}"

    # ------------------------------------------------------------------ simulated laser
    laser = LaserSimulator(grid, config)
    scan_poses = grid.sample_free_poses(rng, 500, clearance=0.3)
    people_xy = grid.sample_free_poses(rng, 3, clearance=0.4)[:, :2]
    people_radius = np.full(3, 0.25)
    scan_rng = np.random.default_rng(seed + 1)

    def scans() -> None:
        for pose in scan_poses:
            laser.scan(pose, 0.0, scan_rng, people_xy, people_radius)

    per_scan = median_seconds(scans, repeats) / len(scan_poses)
    verdict = "meets" if 1.0 / per_scan >= SCAN_TARGET_PER_S else "MISSES"
    rows.append(row(f"laser scans ({config.n_beams} beams, 3 people, {where})", 1.0 / per_scan, "scans/s",
                     f"{verdict} target >= {SCAN_TARGET_PER_S:,.0f}"))

    # ------------------------------------------------------------------ exact vs reference, same rays
    rays = grid.sample_free_poses(rng, 2000)
    args = (grid.blocked, grid.resolution, grid.origin, rays[:, 0], rays[:, 1], rays[:, 2], config.max_range)
    inner = 50

    def exact_many() -> None:
        for _ in range(inner):
            cast_rays(*args)

    exact_rate = inner * len(rays) / median_seconds(exact_many, repeats)
    reference_rate = len(rays) / median_seconds(lambda: cast_rays_reference(*args), max(1, repeats // 2))
    exact = cast_rays(*args)
    agree = float(np.mean(np.abs(exact - cast_rays_reference(*args)) <= grid.resolution))
    rows.append(row("cast_rays (exact DDA, 1 thread)", exact_rate, "rays/s",
                     f"{exact_rate / reference_rate:,.0f}x the reference; {agree:.1%} within a cell of it"))
    rows.append(row("cast_rays_reference (brute force, res/50 steps)", reference_rate, "rays/s", "baseline"))

    # ------------------------------------------------------------------ the expected-range table
    builds = []
    for _ in range(build_repeats):
        table = RangeTable(grid.blocked, grid.resolution, grid.origin, config.max_range, 360, name=grid.name)
        builds.append(table.build_seconds)
    free_cells = table.table.shape[0]
    rows.append(row(f"RangeTable build ({free_cells:,} free cells x 360 headings)", statistics.median(builds), "s",
                     f"{free_cells * 360 / statistics.median(builds):,.0f} rays/s, all threads"))
    rows.append(row("RangeTable memory", table.nbytes / 2**20, "MiB", "uint16 table + int32 cell index"))

    beams = np.linspace(-math.pi / 2, math.pi / 2, FILTER_BEAMS)
    poses = grid.sample_free_poses(rng, 4000)
    looked_up = table.ranges(poses, beams)
    truth = cast_rays(grid.blocked, grid.resolution, grid.origin, np.repeat(poses[:, 0], beams.size),
                      np.repeat(poses[:, 1], beams.size), (poses[:, 2:3] + beams).ravel(), config.max_range)
    error_cells = np.abs(looked_up.ravel() - truth) / grid.resolution
    rows.append(row("RangeTable beams within one cell of cast_rays", 100.0 * np.mean(error_cells <= 1.0), "%",
                     f"random free poses; 99th percentile {np.quantile(error_cells, 0.99):.2f} cells"))
    rows.append(row("RangeTable median error", float(np.median(error_cells)), "cells",
                     f"= {np.median(error_cells) * grid.resolution * 1000:.2f} mm"))

    for n_particles, target_s in ((2_000, 1e-3), (100_000, 0.1)):
        particles = grid.sample_free_poses(rng, n_particles)
        out = np.empty((n_particles, beams.size))
        seconds = median_seconds(lambda p=particles, o=out: table.ranges(p, beams, out=o), repeats)
        verdict = "meets" if seconds <= target_s else "MISSES"
        rows.append(row(f"RangeTable lookup, {n_particles:,} x {FILTER_BEAMS} beams", 1000.0 * seconds, "ms",
                         f"{n_particles * beams.size / seconds:,.0f} rays/s; {verdict} <= {1000 * target_s:g} ms "
                         "(uniform particles: cache worst case)"))
    return rows


def main() -> None:
    from train.reporting import format_table

    rows = bench_laser()
    print(format_table(rows, ("name", "value", "unit", "comparison")))


if __name__ == "__main__":
    main()
