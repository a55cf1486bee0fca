"""The policy interface, the robot-state accessor (no truth in it), and the scripted agents on the
built-in office: each one runs an episode without a collision it could have avoided."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

from agents.base import POLICIES, CommandEncoder, Policy, available_policies, make_policy
from agents.belief_modes import hypotheses
from filters.messages import LaserScan
from filters.navigation.planner import CostGrid, propagate_any
from filters.navigation.shield import LaserShield
from filters.robot_state import RobotState

LOCALIZE_AGENTS = ("random-walk", "wall-follower", "path-follower", "entropy-greedy", "lookahead")


@pytest.fixture(scope="module")
def env():
    e = gym.make("coopmcl_env:CoopMCL-Localize-v0")
    yield e
    e.close()


# ---------------------------------------------------------------------- the accessor
def _walk(value, seen=None):
    """Every object reachable through dataclass fields, mappings and sequences."""
    seen = set() if seen is None else seen
    if id(value) in seen:
        return
    seen.add(id(value))
    yield value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            yield from _walk(getattr(value, f.name), seen)
    elif isinstance(value, dict):
        for v in value.values():
            yield from _walk(v, seen)
    elif isinstance(value, (list, tuple, frozenset)):
        for v in value:
            yield from _walk(v, seen)


def test_robot_state_carries_no_truth(env):
    env.reset(seed=3)
    for _ in range(15):
        env.step(0)
    base = env.unwrapped
    state = base.robot_state()
    assert isinstance(state, RobotState)
    for obj in _walk(state):
        module = type(obj).__module__
        assert not module.startswith("coopmcl_env.world"), f"simulator object {type(obj).__name__} in robot_state"
    # the cameras are the robot's calibrated models, not the simulator's
    assert set(state.cameras) == set(base.robot_cameras)
    for cid, model in state.cameras.items():
        assert model is base.robot_cameras[cid]
        assert model is not base.world.cameras[cid].true_camera
    # no array holds the true pose
    true = base.world.true_pose
    for obj in _walk(state):
        if isinstance(obj, np.ndarray) and obj.dtype.kind == "f" and obj.ndim == 2 and obj.shape[1] == 3:
            assert not np.any(np.all(np.isclose(obj, true, atol=1e-12), axis=1))
    assert not state.particles.flags.writeable and not state.weights.flags.writeable


def test_robot_state_does_not_change_when_only_the_truth_does(env):
    """Moving the true robot without any message leaves the robot's state as it was."""
    env.reset(seed=4)
    base = env.unwrapped
    before = base.robot_state()
    moved = base.world.true_pose + np.array([0.3, -0.2, 0.5])
    base.world._pose = moved  # the truth only: no message is produced
    assert np.allclose(base.world.true_pose, moved)
    after = base.robot_state()
    np.testing.assert_array_equal(before.particles, after.particles)
    np.testing.assert_array_equal(before.weights, after.weights)
    assert before.scan is after.scan and before.time == after.time


# ---------------------------------------------------------------------- the interface
def test_registry_lists_every_scripted_agent():
    names = available_policies()
    for name in (*LOCALIZE_AGENTS, "zigzag"):
        assert name in names and name in POLICIES


def test_unknown_policy_lists_the_valid_ones(env):
    with pytest.raises(ValueError, match=r"unknown policy 'nope'.*lookahead"):
        make_policy("nope", env)


def test_scripted_policies_need_the_robot_state(env):
    policy = make_policy("lookahead", env)
    assert isinstance(policy, Policy) and policy.uses_robot_state
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    with pytest.raises(ValueError, match="robot_state"):
        policy.act(obs, None)


def test_encoder_error_diffusion_follows_the_wanted_turn_rate():
    table = [(0.3, 0.0), (0.3, 0.4), (0.3, -0.4), (0.0, 0.8), (0.0, -0.8)]
    enc = CommandEncoder(gym.spaces.Discrete(5), table, (0.3, 0.8))
    chosen = [enc.command_of(enc.encode(0.3, 0.1)) for _ in range(400)]
    assert np.mean([w for _, w in chosen]) == pytest.approx(0.1, abs=0.01)
    box = CommandEncoder(gym.spaces.Box(-1, 1, (2,), np.float32), None, (0.3, 0.8))
    np.testing.assert_allclose(box.encode(0.15, -0.4), [0.5, -0.5])


def test_shield_stops_at_a_wall_but_lets_the_robot_turn():
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
    ranges = np.full(181, 8.0)
    ranges[np.abs(angles) < math.radians(30)] = 0.45  # a wall ahead
    scan = LaserScan(0.0, float(angles[0]), float(angles[1] - angles[0]), 8.0, ranges)
    safe = LaserShield().safe([[0.3, 0.0], [0.0, 0.8], [0.0, -0.8]], scan)
    assert safe.tolist() == [False, True, True]
    ranges[90] = 0.1  # one stray short reading in the open is not an obstacle
    ranges[np.abs(angles) < math.radians(30)] = 8.0
    scan = LaserScan(0.0, float(angles[0]), float(angles[1] - angles[0]), 8.0, ranges)
    assert LaserShield().safe([[0.3, 0.0]], scan).tolist() == [True]


def test_shield_is_not_cleared_by_a_short_reading_beside_a_wall():
    # A wall 0.29 m away at 60° to the left (inside the 0.29 m reach), and a pair of short
    # readings (1.3 cm, which the median of three keeps) in the same direction — the scan the
    # zig-zag had when it drove into the office's wall. Driving on brings the disc closer to the
    # wall and must be refused; it was passed while the stray readings, from inside the robot's
    # own body, counted as the nearest point (the robot moved away from them: "no closer").
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
    ranges = np.full(181, 8.0)
    wall = np.abs(angles - math.radians(60)) < math.radians(20)
    ranges[wall] = 0.29 / np.cos(angles[wall] - math.radians(60))
    ranges[[143, 144]] = 0.013
    scan = LaserScan(0.0, float(angles[0]), float(angles[1] - angles[0]), 8.0, ranges)
    shield = LaserShield()
    assert shield.safe([[0.17, -0.79], [0.2, 0.0]], scan).tolist() == [False, False]
    assert shield.safe([[0.0, -0.8], [-0.1, 0.0]], scan).tolist() == [True, True]  # turn, or back away


def test_dijkstra_paths_keep_clear_of_walls(env):
    state = env.unwrapped.robot_state()
    grid = CostGrid(state.grid, radius=0.33)
    tree = grid.dijkstra([2.0, 6.0])
    path = tree.path_to(int(grid.cell_of([19.5, 6.0])[0]))
    assert len(path) > 10 and np.all(state.grid.clearance(path) >= 0.33)
    flags = np.zeros(grid.passable.size, dtype=bool)
    flags[grid.cell_of([8.0, 6.0])] = True
    through = propagate_any(flags, tree.parent, tree.order)
    assert through[grid.cell_of([19.5, 6.0])[0]] and not through[grid.cell_of([4.0, 6.0])[0]]


def test_hypotheses_find_two_modes():
    rng = np.random.default_rng(0)
    a = np.c_[rng.normal(2, 0.1, (200, 2)), rng.normal(0, 0.05, 200)]
    b = np.c_[rng.normal(8, 0.1, (100, 2)), rng.normal(3.0, 0.05, 100)]
    h = hypotheses(np.vstack([a, b]), np.ones(300))
    assert len(h.mass) == 2
    np.testing.assert_allclose(h.mass, [2 / 3, 1 / 3], atol=0.02)
    np.testing.assert_allclose(h.poses[0, :2], [2, 2], atol=0.05)


# ---------------------------------------------------------------------- episodes on the office
def _episode(policy_name: str, seed: int, max_steps: int, config=None) -> dict:
    e = gym.make("coopmcl_env:CoopMCL-Localize-v0", config=config)
    policy = make_policy(policy_name, e)
    obs, info = e.reset(seed=seed)
    policy.reset(seed)
    base = e.unwrapped
    walls = 0
    for _ in range(max_steps):
        obs, _, term, trunc, info = e.step(policy.act(obs, base.robot_state()))
        if info["collided"]:
            walls += 1
        if term or trunc:
            break
    e.close()
    return {"info": info, "wall_contacts": walls}


@pytest.mark.parametrize("name", LOCALIZE_AGENTS)
def test_agent_drives_without_avoidable_collisions(name):
    """Avoidable: any contact. The people are switched off so that every contact is with a wall
    the laser showed; 300 steps (30 s) from a start in the symmetric west block."""
    out = _episode(name, seed=0, max_steps=300, config={"world": {"people": False}})
    assert out["wall_contacts"] == 0, f"{name}: {out['wall_contacts']} contacts"


def test_agents_are_reproducible():
    a = _episode("entropy-greedy", seed=5, max_steps=60)
    b = _episode("entropy-greedy", seed=5, max_steps=60)
    assert a["info"]["pose_error_m"] == b["info"]["pose_error_m"]


def _touching_person(base, slack: float = 0.05) -> bool:
    """Scoring only (truth): whether this step's contact was with a person, not a wall."""
    people = base.world.people
    if people is None or len(people) == 0:
        return False
    gap = np.hypot(*(people.positions - base.world.true_pose[:2]).T) - people.radii - base.world.config.robot.radius
    return bool(np.min(gap) <= slack)


@pytest.mark.slow
@pytest.mark.parametrize("camera", ["cam1", "cam2"])
def test_zigzag_completes_calibrate_on_each_camera(camera):
    """The scripted agents' bar: with the env's defaults (people walking, the default time limit), the
    zig-zag fills the pair collector and calibrates within the camera-perception issue's bar
    (floor RMS ≤ 5 cm over the true view), without touching a wall, and well inside the time
    limit (measured: 200–330 s for seeds 0–19 of both cameras against the 450 s limit)."""
    e = gym.make("coopmcl_env:CoopMCL-Calibrate-v0", config={"calibration": {"camera": camera}})
    limit = e.unwrapped.config["time_limit"]
    policy = make_policy("zigzag", e)
    obs, info = e.reset(seed=0)
    policy.reset(0)
    base = e.unwrapped
    term = trunc = False
    walls = 0
    while not (term or trunc):
        obs, _, term, trunc, info = e.step(policy.act(obs, base.robot_state()))
        walls += int(info["collided"] and not _touching_person(base))
    e.close()
    assert term and not trunc and info["calibrated"] and not info["lost"], info
    assert info["is_success"] and info["floor_rms_m"] <= 0.05
    assert info["pairs"] == 200 and info["time_s"] <= 0.8 * limit
    assert walls == 0


def test_zigzag_without_a_leg_to_drive_searches_again():
    """A camera that sees the robot at one spot and then never again (switched off, say): the
    sweep's legs find nothing more, and with no leg worth driving the driver goes back to its
    approach path and searches — every step bounded, never a recursion."""
    from filters.calibration.self_calibration import PairCollector
    from filters.geometry import compose
    from filters.navigation.zigzag import ZigZagCalibrator
    from tests.mcl_fixtures import box_grid

    grid = box_grid(8.0, 6.0)
    col = PairCollector((200, 200), target=100)
    agent = ZigZagCalibrator(grid, approach_path=[[1.0, 3.0], [7.0, 3.0]], collector=col)
    pose = np.array([1.0, 3.0, 0.0])
    phases = []
    detected = False
    for tick in range(3000):
        v, w = agent.command(pose, detected)
        pose = compose(pose, [v * 0.1, 0.0, w * 0.1])
        assert grid.clearance(pose[:2]) > 0.25
        detected = bool(tick < 200 and abs(pose[0] - 4.0) < 0.3 and abs(pose[1] - 3.0) < 0.3)
        phases.append(agent.phase)
    assert phases[0] == "approach" and "sweep" in phases and phases[-1] == "approach"
    assert agent.legs_driven >= 1 and not col.full
