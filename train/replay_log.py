"""``coopmcl replay-log LOG``: real scans and real wheel odometry (a CARMEN log, e.g. the Intel
Research Lab's, or a ROS 2 bag) replayed through the robot's filter, scored against the log's
corrected poses (a bag's ground-truth topic).

A ROS 2 bag (a rosbag2 folder, sqlite3 or MCAP storage, or a bare ``.mcap``/``.db3`` file) is read
by :mod:`filters.logs.rosbag`: ``sensor_msgs/LaserScan`` on ``--scan-topic``, ``nav_msgs/Odometry``
(or ``/tf`` ``odom`` → ``base_link``) on ``--odom-topic`` and the ground truth on
``--truth-topic``. ``coopmcl convert-log`` writes a CARMEN log as such a bag.

Three figures:

1. **Position tracking** from the first corrected pose over the whole log: position and heading
   error of the estimate (the heaviest cluster's mean) against the corrected pose at every scan.
2. **Global localization** from a uniform belief, started at K scans spread evenly over the log:
   localized when the cluster estimate is within 0.25 m and 0.25 rad of the corrected pose and
   stays so for the next 4 scans (or to the end of the window); the fraction localized within the
   window (60 scans) and the median number of scans needed (0: after the first scan's update).
3. **Update rate** (odometry predict + laser update, resampling forced every update as in
   ``coopmcl bench filter``) at N particles on the real scans, next to the same on scans
   ray-cast in the simulated office, same N, beams and configuration, in the same run.

The filter sees only the messages (``LaserScan``, ``OdometryIncrement``); the corrected poses
set the initial belief of the tracking run and score — nothing else.

**Filter configuration for real data** (``MCLConfig`` arguments, defaults untouched): the beam
model with σ_hit = 0.15 m and the scan weighted as 10 independent beams (of 60 used); global
localization uses KLD-sampling from 100,000 uniform particles down to 500 (at 50,000, 80–85 % of
the 20 starts localized, seed-dependent). The likelihood field (same σ and weighting) lost the
track within a few scans on this map: it measures distances to *blocked* cells and unknown
counts as blocked, so end points that overshoot a wall into the unknown space behind it score as
hits, and injected particles in the wrong place can outscore the true pose. The motion α's stay
0.2: odometry is predicted per ``ODOM`` line (~0.2 s apart), not chained per scan — the variance
form α·δ² applied to a chained 180° turn between two scans gives a 1.4 rad heading spread and
lost the track.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters.geometry import pose_errors, wrap_angle
from filters.logs.carmen import USABLE_RANGE, CarmenLogError, CarmenReader, ScanStep, scan_steps
from filters.logs.rosbag import BagLogError, BagTopics, is_bag, read_bag
from filters.maps import MapFileError, OccupancyGrid, load_map
from filters.mcl import CoopMCL, MCLConfig
from filters.runtime import RobotRuntime
from train.reporting import add_json_option, emit, format_table, machine_info

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_MAP = ROOT / "coopmcl_env/data/maps/intel-lab/intel-lab.yaml"
OFFICE_MAP = ROOT / "coopmcl_env/data/maps/office/office.yaml"

REAL_DATA_CONFIG: dict[str, Any] = {
    "laser_model": "beam",
    "laser_beams": 60,
    "laser_effective_beams": 10.0,
    "sigma_hit": 0.15,
}
"""``MCLConfig`` arguments for real scans (see the module docstring)."""

INITIAL_STD = (0.05, 0.05, 0.03)
"""Standard deviations (m, m, rad) of the tracking run's initial cloud around the first corrected pose."""

LOCALIZED_XY = 0.25
LOCALIZED_THETA = 0.25
CONFIRM_SCANS = 5
TRACKING_TARGET_MEAN = 0.10
TRACKING_TARGET_MAX = 0.5
GLOBAL_TARGET = 0.8


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "replay-log",
        help="replay a CARMEN log or a ROS 2 bag (e.g. the Intel lab) through the filter, scored against its "
        "corrected poses",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument(
        "log",
        type=Path,
        metavar="LOG",
        help="CARMEN log (plain or .gz) with FLASER and ODOM lines, or a ROS 2 bag (folder, .mcap or .db3)",
    )
    parser.add_argument("--map", type=Path, default=DEFAULT_MAP, help=f"map_server YAML (default: {DEFAULT_MAP.name})")
    parser.add_argument(
        "--particles",
        type=_positive_int,
        default=2000,
        help="particles of the tracking run and of the update-rate figure (default 2000)",
    )
    parser.add_argument(
        "--global-particles",
        type=_positive_int,
        default=100_000,
        help="KLD-sampling's maximum (the initial uniform set) in global localization (default 100000)",
    )
    parser.add_argument(
        "--global-starts",
        type=_nonnegative_int,
        default=20,
        help="global localization runs, started at scans spread over the log (default 20; 0: none)",
    )
    parser.add_argument("--window", type=_positive_int, default=60, help="scans per global run (default 60)")
    parser.add_argument(
        "--max-range",
        type=float,
        default=USABLE_RANGE,
        help=f"usable laser range (m); no-return and longer readings become max-range (default {USABLE_RANGE:g})",
    )
    defaults = BagTopics()
    bag = parser.add_argument_group("ROS 2 bags")
    bag.add_argument("--scan-topic", default=defaults.scan, help=f"sensor_msgs/LaserScan (default {defaults.scan})")
    bag.add_argument(
        "--odom-topic",
        default=defaults.odometry,
        help=f"nav_msgs/Odometry, or tf2_msgs/TFMessage such as /tf (default {defaults.odometry})",
    )
    bag.add_argument("--odom-frame", default=defaults.odom_frame, help="odometry frame of a /tf topic (default odom)")
    bag.add_argument("--base-frame", default=defaults.base_frame, help="robot frame of a /tf topic (default base_link)")
    bag.add_argument(
        "--truth-topic",
        default=defaults.truth,
        help=f"ground truth: PoseStamped, PoseWithCovarianceStamped or Odometry (default {defaults.truth})",
    )
    bag.add_argument(
        "--truth-tolerance",
        type=float,
        default=defaults.truth_tolerance,
        help=f"seconds between a scan and its truth pose at most (default {defaults.truth_tolerance})",
    )
    parser.add_argument(
        "--no-bridge-anchors",
        action="store_true",
        help="odometry only between consecutive non-anchor ODOM lines (drops the motion out of anchors)",
    )
    parser.add_argument(
        "--timing-updates",
        type=_nonnegative_int,
        default=40,
        help="updates timed for the update-rate figures (default 40; 0: skip)",
    )
    parser.add_argument(
        "--skip-bad", action="store_true", help="skip and count unreadable log lines instead of failing"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("replay-log-output"), help="folder for the plot and the JSON")
    add_json_option(parser)
    parser.set_defaults(run=run)
    return parser


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def _nonnegative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


# ---------------------------------------------------------------------- the runs
def read_log(
    path: Path, max_range: float, skip_bad: bool, bridge_anchors: bool, topics: BagTopics | None = None
) -> tuple[list[ScanStep], dict]:
    """All scan steps of a log (CARMEN, or a ROS 2 bag read with ``topics``) and the reader's
    counts; unreadable logs end the job with a message."""
    if is_bag(path):
        try:
            steps, stats = read_bag(path, topics or BagTopics(), max_range)
        except BagLogError as exc:
            raise SystemExit(f"replay-log: {exc}") from exc
        if len(steps) < 2:
            raise SystemExit(f"replay-log: {path}: {len(steps)} scan(s); at least 2 are needed")
        return steps, stats.as_dict()
    try:
        reader = CarmenReader(path, skip_bad=skip_bad)
        steps = list(scan_steps(reader, max_range=max_range, bridge_anchors=bridge_anchors))
    except (CarmenLogError, FileNotFoundError) as exc:
        raise SystemExit(f"replay-log: {exc}") from exc
    if len(steps) < 2:
        raise SystemExit(f"replay-log: {path}: {len(steps)} FLASER scan(s); at least 2 are needed")
    return steps, reader.stats.as_dict()


#: The share of the log's true poses that may stand off the map's free floor (its ground truth
#: grazes walls drawn thick): beyond it the map is not the log's building.
MAX_OFF_FLOOR_SHARE = 0.05


def check_map_fits(grid: OccupancyGrid, steps: Sequence[ScanStep], map_path: Path) -> None:
    """End the job with a message when the log's true poses do not stand on the map's free floor:
    another building's map, or one too small, scores a filter that cannot be right."""
    xy = np.array([step.corrected_pose[:2] for step in steps], dtype=np.float64)
    inside = grid.in_bounds(grid.world_to_cell(xy))
    off = float(grid.is_blocked(xy).mean())
    if off > MAX_OFF_FLOOR_SHARE:
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        raise SystemExit(
            f"replay-log: --map {map_path}: {off:.0%} of the log's true poses are off its free floor "
            f"({int((~inside).sum())} outside its {grid.width_m:.1f} × {grid.height_m:.1f} m, origin "
            f"({grid.origin[0]:.1f}, {grid.origin[1]:.1f})); the poses span x {lo[0]:.1f}…{hi[0]:.1f}, "
            f"y {lo[1]:.1f}…{hi[1]:.1f} m. Is it the map of the log's building?"
        )


def _errors(estimate: NDArray[np.float64], truth: NDArray[np.float64]) -> tuple[float, float]:
    return math.hypot(estimate[0] - truth[0], estimate[1] - truth[1]), abs(float(wrap_angle(estimate[2] - truth[2])))


def _advance(robot: RobotRuntime, step: ScanStep, first: bool) -> None:
    """Feed the robot one scan step of the log: its odometry since the last scan, then the scan."""
    robot.receive([step.scan] if first else [*step.increments, step.scan])


def track(grid: OccupancyGrid, steps: Sequence[ScanStep], config: MCLConfig, rng: np.random.Generator) -> dict:
    """Position tracking over the whole log from the first corrected pose."""
    mcl = CoopMCL(grid, config)
    mcl.reset_tracking(steps[0].corrected_pose, np.square(INITIAL_STD), rng)
    robot = RobotRuntime(mcl)
    estimates = np.empty((len(steps), 3))
    seconds = np.empty(len(steps))
    for k, step in enumerate(steps):
        started = time.perf_counter()
        _advance(robot, step, first=k == 0)
        seconds[k] = time.perf_counter() - started
        estimates[k] = mcl.estimate("cluster").mean
    truth = np.array([s.corrected_pose for s in steps])
    position, heading = pose_errors(estimates, truth)
    stamps = np.array([s.scan.stamp for s in steps])
    return {
        "scans": len(steps),
        "odometry_increments": int(sum(s.n_increments for s in steps)),
        "duration_s": float(stamps[-1] - stamps[0]),
        "position_error_mean_m": float(position.mean()),
        "position_error_max_m": float(position.max()),
        "position_error_p95_m": float(np.percentile(position, 95)),
        "heading_error_mean_rad": float(heading.mean()),
        "heading_error_max_rad": float(heading.max()),
        "worst_scan": int(position.argmax()),
        "processing_s": float(seconds[1:].sum()),
        "series": {
            "stamp_s": stamps - stamps[0],
            "position_error_m": position,
            "heading_error_rad": heading,
            "estimate": estimates,
            "corrected": truth,
        },
    }


def start_scans(n_scans: int, k: int, window: int) -> NDArray[np.int64]:
    """``k`` start indices spread evenly so that each window of scans fits in the log."""
    last = max(n_scans - window, 0)
    return np.unique(np.round(np.linspace(0, last, k)).astype(np.int64)) if k else np.zeros(0, dtype=np.int64)


def localize_globally(
    grid: OccupancyGrid,
    steps: Sequence[ScanStep],
    config: MCLConfig,
    starts: Sequence[int],
    window: int,
    seeds: Sequence[np.random.SeedSequence],
) -> dict:
    """Global localization runs from a uniform belief at each start scan."""
    runs = []
    for start, seed in zip(starts, seeds, strict=True):
        mcl = CoopMCL(grid, config)
        mcl.reset_global(np.random.default_rng(seed))
        robot = RobotRuntime(mcl)
        within = []
        span = steps[start : start + window]
        for k, step in enumerate(span):
            _advance(robot, step, first=k == 0)
            xy, theta = _errors(mcl.estimate("cluster").mean, step.corrected_pose)
            within.append(xy <= LOCALIZED_XY and theta <= LOCALIZED_THETA)
        ok = np.array(within)
        needed = next((k for k in range(ok.size) if ok[k : k + CONFIRM_SCANS].all()), None)
        runs.append(
            {
                "start_scan": int(start),
                "scans_needed": needed,
                "localized_at_end": bool(ok[-1]),
                "final_particles": mcl.n_particles,
            }
        )
    needed = [r["scans_needed"] for r in runs if r["scans_needed"] is not None]
    return {
        "runs": runs,
        "starts": len(runs),
        "window_scans": window,
        "fraction_localized": float(len(needed) / len(runs)) if runs else float("nan"),
        "median_scans_needed": float(np.median(needed)) if needed else None,
        "fraction_localized_at_end": float(np.mean([r["localized_at_end"] for r in runs])) if runs else float("nan"),
    }


def _time_updates(mcl: CoopMCL, scans: Sequence[Any], odometry: Sequence[Any], repeats: int) -> NDArray[np.float64]:
    """Seconds of (predict + update_laser) over ``repeats`` consecutive steps, after 2 warm-ups."""
    times = []
    for k in range(repeats + 2):
        i = k % len(scans)
        started = time.perf_counter()
        if odometry[i] is not None:
            mcl.predict(odometry[i])
        mcl.update_laser(scans[i])
        times.append(time.perf_counter() - started)
    return np.asarray(times[2:])


def update_rates(grid: OccupancyGrid, steps: Sequence[ScanStep], config: MCLConfig, repeats: int, seed: int) -> dict:
    """Median update time on the real scans and on simulated office scans, same N, beams, config."""
    from train.bench_filter import make_log

    # Every timed step must be a full update: resampling forced (as ``bench filter`` does), and no
    # scan skipped for too little motion (``update_min_*``, where the filter has them).
    forced = {"resample_threshold": 1.0, "update_min_distance": 0.0, "update_min_angle": 0.0}
    values = _config_dict(config)
    timed = MCLConfig(**{**values, **{k: v for k, v in forced.items() if k in values}})
    first = min(len(steps) // 3, max(len(steps) - repeats - 3, 0))
    chunk = steps[first : first + repeats + 3]
    mcl = CoopMCL(grid, timed)
    mcl.reset_tracking(chunk[0].corrected_pose, np.square(INITIAL_STD), np.random.default_rng(seed))
    mcl.update_laser(chunk[0].scan)
    real = _time_updates(mcl, [s.scan for s in chunk[1:]], [s.odometry for s in chunk[1:]], repeats)

    office = load_map(OFFICE_MAP)
    n_rays = steps[0].scan.ranges.size
    scans, odometry, poses = make_log(office, n_scans=repeats + 3, n_rays=n_rays, max_range=8.0, seed=seed)
    sim = CoopMCL(office, timed)
    sim.reset_tracking(poses[0], np.square(INITIAL_STD), np.random.default_rng(seed))
    sim.update_laser(scans[0])
    simulated = _time_updates(sim, scans[1:], odometry[1:], repeats)

    def figures(t: NDArray[np.float64]) -> dict[str, float]:
        median = float(np.median(t))
        return {"median_ms": median * 1e3, "p90_ms": float(np.percentile(t, 90)) * 1e3, "hz": 1.0 / median}

    return {
        "n_particles": timed.n_particles,
        "beams_used": timed.laser_beams,
        "scan_beams": n_rays,
        "laser_model": timed.laser_model,
        "updates": repeats,
        "real": {"map": grid.name, "range_max_m": float(steps[0].scan.range_max), **figures(real)},
        "simulated": {"map": office.name, "range_max_m": 8.0, **figures(simulated)},
    }


def _config_dict(config: MCLConfig) -> dict[str, Any]:
    from dataclasses import fields

    return {f.name: getattr(config, f.name) for f in fields(config)}


# ---------------------------------------------------------------------- plot
def plot(grid: OccupancyGrid, tracking: dict, global_runs: dict | None, steps: Sequence[ScanStep], path: Path) -> Path:
    """Estimated and corrected trajectories on the map, errors over time, global starts marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = tracking["series"]
    image = np.full(grid.shape, 0.75)
    image[grid.free] = 1.0
    image[grid.occupied] = 0.0
    extent = (grid.origin[0], grid.origin[0] + grid.width_m, grid.origin[1], grid.origin[1] + grid.height_m)
    fig, (ax_map, ax_err) = plt.subplots(1, 2, figsize=(15, 6.5), gridspec_kw={"width_ratios": [1, 1.3]})
    ax_map.imshow(image, cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent, interpolation="nearest")
    corrected, estimate = series["corrected"], series["estimate"]
    ax_map.plot(corrected[:, 0], corrected[:, 1], "-", color="tab:green", lw=1.2, label="corrected (ground truth)")
    ax_map.plot(estimate[:, 0], estimate[:, 1], "--", color="tab:red", lw=1.0, label="MCL estimate (tracking)")
    if global_runs and global_runs["runs"]:
        xy = np.array([steps[r["start_scan"]].corrected_pose[:2] for r in global_runs["runs"]])
        ok = np.array([r["scans_needed"] is not None for r in global_runs["runs"]])
        ax_map.scatter(
            *xy[ok].T, marker="o", s=30, facecolors="none", edgecolors="tab:blue", label="global start: localized"
        )
        ax_map.scatter(*xy[~ok].T, marker="x", s=30, color="tab:orange", label="global start: not localized")
    pad = 1.5
    ax_map.set_xlim(corrected[:, 0].min() - pad - 3, corrected[:, 0].max() + pad + 3)
    ax_map.set_ylim(corrected[:, 1].min() - pad - 3, corrected[:, 1].max() + pad + 3)
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("x (m)")
    ax_map.set_ylabel("y (m)")
    ax_map.set_title(f"{grid.name}: trajectories")
    ax_map.legend(loc="lower left", fontsize=8)
    t = series["stamp_s"]
    ax_err.plot(t, series["position_error_m"], color="tab:red", lw=0.9, label="position error (m)")
    ax_err.axhline(TRACKING_TARGET_MAX, color="tab:red", ls=":", lw=0.8)
    ax_err.set_xlabel("time since first scan (s)")
    ax_err.set_ylabel("position error (m)")
    ax_head = ax_err.twinx()
    ax_head.plot(t, np.degrees(series["heading_error_rad"]), color="tab:blue", lw=0.6, alpha=0.7)
    ax_head.set_ylabel("heading error (°)", color="tab:blue")
    ax_err.set_title(
        f"tracking: mean {tracking['position_error_mean_m']:.3f} m, max {tracking['position_error_max_m']:.3f} m; "
        f"heading mean {math.degrees(tracking['heading_error_mean_rad']):.2f}°"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------- the job
def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.max_range) and args.max_range > 0):
        raise SystemExit(f"replay-log: --max-range must be a positive number, got {args.max_range}")
    try:
        grid = load_map(args.map)
    except MapFileError as exc:
        raise SystemExit(f"replay-log: --map: {exc}") from exc
    steps, reader_stats = read_log(
        args.log, args.max_range, args.skip_bad, not args.no_bridge_anchors, _bag_topics(args)
    )
    check_map_fits(grid, steps, args.map)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SystemExit(f"replay-log: --out {args.out}: cannot write ({exc.strerror})") from exc
    seeds = np.random.SeedSequence(args.seed).spawn(args.global_starts + 1)
    tracking_config = MCLConfig(n_particles=args.particles, **REAL_DATA_CONFIG)
    tracking = track(grid, steps, tracking_config, np.random.default_rng(seeds[0]))

    global_runs = None
    if args.global_starts:
        window = min(args.window, len(steps))
        global_config = MCLConfig(
            n_particles=min(args.particles, args.global_particles),
            kld_sampling=True,
            kld_min_particles=min(500, args.global_particles),
            kld_max_particles=args.global_particles,
            **REAL_DATA_CONFIG,
        )
        starts = start_scans(len(steps), args.global_starts, window)
        global_runs = localize_globally(grid, steps, global_config, starts, window, seeds[1 : 1 + len(starts)])

    rates = update_rates(grid, steps, tracking_config, args.timing_updates, args.seed) if args.timing_updates else None
    picture = plot(grid, tracking, global_runs, steps, args.out / "replay_log.png")

    summary = {name: value for name, value in tracking.items() if name != "series"}
    report: dict[str, Any] = {
        "log": str(args.log),
        "map": str(args.map),
        "reader": reader_stats,
        "odometry": _odometry_note(args),
        "max_range_m": args.max_range,
        "config": REAL_DATA_CONFIG,
        "tracking": summary,
        "global_localization": global_runs,
        "update_rate": rates,
        "machine": machine_info(),
        "files": [picture.name, "replay_log.json"],
    }
    full = {**report, "tracking": {**summary, "series": {k: np.round(v, 4) for k, v in tracking["series"].items()}}}
    (args.out / "replay_log.json").write_text(json.dumps(full, default=_plain) + "\n")
    emit(report, format_table(_rows(report), ("figure", "value", "unit", "target")), args.json)
    return 0


def _bag_topics(args: argparse.Namespace) -> BagTopics | None:
    """The bag options, checked (None for a CARMEN log, which refuses them)."""
    if not is_bag(args.log):
        return None
    if args.skip_bad or args.no_bridge_anchors:
        raise SystemExit("replay-log: --skip-bad and --no-bridge-anchors are for CARMEN logs, not ROS 2 bags")
    if not args.truth_topic:
        raise SystemExit("replay-log: the figures are scored against ground truth: name the bag's truth topic")
    if not (math.isfinite(args.truth_tolerance) and args.truth_tolerance >= 0):
        raise SystemExit(f"replay-log: --truth-tolerance must be >= 0 seconds, got {args.truth_tolerance}")
    return BagTopics(
        scan=args.scan_topic,
        odometry=args.odom_topic,
        truth=args.truth_topic,
        odom_frame=args.odom_frame,
        base_frame=args.base_frame,
        truth_tolerance=args.truth_tolerance,
    )


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _rows(report: dict[str, Any]) -> list[dict[str, Any]]:
    t = report["tracking"]
    rows = [
        {"figure": "tracking: scans / odometry increments", "value": f"{t['scans']} / {t['odometry_increments']}"},
        {
            "figure": "tracking: mean position error",
            "value": t["position_error_mean_m"],
            "unit": "m",
            "target": f"<= {TRACKING_TARGET_MEAN}",
        },
        {
            "figure": "tracking: max position error",
            "value": t["position_error_max_m"],
            "unit": "m",
            "target": f"<= {TRACKING_TARGET_MAX}",
        },
        {
            "figure": "tracking: mean / max heading error",
            "unit": "rad",
            "value": f"{t['heading_error_mean_rad']:.4f} / {t['heading_error_max_rad']:.4f}",
        },
    ]
    g = report["global_localization"]
    if g:
        median = g["median_scans_needed"]
        rows += [
            {
                "figure": f"global: localized within {g['window_scans']} scans ({g['starts']} starts)",
                "value": g["fraction_localized"],
                "unit": "fraction",
                "target": f">= {GLOBAL_TARGET}",
            },
            {"figure": "global: median scans needed", "value": "-" if median is None else median, "unit": "scans"},
        ]
    r = report["update_rate"]
    if r:
        for kind in ("real", "simulated"):
            rows.append(
                {
                    "figure": f"update rate, {kind} ({r[kind]['map']}), N={r['n_particles']}",
                    "value": r[kind]["hz"],
                    "unit": "Hz",
                    "target": f"median {r[kind]['median_ms']:.2f} ms",
                }
            )
    reader = report["reader"]
    if "topics" in reader:  # a ROS 2 bag
        rows.append({"figure": f"bag ({reader['storage']}): topics", "value": ", ".join(reader["topics"].values())})
        return rows
    skipped = reader["skipped"]
    rows.append(
        {
            "figure": "reader: skipped lines by type",
            "value": ", ".join(f"{k} {v}" for k, v in skipped.items()) or "none",
        }
    )
    rows.append({"figure": "reader: bad lines skipped", "value": reader["bad_lines"]})
    return rows


def _odometry_note(args: argparse.Namespace) -> str:
    if is_bag(args.log):
        return f"increments between consecutive {args.odom_topic} poses"
    return "bridged out of anchors" if not args.no_bridge_anchors else "consecutive non-anchor ODOM only"
