"""The robot's image pipeline on the simulator's frames: marker, occupied pixels, timing."""

from __future__ import annotations

import numpy as np
import pytest

from coopmcl_env.assets import BUILTIN_MAPS
from coopmcl_env.world.scenario import load_scenario, scenario_path_for_map
from coopmcl_env.world.simulator import World, WorldConfig
from filters.messages import CameraFrame
from filters.perception import CameraPerception, PerceptionConfig


@pytest.fixture(scope="module")
def world_with_occluder():
    scenario = load_scenario(scenario_path_for_map(BUILTIN_MAPS["office"]))
    return World(scenario, WorldConfig(camera_mode="image", people=False, occluders=True))


def test_frames_become_detections_with_occlusion(world_with_occluder):
    world = world_with_occluder
    world.reset(np.random.default_rng(1), world.scenario.places["B"])
    camera = world.cameras["cam1"]
    perception = CameraPerception("cam1", (camera.height, camera.width), PerceptionConfig(occlusion_margin_px=3))
    for image in world.empty_scene_frames("cam1", 30):
        perception.learn_background(image)
    detections = []
    for _ in range(5):
        for message in world.step(0.0, 0.0).messages:
            if isinstance(message, CameraFrame) and message.camera_id == "cam1":
                detections.append(perception.process(message))
    assert len(detections) == 5
    xy, radii, heights, _ = world.people_state()
    truth = camera.foreground_mask(world.true_pose, xy, radii, heights)
    for det in detections:
        assert det.detected
        assert np.linalg.norm(det.marker_pixel - camera.marker_pixel(world.true_pose)) < 1.0
        # the standing person is found (grown by the margin), the robot is not
        assert det.foreground_mask()[truth].mean() > 0.95
        robot = camera.labels(world.true_pose) > 0
        assert det.foreground_mask()[robot & ~truth].mean() < 0.2
        assert det.arrival_stamp - det.stamp == pytest.approx(0.1)


def test_without_a_background_model_no_occlusion_is_claimed(world_with_occluder):
    world = world_with_occluder
    world.reset(np.random.default_rng(2), world.scenario.places["B"])
    camera = world.cameras["cam1"]
    perception = CameraPerception("cam1", (camera.height, camera.width))
    frame = next(m for m in world.step(0.0, 0.0).messages if isinstance(m, CameraFrame) and m.camera_id == "cam1")
    det = perception.process(frame)
    assert det.detected and det.foreground is None


def test_pipeline_refuses_bad_frames(world_with_occluder):
    perception = CameraPerception("cam1", (240, 320))
    bad = CameraFrame("cam1", 0.0, 0.1, np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ValueError, match="320x240"):
        perception.process(bad)
    with pytest.raises(ValueError, match="cam2"):
        perception.process(CameraFrame("cam2", 0.0, 0.1, np.zeros((240, 320, 3), np.uint8)))
    with pytest.raises(ValueError, match="occlusion_margin_px"):
        PerceptionConfig(occlusion_margin_px=-1)
