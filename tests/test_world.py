"""The assembled world: message timing, determinism, and what the robot may not see."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from coopmcl_env.assets import BUILTIN_MAPS
from coopmcl_env.world.laser import LaserConfig
from coopmcl_env.world.odometry import OdometrySimulator
from coopmcl_env.world.scenario import load_scenario, scenario_path_for_map
from coopmcl_env.world.simulator import GeometricDetectorModel, World, WorldConfig
from filters.messages import CameraDetection, CameraFrame, LaserScan, OdometryIncrement


@pytest.fixture(scope="module")
def office():
    return load_scenario(scenario_path_for_map(BUILTIN_MAPS["office"]))


def _drive(world: World, seed: int, steps: int, pose=None):
    messages = list(world.reset(np.random.default_rng(seed), pose))
    for k in range(steps):
        step = world.step(0.3, 0.2 * np.sin(0.1 * k))
        messages.extend(step.messages)
    return messages


def _fingerprint(messages) -> list:
    out = []
    for m in messages:
        if isinstance(m, LaserScan):
            out.append(("scan", m.stamp, m.ranges.tobytes()))
        elif isinstance(m, OdometryIncrement):
            out.append(("odom", m.stamp, m.pose.tobytes()))
        elif isinstance(m, CameraFrame):
            out.append(("frame", m.camera_id, m.stamp, m.image.tobytes()))
        else:
            pixel = None if m.marker_pixel is None else m.marker_pixel.tobytes()
            out.append(("det", m.camera_id, m.stamp, pixel, m.foreground_mask().tobytes()))
    return out


@pytest.mark.parametrize("mode", ["image", "geometric"])
def test_one_seed_gives_the_same_run_bit_for_bit(office, mode):
    world = World(office, WorldConfig(camera_mode=mode, occluders=True))
    start = office.places["A"]
    first = _fingerprint(_drive(world, 7, 40, start))
    second = _fingerprint(_drive(world, 7, 40, start))
    assert first == second
    other = _fingerprint(_drive(world, 8, 40, start))
    assert other != first


def test_message_timing_rates_and_latency(office):
    config = WorldConfig(camera_mode="geometric", laser=LaserConfig(rate_hz=5.0))
    world = World(office, config)
    messages = _drive(world, 0, 50, office.places["A"])
    odometry = [m for m in messages if isinstance(m, OdometryIncrement)]
    scans = [m for m in messages if isinstance(m, LaserScan)]
    detections = [m for m in messages if isinstance(m, CameraDetection)]
    assert len(odometry) == 50
    assert np.allclose(np.diff([m.stamp for m in odometry]), 0.1)
    # 5 Hz laser on a 10 Hz tick: every other tick, the first at t = 0
    assert np.allclose([m.stamp for m in scans], np.arange(0.0, 5.01, 0.2))
    for cid in world.cameras:
        mine = [m for m in detections if m.camera_id == cid]
        latency = office.camera_mount(cid).latency_s
        assert len(mine) >= 49
        assert all(abs(m.arrival_stamp - m.stamp - latency) < 1e-9 for m in mine)
    # each message is delivered no earlier than it arrives
    now = 0.0
    for m in messages:
        if isinstance(m, OdometryIncrement):
            now = m.stamp
        if isinstance(m, CameraDetection):
            assert m.arrival_stamp <= now + 1e-9


def test_geometric_detection_follows_the_true_marker(office):
    model = GeometricDetectorModel(pixel_sigma=0.5, detection_probability=1.0, false_detection_rate=0.0)
    world = World(office, WorldConfig(camera_mode="geometric", geometric=model, people=False))
    world.reset(np.random.default_rng(3), office.places["B"])
    seen = 0
    for _ in range(20):
        step = world.step(0.0, 0.0)
        for m in step.messages:
            if isinstance(m, CameraDetection) and m.camera_id == "cam1":
                assert m.detected == world.marker_in_view("cam1")
                if m.detected:
                    seen += 1
                    truth = world.cameras["cam1"].marker_pixel(world.true_pose)
                    assert np.linalg.norm(m.marker_pixel - truth) < 4 * 0.5
    assert seen >= 19


def test_odometry_frame_is_not_the_map_frame(office):
    world = World(office, WorldConfig(camera_mode="geometric"))
    world.reset(np.random.default_rng(0), office.places["A"])
    for _ in range(30):
        world.step(0.3, 0.0)
    # the odometry frame starts at the origin: it knows the motion, not where it happened
    assert np.hypot(*world.odometry_pose[:2]) == pytest.approx(0.9, abs=0.1)
    assert np.hypot(*(world.true_pose[:2] - office.places["A"][:2])) == pytest.approx(0.9, abs=1e-6)


def test_random_start_is_free_and_seeded(office):
    world = World(office, WorldConfig(camera_mode="geometric"))
    world.reset(np.random.default_rng(5))
    a = world.true_pose
    assert world.robot.is_free(a)
    world.reset(np.random.default_rng(5))
    assert np.array_equal(a, world.true_pose)


def test_bad_world_settings(office):
    with pytest.raises(ValueError, match="camera_mode"):
        WorldConfig(camera_mode="fast")
    with pytest.raises(ValueError, match="lighting_sigma"):
        WorldConfig(lighting_sigma=-1)
    with pytest.raises(ValueError, match=r"robot\.dt"):
        WorldConfig(dt=0.05)
    with pytest.raises(ValueError, match="cam9"):
        World(office, WorldConfig(cameras=("cam9",)))
    world = World(office, dataclasses.replace(WorldConfig(), camera_mode="geometric"))
    with pytest.raises(RuntimeError, match="reset"):
        world.step(0.1, 0.0)
    with pytest.raises(ValueError, match="robot_pose"):
        world.reset(np.random.default_rng(0), [0.0, 0.0])
    with pytest.raises(ValueError, match="overlaps"):
        world.reset(np.random.default_rng(0), [0.0, 0.0, 0.0])  # the map's corner is a wall


def test_the_ticks_checked_paths_give_what_the_public_methods_give(office):
    # The world's tick calls the parts' *_checked methods (its own pose, the crowd's own
    # arrays); they must be the public methods minus the argument checks, draw for draw.
    world = World(office, WorldConfig(camera_mode="geometric", occluders=True))
    world.reset(np.random.default_rng(3), office.places["A"])
    for _ in range(20):
        world.step(0.3, 0.1)
    pose = world.true_pose
    xy, radii, _, _ = world.people_state()
    assert xy.shape[0] > 0  # the crowd is in the checks

    stepped = world.robot.step(pose, 0.3, -0.4, xy, radii)
    checked = world.robot.step_checked(*pose.tolist(), 0.3, -0.4, xy, radii)
    assert np.array_equal(stepped.pose, checked.pose) and stepped.collided == checked.collided
    assert stepped.travelled == checked.travelled

    scans = [
        world.laser.scan(pose, 2.5, np.random.default_rng(1), xy, radii),
        world.laser.scan_checked(*pose.tolist(), 2.5, np.random.default_rng(1), xy, radii),
    ]
    assert np.array_equal(scans[0].ranges, scans[1].ranges) and scans[0].stamp == scans[1].stamp

    after = pose + np.array([0.05, 0.01, 0.1])
    increments = []
    for name in ("update", "update_checked"):
        sim = OdometrySimulator(world.odometry.config)
        sim.reset(np.zeros(3), 0.0)
        increments.append(getattr(sim, name)(pose, after, 0.1, np.random.default_rng(2)))
    assert np.array_equal(increments[0].pose, increments[1].pose)

    positions = []
    for checked_path in (False, True):
        people = world.people
        people.reset(np.random.default_rng(4))
        rng = np.random.default_rng(5)
        for _ in range(30):
            if checked_path:
                people.step_checked(0.1, rng, 2.0, 6.0, 0.25)
            else:
                people.step(0.1, rng, robot_xy=np.array([2.0, 6.0]), robot_radius=0.25)
        positions.append(people.positions)
    assert np.array_equal(positions[0], positions[1])


def test_world_step_still_refuses_a_command_the_robot_cannot_drive(office):
    world = World(office, WorldConfig(camera_mode="geometric"))
    world.reset(np.random.default_rng(0), office.places["A"])
    with pytest.raises(ValueError, match="max_linear_speed"):
        world.step(50.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        world.step(float("nan"), 0.0)
