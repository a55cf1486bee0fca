"""The robot's calibrated camera model (filters/cameras.py): the marker-plane shift, the
projections, the visible region, persistence, and its use by the filter."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coopmcl_env.world.appearance import DEFAULT_ROBOT
from coopmcl_env.world.office import OFFICE_SCENARIO_PATH
from coopmcl_env.world.scenario import load_scenario
from filters.calibration.self_calibration import calibrate_marker_plane
from filters.calibration.tsai import CameraConstants
from filters.cameras import CalibratedCamera, floor_frame_camera
from filters.mcl import CameraModel, CoopMCL, MCLConfig
from filters.messages import CameraDetection
from filters.visibility import visible_floor_mask

H = DEFAULT_ROBOT.marker_height


@pytest.fixture(scope="module")
def office():
    return load_scenario(OFFICE_SCENARIO_PATH)


def _synthetic_model(scenario, camera_id="cam1", n=200, noise_px=0.5, seed=0, true_centre=False):
    """Calibrate from pairs the true camera would give at marker height (a test may use the truth)."""
    true = scenario.camera(camera_id)
    rng = np.random.default_rng(seed)
    region = visible_floor_mask(true, scenario.grid, H)
    rc = np.argwhere(region)
    xy = scenario.grid.cell_to_world(rc[rng.choice(len(rc), n, replace=False)])
    pixels = true.project(np.c_[xy, np.full(n, H)]) + noise_px * rng.standard_normal((n, 2))
    intr = true.intrinsics
    centre = {"cx": intr.cx, "cy": intr.cy} if true_centre else {}
    constants = CameraConstants(ncx=intr.ncx, nfx=intr.nfx, dx=intr.dx, dy=intr.dy, sx=intr.sx, **centre)
    calibration = calibrate_marker_plane(xy, pixels, constants)
    model = CalibratedCamera(camera_id, calibration, scenario.grid, H, (0.03, 0.04), 0.95, provenance={"seed": seed})
    return model, true, region


def test_implements_the_filters_camera_protocol(office):
    model, _, _ = _synthetic_model(office)
    assert isinstance(model, CameraModel)
    assert model.camera_id == "cam1"
    assert model.image_size == (320, 240)
    assert model.detection_sigma == (0.03, 0.04)
    assert model.detection_probability == 0.95
    assert model.marker_height == pytest.approx(H)


def test_floor_frame_shift_recovers_the_true_translation(office):
    model, true, _ = _synthetic_model(office, noise_px=0.0, true_centre=True)
    # T = T' − h·R·e_z: the plane-frame translation differs from the truth by h·R[:, 2] …
    assert np.allclose(model.camera.translation, true.translation, atol=1e-4)
    assert np.allclose(model.camera.centre, true.centre, atol=1e-4)
    assert not np.allclose(model.calibration.camera.translation, true.translation, atol=0.1)
    # … and the camera centre rises by exactly h.
    assert model.camera.centre[2] - model.calibration.camera.centre[2] == pytest.approx(H)
    same = floor_frame_camera(model.calibration.camera, 0.0)
    assert np.allclose(same.translation, model.calibration.camera.translation)


def test_pixel_to_world_and_back(office):
    model, true, region = _synthetic_model(office)
    xy = office.grid.cell_to_world(np.argwhere(region))
    assert np.allclose(model.pixel_to_world(model.world_to_pixel(xy)), xy, atol=1e-6)
    # The true marker pixels land within a few centimetres of the true positions.
    back = model.pixel_to_world(true.project(np.c_[xy, np.full(len(xy), H)]))
    assert np.sqrt(np.mean(np.sum((back - xy) ** 2, axis=1))) < 0.02
    assert np.all(np.isnan(model.pixel_to_world([np.nan, 3.0])))
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        model.pixel_to_world([1.0, 2.0, 3.0])


def test_sees_matches_the_true_view(office):
    model, _, region = _synthetic_model(office)
    grid = office.grid
    rc = np.argwhere(grid.free)
    xy = grid.cell_to_world(rc)
    seen = model.sees(xy)
    truth = region[rc[:, 0], rc[:, 1]]
    iou = np.count_nonzero(seen & truth) / np.count_nonzero(seen | truth)
    assert iou > 0.95
    assert not model.visible_region.flags.writeable
    outside = np.array([[-5.0, -5.0], [np.nan, 1.0], [1e6, 0.0]])
    assert not model.sees(outside).any()
    assert model.sees(np.zeros((0, 2))).shape == (0,)
    # sees_any: sees(...).any(), for sets with and without a seen position
    assert not model.sees_any(outside) and not model.sees_any(np.zeros((0, 2)))
    rng = np.random.default_rng(0)
    answers = set()
    for _ in range(40):
        subset = xy[rng.choice(xy.shape[0], size=4)]
        answers.add(model.sees_any(subset))
        assert model.sees_any(subset) == bool(model.sees(subset).any())
    assert answers == {True, False}
    assert model.sees_any(np.vstack([outside, xy[seen][:1]]))


def test_save_load_round_trip(office, tmp_path):
    model, _, _ = _synthetic_model(office)
    path = model.save(tmp_path / "cam1.json")
    data = json.loads(path.read_text())
    assert data["format"] == "coopmcl.calibrated_camera" and data["marker_height"] == pytest.approx(H)
    loaded = CalibratedCamera.load(path, office.grid)
    xy = np.array([[8.0, 6.0], [9.5, 5.5]])
    assert np.allclose(loaded.world_to_pixel(xy), model.world_to_pixel(xy))
    assert loaded.detection_sigma == model.detection_sigma
    assert loaded.provenance == {"seed": 0}
    assert np.array_equal(loaded.visible_region, model.visible_region)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.pop("detection_sigma"), "missing key 'detection_sigma'"),
        (lambda d: d.update(format="other"), r"'format'"),
        (lambda d: d.update(detection_sigma=[0.0, 0.1]), "detection_sigma must be two positive"),
        (lambda d: d.update(detection_probability=1.5), r"detection_probability must be in \[0, 1\]"),
    ],
)
def test_bad_files_are_clear_errors(office, tmp_path, edit, message):
    model, _, _ = _synthetic_model(office)
    data = model.to_dict()
    edit(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message):
        CalibratedCamera.load(path, office.grid)


def test_not_json_names_the_file(office, tmp_path):
    path = tmp_path / "broken.json"
    path.write_text("{ not json")
    with pytest.raises(ValueError, match=r"broken\.json: not valid JSON"):
        CalibratedCamera.load(path, office.grid)


def test_the_filter_uses_it(office):
    model, true, _ = _synthetic_model(office)
    mcl = CoopMCL(office.grid, MCLConfig(), cameras=[model])
    rng = np.random.default_rng(1)
    mcl.reset_tracking([8.6, 6.0, 0.0], [0.3**2, 0.3**2, 0.1], rng)
    pixel = true.project(np.array([9.0, 6.2, H]))
    mcl.update_detection(CameraDetection("cam1", 0.0, 0.1, pixel, 1.0))
    assert np.hypot(*(mcl.estimate().mean[:2] - [9.0, 6.2])) < 0.05


def test_shipped_office_calibration_is_valid(office):
    from coopmcl_env.calibration_runs import robot_camera_models, scenario_hash, shipped_calibration_dir

    folder = shipped_calibration_dir(office)
    if not (folder / "cam1.json").is_file():
        pytest.skip("no shipped calibration")
    models = robot_camera_models(office, cache_dir="/nonexistent-cache-must-not-be-used")
    assert set(models) == {"cam1", "cam2"}
    for cid, model in models.items():
        assert model.provenance["scenario_hash"] == scenario_hash(office)
        assert model.n_pairs >= 200
        assert model.errors["floor_rms_m"] <= 0.05
        assert all(0 < s < 0.2 for s in model.detection_sigma)
        assert 0.5 < model.detection_probability <= 1.0
        true = office.camera(cid)
        xy = office.grid.cell_to_world(np.argwhere(visible_floor_mask(true, office.grid, H)))
        back = model.pixel_to_world(true.project(np.c_[xy, np.full(len(xy), H)]))
        assert np.sqrt(np.nanmean(np.sum((back - xy) ** 2, axis=1))) <= 0.05


def test_marker_view_is_sees_and_marker_occluded_in_one_pass(office):
    # The compiled pass of the negative update answers what sees() and marker_occluded() do,
    # point for point, including points off the map, non-finite ones and the image's edges.
    from filters.mcl.detection import marker_occluded

    model, _, _ = _synthetic_model(office)
    grid = office.grid
    rng = np.random.default_rng(2)
    x0, y0 = grid.origin
    xy = np.c_[rng.uniform(x0 - 1, x0 + grid.width_m + 1, 20000), rng.uniform(y0 - 1, y0 + grid.height_m + 1, 20000)]
    xy[:3] = [[np.nan, 1.0], [1.0, np.inf], [np.nan, np.nan]]
    width, height = model.image_size
    foreground = rng.random((height, width)) < 0.3
    seen, occluded = model.marker_view(xy, foreground)
    pixels = model.world_to_pixel(xy)
    in_region = np.zeros(len(xy), dtype=bool)
    finite = np.all(np.isfinite(xy), axis=1)
    rc = grid.world_to_cell(xy[finite])
    inside = grid.in_bounds(rc)
    in_region[np.flatnonzero(finite)[inside]] = model.visible_region[rc[inside, 0], rc[inside, 1]]
    expected_seen = in_region & model.camera.in_image(pixels)
    assert expected_seen.sum() > 200
    np.testing.assert_array_equal(seen, expected_seen)
    np.testing.assert_array_equal(model.sees(xy), expected_seen)
    np.testing.assert_array_equal(occluded[seen], marker_occluded(xy[seen], model, foreground))
    assert not occluded[~seen].any()
    assert not model.marker_view(xy)[1].any()
