"""``coopmcl reproduce``: the paper's Section 4 on the built-in office — the project's main job.

Runs each configuration of :mod:`train.experiments` (conventional laser-only MCL, + positive,
+ positive and negative, + negative with camera 1 occluded) ``--runs`` times with seeds
0 … runs−1 (the same seeds for every configuration: paired comparisons), in ``--jobs``
processes, and writes into ``--out`` (default ``results/``):

* ``figure10.png`` — the sample error against time per configuration, mean and 95 % band
  (the paper's Figure 10);
* ``beliefs.png`` — particle snapshots like the paper's Figures 5, 6, 8 and 9;
* ``results.md`` and ``results.json`` — per configuration the error at 5, 10, 20 and 30 s and
  the time until the error first stays under 0.5 m, each with its 95 % interval, and the
  detection model and calibration errors of the cameras the robot used;
* ``runs.jsonl`` — every finished run, written as it finishes, so an interrupted job (Ctrl-C)
  keeps them and its report covers the runs done.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from train.experiments import CONFIGURATIONS, robot_cameras, run_task
from train.jobs import ResultLog, writable_dir
from train.reporting import strict_json
from train.statistics import mean_ci, median_ci, time_to_stay_below

REPORT_TIMES = (5.0, 10.0, 20.0, 30.0)
LOCALIZED_BELOW_M = 0.5


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("reproduce", help="the paper's experiments (Section 4) on the built-in office")
    parser.add_argument("--runs", type=int, default=20, help="runs per configuration (default 20; the paper had 10)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--out", default="results", help="output folder (default results/)")
    parser.add_argument("--duration", type=float, default=40.0, help="seconds of each run (default 40)")
    parser.add_argument(
        "--configurations",
        default=",".join(CONFIGURATIONS),
        help=f"comma-separated subset of {','.join(CONFIGURATIONS)}",
    )
    parser.add_argument(
        "--camera-mode",
        choices=("image", "geometric"),
        default="image",
        help="image: rendered frames through OpenCV (default); geometric: the detector reproduced analytically",
    )
    parser.add_argument("--particles", type=int, default=400, help="particles (default 400, as in the paper)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.runs < 1:
        raise SystemExit(f"--runs must be >= 1, got {args.runs}")
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be >= 1, got {args.jobs}")
    if not (math.isfinite(args.duration) and args.duration >= max(REPORT_TIMES)):
        raise SystemExit(f"--duration must be at least {max(REPORT_TIMES):g} s, got {args.duration}")
    if args.particles < 1:
        raise SystemExit(f"--particles must be >= 1, got {args.particles}")
    names = [c.strip() for c in args.configurations.split(",") if c.strip()]
    unknown = [c for c in names if c not in CONFIGURATIONS]
    if unknown or not names:
        raise SystemExit(f"--configurations: unknown {unknown}; choose from {', '.join(CONFIGURATIONS)}")
    out = writable_dir(args.out, "--out")
    report = reproduce(names, args.runs, args.jobs, out, args.duration, args.camera_mode, args.particles)
    print(report["markdown"])
    print(f"\nwritten to {out}/: figure10.png, beliefs.png, results.md, results.json, runs.jsonl")
    return 130 if report["interrupted"] else 0


def reproduce(
    configurations: list[str],
    runs: int,
    jobs: int,
    out: Path,
    duration_s: float = 40.0,
    camera_mode: str = "image",
    particles: int = 400,
) -> dict[str, Any]:
    """Run everything, write the outputs, return the report (also when interrupted)."""
    started = time.perf_counter()
    # The robot's calibration of its cameras: loaded (shipped, or cached) or made now, once,
    # before the workers need it.
    cameras = robot_cameras("office")
    options = {"duration_s": duration_s, "camera_mode": camera_mode, "n_particles": particles}
    tasks = [(c, seed, {**options, "snapshots": seed == 0}) for seed in range(runs) for c in configurations]
    runs_log = ResultLog(out / "runs.jsonl", len(tasks), "runs", "run", line=_without_snapshots)
    interrupted = runs_log.run(run_task, tasks, jobs)
    results = runs_log.results
    report = summarise(results, configurations, cameras, interrupted, time.perf_counter() - started, options)
    write_outputs(report, results, out)
    return report


def _without_snapshots(result: dict[str, Any]) -> dict[str, Any]:
    """A run's line of ``runs.jsonl``: the run without its belief snapshots."""
    return {k: v for k, v in result.items() if k != "snapshots"}


def summarise(
    results: list[dict[str, Any]],
    configurations: list[str],
    cameras: dict,
    interrupted: bool,
    wall_s: float,
    options: dict[str, Any],
) -> dict[str, Any]:
    table: dict[str, Any] = {}
    for name in configurations:
        mine = sorted((r for r in results if r["configuration"] == name), key=lambda r: r["seed"])
        if not mine:
            continue
        entry: dict[str, Any] = {"label": CONFIGURATIONS[name].label, "runs": len(mine)}
        for t in REPORT_TIMES:
            values = [_value_at(r, t) for r in mine]
            entry[f"error_at_{t:g}s"] = mean_ci(values).as_dict()
        settle = [time_to_stay_below(r["times"], r["sample_error"], LOCALIZED_BELOW_M) for r in mine]
        entry["time_to_stay_below_0.5m_s"] = median_ci(settle).as_dict()
        entry["localized_fraction"] = float(np.mean(np.isfinite(settle)))
        detections = [r["first_detection_s"] for r in mine if r["first_detection_s"] is not None]
        entry["first_detection_s"] = median_ci(detections).as_dict() if detections else None
        entry["collisions"] = int(sum(r["collisions"] for r in mine))
        table[name] = entry
    from filters.mcl import MCLConfig

    defaults = MCLConfig()
    camera_info = {
        cid: {
            "detection_sigma_m": list(model.detection_sigma),
            "detection_probability": model.detection_probability,
            "filter_sigma_m": [max(s, defaults.detection_sigma_floor) for s in model.detection_sigma],
            "filter_detection_probability": min(model.detection_probability, defaults.max_detection_probability),
            "n_pairs": getattr(model, "n_pairs", None),
            "errors": getattr(model, "errors", None),
        }
        for cid, model in cameras.items()
    }
    report = {
        "configurations": table,
        "cameras": camera_info,
        "options": options,
        "interrupted": interrupted,
        "runs_finished": len(results),
        "wall_s": round(wall_s, 1),
    }
    report["findings"] = findings(table)
    report["markdown"] = markdown(report)
    return report


def _value_at(run: dict[str, Any], t: float) -> float:
    times = np.asarray(run["times"])
    k = int(np.argmin(np.abs(times - t)))
    return float(run["sample_error"][k])


def findings(table: dict[str, Any]) -> list[str]:
    """The paper's claims, checked on this run's figures."""
    out = []
    order = [("positive-negative", "positive"), ("positive", "laser-only"), ("occluded", "laser-only")]
    for better, worse in order:
        if better in table and worse in table:
            a, b = table[better]["error_at_20s"], table[worse]["error_at_20s"]
            separated = a["high"] < b["low"]
            verdict = (
                "lower, intervals apart"
                if separated
                else ("lower, intervals overlap" if a["estimate"] < b["estimate"] else "NOT lower")
            )
            out.append(
                f"error at 20 s: {better} {a['estimate']:.2f} m [{a['low']:.2f}, {a['high']:.2f}] vs "
                f"{worse} {b['estimate']:.2f} m [{b['low']:.2f}, {b['high']:.2f}]: {verdict}"
            )
    return out


def _fmt(interval: dict[str, float], unit: str = "") -> str:
    if interval is None:
        return "—"
    e, lo, hi = interval["estimate"], interval["low"], interval["high"]

    def f(x: float) -> str:
        return "∞" if math.isinf(x) else f"{x:.2f}"

    return f"{f(e)}{unit} [{f(lo)}, {f(hi)}]"


def markdown(report: dict[str, Any]) -> str:
    lines = [
        "| configuration | runs | error at 5 s (m) | 10 s | 20 s | 30 s | time to stay < 0.5 m (s) | localized |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for entry in report["configurations"].values():
        cells = [_fmt(entry[f"error_at_{t:g}s"]) for t in REPORT_TIMES]
        lines.append(
            f"| {entry['label']} | {entry['runs']} | "
            + " | ".join(cells)
            + f" | {_fmt(entry['time_to_stay_below_0.5m_s'])} | {entry['localized_fraction']:.0%} |"
        )
    lines.append("")
    lines.append(
        "Errors: the paper's metric (average distance of all samples from the true position), mean and 95 % "
        "t interval over the runs; time to stay below 0.5 m: median and distribution-free 95 % interval "
        "(∞: some runs never settled)."
    )
    lines.append("")
    for cid, cam in report["cameras"].items():
        sx, sy = cam["detection_sigma_m"]
        fx, fy = cam["filter_sigma_m"]
        lines.append(
            f"- camera {cid}: self-calibrated from {cam['n_pairs']} pairs; fitted detection model "
            f"σx = {sx * 100:.1f} cm, σy = {sy * 100:.1f} cm, P_D = {cam['detection_probability']:.3f}; "
            f"the filter uses σ = ({fx * 100:.0f}, {fy * 100:.0f}) cm and P_D = "
            f"{cam['filter_detection_probability']:.2f} (its floor and cap)"
        )
    lines += [f"- {line}" for line in report["findings"]]
    if report["interrupted"]:
        lines.append(f"- INTERRUPTED: {report['runs_finished']} runs finished")
    return "\n".join(lines)


def write_outputs(report: dict[str, Any], results: list[dict[str, Any]], out: Path) -> None:
    from train.reproduce_plots import draw_beliefs, draw_figure10

    document = strict_json({k: v for k, v in report.items() if k != "markdown"})
    (out / "results.json").write_text(json.dumps(document, indent=2, allow_nan=False) + "\n")
    (out / "results.md").write_text(report["markdown"] + "\n")
    if results:
        draw_figure10(out / "figure10.png", results, report)
        draw_beliefs(out / "beliefs.png", results)


