"""``coopmcl study negative-information``: where a camera that does *not* see the robot speeds up
global localization (the paper's Section 4.2 and Figure 10), mapped over the conditions.

Each cell of the grid — a floor, a camera layout on it, a particle count — runs the paper's
experiment (global localization from A, driven along A → B → C, :func:`train.experiments.run_once`)
with positive detections only and with positive and negative ones, paired by seed: seed k drives
the same world, start, noise and path in both modes, and only the evidence switch differs. Per
cell and mode: the paper's sample error at 5, 10 and 20 s, the time until it stays below 0.5 m
and its restricted mean (a run that never settles counts at the time limit); the gain, the ratio
of the restricted means (positive + negative over positive: below 1 is faster) with a paired
bootstrap interval over the seeds; and the share of runs whose particles held no pose within
0.5 m of the truth at the first negative update (the experiment reads the truth; the filter never
does), which tests the explanation that negative information cannot restore a lost pose.

Floors: the built-in office, :mod:`coopmcl_env.world.paper_corridor` (laid out like the paper's
setup) and generated offices. Layouts: the floor scenario's own cameras, then more placed by
:func:`coopmcl_env.world.scenario.add_cameras` (nested: the 4-camera layout is the first four of
the 8-camera one; a floor without room for more disjoint views gets fewer, and a layout equal to
a smaller one is run once). The robot's camera models are exact
(:func:`coopmcl_env.calibration_runs.exact_camera_models`): the robot cannot self-calibrate a
camera its path never meets, and one source of models keeps the layouts comparable.

Written into ``--out`` (default ``results/negative-information/``): ``study.json`` and ``study.md``
(the table), ``gain.png`` (the gain per cell), ``figure10.png`` (the error curves of the cell
closest to the paper's conditions), ``floors.png`` (the layouts), ``scenarios/`` (each layout's
scenario file) and ``runs.jsonl`` (every run, written as it finishes, so that Ctrl-C keeps them).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from coopmcl_env.assets import map_path
from coopmcl_env.world.appearance import DEFAULT_ROBOT
from coopmcl_env.world.office import OFFICE_SCENARIO_PATH
from coopmcl_env.world.paper_corridor import NAME as PAPER_CORRIDOR
from coopmcl_env.world.paper_corridor import corridor_scenario_path
from coopmcl_env.world.procedural_office import NAME_PATTERN as PROCEDURAL_PATTERN
from coopmcl_env.world.scenario import Scenario, add_cameras, load_scenario, save_scenario, scenario_for_map
from coopmcl_env.world.visibility import visible_floor_mask
from train.experiments import RunRecorder, run_once
from train.jobs import ResultLog, writable_dir
from train.reporting import emit, strict_json
from train.statistics import (
    Interval,
    mean_ci,
    median_ci,
    paired_ratio_of_means,
    restricted_times,
    time_to_stay_below,
)

MODES = ("positive", "positive-negative")
MODE_KEYS = {"positive": "positive", "positive-negative": "positive_negative"}
DEFAULT_FLOORS = ("office", PAPER_CORRIDOR, "procedural-office-twins-0")
DEFAULT_PARTICLES = (400, 1000, 4000)
DEFAULT_CAMERAS = (2, 4, 8)
DEFAULT_RUNS = 30
DEFAULT_DURATION_S = 40.0
#: ``--quick``: a grid small enough for the tests.
QUICK = {"floors": (PAPER_CORRIDOR, "office"), "particles": (100,), "cameras": (2, 4), "runs": 2, "duration": 20.0}
REPORT_TIMES = (5.0, 10.0, 20.0)
LOCALIZED_BELOW_M = 0.5
#: A run has lost the true pose when no particle lies within this distance of it (m).
LOST_BEYOND_M = 0.5
#: Moments (s) at which the lost-pose share is also given, in both modes.
LOST_AT_S = (5.0, 10.0)
#: The added cameras are drawn from this seed, the same for every run.
CAMERA_SEED = 0
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 2010
#: The cell closest to the paper's conditions: its floor, 400 particles, its two cameras.
PAPER_CELL = (PAPER_CORRIDOR, 400, 2)
FLOOR_HELP = f"office, {PAPER_CORRIDOR}, procedural-office-<seed>, procedural-office-twins-<seed>"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "negative-information",
        help="positive vs positive + negative camera information over floors, cameras and particle counts",
        description="The paper's Section 4.2 mapped over the conditions: positive against positive + negative "
        "information, paired by seed, per floor × camera layout × particle count.",
    )
    parser.add_argument("--floors", default=None, help=f"comma-separated floors ({FLOOR_HELP}); default "
                        f"{','.join(DEFAULT_FLOORS)}")
    parser.add_argument("--particles", default=None, help="comma-separated particle counts (default 400,1000,4000)")
    parser.add_argument("--cameras", default=None, help="comma-separated camera counts (default 2,4,8)")
    parser.add_argument("--runs", type=int, default=None, help=f"paired runs per cell (default {DEFAULT_RUNS})")
    parser.add_argument("--duration", type=float, default=None,
                        help=f"seconds of each run, the restricted mean's time limit (default {DEFAULT_DURATION_S:g})")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--camera-mode", choices=("image", "geometric"), default="geometric",
                        help="geometric: the detector reproduced analytically (default); image: rendered frames")
    parser.add_argument("--quick", action="store_true",
                        help="a tiny grid (2 floors, 100 particles, 2 and 4 cameras, 2 runs of 20 s) for tests; "
                        "options given explicitly still apply")
    parser.add_argument("--out", default="results/negative-information",
                        help="output folder (default results/negative-information/)")
    parser.add_argument("--json", default=None, metavar="PATH",
                        help="also write the figures as one JSON object to PATH ('-': to stdout, instead of the table)")
    parser.set_defaults(run=run)


@dataclass(frozen=True)
class StudyPlan:
    floors: tuple[str, ...]
    particles: tuple[int, ...]
    cameras: tuple[int, ...]
    runs: int
    duration_s: float
    jobs: int
    camera_mode: str


def plan_from_args(args: argparse.Namespace) -> StudyPlan:
    """The grid asked for: explicit options, else ``--quick``'s, else the full grid; every
    value checked before any work starts."""
    quick = QUICK if args.quick else {}
    floors = _names(args.floors, "--floors") if args.floors is not None else quick.get("floors", DEFAULT_FLOORS)
    for floor in floors:
        if not is_floor(floor):
            raise SystemExit(f"--floors: unknown floor {floor!r}; choose from {FLOOR_HELP}")
    particles = (_counts(args.particles, "--particles") if args.particles is not None
                 else quick.get("particles", DEFAULT_PARTICLES))
    cameras = _counts(args.cameras, "--cameras") if args.cameras is not None else quick.get("cameras", DEFAULT_CAMERAS)
    runs = args.runs if args.runs is not None else quick.get("runs", DEFAULT_RUNS)
    if runs < 2:
        raise SystemExit(f"--runs must be >= 2 (a paired interval needs two pairs), got {runs}")
    duration = args.duration if args.duration is not None else quick.get("duration", DEFAULT_DURATION_S)
    if not (math.isfinite(duration) and duration >= max(REPORT_TIMES)):
        raise SystemExit(f"--duration must be at least {max(REPORT_TIMES):g} s, got {duration}")
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be >= 1, got {args.jobs}")
    return StudyPlan(tuple(floors), tuple(particles), tuple(cameras), int(runs), float(duration), int(args.jobs),
                     args.camera_mode)


def _names(text: str, option: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        raise SystemExit(f"{option}: give at least one value")
    return names


def _counts(text: str, option: str) -> tuple[int, ...]:
    values = []
    for item in _names(text, option):
        try:
            value = int(item)
        except ValueError:
            raise SystemExit(f"{option}: {item!r} is not a whole number") from None
        if value < 1:
            raise SystemExit(f"{option}: every count must be >= 1, got {value}")
        values.append(value)
    return tuple(sorted(set(values)))


def is_floor(name: str) -> bool:
    return name in ("office", PAPER_CORRIDOR) or PROCEDURAL_PATTERN.match(name) is not None


def floor_scenario(floor: str) -> Scenario:
    """A floor's own scenario: its places, its path A → B → C and its cameras."""
    if floor == "office":
        return load_scenario(OFFICE_SCENARIO_PATH)
    if floor == PAPER_CORRIDOR:
        return load_scenario(corridor_scenario_path())
    if PROCEDURAL_PATTERN.match(floor):
        return scenario_for_map(map_path(floor), seed=0, n_cameras=2)
    raise ValueError(f"unknown floor {floor!r}; choose from {FLOOR_HELP}")


@dataclass(frozen=True)
class Layout:
    """One floor with one camera layout, written as a scenario file the workers load."""

    floor: str
    cameras: int
    scenario_file: str
    coverage: float
    coverage_of_marker: float


def prepare_layouts(
    floors: Sequence[str], camera_counts: Sequence[int], folder: Path
) -> tuple[list[Layout], list[str]]:
    """Each floor's layouts of ``camera_counts`` cameras as scenario files in ``folder``, and a
    note for every layout not run as asked (fewer cameras fit, or the same as a smaller one)."""
    folder.mkdir(parents=True, exist_ok=True)
    layouts: list[Layout] = []
    notes: list[str] = []
    for floor in floors:
        own = floor_scenario(floor)
        full = add_cameras(own, max(camera_counts), seed=CAMERA_SEED)
        made: set[int] = set()
        for asked in sorted(camera_counts):
            n = min(asked, len(full.cameras))
            if n < asked:
                notes.append(f"{floor}: room for {len(full.cameras)} cameras with disjoint views, not {asked}"
                             + (f"; the {n}-camera layout is run once" if n in made else ""))
            if n in made:
                continue
            made.add(n)
            scenario = replace(full, cameras=full.cameras[:n], name=f"{floor}, {n} cameras")
            path = save_scenario(scenario, folder / f"{floor}-{n}cams.scenario.yaml")
            layouts.append(Layout(floor, n, str(path), *coverage(scenario)))
    return layouts, notes


def coverage(scenario: Scenario) -> tuple[float, float]:
    """The share of the free floor that the cameras see, and the share where they see the robot's
    marker (what a negative update rules out)."""
    grid = scenario.grid
    floor = np.zeros(grid.shape, dtype=bool)
    marker = np.zeros(grid.shape, dtype=bool)
    for mount in scenario.cameras:
        camera = mount.camera()
        floor |= visible_floor_mask(camera, grid)
        marker |= visible_floor_mask(camera, grid, float(DEFAULT_ROBOT.marker_height))
    free = grid.free
    n_free = max(int(np.count_nonzero(free)), 1)
    return float(np.count_nonzero(floor & free) / n_free), float(np.count_nonzero(marker & free) / n_free)


class TruthRecorder(RunRecorder):
    """The run's record plus, from the truth, how far the nearest particle is from the true pose:
    every second, and just before the first negative update folds in."""

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.nearest_particle_m: list[float] = []
        self.first_negative_s: float | None = None
        self.nearest_at_first_negative_m: float | None = None

    def nearest(self) -> float:
        poses, truth = self.mcl.poses, self.world.true_pose
        return float(np.min(np.hypot(poses[:, 0] - truth[0], poses[:, 1] - truth[1])))

    def record(self) -> None:
        super().record()
        self.nearest_particle_m.append(round(self.nearest(), 4))

    def before_detection(self, detection: Any, folded: bool) -> None:
        if folded and not detection.detected and self.first_negative_s is None:
            self.first_negative_s = round(self.world.time, 3)
            self.nearest_at_first_negative_m = round(self.nearest(), 4)
        super().before_detection(detection, folded)


Task = tuple[str, int, int, str, int, str, dict[str, Any]]


def run_task(task: Task) -> dict[str, Any]:
    """One run of the study (picklable, for the worker processes): ``(floor, cameras, particles,
    mode, seed, scenario file, options)`` → its record."""
    floor, cameras, particles, mode, seed, scenario_file, options = task
    made: list[TruthRecorder] = []
    cpu_started = time.process_time()

    def recorder(*args: Any) -> TruthRecorder:
        made.append(TruthRecorder(*args))
        return made[-1]

    result = run_once(
        mode,
        seed,
        n_particles=particles,
        scenario_file=scenario_file,
        camera_models="exact",
        recorder=recorder,
        **options,
    )
    truth = made[0]
    return {
        "floor": floor,
        "cameras": cameras,
        "particles": particles,
        "mode": mode,
        "seed": seed,
        "times": result.times,
        "sample_error": result.sample_error,
        "estimate_error": result.estimate_error,
        "nearest_particle_m": truth.nearest_particle_m,
        "first_negative_s": truth.first_negative_s,
        "nearest_at_first_negative_m": truth.nearest_at_first_negative_m,
        "first_detection_s": result.first_detection_s,
        "positive_updates": result.positive_updates,
        "negative_updates": result.negative_updates,
        "collisions": result.collisions,
        "wall_s": round(result.wall_s, 3),
        "cpu_s": round(time.process_time() - cpu_started, 3),
    }


def run(args: argparse.Namespace) -> int:
    plan = plan_from_args(args)
    out = writable_dir(args.out, "--out")
    if args.json not in (None, "-"):
        writable_dir(Path(args.json).parent, "--json")
    report = study(plan, out)
    emit(report["json"], report["markdown"], args.json)
    if args.json != "-":
        print(f"\nwritten to {out}/: study.json, study.md, gain.png, figure10.png, floors.png, runs.jsonl, scenarios/")
    return 130 if report["json"]["interrupted"] else 0


def study(plan: StudyPlan, out: Path) -> dict[str, Any]:
    """Prepare the layouts, run every (cell, mode, seed), write the outputs; the report (also
    after Ctrl-C: over the pairs finished)."""
    started = time.perf_counter()
    layouts, notes = prepare_layouts(plan.floors, plan.cameras, out / "scenarios")
    options = {"duration_s": plan.duration_s, "camera_mode": plan.camera_mode}
    tasks: list[Task] = [
        (layout.floor, layout.cameras, n, mode, seed, layout.scenario_file, options)
        for seed in range(plan.runs)
        for layout in layouts
        for n in plan.particles
        for mode in MODES
    ]
    runs_log = ResultLog(out / "runs.jsonl", len(tasks), "runs", "run", line=strict_json)
    interrupted = runs_log.run(run_task, tasks, plan.jobs)
    results = runs_log.results
    report = summarise(results, layouts, plan, notes, interrupted, time.perf_counter() - started)
    write_outputs(report, results, layouts, out)
    return report


def summarise(
    results: list[dict[str, Any]],
    layouts: Sequence[Layout],
    plan: StudyPlan,
    notes: list[str],
    interrupted: bool,
    wall_s: float,
) -> dict[str, Any]:
    """The study's JSON document and its table."""
    cells = []
    for layout in layouts:
        for n in plan.particles:
            mine = [r for r in results if r["floor"] == layout.floor and r["cameras"] == layout.cameras
                    and r["particles"] == n]
            cell = summarise_cell(mine, plan.duration_s)
            if cell is not None:
                cells.append({"floor": layout.floor, "particles": n, "cameras": layout.cameras,
                              "coverage": round(layout.coverage, 4),
                              "coverage_of_marker": round(layout.coverage_of_marker, 4), **cell})
    document = {
        "cells": cells,
        "paper_cell": dict(zip(("floor", "particles", "cameras"), PAPER_CELL, strict=True)),
        "grid": {"floors": list(plan.floors), "particles": list(plan.particles), "cameras": list(plan.cameras),
                 "runs": plan.runs, "duration_s": plan.duration_s, "camera_mode": plan.camera_mode,
                 "camera_models": "exact"},
        "layouts": [{"floor": lay.floor, "cameras": lay.cameras, "coverage": round(lay.coverage, 4),
                     "scenario": Path(lay.scenario_file).name} for lay in layouts],
        "notes": notes,
        "method": {
            "gain": "restricted mean of positive + negative over that of positive (below 1: faster); 95 % "
            f"percentile interval of a paired bootstrap over the seeds ({BOOTSTRAP_RESAMPLES} resamples, "
            f"generator seed {BOOTSTRAP_SEED})",
            "restricted_mean_s": f"mean time to stay below {LOCALIZED_BELOW_M} m, a run that never does counted at "
            "the time limit; 95 % t interval",
            "error_at_t": "the paper's sample error (mean distance of the samples from the true position); mean and "
            "95 % t interval",
            "true_pose_lost_share": f"share of positive + negative runs with no particle within {LOST_BEYOND_M} m of "
            "the true pose just before the first negative update",
        },
        "interrupted": interrupted,
        "runs_finished": len(results),
        "runs_planned": len(layouts) * len(plan.particles) * len(MODES) * plan.runs,
        "wall_s": round(wall_s, 1),
    }
    return {"json": strict_json(document), "markdown": markdown(document)}


def _value_at(run: dict[str, Any], t: float) -> float:
    times = np.asarray(run["times"])
    return float(run["sample_error"][int(np.argmin(np.abs(times - t)))])


def settling_times(runs: Sequence[dict[str, Any]]) -> list[float]:
    """Each run's time until its sample error stays below :data:`LOCALIZED_BELOW_M` (``inf``: never)."""
    return [time_to_stay_below(r["times"], r["sample_error"], LOCALIZED_BELOW_M) for r in runs]


def lost_share(distances: Sequence[float | None], beyond_m: float = LOST_BEYOND_M) -> float | None:
    """The share of runs whose nearest particle lay farther than ``beyond_m`` from the true pose
    (runs without the measurement, None, left out; None when none has it)."""
    known = [d for d in distances if d is not None]
    if not known:
        return None
    return float(np.mean(np.asarray(known, dtype=np.float64) > beyond_m))


def _lost_at(runs: Sequence[dict[str, Any]], t: float) -> float | None:
    values = []
    for r in runs:
        times = np.asarray(r["times"])
        k = int(np.argmin(np.abs(times - t)))
        values.append(r["nearest_particle_m"][k] if abs(times[k] - t) < 0.5 else None)
    return lost_share(values)


def _interval(interval: Interval) -> dict[str, float]:
    return {"estimate": interval.estimate, "low": interval.low, "high": interval.high}


def summarise_cell(runs: Sequence[dict[str, Any]], duration_s: float) -> dict[str, Any] | None:
    """One cell's figures over its complete pairs (seeds run in both modes); None without any."""
    by_mode = {mode: {r["seed"]: r for r in runs if r["mode"] == mode} for mode in MODES}
    seeds = sorted(set.intersection(*(set(by_mode[m]) for m in MODES)))
    if not seeds:
        return None
    cell: dict[str, Any] = {"runs": len(seeds)}
    restricted = {}
    for mode in MODES:
        mine = [by_mode[mode][s] for s in seeds]
        settle = settling_times(mine)
        restricted[mode] = restricted_times(settle, duration_s)
        entry: dict[str, Any] = {f"error_at_{t:g}s": _interval(mean_ci([_value_at(r, t) for r in mine]))
                                 for t in REPORT_TIMES}
        entry["time_to_stay_below_0.5m_s"] = _interval(median_ci(settle))
        entry["restricted_mean_s"] = _interval(mean_ci(restricted[mode]))
        entry["localized_share"] = float(np.mean(np.isfinite(settle)))
        entry["true_pose_lost_share_at"] = {f"{t:g}s": _lost_at(mine, t) for t in LOST_AT_S}
        detections = [r["first_detection_s"] for r in mine if r["first_detection_s"] is not None]
        entry["first_detection_s"] = _interval(median_ci(detections)) if detections else None
        cell[MODE_KEYS[mode]] = entry
    gain = paired_ratio_of_means(restricted["positive-negative"], restricted["positive"],
                                 resamples=BOOTSTRAP_RESAMPLES, seed=BOOTSTRAP_SEED)
    cell["gain"] = _interval(gain)
    cell["difference_s"] = _interval(mean_ci(restricted["positive-negative"] - restricted["positive"]))
    negative_runs = [by_mode["positive-negative"][s] for s in seeds]
    cell["true_pose_lost_share"] = lost_share([r["nearest_at_first_negative_m"] for r in negative_runs])
    first = [r["first_negative_s"] for r in negative_runs if r["first_negative_s"] is not None]
    cell["first_negative_update_s"] = float(np.median(first)) if first else None
    return cell


def _fmt(interval: dict[str, Any] | None, digits: int = 2) -> str:
    if interval is None or interval.get("estimate") is None:
        return "—"

    def f(x: float | None) -> str:
        return "∞" if x is None else f"{x:.{digits}f}"

    return f"{f(interval['estimate'])} [{f(interval['low'])}, {f(interval['high'])}]"


def markdown(document: dict[str, Any]) -> str:
    lines = [
        "| floor | particles | cameras | coverage | pairs | error at 10 s (m): positive | + negative "
        "| restricted mean (s): positive | + negative | gain [95 % CI] | true pose lost at 1st negative |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in document["cells"]:
        p, pn = c["positive"], c["positive_negative"]
        lost = c["true_pose_lost_share"]
        lines.append(
            f"| {c['floor']} | {c['particles']} | {c['cameras']} | {c['coverage']:.0%} | {c['runs']} "
            f"| {_fmt(p['error_at_10s'])} | {_fmt(pn['error_at_10s'])} "
            f"| {_fmt(p['restricted_mean_s'], 1)} | {_fmt(pn['restricted_mean_s'], 1)} "
            f"| {_fmt(c['gain'])} | {'—' if lost is None else f'{lost:.0%}'} |"
        )
    lines += [
        "",
        "Gain: restricted mean time to stay below 0.5 m with positive + negative information over that with "
        "positive alone (below 1: faster), 95 % paired bootstrap interval over the seeds. Errors: the paper's "
        "sample error, mean and 95 % t interval. Coverage: the share of the free floor the cameras see.",
    ]
    lines += [f"- {note}" for note in document["notes"]]
    if document["interrupted"]:
        lines.append(f"- INTERRUPTED: {document['runs_finished']} of {document['runs_planned']} runs finished")
    lines.append(f"- {document['runs_finished']} runs in {document['wall_s']:.0f} s")
    return "\n".join(lines)


def write_outputs(report: dict[str, Any], results: list[dict[str, Any]], layouts: Sequence[Layout], out: Path) -> None:
    from train.negative_information_plots import draw_figure10, draw_floors, draw_gain

    (out / "study.json").write_text(json.dumps(report["json"], indent=2, allow_nan=False) + "\n")
    (out / "study.md").write_text(report["markdown"] + "\n")
    draw_floors(out / "floors.png", layouts)
    if report["json"]["cells"]:
        draw_gain(out / "gain.png", report["json"])
        draw_figure10(out / "figure10.png", results, report["json"])


def paper_cell(cells: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The cell closest to the paper's conditions: its floor, 400 particles, two cameras, in that
    order of weight (the nearest particle count and camera count on the nearest floor)."""
    if not cells:
        return None
    floor, particles, cameras = PAPER_CELL

    def distance(c: dict[str, Any]) -> tuple[int, float, int]:
        return (c["floor"] != floor, abs(math.log(c["particles"] / particles)), abs(c["cameras"] - cameras))

    return min(cells, key=distance)

