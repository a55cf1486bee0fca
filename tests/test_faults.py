"""Fault injection: each kind of world fault acts as documented, bad settings are refused by key,
no fault leaves a run as it was, and the robot's two defences (refused stamps, the fitted
false-detection rate) work."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import coopmcl_env  # noqa: F401  (registers the ids)
from coopmcl_env.assets import BUILTIN_MAPS
from coopmcl_env.world.faults import (
    CameraMoved,
    ClockOffset,
    DroppedFrames,
    FalseDetections,
    FaultConfig,
    LaserBlackout,
    LatencyJitter,
)
from coopmcl_env.world.scenario import load_scenario, scenario_path_for_map
from coopmcl_env.world.simulator import GeometricDetectorModel, World, WorldConfig
from filters.calibration.self_calibration import fit_false_detection_rate
from filters.mcl import CoopMCL, MCLConfig
from filters.messages import CameraDetection, CameraFrame, LaserScan, OdometryIncrement
from filters.perception.marker import MarkerDetector
from filters.runtime import RobotRuntime, RuntimeListener

FAST = {"filter": {"laser_model": "likelihood_field"}}
EXACT = GeometricDetectorModel(pixel_sigma=0.0, detection_probability=1.0, false_detection_rate=0.0)


@pytest.fixture(scope="module")
def office():
    return load_scenario(scenario_path_for_map(BUILTIN_MAPS["office"]))


def _world(office, mode: str = "geometric", **faults) -> World:
    config = WorldConfig(camera_mode=mode, geometric=EXACT, people=False, cameras=("cam1",),
                         faults=FaultConfig(**faults))
    return World(office, config)


def _run(world: World, seed: int, ticks: int, pose=None, v: float = 0.0) -> list:
    """Every message of ``ticks`` ticks standing (or driving at ``v``) from ``pose``."""
    messages = list(world.reset(np.random.default_rng(seed), pose))
    for _ in range(ticks):
        messages.extend(world.step(v, 0.0).messages)
    return messages


def _camera_messages(messages: list) -> list:
    return [m for m in messages if isinstance(m, (CameraDetection, CameraFrame))]


# ---------------------------------------------------------------------- each kind acts
def test_a_moved_camera_detects_from_its_moved_pose(office):
    moved = CameraMoved("cam1", (0.3, -0.2), 5.0, 1.0)
    world = _world(office, camera_moved=moved)
    pose = office.places["B"]
    detections = [m for m in _run(world, 0, 30, pose) if isinstance(m, CameraDetection)]
    spec = world.cameras["cam1"].spec
    x, y, z = spec.position
    moved_spec = dataclasses.replace(spec, position=(x + 0.3, y - 0.2, z), yaw=spec.yaw + math.radians(5.0))
    height = world.cameras["cam1"].robot.marker_height
    marker = np.array([pose[0], pose[1], height])
    before, after = spec.camera().project(marker), moved_spec.camera().project(marker)
    assert np.linalg.norm(after - before) > 10.0  # the move is visible in pixels
    early = [d for d in detections if d.stamp < 1.0 - 1e-9]
    late = [d for d in detections if d.stamp >= 1.0 - 1e-9 and d.detected]
    assert early and late
    for d in early:
        np.testing.assert_allclose(d.marker_pixel, before, atol=1e-9)
    for d in late:
        np.testing.assert_allclose(d.marker_pixel, after, atol=1e-9)


def test_a_moved_camera_renders_from_its_moved_pose(office):
    moved = CameraMoved("cam1", (0.3, -0.2), 5.0, 1.0)
    world = _world(office, "image", camera_moved=moved)
    pose = office.places["B"]
    frames = [m for m in _run(world, 0, 22, pose) if isinstance(m, CameraFrame)]
    detector = MarkerDetector(image_shape=(240, 320))
    spec = world.cameras["cam1"].spec
    x, y, z = spec.position
    moved_spec = dataclasses.replace(spec, position=(x + 0.3, y - 0.2, z), yaw=spec.yaw + math.radians(5.0))
    marker = np.array([pose[0], pose[1], world.cameras["cam1"].robot.marker_height])
    expected = {False: spec.camera().project(marker), True: moved_spec.camera().project(marker)}
    for frame in frames:
        found = detector.detect(frame.image)
        assert found is not None
        assert np.linalg.norm(found.pixel - expected[frame.stamp >= 1.0 - 1e-9]) < 1.5


def test_false_detections_come_at_their_rate_anywhere_in_the_image(office):
    world = _world(office, false_detections=FalseDetections(rate=0.3))
    pose = office.places["A"]  # out of cam1's view: every detection is false
    detections = [m for m in _run(world, 1, 400, pose) if isinstance(m, CameraDetection)]
    spurious = np.array([d.marker_pixel for d in detections if d.detected])
    n = len(detections)
    assert not world.marker_in_view("cam1")
    assert abs(len(spurious) - 0.3 * n) < 4 * math.sqrt(0.3 * 0.7 * n)
    assert all(d.confidence == 1.0 for d in detections if d.detected)
    assert spurious[:, 0].min() < 40 and spurious[:, 0].max() > 280
    assert spurious[:, 1].min() < 30 and spurious[:, 1].max() > 210


def test_dropped_frames_share_within_binomial_bounds(office):
    delivered = total = 0
    for seed in range(3):
        clean = _camera_messages(_run(_world(office), seed, 200))
        lossy = _camera_messages(_run(_world(office, dropped_frames=DroppedFrames(share=0.25)), seed, 200))
        total += len(clean)
        delivered += len(lossy)
    expected = 0.75 * total
    assert abs(delivered - expected) < 4 * math.sqrt(0.25 * 0.75 * total)


def test_dropped_frame_bursts_leave_gaps_of_their_length(office):
    world = _world(office, dropped_frames=DroppedFrames(burst_length_s=1.5, burst_rate_hz=0.2))
    stamps = np.array([m.stamp for m in _camera_messages(_run(world, 2, 600))])
    gaps = np.diff(stamps)
    assert gaps.max() >= 1.5 - 1e-6
    assert np.all((np.abs(gaps - 0.1) < 1e-6) | (gaps >= 1.5 - 0.1 - 1e-6))
    assert len(stamps) < 600


def test_jittered_frames_arrive_late_and_out_of_order(office):
    world = _world(office, latency_jitter=LatencyJitter(max_s=0.5))
    messages = _camera_messages(_run(world, 3, 200))
    delays = np.array([m.arrival_stamp - m.stamp for m in messages])
    latency = world.cameras["cam1"].spec.latency_s
    assert delays.min() >= latency - 1e-9 and delays.max() <= latency + 0.5 + 1e-9
    stamps = np.array([m.stamp for m in messages])
    assert np.any(np.diff(stamps) < 0)  # delivered in arrival order, not stamp order


def test_a_clock_offset_shifts_the_stamps_only(office):
    clean = _camera_messages(_run(_world(office), 4, 50))
    shifted = _camera_messages(_run(_world(office, clock_offset=ClockOffset(offset_s=0.7, camera="cam1")), 4, 50))
    assert len(clean) == len(shifted)
    for a, b in zip(clean, shifted, strict=True):
        assert b.stamp == pytest.approx(a.stamp + 0.7)
        assert b.arrival_stamp == a.arrival_stamp


@pytest.mark.parametrize("mode", ["max", "zero"])
def test_laser_blackout_only_in_its_window(office, mode):
    world = _world(office, laser_blackout=LaserBlackout(time_s=1.0, duration_s=2.0, mode=mode))
    scans = [m for m in _run(world, 5, 50) if isinstance(m, LaserScan)]
    inside = [s for s in scans if 1.0 - 1e-9 <= s.stamp < 3.0 - 1e-9]
    outside = [s for s in scans if not 1.0 - 1e-9 <= s.stamp < 3.0 - 1e-9]
    assert inside and outside
    value = inside[0].range_max if mode == "max" else 0.0
    assert all(np.all(s.ranges == value) for s in inside)
    assert all(len(np.unique(s.ranges)) > 1 for s in outside)


# ---------------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    ("faults", "message"),
    [
        ({"camera_moved": {"camera": "cam1", "offset_m": [0.1]}},
         "world.faults.camera_moved.offset_m must be a list of 2 finite numbers, got [0.1]"),
        ({"camera_moved": {"camera": "cam1", "offset_m": [0.1, float("nan")]}}, "world.faults.camera_moved.offset_m"),
        ({"camera_moved": {"offset_m": [0.1, 0.0]}}, "world.faults.camera_moved needs ['camera']"),
        ({"camera_moved": {"camera": "cam9"}}, "world.faults.camera_moved.camera is 'cam9'"),
        ({"false_detections": {"rate": 1.5}}, "world.faults.false_detections.rate must be a probability"),
        ({"dropped_frames": {"share": -0.1}}, "world.faults.dropped_frames.share"),
        ({"dropped_frames": {"burst_length_s": 1.0}}, "burst_length_s and burst_rate_hz must both be > 0"),
        ({"latency_jitter": {"max_s": -1}}, "world.faults.latency_jitter.max_s must be a delay >= 0 s"),
        ({"clock_offset": {"offset_s": "soon"}}, "world.faults.clock_offset.offset_s must be a finite number"),
        ({"laser_blackout": {"time_s": 1, "duration_s": 1, "mode": "dark"}}, "world.faults.laser_blackout.mode"),
        ({"laser_blackot": {}}, "unknown config key 'world.faults.laser_blackot'"),
        ({"laser_blackout": {"time_s": 1, "duration_s": 1, "colour": 1}},
         "unknown config key 'world.faults.laser_blackout.colour'"),
        ({"draw_one_per_episode": "yes"}, "world.faults.draw_one_per_episode must be True or False"),
    ],
)
def test_bad_fault_settings_name_their_key(faults, message):
    with pytest.raises(ValueError, match=None) as err:
        gym.make("coopmcl_env:CoopMCL-Localize-v0", config={**FAST, "world": {"faults": faults}})
    assert message in str(err.value)


def test_no_fault_that_acts_leaves_the_rollout_as_it_was():
    """A fault configured but never acting (a blackout after the episode) spawns the fault
    generator from the episode's: the rollout must be the unfaulted one, bit for bit."""
    late = {"world": {"faults": {"laser_blackout": {"time_s": 1e6, "duration_s": 1.0}}}}
    runs = []
    for config in (FAST, {**FAST, **late}):
        env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config=config)
        env.action_space.seed(0)
        obs, info = env.reset(seed=11)
        trace = [obs, info["pose_error_m"]]
        for _ in range(25):
            obs, reward, *_, info = env.step(env.action_space.sample())
            trace += [obs, reward, info["pose_error_m"], info["entropy"]]
        runs.append((trace, info))
        env.close()
    (clean, clean_info), (faulted, faulted_info) = runs
    assert "refused_detections" not in clean_info and faulted_info["refused_detections"] == {}
    for a, b in zip(clean, faulted, strict=True):
        if isinstance(a, dict):
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
        else:
            assert a == b


def test_the_faulty_variant_draws_one_fault_reproducibly_from_the_seed():
    env = gym.make("coopmcl_env:CoopMCL-Localize-Faulty-v0", config=FAST)
    drawn = {}
    for seed in range(12):
        _, info = env.reset(seed=seed)
        drawn[seed] = info["fault"]
        assert set(info["fault"]) == {"kind", "camera", "time"}
        assert 0.0 <= info["fault"]["time"] <= 20.0
    again = gym.make("coopmcl_env:CoopMCL-Localize-Faulty-v0", config=FAST)
    for seed in (0, 5, 11):
        _, info = again.reset(seed=seed)
        assert info["fault"] == drawn[seed]
        _, _, _, _, info = again.step(again.action_space.sample())
        assert info["fault"] == drawn[seed]
    assert len({f["kind"] for f in drawn.values()}) >= 3


# ---------------------------------------------------------------------- the robot's defences
class _Refusals(RuntimeListener):
    def __init__(self) -> None:
        self.reasons: list[str] = []

    def on_refused_detection(self, detection: CameraDetection, reason: str) -> None:
        self.reasons.append(reason)


def test_the_runtime_refuses_and_counts_impossible_stamps(office):
    world = _world(office)
    mcl = CoopMCL(office.grid, MCLConfig(laser_model="likelihood_field", odometry_history=1.0))
    mcl.reset_tracking(office.places["A"], [0.01, 0.01, 0.01], np.random.default_rng(0))
    listener = _Refusals()
    robot = RobotRuntime(mcl, ("cam1", "cam2"), listener=listener)
    report = CameraDetection("cam2", 0.0, 0.1, None)
    robot.receive([report])  # before any odometry: nothing to compare with, accepted
    world.reset(np.random.default_rng(0), office.places["A"])
    for _ in range(30):
        robot.receive([m for m in world.step(0.2, 0.0).messages if isinstance(m, OdometryIncrement)])
    oldest, newest = mcl.odometry_span
    assert newest == pytest.approx(3.0) and oldest > 1.0
    tolerance = mcl.config.detection_stamp_tolerance
    robot.receive([
        CameraDetection("cam2", newest + tolerance + 0.05, newest, None),  # from the future
        CameraDetection("cam2", oldest - 0.05, newest, None),  # too old to place
        CameraDetection("cam2", newest - 0.1, newest, None),  # fine
        CameraDetection("cam2", newest + 0.5 * tolerance, newest, None),  # a little ahead: fine
    ])
    assert robot.refused_detections == {"cam2": 2}
    assert listener.reasons == ["future", "too_old"]
    assert robot.frame_now[1]
    robot.clear()
    assert robot.refused_detections == {}


def test_a_camera_clock_ahead_is_refused_in_the_env():
    faults = {"clock_offset": {"camera": "cam1", "offset_s": 1.0}}
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config={**FAST, "world": {"faults": faults}})
    env.reset(seed=0)
    for _ in range(20):
        *_, info = env.step(env.action_space.sample())
    assert info["refused_detections"]["cam1"] >= 19 and "cam2" not in info["refused_detections"]
    assert env.unwrapped.robot.refused_detections == info["refused_detections"]


def test_the_em_fit_recovers_the_outlier_share():
    rng = np.random.default_rng(0)
    n, epsilon, sigma, side = 4000, 0.07, (0.03, 0.05), 6.0
    robot = rng.uniform(0.0, side, (n, 2))
    camera = robot + rng.standard_normal((n, 2)) * sigma
    outliers = rng.random(n) < epsilon
    camera[outliers] = rng.uniform(0.0, side, (int(outliers.sum()), 2))
    fitted, fitted_sigma = fit_false_detection_rate(camera, robot, (0.2, 0.2), 1.0 / side**2)
    assert fitted == pytest.approx(outliers.mean(), abs=0.01)
    np.testing.assert_allclose(fitted_sigma, sigma, rtol=0.1)
    clean = robot + rng.standard_normal((n, 2)) * sigma
    assert fit_false_detection_rate(clean, robot, sigma, 1.0 / side**2)[0] < 1e-3


def test_the_positive_outlier_part_uses_the_cameras_fitted_rate(office):
    from coopmcl_env.calibration_runs import robot_camera_models

    camera = robot_camera_models(office)["cam1"].with_detection_model((0.05, 0.05), 0.95, false_detection_rate=0.04)
    off = CoopMCL(office.grid, MCLConfig(laser_model="likelihood_field"), cameras=[camera])
    on = CoopMCL(office.grid, MCLConfig(laser_model="likelihood_field", positive_outlier=True), cameras=[camera])
    free_area = float(np.count_nonzero(office.grid.free)) * office.grid.resolution**2
    assert off._positive_outlier(camera) == (0.05, 1.0 / free_area)
    assert on._positive_outlier(camera) == (0.04, 1.0 / camera.visible_floor_area)
    assert camera.visible_floor_area < free_area
    unfitted = camera.with_detection_model((0.05, 0.05), 0.95)
    assert unfitted.false_detection_rate == 0.04  # kept
    saved = camera.to_dict()
    assert saved["false_detection_rate"] == 0.04
    assert type(camera).from_dict(saved, office.grid).false_detection_rate == 0.04


def test_self_calibration_fits_the_false_detection_rate(office):
    """ε is the share of the fit drive's detections that are false: near the per-frame rate, above
    it by the frames without the robot in view (where every detection is false). The false
    detections start once the pairs are collected (a clean run says when: until then the two runs
    are the same, the faults drawing from their own generator), so the calibration itself holds."""
    from coopmcl_env.calibration_runs import self_calibrate

    clean, report = self_calibrate(office, "cam1", 0, "geometric", fit_detections=400)
    assert clean.false_detection_rate < 0.01
    rate = 0.05
    faults = FaultConfig(false_detections=FalseDetections(rate=rate, start_s=report["collector_full_s"]))
    model, faulted = self_calibrate(office, "cam1", 0, "geometric", faults=faults, fit_detections=400)
    assert faulted["collector_full_s"] == report["collector_full_s"]
    assert faulted["false_detection_rate"] == model.false_detection_rate
    assert 0.5 * rate < model.false_detection_rate < 2.5 * rate
    # the mixture's σ weighs the false detections out; the gated σ does not
    assert max(faulted["detection_error"]["mixture_sigma"]) < 1.5 * max(clean.detection_sigma)
