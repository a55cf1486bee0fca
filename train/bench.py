"""``coopmcl bench``: speed, measured. Each suite prints a table of figures with the comparison
each is measured against in the same run, and the machine; ``--json`` gives the same as JSON."""

from __future__ import annotations

import argparse
from typing import Any

from train.reporting import add_json_option, emit, format_table, machine_info
from train.timing import pin_to_one_core

SUITES = ("sensors", "filter", "env", "video", "faults", "soak")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "bench",
        help="benchmarks: sensors (scans/s, frames/s), filter (update time vs amcl), env (steps/s), "
        "video (recording's cost per step), faults (localization under each world fault, camera defence on and off), "
        "soak (a long faulty run watched for leaks, NaNs and slowdown)",
    )
    parser.add_argument("suite", choices=SUITES, help="what to measure")
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats per figure; the median is reported")
    parser.add_argument(
        "--vector-only", action="store_true",
        help="env suite: only the native vector env's rows (steps/s by N against SyncVectorEnv and the single env)",
    )
    parser.add_argument(
        "--ppo-only", action="store_true",
        help="env suite: only PPO's decisions/s by training path (subproc single envs, native vector env)",
    )
    parser.add_argument("--runs", type=int, default=50, help="faults suite: seeded runs per fault kind (default 50)")
    parser.add_argument(
        "--kinds", default=None,
        help="faults suite: the fault kinds to measure, comma-separated (e.g. laser_blackout,clock_offset; "
        "default: every kind)",
    )
    parser.add_argument("--steps", type=int, default=1_000_000, help="soak suite: env steps (default 1,000,000)")
    add_json_option(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.repeats < 1:
        raise SystemExit(f"--repeats must be >= 1, got {args.repeats}")
    if args.suite == "sensors":
        report = bench_sensors(args.repeats)
        table = format_table(report["rows"], ("name", "value", "unit", "comparison"))
    elif args.suite == "filter":
        from train.bench_filter import bench_filter_report, format_report

        report = bench_filter_report(repeats=max(args.repeats, 5))
        table = format_report(report)
    elif args.suite == "video":
        from train.bench_video import COLUMNS, bench_video_report

        report = bench_video_report(repeats=min(args.repeats, 5))
        table = format_table(report["rows"], COLUMNS)
    elif args.suite == "faults":
        if args.runs < 1:
            raise SystemExit(f"--runs must be >= 1, got {args.runs}")
        from train.bench_faults import bench_faults_report, parse_kinds
        from train.bench_faults import format_report as format_faults

        try:
            kinds = None if args.kinds is None else parse_kinds(args.kinds)
        except ValueError as exc:
            raise SystemExit(f"--kinds: {exc}") from exc
        report = bench_faults_report(runs=args.runs, kinds=kinds)
        table = format_faults(report)
    elif args.suite == "soak":
        from train.bench_soak import COLUMNS as SOAK_COLUMNS
        from train.bench_soak import bench_soak_report, format_targets

        try:
            report = bench_soak_report(steps=args.steps)
        except ValueError as exc:
            raise SystemExit(f"--steps: {exc}") from exc
        table = format_table(report["rows"], SOAK_COLUMNS) + "\n" + format_targets(report)
    else:
        from train.bench_env import bench_env_report
        from train.bench_env import format_report as format_env

        if args.vector_only and args.ppo_only:
            raise SystemExit("--vector-only and --ppo-only: choose one")
        report = {"suite": "env", **bench_env_report(repeats=min(args.repeats, 3), vector_only=args.vector_only,
                                                     ppo_only=args.ppo_only)}
        table = format_env(report)
    report.setdefault("machine", machine_info())
    machine = report["machine"]
    header = f"coopmcl bench {args.suite} — {machine['cpu']} ({machine['cores']} cores), {report['affinity']}"
    emit(report, f"{header}\n{table}\n{_verdict(report)}", args.json)
    return 0


def bench_sensors(repeats: int = 7) -> dict[str, Any]:
    """Laser scans/s (181 beams, people included) and camera frames/s at 320×240, on one core."""
    affinity = pin_to_one_core()
    from train.bench_camera import bench_camera
    from train.bench_laser import bench_laser

    rows = bench_laser(repeats=repeats) + bench_camera(repeats=repeats)
    scans = next(r["value"] for r in rows if r["unit"] == "scans/s")
    frames = next(r["value"] for r in rows if r["unit"] == "frames/s")
    targets = {
        "laser_scans_per_s": {"measured": scans, "target": 5000.0, "met": scans >= 5000.0},
        "camera_frames_per_s": {"measured": frames, "target": 500.0, "met": frames >= 500.0},
    }
    return {"suite": "sensors", "machine": machine_info(), "affinity": affinity, "rows": rows, "targets": targets}


def _verdict(report: dict[str, Any]) -> str:
    if report.get("suite") != "sensors":
        return ""  # the filter, env and faults tables state their targets themselves
    lines = []
    for name, t in report.get("targets", {}).items():
        lines.append(f"{name}: {t['measured']:,.0f} (target >= {t['target']:,.0f}) {'met' if t['met'] else 'NOT met'}")
    return "\n".join(lines)
