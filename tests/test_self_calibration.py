"""Self-calibration as the robot does it: pair collection, the marker plane, the detection model,
synchronisation of late frames, the zig-zag driver, and (slow) the whole protocol in the office."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from coopmcl_env.calibration_runs import self_calibrate
from coopmcl_env.world.appearance import DEFAULT_ROBOT
from coopmcl_env.world.office import OFFICE_SCENARIO_PATH
from coopmcl_env.world.scenario import load_scenario
from filters.calibration.self_calibration import (
    DetectionProbabilityEstimator,
    PairCollector,
    PoseSynchroniser,
    detection_error_summary,
    fit_detection_model,
)
from filters.calibration.tsai import CalibrationInputError, CameraConstants
from filters.cameras import CalibratedCamera
from filters.geometry import compose
from filters.mcl import CoopMCL, MCLConfig
from filters.messages import CameraDetection, OdometryIncrement
from filters.navigation.planner import plan_route
from filters.navigation.zigzag import ZigZagCalibrator
from filters.visibility import visible_floor_mask
from tests.mcl_fixtures import box_grid

H = DEFAULT_ROBOT.marker_height


@pytest.fixture(scope="module")
def office():
    return load_scenario(OFFICE_SCENARIO_PATH)


def _constants(camera):
    i = camera.intrinsics
    return CameraConstants(ncx=i.ncx, nfx=i.nfx, dx=i.dx, dy=i.dy, sx=i.sx, cx=i.cx, cy=i.cy)


def _view_points(office, camera_id, n, rng):
    true = office.camera(camera_id)
    rc = np.argwhere(visible_floor_mask(true, office.grid, H))
    xy = office.grid.cell_to_world(rc[rng.choice(len(rc), n, replace=False)])
    return true, xy, true.project(np.c_[xy, np.full(n, H)])


# ---------------------------------------------------------------------------- pair collection
def test_collector_keeps_pairs_spaced_and_stops_at_target():
    col = PairCollector((320, 240), target=10, min_spacing=0.2)
    kept = [col.offer([0.05 * k, 0.0], [10.0 + k, 20.0]) for k in range(60)]
    assert sum(kept) == 10 and col.full
    assert np.all(np.hypot(*np.diff(col.world, axis=0).T) >= 0.2 - 1e-12)
    assert not col.offer([100.0, 100.0], [5.0, 5.0])  # full: nothing more


def test_collector_tracks_image_coverage():
    col = PairCollector((320, 240), target=16, min_spacing=0.0)
    for r in range(4):
        for c in range(4):
            col.offer([c, r], [c * 80 + 40, r * 60 + 30])
    assert col.coverage == 1.0 and np.all(col.cell_counts == 1)


def test_nan_pixel_is_an_error():
    col = PairCollector((320, 240))
    with pytest.raises(ValueError, match="non-finite"):
        col.offer([1.0, 2.0], [np.nan, 3.0])


def test_collinear_pairs_refuse_with_zigzag_advice(office):
    rng = np.random.default_rng(0)
    true = office.camera("cam1")
    col = PairCollector((320, 240), target=20)
    for x in np.linspace(7.5, 11.0, 20):  # one straight drive (0.18 m steps → keep every other) along the corridor
        col.offer([x, 6.0], true.project(np.array([x, 6.0, H])) + 0.3 * rng.standard_normal(2))
    with pytest.raises(CalibrationInputError, match="zig-zag"):
        col.calibrate(_constants(true), allow_partial=True)


def test_too_few_pairs_refuse(office):
    true = office.camera("cam1")
    col = PairCollector((320, 240), target=200)
    col.offer([8.0, 6.0], true.project(np.array([8.0, 6.0, H])))
    with pytest.raises(CalibrationInputError, match="needs at least"):
        col.calibrate(_constants(true))
    for x, y in [(8.5, 5.5), (9.0, 6.5), (9.5, 5.8), (10.0, 6.2), (8.2, 6.6)]:
        col.offer([x, y], true.project(np.array([x, y, H])))
    with pytest.raises(CalibrationInputError, match="keep driving"):
        col.calibrate(_constants(true))
    assert col.calibrate(_constants(true), allow_partial=True).n_points == 6


def test_gross_false_detections_are_gated_before_tsai(office):
    rng = np.random.default_rng(3)
    true, xy, px = _view_points(office, "cam1", 200, rng)
    px = px + 0.5 * rng.standard_normal(px.shape)
    px[:6] = rng.uniform([0, 0], [319, 239], size=(6, 2))  # false detections at random pixels
    col = PairCollector((320, 240), min_spacing=0.0)
    for w, p in zip(xy, px, strict=True):
        col.offer(w, p)
    calibration = col.calibrate(_constants(true))
    assert set(range(6)) <= set(col.rejected)
    model = CalibratedCamera("cam1", calibration, office.grid, H, (0.02, 0.02), 0.98)
    _, xy2, px2 = _view_points(office, "cam1", 300, np.random.default_rng(4))
    assert np.sqrt(np.mean(np.sum((model.pixel_to_world(px2) - xy2) ** 2, axis=1))) < 0.01


# ---------------------------------------------------------------------------- detection model
def test_fit_detection_model_is_the_zero_mean_ml_estimate():
    rng = np.random.default_rng(0)
    robot = rng.uniform(0, 5, size=(20000, 2))
    camera = robot + rng.standard_normal((20000, 2)) * [0.15, 0.05]
    sx, sy = fit_detection_model(camera, robot)
    assert sx == pytest.approx(0.15, rel=0.02) and sy == pytest.approx(0.05, rel=0.02)
    summary = detection_error_summary(camera, robot)
    assert abs(summary["mean_x"]) < 0.005 and summary["n"] == 20000
    with pytest.raises(ValueError, match="2 camera estimates but 3"):
        fit_detection_model(camera[:2], robot[:3])


class _RectangleCamera:
    """Sees the marker inside [0, 1] × [0, 1]; projects x, y → pixels 100·(x, y)."""

    camera_id = "rect"
    marker_height = 0.36
    image_size = (100, 100)
    detection_sigma = (0.1, 0.1)
    detection_probability = 0.9

    def sees(self, xy):
        xy = np.asarray(xy).reshape(-1, 2)
        return np.all((xy >= 0) & (xy <= 1), axis=1)

    def world_to_pixel(self, xy):
        return 100.0 * np.asarray(xy, dtype=float)

    def pixel_to_world(self, px):
        return np.asarray(px, dtype=float) / 100.0


def test_detection_probability_counts_only_visible_unoccluded_frames():
    est = DetectionProbabilityEstimator()
    cam = _RectangleCamera()
    foreground = np.zeros((100, 100), dtype=bool)
    foreground[40:60, 40:60] = True
    for k in range(100):
        est.add(cam, [0.2, 0.2], detected=k < 90)  # visible: 90 % detected
    est.add(cam, [3.0, 3.0], detected=False)  # out of view: not counted
    est.add(cam, [0.5, 0.5], detected=False, foreground=foreground)  # occluded: not counted
    assert est.frames == 100 and est.value == pytest.approx(0.9)
    assert est.not_visible == 1 and est.occluded == 1
    lo, hi = est.interval()
    assert lo < 0.9 < hi


# ---------------------------------------------------------------------------- synchronisation
def _drive(n_ticks, v=0.3, w=0.3, dt=0.1, start=(7.6, 5.8, 0.2)):
    """True poses and (noise-free) odometry increments of a robot driving an arc."""
    poses = [np.array(start, dtype=float)]
    for _ in range(n_ticks):
        p = poses[-1]
        poses.append(compose(p, [v * dt, 0.0, w * dt]))
    incs = [OdometryIncrement(k * dt, (k + 1) * dt, poses[k], poses[k + 1]) for k in range(n_ticks)]
    return np.array(poses), incs


def test_pose_synchroniser_carries_back_and_forward():
    poses, incs = _drive(20)
    sync = PoseSynchroniser()
    for inc in incs:
        sync.add_odometry(inc)
    now = poses[-1]
    assert np.allclose(sync.pose_at(1.9, now), poses[19], atol=1e-9)
    assert np.allclose(sync.carry_forward(1.9, poses[19][:2], now), now[:2], atol=1e-9)


def _sync_errors(office, synchronised: bool, latency=0.1, seed=0):
    """Position error of (a) the detection-implied robot position and (b) the posterior mean
    against the true position at the moment the detection is applied (its arrival)."""
    rng = np.random.default_rng(seed)
    true = office.camera("cam1")
    constants = _constants(true)
    _, xy, px = _view_points(office, "cam1", 200, rng)
    col = PairCollector((320, 240), min_spacing=0.0)
    for w, p in zip(xy, px + 0.3 * rng.standard_normal(px.shape), strict=True):
        col.offer(w, p)
    model = CalibratedCamera("cam1", col.calibrate(constants), office.grid, H, (0.03, 0.03), 0.98)
    poses, incs = _drive(60)
    mcl = CoopMCL(office.grid, MCLConfig(n_particles=400, recovery=False), cameras=[model])
    mcl.reset_tracking(poses[0], [0.05**2, 0.05**2, 0.02**2], rng)
    sync = PoseSynchroniser()
    implied, posterior = [], []
    lag = round(latency / 0.1)
    for k, inc in enumerate(incs):
        mcl.predict(inc)
        sync.add_odometry(inc)
        j = k + 1 - lag  # the frame taken `latency` ago arrives now
        if j < 0:
            continue
        pixel = true.project(np.array([*poses[j][:2], H])) + 0.3 * rng.standard_normal(2)
        stamp = inc.stamp - latency if synchronised else inc.stamp  # "without": applied as if taken now
        mcl.update_detection(CameraDetection("cam1", stamp, inc.stamp, pixel, 1.0))
        where = model.pixel_to_world(pixel)
        if synchronised:
            where = sync.carry_forward(stamp, where, mcl.estimate().mean)
        if k >= 20:
            implied.append(np.hypot(*(where - poses[k + 1][:2])))
            posterior.append(np.hypot(*(mcl.estimate().mean[:2] - poses[k + 1][:2])))
    return float(np.mean(implied)), float(np.mean(posterior))


def test_synchronisation_at_0_3_m_s_and_100_ms(office):
    implied_sync, post_sync = _sync_errors(office, synchronised=True)
    implied_late, post_late = _sync_errors(office, synchronised=False)
    # Without synchronisation the detection is 0.3 m/s · 0.1 s = 3 cm behind the robot.
    assert implied_late == pytest.approx(0.03, abs=0.008)
    assert implied_sync < 0.012
    assert post_late > 0.02 and post_sync < 0.6 * post_late
    print(
        f"sync: implied {100 * implied_sync:.1f} cm vs {100 * implied_late:.1f} cm without; "
        f"posterior {100 * post_sync:.1f} cm vs {100 * post_late:.1f} cm without"
    )


# ---------------------------------------------------------------------------- the zig-zag driver
def test_zigzag_fills_a_collector_in_an_empty_room():
    """Ideal kinematics, a 'camera' seeing a 2 m × 2 m square: the boustrophedon fills the
    collector with pairs spread in both directions, never leaving the free space."""
    grid = box_grid(8.0, 6.0)
    col = PairCollector((200, 200), target=100)
    agent = ZigZagCalibrator(grid, approach_path=[[1.0, 3.0], [7.0, 3.0]], collector=col)
    pose = np.array([1.0, 3.0, 0.0])
    seen, visited = [], []
    detected = False
    for _ in range(6000):
        if col.full:
            break
        v, w = agent.command(pose, detected)
        pose = compose(pose, [v * 0.1, 0.0, w * 0.1])
        assert grid.clearance(pose[:2]) > 0.25
        visited.append(pose[:2].copy())
        detected = bool(3.0 <= pose[0] <= 5.0 and 2.0 <= pose[1] <= 4.0)
        if detected:
            col.offer(pose[:2], 100.0 * (pose[:2] - [3.0, 2.0]))
            seen.append(pose[:2].copy())
    assert col.full and agent.legs_driven >= 4
    spread = col.spread()
    assert spread["minor_std_m"] > 0.3
    assert col.coverage >= 0.75
    assert agent.command(pose, False) == (0.0, 0.0)


def test_route_goes_around_walls(office):
    route = plan_route(office.grid, [4.7, 4.6], [2.0, 6.0], clearance=0.35)
    assert route is not None
    pts = np.concatenate([np.linspace(a, b, 10) for a, b in itertools.pairwise(route)])
    assert np.all(office.grid.clearance(pts) > 0.2)


# ---------------------------------------------------------------------------- end to end (slow)
@pytest.mark.slow
@pytest.mark.parametrize("camera_id", ["cam1", "cam2"])
def test_self_calibration_end_to_end_in_the_office(office, camera_id):
    model, report = self_calibrate(office, camera_id, seed=0, camera_mode="image")
    assert report["pairs"] == 200 and report["min_pair_spacing_m"] >= 0.2
    assert report["floor_rms_m"] <= 0.05
    assert 0.0 < report["sigma_x"] < 0.15 and 0.0 < report["sigma_y"] < 0.15
    assert 0.8 <= report["detection_probability"] <= 1.0
    assert report["collisions"] == 0  # the laser shield keeps the zig-zag off the walls
    assert model.detection_sigma == (report["sigma_x"], report["sigma_y"])
    assert math.isfinite(report["wall_time_s"])


@pytest.mark.parametrize(
    ("camera_id", "limit_s", "message"),
    [
        ("cam2", 5.0, r"only 0 of 200 pairs after \d+ s .*the sweep never started"),  # far from the start
        ("cam1", 90.0, r"of 200 pairs after \d+ s .*the sweep drove [1-9]\d* legs through the view"),
    ],
)
def test_a_calibration_out_of_time_says_whether_the_camera_was_ever_met(office, camera_id, limit_s, message):
    with pytest.raises(RuntimeError, match=message):
        self_calibrate(office, camera_id, seed=0, camera_mode="geometric", max_calibration_time_s=limit_s)
