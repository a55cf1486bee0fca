"""CoopMCL as a whole: config validation, bad inputs, all-zero weights, reproducibility, log replay."""

import logging
import math

import numpy as np
import pytest
from mcl_fixtures import RectangleCamera, box_grid

from filters.mcl import CoopMCL, MCLConfig
from filters.messages import CameraDetection, LaserScan, OdometryIncrement
from filters.runtime import RobotRuntime, replay

GRID = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0), (4.0, 2.5, 4.4, 3.5)])


def _scan(pose, n=181, stamp=0.0):
    from filters.raycast import cast_rays

    angles = np.linspace(-math.pi / 2, math.pi / 2, n)
    r = cast_rays(GRID.blocked, GRID.resolution, GRID.origin, pose[0], pose[1], pose[2] + angles, 8.0)
    return LaserScan(stamp, -math.pi / 2, math.pi / (n - 1), 8.0, r)


def _mcl(**cfg):
    mcl = CoopMCL(GRID, MCLConfig(**cfg), cameras=[RectangleCamera()])
    mcl.reset_global(np.random.default_rng(0))
    return mcl


@pytest.mark.parametrize(
    ("field", "value"),
    [("n_particles", 0), ("n_particles", 2.5), ("alpha1", -0.1), ("alpha3", math.nan), ("laser_model", "sonar"),
     ("laser_beams", 0), ("z_hit", 0.9), ("sigma_hit", 0.0), ("lambda_short", -1.0), ("max_range_bin", 0.0),
     ("laser_effective_beams", 0.0), ("range_quantum", 0.0), ("laser_pose", (0.0, 0.0)), ("detection_epsilon", 0.0),
     ("resample_threshold", 1.5), ("kld_sampling", 1), ("kld_max_particles", 10), ("kld_delta", 1.0),
     ("kld_bin_theta", 0.0), ("alpha_slow", 0.5), ("recovery_max_fraction", 2.0), ("entropy_bin_xy", -1.0),
     ("scan_beams", 0), ("odometry_history", 0.0), ("range_table_headings", 2), ("recovery_candidates", 0),
     ("recovery_pool", 0), ("recovery_jitter", (0.1, 0.1)), ("recovery_jitter", (0.1, -0.1, 0.0)),
     ("recovery_min_log_ratio", -1.0), ("recovery_proposal", "dual"), ("foreground_max_width", -0.1),
     ("foreground_min_jump", 0.0)],
)
def test_config_errors_name_the_field(field, value):
    with pytest.raises(ValueError, match=field if field != "z_hit" else "sum to 1"):
        MCLConfig(**{field: value})


def test_config_from_dict_refuses_unknown_keys_with_a_suggestion():
    assert MCLConfig.from_dict({"n_particles": 100}).n_particles == 100
    with pytest.raises(ValueError, match="did you mean 'n_particles'"):
        MCLConfig.from_dict({"n_particle": 100})


def test_bad_scans_are_refused_by_name():
    mcl = _mcl(scan_beams=181)
    good = _scan([1, 1, 0])
    with pytest.raises(ValueError, match="181"):
        mcl.update_laser(LaserScan(0.0, -1.0, 0.01, 8.0, good.ranges[:100]))
    nan = good.ranges.copy()
    nan[7] = np.nan
    with pytest.raises(ValueError, match=r"NaN at beam\(s\) \[7\]"):
        mcl.update_laser(LaserScan(0.0, -1.0, 0.01, 8.0, nan))
    neg = good.ranges.copy()
    neg[3] = -0.5
    with pytest.raises(ValueError, match="negative"):
        mcl.update_laser(LaserScan(0.0, -1.0, 0.01, 8.0, neg))
    with pytest.raises(ValueError, match="range_max"):
        mcl.update_laser(LaserScan(0.0, -1.0, 0.01, -1.0, good.ranges))
    inf = good.ranges.copy()
    inf[0] = np.inf  # "no return" (REP 117) is accepted as a max-range reading
    assert not mcl.update_laser(LaserScan(0.0, good.angle_min, good.angle_increment, 8.0, inf)).recovered


def test_scan_length_is_fixed_by_the_first_scan():
    mcl = _mcl()
    mcl.update_laser(_scan([1, 1, 0]))
    with pytest.raises(ValueError, match=r"LaserScan\.ranges has 90 beams"):
        mcl.update_laser(_scan([1, 1, 0], n=90))


def test_bad_odometry_and_unknown_camera():
    mcl = _mcl()
    with pytest.raises(ValueError, match=r"OdometryIncrement\.pose"):
        mcl.predict(OdometryIncrement(0.0, 0.1, np.zeros(3), np.array([0.1, np.nan, 0.0])))
    with pytest.raises(ValueError, match=r"OdometryIncrement\.stamp"):
        mcl.predict(OdometryIncrement(0.0, math.nan, np.zeros(3), np.zeros(3)))
    with pytest.raises(ValueError, match="camera_id 'cam9' is not a camera the filter knows"):
        mcl.update_detection(CameraDetection("cam9", 0.0, 0.1, None))
    with pytest.raises(ValueError, match="does not match"):
        mcl.update_detection(CameraDetection("cam9", 0.0, 0.1, None), RectangleCamera("cam0"))
    with pytest.raises(ValueError, match="marker_pixel"):
        mcl.update_detection(CameraDetection("cam0", 0.0, 0.1, np.array([np.nan, 1.0])))


def test_not_reset_is_an_error():
    with pytest.raises(RuntimeError, match="reset"):
        CoopMCL(GRID).update_laser(_scan([1, 1, 0]))


def test_all_zero_weights_trigger_recovery_not_nan(caplog):
    # A camera that sees the whole map and never misses: "not detected" excludes every particle.
    blind_everywhere = RectangleCamera("all", rect=(-1.0, -1.0, 10.0, 10.0), p_detect=1.0)
    mcl = CoopMCL(GRID, MCLConfig(n_particles=300, max_detection_probability=1.0), cameras=[blind_everywhere])
    mcl.reset_tracking([1.0, 1.0, 0.0], [0.01, 0.01, 0.01], np.random.default_rng(0))
    with caplog.at_level(logging.WARNING, logger="filters.mcl.filter"):
        result = mcl.update_detection(CameraDetection("all", 0.0, 0.1, None))
    assert result.recovered and result.log_likelihood == -math.inf
    assert "zero weight" in caplog.text
    assert np.all(np.isfinite(mcl.log_weights)) and np.all(np.isfinite(mcl.poses))
    assert mcl.poses[:, 0].std() > 1.0  # re-initialised over the free space
    assert math.isfinite(mcl.entropy()) and np.all(np.isfinite(mcl.estimate().mean))


def test_all_zero_weights_from_an_impossible_scan():
    # No random/short/max components: a scan > 10σ off everywhere has zero likelihood.
    mcl = CoopMCL(GRID, MCLConfig(n_particles=200, z_hit=1.0, z_short=0.0, z_max=0.0, z_rand=0.0, sigma_hit=0.01))
    mcl.reset_tracking([1.0, 1.0, 0.0], [1e-4, 1e-4, 1e-4], np.random.default_rng(0))
    impossible = LaserScan(0.0, -math.pi / 2, math.pi / 180, 8.0, np.full(181, 7.9))
    result = mcl.update_laser(impossible)
    assert result.recovered and np.all(np.isfinite(mcl.weights))


def _log(steps=20):
    pose, odom, messages = np.array([1.0, 1.0, 0.0]), np.zeros(3), []
    for k in range(steps):
        step = np.array([0.03, 0.0, 0.02])
        from filters.geometry import compose

        new_pose, new_odom = compose(pose, step), compose(odom, step)
        messages.append(OdometryIncrement(k * 0.1, (k + 1) * 0.1, odom, new_odom))
        messages.append(_scan(new_pose, stamp=(k + 1) * 0.1))
        pose, odom = new_pose, new_odom
    messages.append(CameraDetection("cam0", 1.0, 1.1, RectangleCamera().world_to_pixel(np.array([1.5, 1.2]))))
    return messages, pose


def test_same_seed_same_belief_bit_for_bit_and_log_replay():
    messages, _ = _log()
    runs = []
    for _ in range(2):
        mcl = CoopMCL(GRID, MCLConfig(n_particles=500), cameras=[RectangleCamera()])
        mcl.reset_global(np.random.default_rng(42))
        # replayed in arrival order whatever the input order
        steps = replay(RobotRuntime(mcl, ["cam0"]), messages[::-1])
        runs.append((mcl.poses.copy(), mcl.log_weights.copy(), steps))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert len(runs[0][2]) == len(messages)
    assert [type(s.message).__name__ for s in runs[0][2][:2]] == ["OdometryIncrement", "LaserScan"]


def test_tracking_follows_the_robot():
    messages, final = _log(30)
    mcl = CoopMCL(GRID, MCLConfig(n_particles=1000))
    mcl.reset_tracking([1.0, 1.0, 0.0], [0.1**2, 0.1**2, 0.05**2], np.random.default_rng(3))
    replay(RobotRuntime(mcl), [m for m in messages if not isinstance(m, CameraDetection)], record=False)
    est = mcl.estimate()
    assert np.hypot(*(est.mean[:2] - final[:2])) < 0.1
    assert abs(est.mean[2] - final[2]) < 0.1
    assert mcl.entropy() < math.log(GRID.width_m * GRID.height_m * 2 * math.pi) - 5


def test_likelihood_field_model_is_selectable():
    messages, final = _log(30)
    mcl = CoopMCL(GRID, MCLConfig(n_particles=1000, laser_model="likelihood_field"))
    mcl.reset_tracking([1.0, 1.0, 0.0], [0.1**2, 0.1**2, 0.05**2], np.random.default_rng(3))
    replay(RobotRuntime(mcl), [m for m in messages if not isinstance(m, CameraDetection)], record=False)
    assert np.hypot(*(mcl.estimate().mean[:2] - final[:2])) < 0.1


def test_belief_raster_covers_the_map_and_pickles():
    import pickle

    mcl = _mcl()
    raster = mcl.belief_raster((40, 60), n_headings=4)
    assert raster.shape == (4, 40, 60) and raster.sum() == pytest.approx(1.0, abs=1e-5)
    clone = pickle.loads(pickle.dumps(mcl))
    assert np.array_equal(clone.poses, mcl.poses)


def test_bad_odometry_names_the_field_and_leaves_the_belief_untouched():
    mcl = _mcl()
    before = mcl.poses.copy()
    for bad in (OdometryIncrement(0.0, 0.1, np.array([np.nan, 0.0, 0.0]), np.zeros(3)),
                OdometryIncrement(0.0, 0.1, np.zeros(3), np.array([0.0, 0.0, np.inf]))):
        with pytest.raises(ValueError, match=r"OdometryIncrement\.pose(_before)? must be a finite"):
            mcl.predict(bad)
    with pytest.raises(ValueError, match=r"OdometryIncrement\.stamp_before"):
        mcl.predict(OdometryIncrement(math.nan, 0.1, np.zeros(3), np.zeros(3)))
    np.testing.assert_array_equal(mcl.poses, before)


def test_scan_of_the_wrong_length_names_both_lengths():
    mcl = _mcl(scan_beams=181)
    with pytest.raises(ValueError, match=r"has 60 beams, but the filter's laser has 181"):
        mcl.update_laser(_scan([1, 1, 0], n=60))


def test_scans_are_used_only_after_the_robot_moved():
    gated = MCLConfig(n_particles=200, global_init_candidates=0, update_min_distance=0.2, update_min_angle=0.5)
    mcl = CoopMCL(GRID, gated)
    mcl.reset_tracking([1.0, 1.0, 0.0], [0.01, 0.01, 0.01], np.random.default_rng(0))
    scan = LaserScan(0.0, -math.pi / 2, math.pi / 180, 8.0, np.full(181, 2.0))
    assert mcl.update_laser(scan).affected > 0  # the first scan is always used
    assert mcl.update_laser(scan).affected == 0  # the same pose again: not new evidence
    odom = OdometryIncrement(0.0, 0.1, np.zeros(3), np.array([0.25, 0.0, 0.0]))
    mcl.predict(odom)
    assert mcl.update_laser(scan).affected > 0  # moved 0.25 m >= update_min_distance


def test_global_start_draws_the_particles_from_scan_weighted_candidates():
    from mcl_fixtures import box_grid

    grid = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0), (4.0, 2.5, 4.4, 3.5)])
    truth = np.array([1.0, 3.0, 0.4])
    from test_mcl_resampling import _scan

    near = {}
    for candidates in (0, 20_000):
        mcl = CoopMCL(grid, MCLConfig(n_particles=300, global_init_candidates=candidates))
        mcl.reset_global(np.random.default_rng(5))
        mcl.update_laser(_scan(grid, truth))
        distance = np.hypot(*(mcl.poses[:, :2] - truth[:2]).T)
        heading_error = np.abs(np.angle(np.exp(1j * (mcl.poses[:, 2] - truth[2]))))
        near[candidates] = int(np.count_nonzero((distance < 0.3) & (heading_error < 0.2)))
    assert near[20_000] >= 10 * max(near[0], 1)
