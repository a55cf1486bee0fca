"""Self-calibration runs in the simulator, scored against the truth.

:func:`self_calibrate` plays the paper's protocol for one camera: the robot starts at a known pose
(laser MCL in position tracking), drives toward the camera along the scenario's path until the
camera first sees it, zig-zags through the view (:class:`filters.navigation.zigzag.ZigZagCalibrator`) until it
holds 200 (estimated position, marker pixel) pairs at least 0.2 m apart, calibrates (Tsai,
coplanar, in the marker plane), then drives through the view again to fit the joint detection
model (σx, σy), the false-detection rate ε and the detection probability. Everything the robot
computes uses only messages and its own estimates (``filters/``); the truth is read here only to
*score*: the floor error of the calibrated model over the camera's true view, and the MCL error of
the pairs.

:func:`robot_camera_models` gives the envs and the experiments the robot's calibrated cameras of a
scenario: from the files shipped beside the scenario (the built-in office:
``coopmcl_env/data/maps/office/calibration/<camera>.json``), else from a user cache
(:func:`filters.cache.user_cache_dir`, keyed by the scenario's content hash), else
by running :func:`self_calibrate` once and caching the result.

Regenerate the shipped office calibration (about a minute per camera on one core)::

    python -m coopmcl_env.calibration_runs --scenario office --seed 0 \
        --out coopmcl_env/data/maps/office/calibration
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import math
import sys
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coopmcl_env.world.appearance import DEFAULT_ROBOT
from coopmcl_env.world.faults import FaultConfig
from coopmcl_env.world.office import OFFICE_SCENARIO_PATH
from coopmcl_env.world.scenario import Scenario, load_scenario, scenario_to_dict
from coopmcl_env.world.simulator import World, WorldConfig
from coopmcl_env.world.visibility import visible_floor_mask
from filters.cache import distrust, entry_lock, user_cache_dir
from filters.calibration.self_calibration import (
    PROVISIONAL_P_D,
    PROVISIONAL_SIGMA,
    DetectionProbabilityEstimator,
    PairCollector,
    PoseSynchroniser,
    data_sheet_constants,
    detection_error_summary,
    fit_false_detection_rate,
)
from filters.cameras import CalibratedCamera
from filters.mcl import CoopMCL, MCLConfig
from filters.mcl.filter import UpdateResult
from filters.messages import CameraDetection, OdometryIncrement
from filters.navigation.shield import LaserShield
from filters.navigation.zigzag import ZigZagCalibrator, ZigZagConfig
from filters.perception import CameraPerception
from filters.runtime import RobotRuntime, RuntimeListener

#: Bump when the protocol changes: cached results of an older protocol are recomputed.
#: 2: the zig-zag plans its legs by expected pairs per second; the tracking runs without recovery.
#: 3: a calibrated camera's view ignores the wall cells (or off-map cells) at its estimated
#: centre (filters.visibility.CAMERA_MOUNT_DEPTH), which P_D is measured over.
PROTOCOL_VERSION = 3
#: Initial belief of the position tracking: the start pose is known to a few centimetres.
START_STD = (0.05, 0.05, math.radians(2.0))
#: Detections further than this from the robot's estimate are gross errors (a false detection,
#: a marker cut by the image border), not samples of the Gaussian; counted and left out of σ.
GROSS_ERROR_M = 1.0


# ======================================================================================
# One camera
# ======================================================================================
def self_calibrate(
    scenario: Scenario | str | Path,
    camera_id: str,
    seed: int,
    camera_mode: str = "image",
    *,
    people: bool = False,
    full_optimisation: bool = False,
    start_pose: NDArray[np.float64] | None = None,
    approach_path: NDArray[np.float64] | None = None,
    target_pairs: int = 200,
    min_spacing: float = 0.2,
    fit_detections: int = 300,
    max_calibration_time_s: float = 1200.0,
    max_fit_time_s: float = 240.0,
    mcl_config: MCLConfig | None = None,
    zigzag: ZigZagConfig | None = None,
    expected_ranges: Any = None,
    score_step_m: float = 0.1,
    faults: FaultConfig | None = None,
) -> tuple[CalibratedCamera, dict[str, Any]]:
    """Calibrate camera ``camera_id`` of ``scenario`` as the robot would; returns the robot's
    model and a report (pairs, spread, reprojection RMS, floor RMS over the view against the
    truth, σx, σy, P_D, simulated and wall time).

    ``people`` (default off: the robot calibrates in a quiet office) lets the scenario's walkers
    roam; frames where the predicted marker is covered by foreground (geometric mode reports it)
    then do not count toward P_D. ``start_pose``/``approach_path`` default to the scenario's
    first path (start at its first point, heading to the second). ``expected_ranges`` may be a
    shared :class:`filters.raycast.RangeTable` for the map to save building it per run.
    ``faults``: the simulated world's faults during the run (default none).
    """
    wall_start = time.perf_counter()
    run = _CalibrationRun(
        _as_scenario(scenario), camera_id, seed, camera_mode, people, start_pose, approach_path,
        mcl_config, expected_ranges, faults,
    )
    collector = PairCollector((run.width, run.height), target=target_pairs, min_spacing=min_spacing)
    agent = ZigZagCalibrator(run.grid, approach_path=run.approach_path, collector=collector, config=zigzag)
    pair_truth = run.collect_pairs(agent, max_calibration_time_s)
    run.events["collector_full_s"] = run.world.time
    calibration = collector.calibrate(data_sheet_constants(run.spec.intrinsics), full_optimisation=full_optimisation)
    provisional = CalibratedCamera(
        camera_id, calibration, run.grid, run.marker_height, PROVISIONAL_SIGMA, PROVISIONAL_P_D, n_pairs=collector.n
    )
    fit_start = run.world.time
    fit_agent = ZigZagCalibrator(
        run.grid,
        approach_path=run.approach_path,
        collector=PairCollector((run.width, run.height), target=10**6, min_spacing=min_spacing),
        config=zigzag,
    )
    fit = run.fit_detection_model(provisional, fit_agent, fit_detections, max_fit_time_s)
    score = score_camera(
        provisional, run.world.cameras[camera_id].true_camera, run.grid, run.marker_height, step_m=score_step_m
    )
    pair_err = np.hypot(*(collector.world - np.asarray(pair_truth)[:, :2]).T)
    report = run.report(collector, calibration, agent, fit, score, pair_err, fit_start, full_optimisation)
    report["wall_time_s"] = time.perf_counter() - wall_start
    model = run.fitted_model(provisional, fit, calibration, score, collector)
    return model, report


@dataclass
class _DetectionFit:
    """The joint detection model fitted on the second drive: σ, P_D and what they came from."""

    sigma: tuple[float, float]
    p_detect: float
    errors: dict[str, Any]
    p_d: DetectionProbabilityEstimator
    gross: int
    false_detection_rate: float


class _CalibrationRun:
    """One self-calibration in the simulator: the world, the robot (position tracking from a
    known start, driven through :class:`filters.runtime.RobotRuntime`) and the truth kept to
    score the pairs."""

    def __init__(
        self,
        scenario: Scenario,
        camera_id: str,
        seed: int,
        camera_mode: str,
        people: bool,
        start_pose: NDArray[np.float64] | None,
        approach_path: NDArray[np.float64] | None,
        mcl_config: MCLConfig | None,
        expected_ranges: Any,
        faults: FaultConfig | None = None,
    ) -> None:
        self.scenario, self.camera_id, self.seed = scenario, camera_id, int(seed)
        self.camera_mode, self.people = camera_mode, bool(people)
        self.spec = scenario.camera_mount(camera_id)
        self.grid = scenario.grid
        self.marker_height = float(DEFAULT_ROBOT.marker_height)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(camera_id.encode())]))
        if approach_path is None or start_pose is None:
            default_start, default_path = _default_approach(scenario)
            start_pose = default_start if start_pose is None else start_pose
            approach_path = default_path if approach_path is None else approach_path
        self.approach_path = approach_path
        start_pose = np.asarray(start_pose, dtype=np.float64).reshape(3)
        world_config = WorldConfig(
            camera_mode=camera_mode, people=people, cameras=(camera_id,), faults=faults or FaultConfig()
        )
        self.world = World(scenario, world_config)
        self.world.reset(rng, start_pose)
        # Position tracking from a known start, without augmented-MCL recovery: the random particles
        # it injects can only hurt a robot that knows where it started — one that explains a spoiled
        # scan better than the true pose makes the estimate jump, and every pair after it is wrong
        # (on the turtlebot3 world's pillars that failed the calibration). As CoopMCL-Calibrate-v0.
        self.mcl = CoopMCL(self.grid, mcl_config or MCLConfig(recovery=False), expected_ranges=expected_ranges)
        self.mcl.reset_tracking(start_pose, np.square(START_STD), rng)
        self.width, self.height = self.spec.intrinsics.width, self.spec.intrinsics.height
        # The robot's perception of the camera, before it has learned the camera's empty scene: the
        # robot calibrates in a quiet office, so it needs the marker only, not occlusion masks.
        self.tick = _CalibrationTick(PoseSynchroniser(duration=max(2.0, 5.0 * self.spec.latency_s)))
        perception = {camera_id: CameraPerception(camera_id, (self.height, self.width))}
        self.robot = RobotRuntime(self.mcl, (camera_id,), perception, listener=self.tick)
        self.shield = LaserShield(radius=self.world.config.robot.radius)
        self.truth_log: dict[float, NDArray[np.float64]] = {0.0: self.world.true_pose}
        self.counters = {"frames": 0, "detections": 0, "collisions": 0}
        self.events: dict[str, float | None] = {"first_detection_s": None, "collector_full_s": None}

    def drive(self, v: float, w: float) -> list[tuple[CameraDetection, NDArray[np.float64]]]:
        """One world tick through the robot; returns this tick's camera reports (all frames,
        detected or not) with the robot's estimated pose at each frame's stamp. The command
        passes the laser shield first: one the last scans show would touch a wall is replaced
        by a turn toward the open side."""
        scans = self.robot.recent_scans  # the laser shield's memory
        if scans and not bool(self.shield.safe([[v, w]], list(scans))[0]):
            v, w = 0.0, math.copysign(0.6, self.shield.open_side(scans[-1]))
        step = self.world.step(v, w)
        self.counters["collisions"] += int(step.collided)
        self.truth_log[round(step.time, 6)] = self.world.true_pose
        self.tick.reports.clear()
        self.robot.receive(step.messages)
        estimate = self.mcl.estimate().mean
        return [(d, self.tick.sync.pose_at(d.stamp, estimate)) for d in self.tick.reports]

    def collect_pairs(self, agent: ZigZagCalibrator, max_time_s: float) -> list[NDArray[np.float64]]:
        """Approach and zig-zag until ``agent``'s collector is full; the true pose of each pair."""
        collector, world = agent.collector, self.world
        pair_truth: list[NDArray[np.float64]] = []
        detected = False
        estimate = self.mcl.estimate().mean
        while not collector.full:
            if world.time > max_time_s:
                raise RuntimeError(self._too_few_pairs(agent))
            v, w = agent.command(estimate, detected)
            detected = False
            for det, pose_then in self.drive(v, w):
                self.counters["frames"] += 1
                if not det.detected:
                    continue
                self.counters["detections"] += 1
                detected = True
                if self.events["first_detection_s"] is None:
                    self.events["first_detection_s"] = world.time
                if collector.offer(pose_then[:2], det.marker_pixel, det.stamp):
                    pair_truth.append(self.truth_log.get(round(det.stamp, 6), world.true_pose))
            estimate = self.mcl.estimate().mean
        return pair_truth

    def _too_few_pairs(self, agent: ZigZagCalibrator) -> str:
        collector = agent.collector
        # No leg driven: the camera never reported the robot a few frames in a row, and the
        # pairs there are are lone (false) detections — the path never met the view.
        why = (
            f"the sweep drove {agent.legs_driven} legs through the view"
            if agent.legs_driven
            else "the sweep never started (no run of detections: any pairs are lone, likely false "
            "detections); does the approach path pass through the camera's view?"
        )
        return (
            f"self-calibration of {self.camera_id!r}: only {collector.n} of {collector.target} pairs after "
            f"{self.world.time:.0f} s of simulated time (coverage {collector.coverage:.2f}); {why}"
        )

    def fit_detection_model(
        self, provisional: CalibratedCamera, agent: ZigZagCalibrator, detections: int, max_time_s: float
    ) -> _DetectionFit:
        """Drive through the view again; σ of the calibrated model's detection error, ε (the share
        of detections that are not the robot, over every detection the model puts on the floor,
        gross errors included) and P_D."""
        fit_start = self.world.time
        p_d = DetectionProbabilityEstimator()
        cam_xy: list[NDArray[np.float64]] = []
        rob_xy: list[NDArray[np.float64]] = []
        all_cam: list[NDArray[np.float64]] = []
        all_rob: list[NDArray[np.float64]] = []
        gross = 0
        detected = False
        estimate = self.mcl.estimate().mean
        while len(cam_xy) < detections and self.world.time - fit_start < max_time_s:
            v, w = agent.command(estimate, detected)
            detected = False
            for det, pose_then in self.drive(v, w):
                p_d.add(provisional, pose_then[:2], det.detected, det.foreground_mask())
                if not det.detected:
                    continue
                detected = True
                agent.collector.offer(pose_then[:2], det.marker_pixel)
                where = provisional.pixel_to_world(det.marker_pixel)
                if np.all(np.isfinite(where)):
                    all_cam.append(where)
                    all_rob.append(pose_then[:2])
                if not np.all(np.isfinite(where)) or math.hypot(*(where - pose_then[:2])) > GROSS_ERROR_M:
                    gross += 1
                    continue
                cam_xy.append(where)
                rob_xy.append(pose_then[:2])
            estimate = self.mcl.estimate().mean
        if len(cam_xy) < 10:
            raise RuntimeError(
                f"self-calibration of {self.camera_id!r}: only {len(cam_xy)} detections in {max_time_s:.0f} s of "
                "the fitting drive; the detection model cannot be fitted"
            )
        errors = detection_error_summary(cam_xy, rob_xy)
        sigma = (errors["sigma_x"], errors["sigma_y"])
        area = provisional.visible_floor_area
        density = 1.0 / (area if area > 0 else float(np.count_nonzero(self.grid.free)) * self.grid.resolution**2)
        epsilon, mixture_sigma = fit_false_detection_rate(all_cam, all_rob, sigma, density)
        errors["mixture_sigma"] = list(mixture_sigma)
        return _DetectionFit(sigma, p_d.value if p_d.frames else PROVISIONAL_P_D, errors, p_d, gross, epsilon)

    def fitted_model(
        self,
        provisional: CalibratedCamera,
        fit: _DetectionFit,
        calibration: Any,
        score: dict[str, Any],
        collector: PairCollector,
    ) -> CalibratedCamera:
        """The robot's model of the camera: the calibration with its fitted detection model, the
        errors measured on the way and where it came from."""
        return provisional.with_detection_model(
            fit.sigma,
            fit.p_detect,
            false_detection_rate=fit.false_detection_rate,
            errors={
                "reprojection_rms_px": calibration.rms_px,
                "floor_rms_m": score["floor_rms_m"],
                "detection_mean_error_m": [fit.errors["mean_x"], fit.errors["mean_y"]],
                "detection_fit_n": fit.errors["n"],
                "detection_probability_frames": fit.p_d.frames,
                "image_coverage": collector.coverage,
            },
            provenance={
                "scenario": self.scenario.name,
                "scenario_hash": scenario_hash(self.scenario),
                "seed": self.seed,
                "camera_mode": self.camera_mode,
                "people": self.people,
                "protocol_version": PROTOCOL_VERSION,
                "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                "command": "python -m coopmcl_env.calibration_runs",
                "sim_time_s": self.world.time,
            },
        )

    def report(
        self,
        collector: PairCollector,
        calibration: Any,
        agent: ZigZagCalibrator,
        fit: _DetectionFit,
        score: dict[str, Any],
        pair_err: NDArray[np.float64],
        fit_start: float,
        full_optimisation: bool,
    ) -> dict[str, Any]:
        """The run's report (everything but the wall time)."""
        intr = self.spec.intrinsics
        sim_time = self.world.time
        return {
            "camera_id": self.camera_id,
            "scenario": self.scenario.name,
            "seed": self.seed,
            "camera_mode": self.camera_mode,
            "people": self.people,
            "full_optimisation": bool(full_optimisation),
            "pairs": collector.n,
            "min_pair_spacing_m": float(
                np.min(np.hypot(*np.diff(collector.world, axis=0).T)) if collector.n > 1 else math.nan
            ),
            "spread": collector.spread(),
            "image_coverage": collector.coverage,
            "image_cell_counts": collector.cell_counts.tolist(),
            "reprojection_rms_px": calibration.rms_px,
            "reprojection_max_px": calibration.max_px,
            "outliers_dropped": calibration.n_dropped,
            "pairs_rejected_ransac": len(collector.rejected),
            "floor_rms_m": score["floor_rms_m"],
            "floor_max_m": score["floor_max_m"],
            "floor_points": score["points"],
            "pair_pose_error_rms_m": float(np.sqrt(np.mean(pair_err**2))),
            "sigma_x": fit.sigma[0],
            "sigma_y": fit.sigma[1],
            "detection_error": fit.errors,
            "gross_detections": fit.gross,
            "false_detection_rate": fit.false_detection_rate,
            **fit.p_d.summary(),
            "calibration": {k: calibration.to_dict()[k] for k in ("f", "kappa1", "Cx", "Cy", "Tx", "Ty", "Tz")},
            "truth": {"f": intr.f, "kappa1": intr.kappa1, "Cx": intr.cx, "Cy": intr.cy},
            **self.counters,
            "legs_driven": agent.legs_driven,
            "sweeps": agent.sweeps,
            **self.events,
            "fit_time_s": sim_time - fit_start,
            "sim_time_s": sim_time,
        }


class _CalibrationTick(RuntimeListener):
    """What a calibration run keeps of the robot's messages: the odometry (to carry a frame's
    estimate back to its stamp) and the camera reports of the current tick."""

    def __init__(self, sync: PoseSynchroniser) -> None:
        self.sync = sync
        self.reports: list[CameraDetection] = []

    def on_odometry(self, increment: OdometryIncrement) -> None:
        self.sync.add_odometry(increment)

    def on_detection(self, detection: CameraDetection, result: UpdateResult | None) -> None:
        self.reports.append(detection)


def score_camera(
    model: CalibratedCamera, true_camera: Any, grid: Any, marker_height: float, step_m: float = 0.1
) -> dict[str, Any]:
    """Floor error of the calibrated model over the camera's true view: robot positions on a
    ``step_m`` grid over the true visible region at marker height, their true marker pixels
    back-projected by the model, compared with the positions (truth side: scoring only)."""
    region = visible_floor_mask(true_camera, grid, marker_height)
    rc = np.argwhere(region)
    xy = grid.cell_to_world(rc)
    stride = max(1, round(step_m / grid.resolution))
    keep = (rc[:, 0] % stride == 0) & (rc[:, 1] % stride == 0)
    xy = xy[keep]
    pixels = true_camera.project(np.c_[xy, np.full(len(xy), marker_height)])
    back = model.pixel_to_world(pixels)
    err = np.hypot(*(back - xy).T)
    ok = np.isfinite(err)
    predicted = model.visible_region
    iou = float(np.count_nonzero(predicted & region)) / max(1, int(np.count_nonzero(predicted | region)))
    return {
        "points": int(ok.sum()),
        "floor_rms_m": float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else math.nan,
        "floor_max_m": float(err[ok].max()) if ok.any() else math.nan,
        "visible_region_iou": iou,
    }


# ======================================================================================
# The robot's cameras of a scenario, cached
# ======================================================================================
def robot_camera_models(
    scenario: Scenario | str | Path,
    seed: int = 0,
    cache_dir: str | Path | None = None,
    camera_mode: str = "image",
    progress: Callable[[str], None] | None = None,
) -> dict[str, CalibratedCamera]:
    """The robot's calibrated cameras of ``scenario`` by camera id, computed once and cached.

    Looked up in order: the files shipped beside the scenario (``<map dir>/calibration/<id>.json``,
    used when their checksum holds and their recorded scenario hash and protocol match — the
    built-in office ships them), the cache (``cache_dir``, default
    :func:`filters.cache.user_cache_dir`; ``<hash>/seed<seed>-<mode>/<id>.json``, used when its
    checksum holds and it records the same scenario hash, protocol, seed and mode), else
    :func:`self_calibrate` runs and its result is stored in the cache. A file that fails those
    checks or cannot be parsed is a :class:`filters.cache.CacheWarning` naming it, then the
    camera is recalibrated. Concurrent processes calibrate a camera once: the cache entry's lock
    (:func:`filters.cache.entry_lock`) makes the others wait and read its result.
    """
    scenario = _as_scenario(scenario)
    key = scenario_hash(scenario)
    shipped = shipped_calibration_dir(scenario)
    cache = Path(cache_dir) if cache_dir is not None else user_cache_dir()
    cached_dir = cache / key / f"seed{int(seed)}-{camera_mode}"
    recorded = {"scenario_hash": key, "protocol_version": PROTOCOL_VERSION}
    out: dict[str, CalibratedCamera] = {}
    for spec in scenario.cameras:
        model = _trusted_calibration(shipped / f"{spec.id}.json", scenario, recorded)
        if model is None:
            cached_path = cached_dir / f"{spec.id}.json"
            with entry_lock(cached_path):
                model = _trusted_calibration(
                    cached_path, scenario, {**recorded, "seed": int(seed), "camera_mode": camera_mode}
                )
                if model is None:
                    if progress is not None:
                        progress(f"self-calibrating camera {spec.id!r} of scenario {scenario.name!r} (seed {seed})")
                    model, _ = self_calibrate(scenario, spec.id, seed, camera_mode)
                    model.save(cached_path)
        out[spec.id] = model
    return out


def _trusted_calibration(path: Path, scenario: Scenario, recorded: dict[str, Any]) -> CalibratedCamera | None:
    """The calibrated camera in ``path`` when the file exists, its checksum holds and its
    provenance records ``recorded``; else None, with a warning naming the file if it exists."""
    if not path.exists():
        return None
    try:
        model = CalibratedCamera.load(path, scenario.grid, require_checksum=True)
    except ValueError as err:
        distrust(path, str(err).removeprefix(f"{path}: "))
        return None
    provenance = model.provenance
    for field, want in recorded.items():
        if provenance.get(field) != want:
            distrust(path, f"made for {field} {provenance.get(field)!r}, not {want!r}")
            return None
    return model


def exact_camera_models(scenario: Scenario, mcl_config: MCLConfig | None = None) -> dict[str, CalibratedCamera]:
    """The robot's camera models as if its self-calibration had been exact: each true camera in
    the marker-plane frame, with the detection model the filter would use anyway (σ at its floor,
    P_D at its cap). For experiments over camera layouts that the scenario's path never meets,
    where the robot could not self-calibrate; never for the envs."""
    from filters.calibration.tsai import TsaiCalibration
    from filters.camera_model import TsaiCamera

    config = mcl_config or MCLConfig()
    h = float(DEFAULT_ROBOT.marker_height)
    sigma = (config.detection_sigma_floor, config.detection_sigma_floor)
    out: dict[str, CalibratedCamera] = {}
    for spec in scenario.cameras:
        true = spec.camera()
        # the inverse of filters.cameras.floor_frame_camera: T' = T + h·R·e_z
        plane = TsaiCamera(true.intrinsics, true.rotation, true.translation + h * true.rotation[:, 2])
        calibration = TsaiCalibration(camera=plane, mean_px=0.0, rms_px=0.0, max_px=0.0, n_points=0)
        out[spec.id] = CalibratedCamera(
            spec.id,
            calibration,
            scenario.grid,
            h,
            sigma,
            config.max_detection_probability,
            provenance={"scenario": scenario.name, "exact": True},
        )
    return out


def scenario_hash(scenario: Scenario) -> str:
    """Content hash of a scenario: its document (cameras, places, paths, people) and its map's cells."""
    document = scenario_to_dict(scenario, scenario.map_path.parent)
    document.pop("map", None)
    document.pop("description", None)
    digest = hashlib.sha256(json.dumps(document, sort_keys=True).encode())
    grid = scenario.grid
    digest.update(np.ascontiguousarray(grid.data).tobytes())
    digest.update(json.dumps([grid.resolution, list(grid.origin), list(grid.shape)]).encode())
    return digest.hexdigest()[:16]


def shipped_calibration_dir(scenario: Scenario) -> Path:
    return scenario.map_path.parent / "calibration"


# ======================================================================================
# helpers
# ======================================================================================
def _as_scenario(scenario: Scenario | str | Path) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str) and scenario == "office":
        return load_scenario(OFFICE_SCENARIO_PATH)
    return load_scenario(scenario)


def _default_approach(scenario: Scenario) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Start at the first point of the scenario's first path, heading to the next; follow it."""
    if scenario.paths:
        points = scenario.path_points(next(iter(scenario.paths)))
    elif len(scenario.places) >= 2:
        points = np.array([p[:2] for p in scenario.places.values()], dtype=np.float64)
    else:
        raise ValueError(f"scenario {scenario.name!r} has no path and fewer than two places: give approach_path")
    heading = math.atan2(points[1, 1] - points[0, 1], points[1, 0] - points[0, 0])
    return np.array([points[0, 0], points[0, 1], heading]), points


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="office", help="'office' or a scenario YAML")
    parser.add_argument("--camera", action="append", help="camera id (repeatable; default: all)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--mode", choices=("image", "geometric"), default="image")
    parser.add_argument("--full", action="store_true", help="Tsai's full optimisation (frees the image centre)")
    parser.add_argument("--out", type=Path, help="folder for <camera>.json (default: only the report)")
    parser.add_argument("--json", action="store_true", help="print the reports as JSON")
    args = parser.parse_args(argv)
    scenario = _as_scenario(args.scenario)
    cameras = args.camera or [c.id for c in scenario.cameras]
    reports = {}
    for cid in cameras:
        model, report = self_calibrate(scenario, cid, args.seed, args.mode, full_optimisation=args.full)
        if args.out is not None:
            command = " ".join(
                ["python -m coopmcl_env.calibration_runs", *(argv if argv is not None else sys.argv[1:])]
            )
            model = model.with_detection_model(
                model.detection_sigma, model.detection_probability, provenance={"command": command}
            )
            model.save(args.out / f"{cid}.json")
        reports[cid] = report
        if not args.json:
            print(
                f"{cid}: pairs {report['pairs']}, coverage {report['image_coverage']:.2f}, reprojection "
                f"{report['reprojection_rms_px']:.2f} px, floor RMS {100 * report['floor_rms_m']:.1f} cm, "
                f"sigma ({100 * report['sigma_x']:.1f}, {100 * report['sigma_y']:.1f}) cm, "
                f"P_D {report['detection_probability']:.3f}, sim {report['sim_time_s']:.0f} s, "
                f"wall {report['wall_time_s']:.1f} s"
            )
    if args.json:
        print(json.dumps(reports, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
