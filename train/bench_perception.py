"""Measured quality and cost of the robot's camera perception (``filters.perception``).

On rendered frames of the built-in office's two cameras, with people walking (shirts from the
palette, the scenario's reds, and the legal colours nearest the marker's magenta: violet-blue at
hue ≈ 116–118 and crimson at hue ≈ 173–175), a global lighting gain drawn from 0.6–1.4, the slow
light gradient at a random phase, and sensor noise:

* **marker detection** — recall when the marker is *fully in view* (defined in
  :func:`marker_fully_in_view`), false detections in frames without the robot, centroid error
  against the true projection of the marker's centre (``SimCamera.marker_pixel``);
* **occlusion** — after learning each camera's empty scene (frames with varied lighting), people
  standing in view (the robot also in view in half of the frames, sometimes right beside a
  person): intersection over union of the occluded floor region inferred from the image (the
  *true* camera used for the geometry, to measure perception alone) with the simulator's
  ``SimCamera.occluded_floor_region``, over the visible floor except the cells the robot itself
  hides (the truth counts floor behind a person even where the robot stands in front of that
  person, which no image can show; the IoU counting those cells is reported too); the
  foreground's IoU with the true people mask; and how much of the robot's own image was
  reported as foreground;
* time per frame of the detector and of background subtraction (one core: OpenCV single-threaded).

Everything is drawn from one seeded ``numpy.random.Generator``; the same seed gives the same
figures. ``python -m train.bench_perception [--frames N] [--seed S]`` prints them.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from coopmcl_env.world import render_camera
from coopmcl_env.world.appearance import DEFAULT_ROBOT, SHIRT_PALETTE
from coopmcl_env.world.camera import SimCamera
from coopmcl_env.world.scenario import load_scenario
from filters.perception import BackgroundConfig, BackgroundModel, MarkerDetector, occluded_floor_region

OFFICE_SCENARIO = (
    Path(__file__).resolve().parents[1] / "coopmcl_env" / "data" / "maps" / "office" / "office.scenario.yaml"
)

NEAR_MARKER_SHIRTS: tuple[tuple[int, int, int], ...] = ((200, 50, 27), (190, 51, 41), (71, 29, 210), (55, 22, 220))
"""Legal shirts nearest the marker's hue (``people.is_marker_like`` is False for each): hue 116,
118 (violet-blue) and 173, 175 (crimson)."""
SHIRTS: tuple[tuple[int, int, int], ...] = (*SHIRT_PALETTE, (60, 40, 170), (30, 30, 200), *NEAR_MARKER_SHIRTS)

FULL_VIEW_MIN_PIXELS = 12
"""A marker shown by fewer pixels is too small to count as "fully in view"."""
FULL_VIEW_COVERAGE = 0.9
MATCH_RADIUS_PX = 3.0
"""A detection within this distance of the true marker pixel found the marker."""
PERSON_IN_VIEW_MIN_CELLS = 20
PERSON_IN_VIEW_MIN_PIXELS = 150


@dataclass(frozen=True)
class MarkerFrame:
    """One rendered frame with the truth needed to score the detector."""

    camera_index: int
    image: NDArray[np.uint8]
    pose: NDArray[np.float64] | None
    marker_pixel: NDArray[np.float64] | None
    fully_in_view: bool
    visible_marker_px: int
    visible_marker_centroid: NDArray[np.float64] | None


@functools.lru_cache(maxsize=1)
def office_cameras() -> tuple[SimCamera, ...]:
    """The built-in office's cameras, built once per process (their static scene is precomputed)."""
    scenario = load_scenario(OFFICE_SCENARIO)
    return tuple(SimCamera(spec, scenario.grid, texture_seed=i) for i, spec in enumerate(scenario.cameras))


def marker_fully_in_view(camera: SimCamera, pose: NDArray[np.float64], labels: NDArray[np.int16]) -> tuple[bool, int]:
    """Whether the marker is *fully in view*, and how many of its pixels are visible.

    Fully in view: the marker disk's projected rim lies inside the image with a 1-pixel margin
    (not cut by the border), at least ``FULL_VIEW_MIN_PIXELS`` marker pixels are visible, and the
    visible marker pixels cover at least ``FULL_VIEW_COVERAGE`` of the projected disk's area (not
    cut by a person or a wall)."""
    visible = int(np.count_nonzero(labels == render_camera.LABEL_MARKER))
    angles = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
    radius = camera.robot.marker_radius
    rim = np.column_stack(
        [
            pose[0] + radius * np.cos(angles),
            pose[1] + radius * np.sin(angles),
            np.full(angles.size, camera.robot.marker_height),
        ]
    )
    rim_px = camera.true_camera.project(rim)
    if not np.all(np.isfinite(rim_px)) or not np.all(camera.true_camera.in_image(rim_px, margin=1.0)):
        return False, visible
    x, y = rim_px[:, 0], rim_px[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1))))
    return visible >= FULL_VIEW_MIN_PIXELS and visible >= FULL_VIEW_COVERAGE * area, visible


def _robot_cells(camera: SimCamera) -> NDArray[np.float64]:
    """World points where the robot may stand near this camera's view: free with the body's
    clearance, within 0.4 m of the visible floor (so that some poses are cut by the border)."""
    grid = camera.grid
    near = cv2.dilate(camera.visible_floor_region.astype(np.uint8), np.ones((17, 17), np.uint8)).astype(bool)
    rows, cols = np.nonzero(near & (grid.distance >= DEFAULT_ROBOT.body_radius + 0.05))
    return grid.cell_to_world(np.stack([rows, cols], axis=-1))


def _person_cells(camera: SimCamera) -> NDArray[np.float64]:
    grid = camera.grid
    rows, cols = np.nonzero(camera.visible_floor_region & (grid.distance >= 0.25))
    return grid.cell_to_world(np.stack([rows, cols], axis=-1))


def sample_people(
    rng: np.random.Generator,
    cells: NDArray[np.float64],
    count: int,
    robot_xy: NDArray[np.float64] | None,
    beside_robot: bool = False,
) -> dict[str, NDArray[np.float64]]:
    """``count`` people on ``cells``, none overlapping the robot or each other (centres ≥ 0.5 m
    apart); with ``beside_robot`` the first one stands 0.5–0.6 m from the robot."""
    placed: list[NDArray[np.float64]] = []
    for k in range(count):
        for _ in range(200):
            if k == 0 and beside_robot and robot_xy is not None:
                bearing = rng.uniform(-math.pi, math.pi)
                xy = robot_xy + rng.uniform(0.5, 0.6) * np.array([math.cos(bearing), math.sin(bearing)])
                near = np.min(np.hypot(*(cells - xy).T))
                if near > 0.05:
                    continue
            else:
                xy = cells[rng.integers(cells.shape[0])] + rng.uniform(-0.025, 0.025, 2)
            others = [*placed, *([] if robot_xy is None else [robot_xy])]
            if all(np.hypot(*(xy - o)) >= 0.5 for o in others):
                placed.append(xy)
                break
    n = len(placed)
    return {
        "people_xy": np.array(placed).reshape(n, 2),
        "people_radius": rng.uniform(0.18, 0.24, n),
        "people_height": rng.uniform(1.55, 1.9, n),
        "people_colours": np.array([SHIRTS[i] for i in rng.integers(0, len(SHIRTS), n)], dtype=np.float64).reshape(
            n, 3
        ),
    }


def marker_frames(
    n_frames: int, seed: int, robot_fraction: float = 0.6, cameras: tuple[SimCamera, ...] | None = None
) -> list[MarkerFrame]:
    """``n_frames`` rendered frames alternating over the cameras, the robot in ``robot_fraction``
    of them at a random pose and heading, 0–3 people, random lighting and noise."""
    cameras = office_cameras() if cameras is None else cameras
    rng = np.random.default_rng(seed)
    robot_cells = [_robot_cells(c) for c in cameras]
    person_cells = [_person_cells(c) for c in cameras]
    frames = []
    for i in range(n_frames):
        k = i % len(cameras)
        camera = cameras[k]
        pose = None
        if rng.random() < robot_fraction:
            xy = robot_cells[k][rng.integers(robot_cells[k].shape[0])] + rng.uniform(-0.025, 0.025, 2)
            pose = np.array([xy[0], xy[1], rng.uniform(-math.pi, math.pi)])
        people = sample_people(
            rng, person_cells[k], int(rng.integers(0, 4)), None if pose is None else pose[:2], rng.random() < 0.25
        )
        image = camera.render(
            pose, **people, stamp=rng.uniform(0.0, camera.gradient_period_s), rng=rng, lighting=rng.uniform(0.6, 1.4)
        )
        if pose is None:
            frames.append(MarkerFrame(k, image, None, None, False, 0, None))
            continue
        labels = camera.labels(pose, people["people_xy"], people["people_radius"], people["people_height"])
        full, visible = marker_fully_in_view(camera, pose, labels)
        rows, cols = np.nonzero(labels == render_camera.LABEL_MARKER)
        centroid = np.array([cols.mean(), rows.mean()]) if visible else None
        frames.append(MarkerFrame(k, image, pose, camera.marker_pixel(pose), full, visible, centroid))
    return frames


def measure_marker(frames: list[MarkerFrame], detector: MarkerDetector | None = None) -> dict[str, Any]:
    """Recall (fully in view), false-detection rate (frames without the robot), wrong detections
    (robot in frame, detection away from its marker), centroid errors, time per frame."""
    detector = detector or MarkerDetector()
    detections = []
    seconds = []
    for frame in frames:
        started = time.perf_counter()
        detections.append(detector.detect(frame.image))
        seconds.append(time.perf_counter() - started)
    full = [(f, d) for f, d in zip(frames, detections, strict=True) if f.fully_in_view]
    empty = [d for f, d in zip(frames, detections, strict=True) if f.pose is None]
    errors = []
    hits = 0
    for frame, detection in full:
        if detection is not None:
            error = float(np.hypot(*(detection.pixel - frame.marker_pixel)))
            if error <= MATCH_RADIUS_PX:
                hits += 1
                errors.append(error)
    # With the robot in the frame, a detection is wrong unless it lies on the marker's visible
    # part (a marker cut by the border or a person is found off its true centre, not wrongly).
    wrong = sum(
        1
        for f, d in zip(frames, detections, strict=True)
        if f.pose is not None
        and d is not None
        and (f.visible_marker_centroid is None or np.hypot(*(d.pixel - f.visible_marker_centroid)) > MATCH_RADIUS_PX)
    )
    false_count = sum(d is not None for d in empty)
    confidences = [d.confidence for d in detections if d is not None]
    return {
        "frames": len(frames),
        "fully_in_view": len(full),
        "recall": hits / len(full) if full else math.nan,
        "missed": len(full) - hits,
        "frames_without_robot": len(empty),
        "false_detections": false_count,
        "false_detection_rate": false_count / len(empty) if empty else math.nan,
        "wrong_detections_with_robot": wrong,
        "centroid_error_median_px": float(np.median(errors)) if errors else math.nan,
        "centroid_error_p95_px": float(np.percentile(errors, 95)) if errors else math.nan,
        "confidence_min": float(min(confidences)) if confidences else math.nan,
        "detector_ms_median": 1e3 * float(np.median(seconds)),
        "detector_ms_mean": 1e3 * float(np.mean(seconds)),
    }


def learn_background(
    camera: SimCamera, rng: np.random.Generator, n_frames: int = 40, config: BackgroundConfig | None = None
) -> BackgroundModel:
    """A background model of ``camera``'s empty scene, learned from ``n_frames`` frames with the
    lighting gain drawn from 0.6–1.4 and the gradient at random phases."""
    model = BackgroundModel((camera.height, camera.width), config)
    for _ in range(n_frames):
        model.learn(
            camera.render(
                None, stamp=rng.uniform(0.0, camera.gradient_period_s), rng=rng, lighting=rng.uniform(0.6, 1.4)
            )
        )
    return model


def measure_occlusion(
    n_frames: int,
    seed: int,
    config: BackgroundConfig | None = None,
    n_learn: int = 40,
    cameras: tuple[SimCamera, ...] | None = None,
) -> dict[str, Any]:
    """IoU of the image-inferred occluded floor (z = 0, true camera geometry) with the truth, per
    frame with 1–2 people in view (the robot in view in half of the frames, a person right beside
    it in half of those); foreground IoU with the true people mask; share of the robot's own
    pixels reported as foreground; false-foreground share of empty frames."""
    cameras = office_cameras() if cameras is None else cameras
    rng = np.random.default_rng(seed)
    detector = MarkerDetector()
    models = [learn_background(c, rng, n_learn, config) for c in cameras]
    person_cells = [_person_cells(c) for c in cameras]
    robot_cells = [_robot_cells(c) for c in cameras]
    ious, raw_ious, fg_ious, robot_leak, robot_iou = [], [], [], [], []
    seconds = []
    empty_false = []
    for i in range(n_frames):
        k = i % len(cameras)
        camera, model = cameras[k], models[k]
        lighting = {"stamp": rng.uniform(0.0, camera.gradient_period_s), "rng": rng, "lighting": rng.uniform(0.6, 1.4)}
        if i % 5 == 4:  # an empty frame now and then: how much of nothing is called foreground
            image = camera.render(None, **lighting)
            empty_false.append(float(np.mean(model.foreground(image))))
            continue
        with_robot = rng.random() < 0.5
        pose, people, truth, labels = _occlusion_scene(camera, rng, person_cells[k], robot_cells[k], with_robot)
        image = camera.render(pose, **people, **lighting)
        started = time.perf_counter()
        marker = detector.detect(image)
        foreground = model.foreground(image, marker)
        seconds.append(time.perf_counter() - started)
        inferred = occluded_floor_region(foreground, camera.true_camera, camera.grid, camera.visible_floor_region, 0.0)
        # Floor the robot itself hides is unobservable: no image says whether a person is there too.
        robot_pixels = (labels == render_camera.LABEL_ROBOT) | (labels == render_camera.LABEL_MARKER)
        behind_robot = occluded_floor_region(
            robot_pixels, camera.true_camera, camera.grid, camera.visible_floor_region, 0.0
        )
        ious.append(_iou(inferred & ~behind_robot, truth & ~behind_robot))
        raw_ious.append(_iou(inferred, truth))
        fg_ious.append(_iou(foreground, labels >= render_camera.LABEL_PERSON0))
        if pose is not None:
            robot_leak.append(
                float(np.count_nonzero(foreground & robot_pixels)) / max(np.count_nonzero(robot_pixels), 1)
            )
            robot_iou.append(ious[-1])
    return {
        "occlusion_frames": len(ious),
        "iou_median": float(np.median(ious)),
        "iou_min": float(np.min(ious)),
        "iou_p10": float(np.percentile(ious, 10)),
        "iou_share_below_0_7": float(np.mean(np.array(ious) < 0.7)),
        "iou_median_counting_floor_behind_robot": float(np.median(raw_ious)),
        "iou_min_counting_floor_behind_robot": float(np.min(raw_ious)),
        "iou_min_with_robot": float(np.min(robot_iou)) if robot_iou else math.nan,
        "foreground_iou_median": float(np.median(fg_ious)),
        "robot_pixels_reported_median": float(np.median(robot_leak)) if robot_leak else math.nan,
        "robot_pixels_reported_max": float(np.max(robot_leak)) if robot_leak else math.nan,
        "empty_frame_false_foreground_mean": float(np.mean(empty_false)) if empty_false else math.nan,
        "empty_frame_false_foreground_max": float(np.max(empty_false)) if empty_false else math.nan,
        "detector_plus_background_ms_median": 1e3 * float(np.median(seconds)),
    }


def _occlusion_scene(
    camera: SimCamera,
    rng: np.random.Generator,
    person_cells: NDArray[np.float64],
    robot_cells: NDArray[np.float64],
    with_robot: bool,
) -> tuple[NDArray[np.float64] | None, dict[str, NDArray[np.float64]], NDArray[np.bool_], NDArray[np.int16]]:
    """A scene where 1–2 people *stand in view* — each shows at least ``PERSON_IN_VIEW_MIN_PIXELS``
    pixels and together they hide at least ``PERSON_IN_VIEW_MIN_CELLS`` visible floor cells —
    and, ``with_robot``, the robot with its marker fully in view (in half of those a person stands
    right beside it), hiding at most half of any person. Returns (pose, people, true occluded
    floor, labels)."""
    for _ in range(500):
        pose = None
        if with_robot:
            xy = robot_cells[rng.integers(robot_cells.shape[0])]
            pose = np.array([xy[0], xy[1], rng.uniform(-math.pi, math.pi)])
        people = sample_people(
            rng,
            person_cells,
            int(rng.integers(1, 3)),
            None if pose is None else pose[:2],
            with_robot and rng.random() < 0.5,
        )
        shape = (people["people_xy"], people["people_radius"], people["people_height"])
        truth = camera.occluded_floor_region(*shape)
        if np.count_nonzero(truth) < PERSON_IN_VIEW_MIN_CELLS:
            continue
        labels = camera.labels(pose, *shape)
        shown = np.bincount(labels.ravel(), minlength=render_camera.LABEL_PERSON0 + len(shape[0]))
        if len(shape[0]) == 0 or shown[render_camera.LABEL_PERSON0 :].min() < PERSON_IN_VIEW_MIN_PIXELS:
            continue
        if pose is not None:
            if not marker_fully_in_view(camera, pose, labels)[0]:
                continue
            alone = np.bincount(camera.labels(None, *shape).ravel(), minlength=shown.size)
            if np.any(shown[render_camera.LABEL_PERSON0 :] < 0.5 * alone[render_camera.LABEL_PERSON0 :]):
                continue  # a person mostly behind the robot is not "in view"
        return pose, people, truth, labels
    raise RuntimeError(f"camera {camera.spec.id!r}: no scene with a person in view after 500 draws")


def _iou(a: NDArray[np.bool_], b: NDArray[np.bool_]) -> float:
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else float(np.count_nonzero(a & b)) / union


def measure_perception(n_frames: int = 600, seed: int = 0, n_occlusion: int | None = None) -> dict[str, Any]:
    """All figures: marker detection on ``n_frames`` frames and occlusion on ``n_occlusion``
    (default ``n_frames // 4``), single-threaded OpenCV."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        figures = measure_marker(marker_frames(n_frames, seed))
        figures.update(measure_occlusion(n_occlusion if n_occlusion is not None else max(n_frames // 4, 10), seed + 1))
    finally:
        cv2.setNumThreads(threads)
    figures["seed"] = seed
    return figures


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--occlusion-frames", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    figures = measure_perception(args.frames, args.seed, args.occlusion_frames)
    if args.json:
        print(json.dumps(figures, indent=2))
        return
    for name, value in figures.items():
        print(f"{name:40s} {value:.4g}" if isinstance(value, float) else f"{name:40s} {value}")


if __name__ == "__main__":
    main()
