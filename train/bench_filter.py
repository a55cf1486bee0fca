"""Benchmark of one full filter update (motion + laser + resampling), and its scaling in N.

``bench_filter`` takes the map, the scans and the odometry it replays, so another implementation
(e.g. the PyPI ``amcl`` package, in its own venv) can be timed on exactly the same data; by
default it makes them: poses with clearance on the map, 181-beam scans ray-cast from them.

Each configuration is warmed up first (numba compilation and the range table's build excluded,
the build reported separately), then timed ``repeats`` times; the median is reported (the
machine is shared, so medians, not means). Resampling is forced at every update
(``resample_threshold = 1``) so that every timed update does all three steps.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from filters.maps import OccupancyGrid, load_map
from filters.mcl import CoopMCL, MCLConfig
from filters.messages import LaserScan, OdometryIncrement
from filters.raycast import RangeTable, cast_rays

DEFAULT_MAP = (
    Path(__file__).resolve().parent.parent / "coopmcl_env/data/maps/willow-garage-office/willow-2010-02-18-0.10.yaml"
)
UPDATE_SIZES = (500, 2000, 5000)
SCALING_SIZES = (100, 300, 1000, 3000, 10_000, 30_000, 100_000)


def make_log(grid: OccupancyGrid, n_scans: int = 20, n_rays: int = 181, max_range: float = 8.0, seed: int = 0
             ) -> tuple[list[LaserScan], list[OdometryIncrement], np.ndarray]:
    """Scans ray-cast from ``n_scans`` free poses of a short drive, with their odometry."""
    rng = np.random.default_rng(seed)
    start = grid.sample_free_poses(rng, 1, clearance=0.5)[0]
    poses = [start]
    for _ in range(n_scans - 1):
        p = poses[-1]
        step = np.array([0.03 * math.cos(p[2]), 0.03 * math.sin(p[2]), 0.02])
        poses.append(p + step if not grid.is_blocked((p + step)[None, :2])[0] else p + np.array([0.0, 0.0, 0.2]))
    poses_arr = np.array(poses)
    angles = np.linspace(-math.pi / 2, math.pi / 2, n_rays)
    scans, odometry = [], []
    for k, p in enumerate(poses_arr):
        r = cast_rays(grid.blocked, grid.resolution, grid.origin, p[0], p[1], p[2] + angles, max_range)
        scans.append(LaserScan(0.1 * k, -math.pi / 2, math.pi / (n_rays - 1), max_range, r))
        before = poses_arr[k - 1] if k else p
        odometry.append(OdometryIncrement(0.1 * (k - 1), 0.1 * k, before, p))
    return scans, odometry, poses_arr


def _time_updates(mcl: CoopMCL, scans: Sequence[LaserScan], odometry: Sequence[OdometryIncrement],
                  repeats: int) -> list[float]:
    times = []
    span = odometry[-1].stamp - odometry[0].stamp_before + 0.1
    for k in range(repeats):
        i = k % len(scans)
        shift = (k // len(scans)) * span  # replay the log again later, so the stamps keep increasing
        odom = replace(odometry[i], stamp_before=odometry[i].stamp_before + shift, stamp=odometry[i].stamp + shift)
        started = time.perf_counter()
        mcl.predict(odom)
        mcl.update_laser(scans[i])
        times.append(time.perf_counter() - started)
    return times


def bench_filter(
    grid: OccupancyGrid | None = None,
    scans: Sequence[LaserScan] | None = None,
    odometry: Sequence[OdometryIncrement] | None = None,
    update_sizes: Sequence[int] = UPDATE_SIZES,
    scaling_sizes: Sequence[int] = SCALING_SIZES,
    beams: int = 60,
    repeats: int = 30,
    laser_model: str = "beam",
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Rows ``{"table", "n_particles", "beams", "median_ms", "p90_ms", "hz", "ns_per_particle_beam"}``
    for the update table and the scaling table, plus one ``"range_table"`` row (build s, MiB)."""
    grid = load_map(DEFAULT_MAP) if grid is None else grid
    if scans is None or odometry is None:
        scans, odometry, _ = make_log(grid, seed=seed)
    started = time.perf_counter()
    table = RangeTable.for_grid(grid, scans[0].range_max)
    rows: list[dict[str, Any]] = [{
        "table": "range_table", "map": grid.name, "build_s": round(time.perf_counter() - started, 3),
        "mib": round(table.nbytes / 2**20, 1),
    }]
    for name, sizes in (("update", update_sizes), ("scaling", scaling_sizes)):
        for n in sizes:
            config = MCLConfig(n_particles=int(n), laser_beams=beams, resample_threshold=1.0, laser_model=laser_model)
            mcl = CoopMCL(grid, config, expected_ranges=table)
            mcl.reset_global(np.random.default_rng(seed))
            reps = repeats if n <= 10_000 else max(5, repeats // 3)
            t = np.asarray(_time_updates(mcl, scans, odometry, reps + 2)[2:])  # 2 warm-ups: compilation, caches
            median = float(np.median(t))
            rows.append({
                "table": name, "laser_model": laser_model, "n_particles": int(n), "beams": beams,
                "median_ms": round(median * 1e3, 4), "p90_ms": round(float(np.percentile(t, 90)) * 1e3, 4),
                "hz": round(1.0 / median, 1), "ns_per_particle_beam": round(median * 1e9 / (n * beams), 2),
            })
    return rows


def format_rows(rows: Sequence[dict[str, Any]]) -> str:
    lines = []
    for row in rows:
        if row["table"] == "range_table":
            lines.append(f"range table for {row['map']}: built in {row['build_s']} s, {row['mib']} MiB")
            lines.append(f"{'table':<8} {'N':>8} {'beams':>5} {'median ms':>10} {'p90 ms':>9} {'Hz':>9} "
                         f"{'ns/(N·B)':>9}")
            continue
        lines.append(f"{row['table']:<8} {row['n_particles']:>8} {row['beams']:>5} {row['median_ms']:>10.3f} "
                     f"{row['p90_ms']:>9.3f} {row['hz']:>9.1f} {row['ns_per_particle_beam']:>9.2f}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Time one full MCL update (motion + laser + resampling).")
    parser.add_argument("--map", type=Path, default=DEFAULT_MAP)
    parser.add_argument("--beams", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--laser-model", choices=("beam", "likelihood_field"), default="beam")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    rows = bench_filter(load_map(args.map), beams=args.beams, repeats=args.repeats, laser_model=args.laser_model)
    print(json.dumps(rows, indent=2) if args.json else format_rows(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
