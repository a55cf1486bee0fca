"""The paper's localization experiments (its Section 4), one run at a time.

A run: the robot starts at A with no idea where it is (global localization, 400 particles
uniform over the free space) and is driven along A → B → C at 0.3 m/s — by the experimenter,
as in the paper: the driving controller steers on the true pose, and the filter never sees it.
The robot's filter folds in what each configuration allows:

=====================  ===========================================================
``laser-only``         conventional MCL: odometry and laser only (the baseline)
``positive``           + positive detections of the cameras (paper 4.1)
``positive-negative``  + negative detections too (paper 4.2)
``occluded``           + negative, with a person standing in camera 1's view (4.3)
=====================  ===========================================================

Cameras are the robot's own calibrated models (self-calibrated beforehand; see
:func:`coopmcl_env.calibration_runs.robot_camera_models`). The robot is the environments' robot,
a :class:`filters.runtime.RobotRuntime`: in ``image`` mode each frame goes through the same
perception pipeline as in the envs (marker detector, background subtraction learned from the
empty scene, :func:`coopmcl_env.envs.shared.shared_perception`); in ``geometric`` mode the
detector's behaviour is reproduced analytically.

Every second the run records the paper's error metric — the average distance of all samples
from the true position — and the error of the heaviest cluster's estimate, the entropy, and at
chosen moments a snapshot of the particles for the belief figures.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

from coopmcl_env.calibration_runs import exact_camera_models, robot_camera_models
from coopmcl_env.envs.shared import shared_perception, shared_scenario
from coopmcl_env.world.scenario import Scenario
from coopmcl_env.world.simulator import World, WorldConfig
from filters.mcl import CoopMCL, MCLConfig
from filters.mcl.filter import UpdateResult
from filters.messages import CameraDetection
from filters.navigation.pursuit import PurePursuit
from filters.runtime import EvidenceSwitches, RobotRuntime, RuntimeListener

SNAPSHOT_PARTICLES = 400


@dataclass(frozen=True)
class Configuration:
    name: str
    label: str
    cameras: bool
    positive: bool
    negative: bool
    occluded: bool


CONFIGURATIONS: dict[str, Configuration] = {
    c.name: c
    for c in (
        Configuration("laser-only", "laser only (conventional MCL)", False, False, False, False),
        Configuration("positive", "+ positive information (4.1)", True, True, False, False),
        Configuration("positive-negative", "+ positive and negative (4.2)", True, True, True, False),
        Configuration("occluded", "+ positive and negative, camera 1 occluded (4.3)", True, True, True, True),
    )
}


@dataclass
class RunResult:
    """One run's record: per-second series, events and (optionally) belief snapshots."""

    configuration: str
    seed: int
    times: list[float] = field(default_factory=list)
    sample_error: list[float] = field(default_factory=list)
    estimate_error: list[float] = field(default_factory=list)
    entropy: list[float] = field(default_factory=list)
    positive_updates: int = 0
    negative_updates: int = 0
    first_detection_s: float | None = None
    detection_times: list[float] = field(default_factory=list)
    collisions: int = 0
    wall_s: float = 0.0
    snapshots: dict[str, dict[str, Any]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def scenario_named(map_name: str) -> Scenario:
    """The scenario of a built-in map (or a map YAML path), loaded once per process."""
    return shared_scenario(map_name, None, 0, 2)[0]


@cache
def robot_cameras(map_name: str) -> dict:
    """The robot's calibrated cameras of the map's scenario (shipped, cached, or calibrated now)."""
    return robot_camera_models(scenario_named(map_name))


#: Where a run's camera models come from (see :func:`run_once`).
CAMERA_MODELS = ("calibrated", "exact")
_MODELS: dict[tuple, dict] = {}


def _camera_models(map_name: str, scenario_file: str | None, source: str) -> dict:
    """The robot's camera models of a run's scenario, made once per process."""
    if source == "calibrated" and scenario_file is None:
        return robot_cameras(map_name)
    scenario, key = shared_scenario(map_name, scenario_file, 0, 2)
    if (source, key) not in _MODELS:
        make = exact_camera_models if source == "exact" else robot_camera_models
        _MODELS[(source, key)] = make(scenario)
    return _MODELS[(source, key)]


def run_once(
    configuration: str,
    seed: int,
    map_name: str = "office",
    path_name: str = "paper",
    duration_s: float = 40.0,
    n_particles: int = 400,
    camera_mode: str = "image",
    snapshots: bool = False,
    filter_settings: dict[str, Any] | None = None,
    *,
    scenario_file: str | None = None,
    camera_models: str = "calibrated",
    recorder: Callable[..., RunRecorder] | None = None,
) -> RunResult:
    """One seeded run of ``configuration`` (a key of :data:`CONFIGURATIONS`); ``filter_settings``
    override :class:`MCLConfig` fields (unknown ones are refused, with the closest suggested).

    ``scenario_file`` runs a scenario YAML instead of ``map_name``'s scenario; ``camera_models``
    is ``calibrated`` (the robot's self-calibration) or ``exact`` (the true cameras, see
    :func:`coopmcl_env.calibration_runs.exact_camera_models`: for layouts the robot cannot
    self-calibrate); ``recorder`` makes the run's listener instead of :class:`RunRecorder` (a
    subclass that records more).
    """
    if configuration not in CONFIGURATIONS:
        raise ValueError(f"unknown configuration {configuration!r}; choose from {', '.join(CONFIGURATIONS)}")
    if camera_models not in CAMERA_MODELS:
        raise ValueError(f"unknown camera_models {camera_models!r}; choose from {', '.join(CAMERA_MODELS)}")
    config = CONFIGURATIONS[configuration]
    started = time.perf_counter()
    scenario, scenario_key = shared_scenario(map_name, scenario_file, 0, 2)
    world_rng, filter_rng = np.random.default_rng(np.random.SeedSequence([seed, 2010])).spawn(2)
    world = World(
        scenario,
        WorldConfig(
            camera_mode=camera_mode, people=False, occluders=config.occluded, cameras=None if config.cameras else ()
        ),
    )
    waypoints = scenario.path_points(path_name)
    first = scenario.paths[path_name][0]
    start = np.asarray(scenario.places[first], dtype=np.float64)
    messages = list(world.reset(world_rng, start))

    models = _camera_models(map_name, scenario_file, camera_models) if config.cameras else {}
    settings = {"n_particles": n_particles, **(filter_settings or {})}
    mcl = CoopMCL(scenario.grid, MCLConfig.from_dict(settings), cameras=models)
    mcl.reset_global(filter_rng)
    perception = {}
    if config.cameras and camera_mode == "image":
        perception = {cid: shared_perception(world, scenario_key, cid) for cid in world.cameras}
    result = RunResult(configuration, seed)
    listener = (recorder or RunRecorder)(result, world, mcl, snapshots)
    robot = RobotRuntime(
        mcl, tuple(world.cameras), perception, EvidenceSwitches(config.positive, config.negative), listener
    )
    steer = PurePursuit(waypoints, speed=world.config.robot.default_speed)
    next_record = 0.0
    snapshot_times = {5.0: "t5", 10.0: "t10", 20.0: "t20"} if snapshots else {}

    while True:
        robot.receive(messages)
        if world.time == 0.0:
            listener.snapshot("start")
        if world.time + 1e-9 >= next_record:
            listener.record()
            next_record += 1.0
        name = snapshot_times.get(round(world.time, 6))
        if name:
            listener.snapshot(name)
        if world.time + 1e-9 >= duration_s:
            break
        v, w = steer.command(world.true_pose)
        step = world.step(v, w)
        result.collisions += int(step.collided)
        messages = list(step.messages)
    result.positive_updates, result.negative_updates = robot.positive_updates, robot.negative_updates
    result.wall_s = time.perf_counter() - started
    return result


def run_task(task: tuple[str, int, dict[str, Any]]) -> dict[str, Any]:
    """Picklable wrapper for process pools: ``(configuration, seed, options)`` → result dict."""
    configuration, seed, options = task
    return run_once(configuration, seed, **options).as_dict()


class RunRecorder(RuntimeListener):
    """A run's record of what the robot did: per-second errors, detections, belief snapshots."""

    def __init__(self, result: RunResult, world: World, mcl: CoopMCL, snapshots: bool) -> None:
        self.result, self.world, self.mcl, self.snapshots = result, world, mcl, snapshots

    def record(self) -> None:
        truth = self.world.true_pose
        estimate = self.mcl.estimate("cluster").mean
        self.result.times.append(round(self.world.time, 6))
        self.result.sample_error.append(self.mcl.sample_error(truth[:2]))
        self.result.estimate_error.append(float(np.hypot(*(estimate[:2] - truth[:2]))))
        self.result.entropy.append(self.mcl.entropy())

    def snapshot(self, name: str) -> None:
        if self.snapshots and name not in self.result.snapshots:
            mcl = self.mcl
            keep = np.linspace(0, mcl.n_particles - 1, min(SNAPSHOT_PARTICLES, mcl.n_particles)).astype(int)
            self.result.snapshots[name] = {
                "t": round(self.world.time, 3),
                "poses": mcl.poses[keep].round(3).tolist(),
                "weights": mcl.weights[keep].round(8).tolist(),
                "truth": self.world.true_pose.round(3).tolist(),
            }

    def before_detection(self, detection: CameraDetection, folded: bool) -> None:
        if folded and detection.detected and self.result.first_detection_s is None:
            self.result.first_detection_s = round(self.world.time, 3)
            self.snapshot("before_detection")

    def on_detection(self, detection: CameraDetection, result: UpdateResult | None) -> None:
        if result is None:
            return
        if detection.detected:
            self.result.detection_times.append(round(detection.stamp, 3))
            self.snapshot("after_detection")
        else:
            self.snapshot("after_negative")
