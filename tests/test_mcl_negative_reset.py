"""A belief collapsed onto a twin inside a camera's view is brought back by the camera's "not seen".

The office's corridor repeats itself every 4.2 m (the rooms' doors): a robot at x whose
particles all sit at x + 4.2 m sees the scans its belief expects. Put that twin inside camera 1's
calibrated view and the camera reports "not seen" frame after frame — but every particle is in
the view, loses the same share and normalising forgives it. ``negative_reset_probability`` turns
such a report (one the belief gave less than 20 % probability) into a request to the scan
search, with the camera's verdict counted against the belief and against every hypothesis the
camera would have seen. The robot turns in place (the update gate lets a report through every
0.12 rad), laser and cameras as in ``CoopMCL-Localize-v0``, no people. Scored: the seconds
until less than half the belief's mass is left in the view (where it goes — the truth, or the
corridor's other twins — is the laser's business afterwards).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopmcl_env.world.simulator import World, WorldConfig
from filters.mcl import CoopMCL, MCLConfig
from filters.runtime import RobotRuntime
from train.experiments import robot_cameras, scenario_named

BELIEVED = np.array([8.0, 5.6, 0.0])  # in camera 1's view of the corridor (x 6.5 … 10.4 at y = 5.6)
TRUTH = BELIEVED - [4.2, 0.0, 0.0]  # the corridor's twin, outside every camera's view
SEEDS = range(8)


def _seconds_to_leave_the_view(reset_probability: float, seed: int, limit_s: float = 10.0) -> float:
    scenario = scenario_named("office")
    cameras = robot_cameras("office")
    world = World(scenario, WorldConfig(camera_mode="geometric", people=False))
    messages = world.reset(np.random.default_rng([seed, 0]), TRUTH)
    config = MCLConfig(negative_reset_probability=reset_probability, update_min_distance=0.05, update_min_angle=0.12)
    mcl = CoopMCL(scenario.grid, config, cameras=cameras)
    mcl.reset_tracking(BELIEVED, [0.01, 0.01, 0.005], np.random.default_rng([seed, 1]))
    assert cameras["cam1"].sees(mcl.poses[:, :2]).all() and not cameras["cam1"].sees(TRUTH[None, :2]).any()
    robot = RobotRuntime(mcl, tuple(world.cameras))
    robot.receive(messages)
    while world.time < limit_s:
        robot.receive(world.step(0.0, 0.8).messages)
        if mcl.weights[cameras["cam1"].sees(mcl.poses[:, :2])].sum() < 0.5:
            return world.time
    return math.inf


@pytest.mark.slow
def test_a_camera_that_keeps_not_seeing_the_believed_pose_moves_the_belief_out_of_its_view():
    with_reset = [_seconds_to_leave_the_view(0.2, seed) for seed in SEEDS]
    without = [_seconds_to_leave_the_view(0.0, seed) for seed in SEEDS]
    assert all(math.isfinite(t) for t in with_reset) and np.median(with_reset) < 6.0, with_reset
    assert sum(math.isfinite(t) for t in without) <= 3, without  # normalising forgives the twin
