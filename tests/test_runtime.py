"""The robot runtime and what builds on it: one perception pipeline in every job, the evidence
switches, and an observation type added in one file (this one)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import coopmcl_env  # noqa: F401  (registers the ids)
from coopmcl_env.envs.observations import OBSERVATION_TYPES, BeliefSnapshot, ObservationType
from coopmcl_env.envs.shared import shared_perception, shared_scenario
from coopmcl_env.world.simulator import World, WorldConfig
from filters.mcl import CoopMCL, MCLConfig
from filters.messages import CameraDetection, CameraFrame
from filters.runtime import EvidenceSwitches, RobotRuntime, RuntimeListener
from train.experiments import robot_cameras

LASER_ONLY = {"cameras": {"enabled": False}, "filter": {"laser_model": "likelihood_field"}}


class HeadingOnly(ObservationType):
    """A small observation type defined outside the package: the estimate's cos θ, sin θ."""

    name = "test-heading-only"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {"laser_beams": 32}

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def observe(self, belief: BeliefSnapshot) -> np.ndarray:
        return np.array([np.cos(belief.mean[2]), np.sin(belief.mean[2])], dtype=np.float32)


def test_an_observation_type_is_one_class():
    assert OBSERVATION_TYPES["test-heading-only"] is HeadingOnly
    env = gym.make(
        "coopmcl_env:CoopMCL-Localize-v0", config={"observation": {"type": "test-heading-only"}, **LASER_ONLY}
    )
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    for _ in range(5):
        obs, *_ = env.step(0)
    heading = env.unwrapped.estimate_mean[2]
    np.testing.assert_allclose(obs, [np.cos(heading), np.sin(heading)], rtol=1e-6)


def test_an_observation_type_name_is_registered_once():
    with pytest.raises(ValueError, match="already taken"):
        type("Again", (HeadingOnly,), {"name": "test-heading-only"})


def _office_frames(n: int) -> tuple[World, list[CameraFrame]]:
    """Image-mode frames of the office's cameras, with the robot driving through camera 1's view."""
    scenario, _ = shared_scenario("office", None, 0, 2)
    world = World(scenario, WorldConfig(camera_mode="image", people=True))
    world.reset(np.random.default_rng(5), np.array([*scenario.places["B"][:2], 0.0]))
    frames: list[CameraFrame] = []
    while len(frames) < n:
        frames += [m for m in world.step(0.3, 0.2).messages if isinstance(m, CameraFrame)]
    return world, frames


def test_env_image_mode_and_the_experiments_share_one_perception():
    """The env's image mode and ``reproduce`` run the same pipeline on the same frames: same
    detections, same occlusion masks."""
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config={"cameras": {"mode": "image"}})
    env.reset(seed=0)
    env_perception = env.unwrapped.robot.perception
    world, frames = _office_frames(12)
    key = shared_scenario("office", None, 0, 2)[1]
    experiments_perception = {cid: shared_perception(world, key, cid) for cid in world.cameras}
    assert set(env_perception) == set(experiments_perception) == {"cam1", "cam2"}
    seen = 0
    for frame in frames:
        a = env_perception[frame.camera_id].process(frame)
        b = experiments_perception[frame.camera_id].process(frame)
        assert (a.marker_pixel is None) == (b.marker_pixel is None)
        if a.detected:
            seen += 1
            np.testing.assert_array_equal(a.marker_pixel, b.marker_pixel)
        np.testing.assert_array_equal(a.foreground_mask(), b.foreground_mask())
        assert a.foreground_mask().dtype == bool and not a.foreground_mask().flags.writeable
    assert seen > 0  # the comparison covered detections, not only empty frames


class _Log(RuntimeListener):
    def __init__(self) -> None:
        self.events: list[tuple[str, bool, bool]] = []

    def on_detection(self, detection: CameraDetection, result: Any) -> None:
        self.events.append((detection.camera_id, detection.detected, result is not None))


@pytest.mark.parametrize(
    "switches, positive, negative",
    [
        (EvidenceSwitches(), True, True),
        (EvidenceSwitches(negative=False), True, False),
        (EvidenceSwitches(positive=False), False, True),
    ],
)
def test_evidence_switches_decide_what_is_folded_in(switches, positive, negative):
    scenario, _ = shared_scenario("office", None, 0, 2)
    world = World(scenario, WorldConfig(camera_mode="geometric", people=False))
    messages = list(world.reset(np.random.default_rng(1), np.array([*scenario.places["B"][:2], 0.0])))
    mcl = CoopMCL(
        scenario.grid, MCLConfig(n_particles=200, laser_model="likelihood_field"), cameras=robot_cameras("office")
    )
    mcl.reset_global(np.random.default_rng(2))
    log = _Log()
    robot = RobotRuntime(mcl, tuple(world.cameras), evidence=switches, listener=log)
    for _ in range(80):
        robot.receive(messages)
        messages = world.step(0.3, 0.0).messages
    assert any(detected for _, detected, _ in log.events) and any(not d for _, d, _ in log.events)
    for _, detected, folded in log.events:
        assert folded == (positive if detected else negative)
    assert robot.positive_updates == sum(d and f for _, d, f in log.events)
    assert robot.negative_updates == sum(not d and f for _, d, f in log.events)


def test_runtime_refuses_what_it_cannot_use():
    scenario, _ = shared_scenario("office", None, 0, 2)
    mcl = CoopMCL(
        scenario.grid, MCLConfig(n_particles=50, laser_model="likelihood_field"), cameras=robot_cameras("office")
    )
    with pytest.raises(ValueError, match="not among camera_ids"):
        RobotRuntime(mcl, ("cam1",))
    robot = RobotRuntime(mcl, ("cam1", "cam2"))
    with pytest.raises(ValueError, match="unsupported message type"):
        robot.receive(["a scan"])
    with pytest.raises(ValueError, match="camera 'cam9'"):
        robot.receive([CameraDetection("cam9", 0.0, 0.0, None)])
