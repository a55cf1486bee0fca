"""Time the PyPI ``amcl`` package (nav2's AMCL in C++, nanobind bindings; GPL-3.0) on data that
``train/bench_filter.py`` exported, so both filters are measured on the same map and scans.

Runs **only** inside the benchmark's own venv (``.venv-amcl``, see
``train.bench_filter.create_amcl_venv``): ``amcl`` is GPL and never a dependency of coopmcl. This
file imports nothing of coopmcl, only numpy and amcl::

    .venv-amcl/bin/python train/amcl_timing.py data.npz      # prints one JSON object

The npz holds: ``occupancy`` (H, W) int8 (0 free, 100 occupied, −1 unknown; row 0 at the map's
``origin`` y, as a ROS OccupancyGrid), ``resolution``, ``origin`` (2,); ``ranges`` (S, B) and
``angles`` (B,) of S scans, ``range_max``; ``odometry`` (S, 3) odometry poses at the scans,
``truth`` (S, 3) true poses (to check that amcl tracks, i.e. that the conventions agree);
``init_mean`` (3,), ``init_cov`` (3, 3) of the initial particle cloud; ``sizes`` (K,) particle
counts; ``beams``; ``repeats``; ``alphas`` (4,); ``laser`` (z_hit, z_short, z_max, z_rand,
sigma_hit, lambda_short); ``alpha_slow``, ``alpha_fast``.

What is timed: one ``AMCL.update(scan, odom_pose)`` — nav2's odometry motion model, its beam
model over ``max_beams`` beams (ray marching in the map per particle and beam), and its
resampling — with ``min_particles = max_particles = N`` so the set size stays N. The scans and
odometry are converted to amcl's types before timing; two warm-up updates are not timed.
"""

from __future__ import annotations

import json
import math
import sys
import time
from importlib.metadata import version

import amcl
import numpy as np


def _grid(occupancy: np.ndarray, resolution: float, origin: np.ndarray) -> amcl.OccupancyGrid:
    return amcl.create_occupancy_grid_from_list(
        occupancy.astype(int).tolist(), float(resolution), float(origin[0]), float(origin[1])
    )


def _scans(ranges: np.ndarray, angles: np.ndarray, range_max: float) -> list:
    return [
        amcl.create_laser_scan_from_list([[float(r), float(a)] for r, a in zip(row, angles, strict=True)], range_max)
        for row in ranges
    ]


def time_amcl(data: dict) -> dict:
    """Per particle count: median and p90 of one update (ms), and the final tracking error."""
    grid = _grid(data["occupancy"], data["resolution"], data["origin"])
    range_max = float(data["range_max"])
    scans = _scans(data["ranges"], data["angles"], range_max)
    odometry = [amcl.Vector3D(*map(float, p)) for p in data["odometry"]]
    truth = data["truth"]
    a1, a2, a3, a4 = (float(a) for a in data["alphas"])
    z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short = (float(v) for v in data["laser"])
    cov = amcl.Matrix3D()
    cov.from_list(np.asarray(data["init_cov"], dtype=float).tolist())
    mean = amcl.Vector3D(*map(float, data["init_mean"]))
    repeats = int(data["repeats"])
    rows = []
    for n in (int(v) for v in data["sizes"]):
        motion = amcl.MotionParameters(a1, a2, a3, a4, 0.0)
        laser = amcl.LaserParameters(z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short, 0.05, int(data["beams"]))
        loc = amcl.AMCL(n, n, float(data["alpha_slow"]), float(data["alpha_fast"]), motion, laser, "differential")
        loc.set_map(grid)
        loc.set_laser_pose(amcl.Vector3D(0.0, 0.0, 0.0))
        loc.set_initial_pose(mean, cov)
        times = []
        last = 0
        for k in range(repeats + 2):
            i = k % len(scans)
            started = time.perf_counter()
            loc.update(scans[i], odometry[i])
            elapsed = time.perf_counter() - started
            if k >= 2:
                times.append(elapsed)
            last = i
        pose = loc.get_pose_mean()
        error = math.hypot(pose.x - truth[last][0], pose.y - truth[last][1])
        t = np.asarray(times) * 1e3
        rows.append(
            {
                "n_particles": n,
                "median_ms": float(np.median(t)),
                "p90_ms": float(np.percentile(t, 90)),
                "repeats": len(times),
                "final_xy_error_m": round(error, 4),
            }
        )
    return {"package": "amcl", "version": version("amcl"), "rows": rows}


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: amcl_timing.py data.npz", file=sys.stderr)
        return 2
    with np.load(args[0]) as npz:
        data = {key: npz[key] for key in npz.files}
    print(json.dumps(time_amcl(data)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
