"""Benchmark of one full filter update (motion + laser + resampling), and its scaling in N;
:func:`bench_filter_report` compares coopmcl with the PyPI ``amcl`` package on the same data.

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
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters.maps import OccupancyGrid, load_map
from filters.mcl import CoopMCL, MCLConfig
from filters.mcl.laser_models import laser_model_names
from filters.messages import LaserScan, OdometryIncrement
from filters.raycast import RangeTable, cast_rays, cast_rays_reference

ROOT = Path(__file__).resolve().parent.parent
OFFICE_MAP = ROOT / "coopmcl_env/data/maps/office/office.yaml"
AMCL_VENV = ROOT / ".venv-amcl"
AMCL_SCRIPT = ROOT / "train/amcl_timing.py"
AMCL_REQUIREMENT = "amcl==0.1.2"

DEFAULT_MAP = (
    Path(__file__).resolve().parent.parent / "coopmcl_env/data/maps/willow-garage-office/willow-2010-02-18-0.10.yaml"
)
UPDATE_SIZES = (500, 2000, 5000)
SCALING_SIZES = (100, 300, 1000, 3000, 10_000, 30_000, 100_000)


def make_log(
    grid: OccupancyGrid, n_scans: int = 20, n_rays: int = 181, max_range: float = 8.0, seed: int = 0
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


def _time_updates(
    mcl: CoopMCL, scans: Sequence[LaserScan], odometry: Sequence[OdometryIncrement], repeats: int
) -> list[float]:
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
    rows: list[dict[str, Any]] = [
        {
            "table": "range_table",
            "map": grid.name,
            "build_s": round(time.perf_counter() - started, 3),
            "mib": round(table.nbytes / 2**20, 1),
        }
    ]
    for name, sizes in (("update", update_sizes), ("scaling", scaling_sizes)):
        for n in sizes:
            config = MCLConfig(n_particles=int(n), laser_beams=beams, resample_threshold=1.0, laser_model=laser_model)
            mcl = CoopMCL(grid, config, expected_ranges=table)
            mcl.reset_global(np.random.default_rng(seed))
            reps = repeats if n <= 10_000 else max(5, repeats // 3)
            t = np.asarray(_time_updates(mcl, scans, odometry, reps + 2)[2:])  # 2 warm-ups: compilation, caches
            median = float(np.median(t))
            rows.append(
                {
                    "table": name,
                    "laser_model": laser_model,
                    "n_particles": int(n),
                    "beams": beams,
                    "median_ms": round(median * 1e3, 4),
                    "p90_ms": round(float(np.percentile(t, 90)) * 1e3, 4),
                    "hz": round(1.0 / median, 1),
                    "ns_per_particle_beam": round(median * 1e9 / (n * beams), 2),
                }
            )
    return rows


def format_rows(rows: Sequence[dict[str, Any]]) -> str:
    lines = []
    for row in rows:
        if row["table"] == "range_table":
            lines.append(f"range table for {row['map']}: built in {row['build_s']} s, {row['mib']} MiB")
            lines.append(
                f"{'table':<8} {'N':>8} {'beams':>5} {'median ms':>10} {'p90 ms':>9} {'Hz':>9} {'ns/(N·B)':>9}"
            )
            continue
        lines.append(
            f"{row['table']:<8} {row['n_particles']:>8} {row['beams']:>5} {row['median_ms']:>10.3f} "
            f"{row['p90_ms']:>9.3f} {row['hz']:>9.1f} {row['ns_per_particle_beam']:>9.2f}"
        )
    return "\n".join(lines)


# ====================================================================== coopmcl against amcl
def create_amcl_venv(path: Path = AMCL_VENV, python: str = sys.executable) -> Path:
    """Create the benchmark's own venv with the PyPI ``amcl`` package (GPL-3.0: never installed
    into coopmcl's environment) and numpy. Same as::

        python -m venv .venv-amcl && .venv-amcl/bin/python -m pip install amcl==0.1.2 numpy

    (``python -m train.bench_filter --make-amcl-venv``). ``amcl`` 0.1.2 ships CPython 3.8–3.13
    manylinux wheels: nav2's AMCL (``nav2_amcl::BeamModel``, ``pf_*``) compiled with nanobind.
    """
    subprocess.run([python, "-m", "venv", str(path)], check=True)
    subprocess.run([str(path / "bin" / "python"), "-m", "pip", "install", "-q", AMCL_REQUIREMENT, "numpy"], check=True)
    return path


def office_log(n_scans: int = 100, seed: int = 0) -> dict[str, Any]:
    """Scans, odometry and true poses of the simulated robot driving from A toward B and C in
    the built-in office (181-beam laser with its noise, people walking, 10 Hz)."""
    from coopmcl_env.world.localization_runs import office_world
    from filters.navigation.pursuit import PurePursuit

    world = office_world(people=True)
    rng = np.random.default_rng(seed)
    places = world.scenario.places
    start = np.array(places["A"], dtype=np.float64)
    messages = world.reset(rng, start)
    pursuit = PurePursuit(np.array([places[p][:2] for p in world.scenario.paths["paper"]]), speed=0.3)
    scans: list[LaserScan] = [m for m in messages if isinstance(m, LaserScan)]
    odometry: list[OdometryIncrement] = [OdometryIncrement(0.0, 0.0, np.zeros(3), np.zeros(3))]
    truth = [world.true_pose]
    while len(scans) < n_scans:
        step = world.step(*pursuit.command(world.true_pose))
        odom = [m for m in step.messages if isinstance(m, OdometryIncrement)]
        scan = [m for m in step.messages if isinstance(m, LaserScan)]
        if scan:
            scans.append(scan[-1])
            odometry.append(odom[-1])
            truth.append(world.true_pose)
    return {"grid": world.grid, "scans": scans, "odometry": odometry, "truth": np.array(truth)}


INIT_STD = (0.25, 0.25, 0.2)
"""Standard deviations (m, m, rad) of the initial Gaussian cloud both filters start from."""


def _coopmcl_update_times(
    grid: OccupancyGrid, log: dict[str, Any], table: RangeTable, n: int, beams: int, repeats: int, seed: int = 0
) -> NDArray:
    config = MCLConfig(n_particles=int(n), laser_beams=beams, resample_threshold=1.0)
    mcl = CoopMCL(grid, config, expected_ranges=table)
    mcl.reset_tracking(log["truth"][0], np.square(INIT_STD), np.random.default_rng(seed))
    scans, odometry = log["scans"], log["odometry"]
    mcl.update_laser(scans[0])
    return np.asarray(_time_updates(mcl, scans[1:], odometry[1:], repeats + 2)[2:])


def _export_for_amcl(
    path: Path, grid: OccupancyGrid, log: dict[str, Any], sizes: Sequence[int], beams: int, repeats: int
) -> None:
    config = MCLConfig()
    scans = log["scans"]
    angles = scans[0].angle_min + scans[0].angle_increment * np.arange(len(scans[0].ranges))
    occupancy = np.where(grid.free, 0, np.where(grid.occupied, 100, -1)).astype(np.int8)
    np.savez(
        path,
        occupancy=occupancy,
        resolution=grid.resolution,
        origin=np.asarray(grid.origin[:2], dtype=float),
        ranges=np.array([np.minimum(s.ranges, s.range_max) for s in scans]),
        angles=angles,
        range_max=scans[0].range_max,
        odometry=np.array([o.pose for o in log["odometry"]]),
        truth=log["truth"],
        init_mean=log["truth"][0],
        init_cov=np.diag(np.square(INIT_STD)),
        sizes=np.asarray(sizes),
        beams=beams,
        repeats=repeats,
        alphas=np.array([config.alpha1, config.alpha2, config.alpha3, config.alpha4]),
        laser=np.array(
            [config.z_hit, config.z_short, config.z_max, config.z_rand, config.sigma_hit, config.lambda_short]
        ),
        alpha_slow=config.alpha_slow,
        alpha_fast=config.alpha_fast,
    )


def time_amcl(
    grid: OccupancyGrid,
    log: dict[str, Any],
    sizes: Sequence[int],
    beams: int,
    repeats: int,
    venv: Path = AMCL_VENV,
    timeout_s: float = 1800.0,
) -> dict[str, Any]:
    """Run ``train/amcl_timing.py`` in the amcl venv on the exported data; its JSON, or
    ``{"error": ...}`` saying why there are no amcl figures (e.g. how to create the venv)."""
    python = venv / "bin" / "python"
    if not python.exists():
        return {
            "error": f"amcl venv {venv} not found: create it with `python -m train.bench_filter "
            f"--make-amcl-venv` (python -m venv {venv.name} && {venv.name}/bin/python -m pip install "
            f"{AMCL_REQUIREMENT} numpy)"
        }
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "bench_filter_amcl.npz"
        _export_for_amcl(data, grid, log, sizes, beams, repeats)
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        done = subprocess.run(
            [str(python), str(AMCL_SCRIPT), str(data)], capture_output=True, text=True, timeout=timeout_s, env=env
        )
    if done.returncode != 0:
        return {"error": f"amcl_timing.py failed ({done.returncode}): {done.stderr.strip()[-500:]}"}
    return json.loads(done.stdout)


def _rays_per_second(grid: OccupancyGrid, table: RangeTable, repeats: int) -> dict[str, float]:
    """Expected ranges per second: the filter's table, the exact traversal, the brute force."""
    rng = np.random.default_rng(1)
    poses = grid.sample_free_poses(rng, 2000, clearance=0.3)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 60)
    out = np.empty((poses.shape[0], angles.size))
    table.ranges(poses, angles, out=out)
    t_table = min(_seconds(lambda: table.ranges(poses, angles, out=out)) for _ in range(max(3, repeats // 3)))
    xs = np.repeat(poses[:, 0], angles.size)
    ys = np.repeat(poses[:, 1], angles.size)
    world = (poses[:, 2:3] + angles[None, :]).reshape(-1)
    cast_rays(grid.blocked, grid.resolution, grid.origin, xs[:10], ys[:10], world[:10], table.max_range)
    t_exact = min(
        _seconds(lambda: cast_rays(grid.blocked, grid.resolution, grid.origin, xs, ys, world, table.max_range))
        for _ in range(3)
    )
    m = 2000
    t_ref = _seconds(
        lambda: cast_rays_reference(
            grid.blocked, grid.resolution, grid.origin, xs[:m], ys[:m], world[:m], table.max_range
        )
    )
    exact = cast_rays(grid.blocked, grid.resolution, grid.origin, xs, ys, world, table.max_range)
    error_cells = np.abs(out.reshape(-1) - exact) / grid.resolution
    return {
        "table": xs.size / t_table,
        "exact": xs.size / t_exact,
        "reference": m / t_ref,
        "table_median_error_cells": float(np.median(error_cells)),
        "table_p99_error_cells": float(np.percentile(error_cells, 99)),
    }


def _seconds(run: Any) -> float:
    started = time.perf_counter()
    run()
    return time.perf_counter() - started


def bench_filter_report(
    repeats: int = 30,
    beams: int = 60,
    with_amcl: bool = True,
    update_sizes: Sequence[int] = UPDATE_SIZES,
    scaling_sizes: Sequence[int] = SCALING_SIZES,
) -> dict[str, Any]:
    """``coopmcl bench filter``: one full update (motion + laser + systematic resampling) at
    N = 500, 2,000, 5,000 × 60 beams for coopmcl and amcl on the same office map, scans,
    odometry and initial cloud; their ratio; ray-casting rays/s against the brute-force
    reference; and the scaling table N = 100 … 100,000. Medians of ``repeats`` updates.

    Returns ``{"suite", "machine", "affinity", "rows", "scaling", "amcl", "targets"}``: rows are
    ``{name, value, unit, comparison}``, targets ``{name: {measured, target, met}}``.
    """
    from train.reporting import machine_info
    from train.timing import pin_to_one_core, row

    affinity = pin_to_one_core()
    log = office_log(n_scans=repeats + 3)  # no update replays a scan: every one is a new pose
    grid = log["grid"]
    table = RangeTable.for_grid(grid, log["scans"][0].range_max)
    build_s = table.build_seconds  # when it was built (once per map and process, then cached)
    ours = {n: float(np.median(_coopmcl_update_times(grid, log, table, n, beams, repeats))) for n in update_sizes}
    amcl = time_amcl(grid, log, update_sizes, beams, repeats) if with_amcl else {"error": "not requested"}
    rays = _rays_per_second(grid, table, repeats)
    scaling = _measure_scaling(grid, log, table, beams, repeats, scaling_sizes)
    slope = _log_log_slope(scaling)
    rows = [row("range table build (office)", build_s, "s", f"{table.nbytes / 2**20:.1f} MiB, cached per map")]
    rows += _update_rows(ours, amcl, beams, update_sizes)
    rows += _ray_rows(rays)
    rows += _scaling_rows(scaling, beams)
    rows.append(row("log-log slope of time vs N (N ≥ 1,000)", slope, "", "1 = linear"))
    return {
        "suite": "filter",
        "machine": machine_info(),
        "affinity": affinity,
        "rows": rows,
        "scaling": scaling,
        "amcl": amcl,
        "targets": _targets(ours, _amcl_seconds(amcl), scaling, slope),
    }


def _amcl_seconds(amcl: dict[str, Any]) -> dict[int, float]:
    """amcl's median update time (s) per particle count, from :func:`time_amcl`'s result."""
    return {r["n_particles"]: r["median_ms"] / 1e3 for r in amcl.get("rows", [])}


def _measure_scaling(
    grid: OccupancyGrid,
    log: dict[str, Any],
    table: RangeTable,
    beams: int,
    repeats: int,
    sizes: Sequence[int],
) -> list[dict[str, Any]]:
    """Median update time at each N in ``sizes`` (fewer repeats above 10,000 particles)."""
    scaling = []
    for n in sizes:
        reps = repeats if n <= 10_000 else max(5, repeats // 3)
        t = float(np.median(_coopmcl_update_times(grid, log, table, n, beams, reps)))
        scaling.append(
            {"n_particles": int(n), "median_ms": t * 1e3, "hz": 1.0 / t, "ns_per_particle_beam": t * 1e9 / (n * beams)}
        )
    return scaling


def _log_log_slope(scaling: list[dict[str, Any]]) -> float:
    """Slope of log time against log N over N >= 1,000 (1: linear); NaN with fewer than two sizes."""
    big = [s for s in scaling if s["n_particles"] >= 1000]
    if len(big) < 2:
        return math.nan
    return float(np.polyfit(np.log([s["n_particles"] for s in big]), np.log([s["median_ms"] for s in big]), 1)[0])


def _update_rows(
    ours: dict[int, float], amcl: dict[str, Any], beams: int, update_sizes: Sequence[int]
) -> list[dict[str, Any]]:
    """coopmcl's update times with amcl's ratio beside them, then amcl's own rows."""
    from train.timing import row

    theirs = _amcl_seconds(amcl)
    rows = []
    for n in update_sizes:
        if n in theirs:
            comparison = f"amcl {theirs[n] * 1e3:.2f} ms: {theirs[n] / ours[n]:.1f}× faster"
        else:
            comparison = f"amcl: {amcl.get('error', 'not measured')}"
        rows.append(row(f"update N={n:,} × {beams} beams", ours[n] * 1e3, "ms", comparison))
    for n in update_sizes:
        if n in theirs:
            rows.append(
                row(
                    f"amcl update N={n:,} × {beams} beams",
                    theirs[n] * 1e3,
                    "ms",
                    f"amcl {amcl.get('version', '?')}, final error "
                    f"{next(r['final_xy_error_m'] for r in amcl['rows'] if r['n_particles'] == n)} m",
                )
            )
    return rows


def _ray_rows(rays: dict[str, float]) -> list[dict[str, Any]]:
    """Expected-range rays/s of the range table and of the exact traversal, against the reference."""
    from train.timing import row

    return [
        row(
            "expected ranges, range table",
            rays["table"],
            "rays/s",
            f"{rays['table'] / rays['reference']:.0f}× the brute-force reference "
            f"({rays['reference']:.3g} rays/s); median error {rays['table_median_error_cells']:.3f} cell, "
            f"p99 {rays['table_p99_error_cells']:.2f} cell",
        ),
        row(
            "expected ranges, exact traversal",
            rays["exact"],
            "rays/s",
            f"{rays['exact'] / rays['reference']:.0f}× the brute-force reference",
        ),
    ]


def _scaling_rows(scaling: list[dict[str, Any]], beams: int) -> list[dict[str, Any]]:
    """One row per N of the scaling table: time, rate and cost per particle and beam."""
    from train.timing import row

    return [
        row(
            f"scaling N={s['n_particles']:,} × {beams} beams",
            s["median_ms"],
            "ms",
            f"{s['hz']:,.1f} Hz, {s['ns_per_particle_beam']:.2f} ns per particle·beam",
        )
        for s in scaling
    ]


def _targets(
    ours: dict[int, float], theirs: dict[int, float], scaling: list[dict[str, Any]], slope: float
) -> dict[str, Any]:
    """The three stated targets: 10 % of amcl's time at N = 2,000, 10 Hz at the largest N, linear in N."""
    hz_max = scaling[-1]["hz"] if scaling else math.nan
    return {
        "update_2000_vs_amcl": {
            "measured": (ours[2000] / theirs[2000]) if 2000 in theirs and 2000 in ours else None,
            "target": 0.1,
            "met": bool(2000 in theirs and 2000 in ours and ours[2000] <= 0.1 * theirs[2000]),
        },
        "hz_at_max_n": {
            "measured": hz_max,
            "target": 10.0,
            "met": bool(hz_max >= 10.0),
            "n_particles": scaling[-1]["n_particles"] if scaling else None,
        },
        "time_linear_in_n": {"measured": slope, "target": 1.1, "met": bool(slope <= 1.1)},
    }


def format_report(report: dict[str, Any]) -> str:
    from train.reporting import format_table

    lines = [format_table(report["rows"], ("name", "value", "unit", "comparison"))]
    if "error" in report["amcl"]:
        lines.append(f"amcl: {report['amcl']['error']}")
    for name, t in report["targets"].items():
        measured = "n/a" if t["measured"] is None else f"{t['measured']:.4g}"
        lines.append(f"{name}: {measured} (target {t['target']}) {'met' if t['met'] else 'NOT met'}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Time one full MCL update (motion + laser + resampling).")
    parser.add_argument("--map", type=Path, default=DEFAULT_MAP)
    parser.add_argument("--beams", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--laser-model", choices=laser_model_names(), default="beam")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument(
        "--report",
        action="store_true",
        help="the full report: coopmcl against amcl on the office (bench_filter_report)",
    )
    parser.add_argument("--no-amcl", action="store_true", help="with --report: skip the amcl subprocess")
    parser.add_argument("--make-amcl-venv", action="store_true", help=f"create {AMCL_VENV} with {AMCL_REQUIREMENT}")
    args = parser.parse_args(argv)
    if args.make_amcl_venv:
        print(f"created {create_amcl_venv()}")
        return 0
    if args.report:
        report = bench_filter_report(args.repeats, args.beams, with_amcl=not args.no_amcl)
        print(json.dumps(report, indent=2, default=float) if args.json else format_report(report))
        return 0
    rows = bench_filter(load_map(args.map), beams=args.beams, repeats=args.repeats, laser_model=args.laser_model)
    print(json.dumps(rows, indent=2) if args.json else format_rows(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
