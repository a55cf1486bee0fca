"""Positive and negative camera evidence, and applying late detections at their frame's stamp."""

import math

import numpy as np
import pytest
from mcl_fixtures import RectangleCamera, box_grid

from filters.mcl import CoopMCL, MCLConfig
from filters.mcl.camera_interface import CameraModel
from filters.messages import CameraDetection, OdometryIncrement


def _filter(n=20_000, seed=0, **cfg):
    grid = box_grid()
    camera = RectangleCamera(rect=(1.0, 1.0, 3.0, 3.0), sigma=(0.15, 0.1), p_detect=0.9)
    mcl = CoopMCL(grid, MCLConfig(n_particles=n, resample_threshold=0.0, **cfg), cameras=[camera])
    mcl.reset_global(np.random.default_rng(seed))
    return mcl, camera


def test_rectangle_camera_satisfies_the_protocol():
    assert isinstance(RectangleCamera(), CameraModel)


def test_positive_detection_moves_mass_within_two_sigma():
    mcl, camera = _filter()
    target = np.array([2.2, 1.6])
    pixel = camera.world_to_pixel(target)
    before = _mass_within(mcl, target, camera.detection_sigma, 2.0)
    result = mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, pixel))
    after = _mass_within(mcl, target, camera.detection_sigma, 2.0)
    assert before < 0.02
    assert after > 0.8  # 1 − e^{−2} = 0.865 of a 2-D Gaussian lies within 2σ (the ε part is spread out)
    assert not result.recovered and result.affected == mcl.n_particles
    # one false detection cannot annihilate the far belief: ε keeps it
    assert np.all(np.isfinite(mcl.log_weights))


def _mass_within(mcl, centre, sigma, k):
    d2 = ((mcl.poses[:, 0] - centre[0]) / sigma[0]) ** 2 + ((mcl.poses[:, 1] - centre[1]) / sigma[1]) ** 2
    return float(mcl.weights[d2 <= k * k].sum())


def test_negative_detection_spares_the_occluded_part_and_the_rest():
    mcl, camera = _filter()
    foreground = np.zeros((100, 100), dtype=bool)
    foreground[:, 60:] = True  # a person covers the right 40 % of the image: x in [2.2, 3.0)
    w0 = mcl.weights.copy()
    result = mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, None, foreground=foreground))
    w1 = mcl.weights
    x = mcl.poses[:, 0]
    in_view = camera.sees(mcl.poses[:, :2])
    occluded = in_view & (x >= 2.2 + 0.01)
    visible = in_view & (x < 2.2 - 0.01)
    ratio = w1 / w0
    reference = ratio[~in_view].mean()
    assert np.allclose(ratio[~in_view], reference)            # the rest of the map: untouched
    assert np.allclose(ratio[occluded], reference)            # behind the person: untouched
    assert np.allclose(ratio[visible], reference * (1 - 0.9))  # visible and unseen: × (1 − P_D)
    assert np.count_nonzero(visible) <= result.affected <= np.count_nonzero(in_view & ~occluded)
    assert w1[visible].sum() < 0.2 * w0[visible].sum()


def test_negative_detection_without_occlusion_information_uses_the_whole_view():
    mcl, camera = _filter()
    mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, None))
    in_view = camera.sees(mcl.poses[:, :2])
    ratio = mcl.weights[in_view].mean() / mcl.weights[~in_view].mean()
    assert ratio == pytest.approx(0.1, rel=1e-6)


def test_negative_reports_from_one_pose_are_used_once_positive_ones_always():
    mcl, camera = _filter(n=2000, update_min_distance=0.2, update_min_angle=0.5)
    deferred = []

    def mask():
        deferred.append(1)
        return np.zeros((100, 100), dtype=bool)

    unseen = CameraDetection("cam0", 0.0, 0.1, None, foreground=mask)
    assert mcl.update_detection(unseen).affected > 0  # the first is used …
    assert len(deferred) == 1
    before = mcl.log_weights.copy()
    for _ in range(5):  # … the same view from the same pose again is no new evidence,
        assert mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, None, foreground=mask)).affected == 0
    np.testing.assert_array_equal(mcl.log_weights, before)
    assert len(deferred) == 1  # and its deferred mask is never computed
    seen = CameraDetection("cam0", 0.0, 0.1, camera.world_to_pixel(np.array([2.0, 2.0])))
    assert mcl.update_detection(seen).affected == mcl.n_particles  # a detection always counts
    mcl.predict(OdometryIncrement(0.0, 0.1, np.zeros(3), np.array([0.0, 0.0, 0.6])))
    assert mcl.update_detection(CameraDetection("cam0", 0.1, 0.2, None)).affected > 0  # turned 0.6 rad


def test_a_deferred_mask_is_not_computed_when_no_particle_is_in_view():
    grid = box_grid()
    camera = RectangleCamera(rect=(1.0, 1.0, 3.0, 3.0), sigma=(0.15, 0.1), p_detect=0.9)
    mcl = CoopMCL(grid, MCLConfig(n_particles=500), cameras=[camera])
    mcl.reset_tracking([5.0, 3.0, 0.0], [0.01, 0.01, 0.01], np.random.default_rng(0))
    assert not camera.sees(mcl.poses[:, :2]).any()
    calls = []
    before = mcl.log_weights.copy()
    result = mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, None, foreground=lambda: calls.append(1)))
    assert result.affected == 0 and not calls
    np.testing.assert_array_equal(mcl.log_weights, before)
    with pytest.raises(ValueError, match="foreground"):  # a mask given outright is still checked
        mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, None, foreground=np.zeros((10, 10), bool)))


def test_foreground_of_the_wrong_shape_is_refused():
    mcl, _ = _filter(n=100)
    with pytest.raises(ValueError, match="foreground"):
        mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, None, foreground=np.zeros((10, 10), bool)))


def _drive(mcl, steps, v=0.3, w=0.5, dt=0.1):
    """Odometry of a robot driving an arc (no noise); returns its odometry poses by stamp."""
    pose = np.array([0.0, 0.0, 0.0])
    poses = {0.0: pose.copy()}
    for k in range(steps):
        mid = pose[2] + w * dt / 2
        nxt = pose + np.array([v * dt * math.cos(mid), v * dt * math.sin(mid), w * dt])
        mcl.predict(OdometryIncrement(k * dt, (k + 1) * dt, pose, nxt))
        pose = nxt
        poses[round((k + 1) * dt, 6)] = pose.copy()
    return poses


@pytest.mark.parametrize("latency", [0.1, 0.3])
def test_synchronisation_reduces_the_error_of_a_late_detection(latency):
    # The robot starts at (1.5, 2.0, 0) in the map, odometry frame = map frame shifted.
    errors = {}
    for synced in (True, False):
        grid = box_grid()
        camera = RectangleCamera(rect=(1.0, 1.0, 3.0, 3.0), sigma=(0.05, 0.05))
        mcl = CoopMCL(grid, MCLConfig(n_particles=20_000, alpha1=0, alpha2=0, alpha3=0, alpha4=0,
                                      resample_threshold=0.0), cameras=[camera])
        start = np.array([1.5, 2.0, 0.0])
        mcl.reset_tracking(start, [0.3**2, 0.3**2, 0.0], np.random.default_rng(4))
        odom = _drive(mcl, 10)
        now = 1.0
        frame_stamp = round(now - latency, 6)
        from filters.geometry import compose, relative

        truth_then = compose(start, relative(odom[0.0], odom[frame_stamp]))
        truth_now = compose(start, relative(odom[0.0], odom[now]))
        pixel = camera.world_to_pixel(truth_then[:2])
        stamp = frame_stamp if synced else now  # unsynchronised: pretend the frame is from now
        mcl.update_detection(CameraDetection("cam0", stamp, now, pixel))
        errors[synced] = float(np.hypot(*(mcl.estimate().mean[:2] - truth_now[:2])))
    moved = 0.3 * latency
    assert errors[True] < 0.25 * moved
    assert errors[False] > 0.7 * moved


def test_sensor_resetting_when_the_belief_missed_the_detected_position():
    grid = box_grid()
    camera = RectangleCamera(rect=(1.0, 1.0, 5.0, 3.0), sigma=(0.02, 0.02))
    mcl = CoopMCL(grid, MCLConfig(n_particles=1000), cameras=[camera])
    mcl.reset_tracking([1.5, 1.5, 0.0], [0.05**2, 0.05**2, 0.01], np.random.default_rng(0))
    seen = np.array([4.0, 2.5])
    result = mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, camera.world_to_pixel(seen)))
    near = np.hypot(*(mcl.poses[:, :2] - seen).T) < 3 * 0.05  # the σ floor (0.05 m) applies
    assert result.injected == 300 and near.sum() == pytest.approx(300, abs=5)
    assert mcl.weights[near].sum() == pytest.approx(0.3, abs=0.01)
    # headings of the redrawn particles are uniform: the detection says nothing about them
    assert abs(np.mean(np.exp(1j * mcl.poses[near, 2]))) < 0.2


def test_no_resetting_when_the_belief_expected_the_detection():
    grid = box_grid()
    camera = RectangleCamera(rect=(1.0, 1.0, 5.0, 3.0), sigma=(0.05, 0.05))
    mcl = CoopMCL(grid, MCLConfig(n_particles=1000), cameras=[camera])
    mcl.reset_tracking([4.0, 2.5, 0.0], [0.3**2, 0.3**2, 0.01], np.random.default_rng(1))
    result = mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, camera.world_to_pixel([4.1, 2.4])))
    assert result.injected == 0
    disabled = CoopMCL(grid, MCLConfig(n_particles=500, detection_reset_fraction=0.0), cameras=[camera])
    disabled.reset_tracking([1.5, 1.5, 0.0], [0.05**2, 0.05**2, 0.01], np.random.default_rng(0))
    assert disabled.update_detection(CameraDetection("cam0", 0.0, 0.1, camera.world_to_pixel([4.0, 2.5]))).injected == 0


def test_a_perfect_detector_is_trusted_only_up_to_the_configured_cap():
    grid = box_grid()
    camera = RectangleCamera(rect=(1.0, 1.0, 3.0, 3.0), p_detect=1.0)
    mcl = CoopMCL(grid, MCLConfig(n_particles=2000, resample_threshold=0.0), cameras=[camera])
    mcl.reset_global(np.random.default_rng(2))
    inside = camera.sees(mcl.poses[:, :2])
    before = mcl.weights.copy()
    mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, None))
    ratio = (mcl.weights[inside] / before[inside]) / (mcl.weights[~inside] / before[~inside]).mean()
    np.testing.assert_allclose(ratio, 0.05, rtol=1e-9)  # 1 − max_detection_probability (0.95)
