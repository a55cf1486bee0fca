"""Marker detection, background subtraction and occlusion inference on rendered frames.

The perception's statistical bars are measured by ``train/bench_perception.py`` over a fixed,
seeded set of frames of the built-in office's two cameras (people in several shirt colours,
including the legal colours nearest the marker's magenta, lighting gain 0.6–1.4, the light
gradient, sensor noise); the fast tests use a small set, the ``slow`` ones a large one. The
simulator is used here only for ground truth.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

import train.bench_perception as bench
from coopmcl_env.world import render_camera
from coopmcl_env.world.appearance import DEFAULT_ROBOT
from coopmcl_env.world.people import is_marker_like
from filters.perception import (
    BackgroundConfig,
    BackgroundModel,
    MarkerDetector,
    MarkerDetectorConfig,
    RobotShape,
    check_image,
    floor_projection,
    occluded,
    occluded_floor_region,
    occlusion_mask,
)


@pytest.fixture(scope="module")
def cameras():
    return bench.office_cameras()


@pytest.fixture(scope="module")
def backgrounds(cameras):
    rng = np.random.default_rng(2024)
    return [bench.learn_background(camera, rng, 30) for camera in cameras]


def _spot(camera, rng, clearance=0.4):
    """A floor point well inside the camera's view with ``clearance`` to walls."""
    rows, cols = np.nonzero(camera.visible_floor_region & (camera.grid.distance >= clearance))
    pick = rng.integers(rows.size)
    return camera.grid.cell_to_world(np.array([rows[pick], cols[pick]]))


# ---------------------------------------------------------------------------- marker detection
def _check_marker_figures(figures, min_fully_in_view):
    assert figures["fully_in_view"] >= min_fully_in_view
    assert figures["recall"] >= 0.98, figures
    assert figures["false_detection_rate"] <= 0.005, figures
    assert figures["centroid_error_median_px"] <= 1.0, figures
    assert figures["wrong_detections_with_robot"] == 0, figures
    assert 0.0 < figures["confidence_min"] <= 1.0


def test_marker_detection_meets_the_bars_on_a_small_seeded_set(cameras):
    figures = bench.measure_marker(bench.marker_frames(260, seed=11, cameras=cameras))
    _check_marker_figures(figures, min_fully_in_view=50)
    assert figures["frames_without_robot"] >= 80


@pytest.mark.slow
def test_marker_detection_meets_the_bars_on_the_large_seeded_set(cameras):
    figures = bench.measure_marker(bench.marker_frames(3000, seed=3, cameras=cameras))
    _check_marker_figures(figures, min_fully_in_view=600)
    assert figures["frames_without_robot"] >= 1000


def test_detection_does_not_depend_on_the_heading(cameras):
    camera = cameras[0]
    xy = _spot(camera, np.random.default_rng(5))
    detector = MarkerDetector(image_shape=(camera.height, camera.width))
    pixels = []
    for heading in np.linspace(-math.pi, math.pi, 12, endpoint=False):
        detection = detector.detect(camera.render(np.array([xy[0], xy[1], heading]), rng=None))
        assert detection is not None
        pixels.append(detection.pixel)
    truth = camera.marker_pixel(np.array([xy[0], xy[1], 0.0]))
    assert np.max(np.hypot(*(np.array(pixels) - truth).T)) < 0.5


def test_no_detection_of_the_shirts_nearest_the_marker_colour_under_strong_and_weak_light(cameras):
    detector = MarkerDetector()
    rng = np.random.default_rng(9)
    for colour in bench.NEAR_MARKER_SHIRTS:
        assert not is_marker_like(colour)
        for camera in cameras:
            people_xy = np.array([_spot(camera, rng, 0.3) for _ in range(3)])
            for lighting in (0.6, 1.0, 1.4):
                image = camera.render(
                    None, people_xy, people_colours=np.tile(colour, (3, 1)), stamp=60.0, rng=rng, lighting=lighting
                )
                assert detector.detect(image) is None, (colour, camera.spec.id, lighting)


def test_detection_reports_ellipse_confidence_and_mask(cameras):
    camera = cameras[1]
    pose = np.array([*_spot(camera, np.random.default_rng(1)), 0.7])
    image = camera.render(pose, stamp=10.0, rng=np.random.default_rng(2), lighting=0.8)
    detection = MarkerDetector().detect(image)
    assert detection is not None
    truth = camera.marker_mask(pose)
    mask = detection.mask(image.shape[:2])
    assert np.count_nonzero(mask & truth) >= 0.95 * np.count_nonzero(truth)
    assert detection.area_px == np.count_nonzero(mask)
    assert 0.0 < detection.confidence <= 1.0
    major, minor = detection.axes
    assert major >= minor > 0
    assert math.isclose(math.pi * major * minor, detection.area_px, rel_tol=0.25)


def test_no_detection_in_an_empty_scene(cameras):
    detector = MarkerDetector()
    rng = np.random.default_rng(4)
    for camera in cameras:
        for lighting in (0.6, 1.4):
            assert detector.detect(camera.render(None, stamp=rng.uniform(0, 240), rng=rng, lighting=lighting)) is None


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.zeros((0, 0, 3), np.uint8), "empty"),
        (np.zeros((240, 320, 3), np.float32), "dtype uint8"),
        (np.zeros((240, 320, 3), np.uint16), "dtype uint8"),
        (np.zeros((240, 320), np.uint8), r"\(H, W, 3\)"),
        (np.zeros((240, 320, 4), np.uint8), r"\(H, W, 3\)"),
        (np.zeros((120, 160, 3), np.uint8), "320x240"),
        ([[0, 0, 0]], "numpy"),
        (None, "numpy"),
    ],
)
def test_bad_images_are_refused_with_a_clear_error(image, message):
    detector = MarkerDetector(image_shape=(240, 320))
    with pytest.raises(ValueError, match=message):
        detector.detect(image)
    model = BackgroundModel((240, 320))
    with pytest.raises(ValueError, match=message):
        model.learn(image)


def test_background_refuses_frames_before_learning_and_of_the_wrong_size():
    model = BackgroundModel((240, 320))
    with pytest.raises(RuntimeError, match="learn"):
        model.foreground(np.zeros((240, 320, 3), np.uint8))
    model.learn(np.full((240, 320, 3), 128, np.uint8))
    with pytest.raises(ValueError, match="320x240"):
        model.foreground(np.zeros((240, 321, 3), np.uint8))
    assert check_image(np.zeros((2, 2, 3), np.uint8)).shape == (2, 2, 3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"hue_tolerance": 0.0}, "hue_tolerance"), ({"min_area_px": 0}, "min_area_px"), ({"min_saturation": 300}, "sat")],
)
def test_bad_detector_config_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MarkerDetectorConfig(**kwargs)


def test_bad_background_config_and_masks_are_refused(cameras):
    with pytest.raises(ValueError, match="lighting"):
        BackgroundConfig(lighting="auto")
    with pytest.raises(ValueError, match="method"):
        BackgroundConfig(method="GMG")
    camera = cameras[0]
    for bad in (np.zeros((240, 320), np.uint8), np.zeros((0, 0), bool), np.zeros((2, 2, 2), bool)):
        with pytest.raises(ValueError, match="foreground"):
            occlusion_mask(bad)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        occluded(np.zeros(3), np.zeros((240, 320), bool), camera.true_camera, 0.0)
    with pytest.raises(ValueError, match="visible"):
        occluded_floor_region(np.zeros((240, 320), bool), camera.true_camera, camera.grid, np.zeros((3, 3), bool))


def test_robot_shape_matches_the_robot_the_simulator_renders():
    shape = RobotShape()
    assert (shape.body_radius, shape.body_height, shape.marker_radius) == (
        DEFAULT_ROBOT.body_radius,
        DEFAULT_ROBOT.body_height,
        DEFAULT_ROBOT.marker_radius,
    )


# ---------------------------------------------------------------------------- background subtraction
def test_lighting_changes_alone_are_not_foreground(cameras, backgrounds):
    rng = np.random.default_rng(8)
    for camera, model in zip(cameras, backgrounds, strict=True):
        for lighting in (0.6, 0.8, 1.2, 1.4):
            image = camera.render(None, stamp=rng.uniform(0, 240), rng=rng, lighting=lighting)
            assert np.count_nonzero(model.foreground(image)) == 0, (camera.spec.id, lighting)


def test_gain_field_recovers_a_global_gain(cameras):
    camera = cameras[0]
    model = BackgroundModel((camera.height, camera.width))
    model.learn(camera.render(None, stamp=0.0, rng=None, lighting=1.0))
    gains = model.gain_field(camera.render(None, stamp=0.0, rng=None, lighting=1.25))
    assert np.allclose(gains, 1.25, rtol=0.01)


@pytest.mark.parametrize("lighting", ["plane", "global", "none"])
def test_fused_normalisation_equals_the_reference_bit_for_bit(cameras, lighting):
    """The per-frame path (gain plane, one compiled pass) against gain_field + _normalise, on
    frames with people and the robot under dim to saturating light (clipped channels)."""
    rng = np.random.default_rng(31)
    camera = cameras[0]
    model = BackgroundModel((camera.height, camera.width), BackgroundConfig(lighting=lighting))
    for gain in (1.0, 0.9, 1.1):
        model.learn(camera.render(None, stamp=rng.uniform(0, 60), rng=rng, lighting=gain))
    for gain in (0.5, 0.85, 1.0, 1.3, 1.8):
        people = np.array([_spot(camera, rng) for _ in range(2)])
        robot = np.array([*_spot(camera, rng), rng.uniform(-math.pi, math.pi)])
        image = camera.render(robot, people, stamp=rng.uniform(0, 240), rng=rng, lighting=gain)
        reference = model._normalise(image, model.gain_field(image))
        fused = model._normalise_by_plane(image, model.gain_plane(image))
        assert np.array_equal(fused, reference), (lighting, gain)


def test_the_robot_alone_is_not_foreground(cameras, backgrounds):
    rng = np.random.default_rng(12)
    detector = MarkerDetector()
    for camera, model in zip(cameras, backgrounds, strict=True):
        for _ in range(6):
            pose = np.array([*_spot(camera, rng), rng.uniform(-math.pi, math.pi)])
            image = camera.render(pose, stamp=rng.uniform(0, 240), rng=rng, lighting=rng.uniform(0.6, 1.4))
            marker = detector.detect(image)
            assert marker is not None
            assert np.count_nonzero(model.foreground(image, marker)) == 0
            # Without the detection the robot is (rightly) an unexplained blob.
            assert np.count_nonzero(model.foreground(image)) > 0


def test_a_person_right_beside_the_robot_is_kept(cameras, backgrounds):
    """A person 0.5–0.6 m from the robot (centre to centre) stays foreground, the robot does
    not; where the person stands behind the robot, the robot hides part of them (so the bar per
    frame is lower than on average)."""
    rng = np.random.default_rng(21)
    detector = MarkerDetector()
    kept = []
    for camera, model in zip(cameras, backgrounds, strict=True):
        cells = bench._person_cells(camera)
        for _ in range(40):
            pose = np.array([*_spot(camera, rng), rng.uniform(-math.pi, math.pi)])
            people = bench.sample_people(rng, cells, 1, pose[:2], beside_robot=True)
            if people["people_xy"].shape[0] != 1 or np.hypot(*(people["people_xy"][0] - pose[:2])) > 0.61:
                continue
            labels = camera.labels(pose, people["people_xy"], people["people_radius"], people["people_height"])
            person = labels >= render_camera.LABEL_PERSON0
            robot = (labels == render_camera.LABEL_ROBOT) | (labels == render_camera.LABEL_MARKER)
            if np.count_nonzero(person) < 300 or not bench.marker_fully_in_view(camera, pose, labels)[0]:
                continue
            image = camera.render(pose, **people, stamp=rng.uniform(0, 240), rng=rng, lighting=rng.uniform(0.6, 1.4))
            foreground = model.foreground(image, detector.detect(image))
            kept.append(np.count_nonzero(foreground & person) / np.count_nonzero(person))
            assert np.count_nonzero(foreground & robot) <= 0.1 * np.count_nonzero(robot)
            if len(kept) % 3 == 0:
                break
    assert len(kept) >= 4
    assert min(kept) >= 0.7 and np.median(kept) >= 0.9, kept


def _check_occlusion_figures(figures):
    assert figures["iou_min"] >= 0.7, figures
    assert figures["iou_median"] >= 0.9, figures
    assert figures["iou_min_with_robot"] >= 0.7, figures
    assert figures["robot_pixels_reported_median"] <= 0.01, figures
    assert figures["robot_pixels_reported_max"] <= 0.1, figures
    assert figures["empty_frame_false_foreground_max"] <= 0.001, figures


def test_occluded_floor_from_images_matches_the_truth_small_set(cameras):
    figures = bench.measure_occlusion(40, seed=5, n_learn=30, cameras=cameras)
    assert figures["occlusion_frames"] == 32
    _check_occlusion_figures(figures)


@pytest.mark.slow
def test_occluded_floor_from_images_matches_the_truth_large_set(cameras):
    figures = bench.measure_occlusion(400, seed=17, n_learn=40, cameras=cameras)
    _check_occlusion_figures(figures)


# ---------------------------------------------------------------------------- occlusion geometry
def test_particles_and_region_agree_and_projection_is_cached_read_only(cameras):
    camera = cameras[1]
    rng = np.random.default_rng(3)
    people_xy = np.array([_spot(camera, rng, 0.3) for _ in range(2)])
    foreground = camera.foreground_mask(None, people_xy)
    region = occluded_floor_region(foreground, camera.true_camera, camera.grid, camera.visible_floor_region, 0.0)
    rows, cols = np.nonzero(camera.visible_floor_region)
    xy = camera.grid.cell_to_world(np.stack([rows, cols], axis=-1))
    assert np.array_equal(occluded(xy, foreground, camera.true_camera, 0.0), region[rows, cols])
    first = floor_projection(camera.true_camera, camera.grid, 0.0, foreground.shape)
    assert floor_projection(camera.true_camera, camera.grid, 0.0, foreground.shape) is first
    assert not first.flat_index.flags.writeable
    with pytest.raises(ValueError):
        first.flat_index[0, 0] = 0


def test_true_foreground_gives_the_true_occluded_floor(cameras):
    """With a perfect foreground the geometric inference at z = 0 is the simulator's definition
    (up to pixel rounding at the shadow's edges)."""
    rng = np.random.default_rng(30)
    for camera in cameras:
        people_xy = np.array([_spot(camera, rng, 0.3)])
        truth = camera.occluded_floor_region(people_xy)
        inferred = occluded_floor_region(
            camera.foreground_mask(None, people_xy), camera.true_camera, camera.grid, camera.visible_floor_region
        )
        assert bench._iou(inferred, truth) >= 0.9


def test_a_marker_hidden_by_a_person_is_reported_occluded_at_the_marker_height(cameras):
    camera = cameras[0]
    rng = np.random.default_rng(6)
    height = DEFAULT_ROBOT.marker_height
    hidden_total = 0
    for _ in range(5):
        person = np.array([_spot(camera, rng, 0.3)])
        foreground = camera.foreground_mask(None, person)
        rows, cols = np.nonzero(camera.visible_floor_region)
        xy = camera.grid.cell_to_world(np.stack([rows, cols], axis=-1))[::7]
        xy = xy[np.hypot(*(xy - person[0]).T) > 0.5]
        blocked = np.array(
            [camera.marker_in_view(np.array([x, y, 0.0])) and not camera.marker_in_view(np.array([x, y, 0.0]), person)
             for x, y in xy]
        )  # fmt: skip
        flags = occluded(xy, foreground, camera.true_camera, height, margin_px=2)
        assert np.all(flags[blocked])
        hidden_total += int(blocked.sum())
    assert hidden_total > 0


def test_occlusion_margin_dilates():
    mask = np.zeros((20, 20), bool)
    mask[10, 10] = True
    assert np.count_nonzero(occlusion_mask(mask, 0)) == 1
    grown = occlusion_mask(mask, 2)
    assert grown[10, 12] and grown[12, 10] and not grown[10, 13]
    assert 13 <= cv2.countNonZero(grown.astype(np.uint8)) <= 21  # a digital disk of radius 2
