"""The goal-level action type (``action.type = "goal"``, ``CoopMCL-Localize-Goal-v0``): its space
and config keys, how a goal ends (reached, blocked, timeout, at the episode's end), determinism,
refused actions, and that PPO and the native vector env run with it.

The robot's belief is set to position tracking at the start pose where a test needs the map
frame to be right, and localizing is made impossible (``success.spread_m``) where a test needs
the episode to go on while the goal is driven. The likelihood-field laser model keeps it fast.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import coopmcl_env  # noqa: F401  (registers the ids)
from coopmcl_env.envs.actions import GOAL_OUTCOMES, RelativeGoalAction
from coopmcl_env.envs.shared import shared_scenario
from filters.navigation.goal import GoalDriver
from filters.navigation.shield import LaserShield

#: The tests' goal table: eight headings of 1.5 m and a turn in place (their geometry is set for it).
GOALS = [[float(h), 1.5] for h in (0, 45, 90, 135, 180, -135, -90, -45)] + [[360.0, 0.0]]
FAST = {"filter": {"laser_model": "likelihood_field"}, "action": {"goals": GOALS}}
#: No people in the way, and an episode that does not end by localizing.
OPEN = {"world": {"people": False}, "success": {"spread_m": 1e-6}}
DEFAULT_GOALS = RelativeGoalAction.default_config()["goals"]


def _merged(*configs: dict) -> dict:
    out: dict = {}
    for config in configs:
        for key, value in config.items():
            out[key] = {**out.get(key, {}), **value} if isinstance(value, dict) else value
    return out


def make(*configs: dict, env_id: str = "CoopMCL-Localize-Goal-v0") -> gym.Env:
    return gym.make(f"coopmcl_env:{env_id}", config=_merged(FAST, *configs))


def start_localized(env: gym.Env, pose: list[float], seed: int = 0) -> None:
    """Reset at ``pose`` with the belief tracking it (the map frame of a goal is then right)."""
    env.reset(seed=seed, options={"pose": pose})
    u = env.unwrapped
    u.filter.reset_tracking(np.asarray(pose, dtype=np.float64), np.square([0.03, 0.03, 0.02]), u.np_random)
    u._refresh_belief()


# ---------------------------------------------------------------------- space and config
def test_space_and_config_keys():
    default = gym.make("coopmcl_env:CoopMCL-Localize-Goal-v0")
    assert default.action_space == spaces.Discrete(len(DEFAULT_GOALS)) == spaces.Discrete(17)
    assert default.unwrapped.config["action"]["goals"] == DEFAULT_GOALS and DEFAULT_GOALS[-1] == [360.0, 0.0]
    assert sorted(h for h, d in DEFAULT_GOALS if d > 0) == [22.5 * k for k in range(-7, 9)]
    assert {d for h, d in DEFAULT_GOALS if d > 0} == {1.0}
    assert default.unwrapped.config["observation"]["type"] == "hypotheses"
    env = make()
    assert env.action_space == spaces.Discrete(len(GOALS))
    section = env.unwrapped.config["action"]
    assert section["type"] == "goal"
    for key, value in (("goal_tolerance", 0.15), ("goal_timeout_s", 10.0), ("goal_blocked_ticks", 10)):
        assert section[key] == value
    assert section["goal_tracking"] == "odometry"
    # the table is data
    small = make({"action": {"goals": [[0, 1.0], [-90, 0.5], [180, 0]]}})
    assert small.action_space == spaces.Discrete(3)
    assert small.unwrapped.action_type.goals == [(0.0, 1.0), (-math.pi / 2, 0.5), (math.pi, 0.0)]


@pytest.mark.parametrize(
    ("action", "message"),
    [
        ({"goals": []}, "action.goals"),
        ({"goals": [[0, 1, 2]]}, "action.goals"),
        ({"goals": [[0, 0]]}, "goal 0"),
        ({"goals": [[0, 1.5], [90, 0.1]]}, "goal 1"),
        ({"goals": [[0, -1]]}, "goal 0"),
        ({"goals": [[float("nan"), 1]]}, "action.goals"),
        ({"goal_tolerance": 0}, "action.goal_tolerance"),
        ({"goal_timeout_s": -1.0}, "action.goal_timeout_s"),
        ({"goal_blocked_ticks": 0}, "action.goal_blocked_ticks"),
        ({"goal_tracking": "truth"}, "action.goal_tracking"),
        ({"goal_timeout": 5.0}, "goal_timeout_s"),
    ],
)
def test_bad_config_is_refused_naming_the_key(action, message):
    with pytest.raises(ValueError, match=message):
        make({"action": action})


def test_command_level_types_are_untouched():
    """The discrete default gains no goal keys in its info and keeps its table."""
    env = make(env_id="CoopMCL-Localize-v0")
    env.reset(seed=0)
    *_, info = env.step(0)
    assert "goal_outcome" not in info and "goal_ticks" not in info
    assert env.action_space == spaces.Discrete(5)
    assert env.unwrapped.world.time == pytest.approx(0.1)


# ---------------------------------------------------------------------- how a goal ends
@pytest.mark.parametrize("tracking", ["odometry", "estimate"])
def test_a_goal_straight_ahead_in_the_open_is_reached(tracking):
    env = make(OPEN, {"action": {"goal_tracking": tracking}})
    start = [8.0, 6.0, 0.0]  # the corridor, heading along it
    start_localized(env, start)
    u = env.unwrapped
    *_, terminated, truncated, info = env.step(0)  # 1.5 m straight ahead
    assert info["goal_outcome"] == "reached" and not (terminated or truncated)
    true = u.world.true_pose
    goal = np.array([start[0] + 1.5, start[1]])
    assert float(np.hypot(*(true[:2] - goal))) < u.config["action"]["goal_tolerance"] + 0.1
    # about distance / speed: 5 s at 0.3 m/s, a little less for the tolerance
    seconds = info["goal_ticks"] * u.config["dt"]
    assert 4.0 <= seconds <= 6.0 and u.time == pytest.approx(seconds)
    assert info["collisions"] == 0 and not info["collided"]
    assert u.last_command[0] <= u.config["action"]["linear_speed"] + 1e-12


def test_a_turn_in_place_is_a_full_circle():
    env = make(OPEN)
    start_localized(env, [8.0, 6.0, 0.3])
    *_, info = env.step(len(GOALS) - 1)  # [360, 0]
    true = env.unwrapped.world.true_pose
    assert info["goal_outcome"] == "reached"
    assert info["goal_ticks"] == math.ceil(2 * math.pi / (0.8 * 0.1))
    assert np.allclose(true[:2], [8.0, 6.0]) and abs(math.remainder(true[2] - 0.3, 2 * math.pi)) < 1e-6


def test_a_goal_into_a_wall_ends_blocked_without_a_collision():
    env = make(OPEN)
    start_localized(env, [2.0, 10.5, math.pi / 2])  # a wall about a metre ahead, the goal in it
    *_, info = env.step(0)
    u = env.unwrapped
    true = u.world.true_pose
    assert info["goal_outcome"] == "blocked"
    assert info["goal_ticks"] < 10.0 / 0.1
    assert info["collisions"] == 0 and not info["collided"]
    # it drove up to the wall (0.65 m away at the start) and the shield held it short of it
    grid = u.scenario.grid
    row, col = grid.world_to_cell(true[:2]).tolist()
    assert u.world.config.robot.radius < float(grid.distance[row, col]) < 0.45


def test_the_timeout_ends_a_goal():
    env = make(OPEN, {"action": {"goal_timeout_s": 1.0}})
    start_localized(env, [8.0, 6.0, 0.0])
    *_, terminated, truncated, info = env.step(0)
    assert info["goal_outcome"] == "timeout" and info["goal_ticks"] == 10
    assert env.unwrapped.time == pytest.approx(1.0) and not (terminated or truncated)


def test_the_time_limit_inside_a_goal_ends_the_step_at_that_tick():
    env = make(OPEN, {"time_limit": 2.0})
    start_localized(env, [8.0, 6.0, 0.0])
    *_, terminated, truncated, info = env.step(0)
    assert truncated and not terminated
    assert info["goal_outcome"] == "episode_end" and info["goal_ticks"] == 20
    assert info["time_s"] == pytest.approx(2.0)


def test_localizing_inside_a_goal_ends_the_step_at_that_tick():
    env = make({"world": {"people": False}})  # default success thresholds
    start_localized(env, [8.0, 6.0, 0.0])  # already localized: the first tick ends the episode
    *_, terminated, truncated, info = env.step(0)
    assert terminated and not truncated and info["is_success"]
    assert info["goal_outcome"] == "episode_end" and info["goal_ticks"] == 1
    assert info["time_s"] == pytest.approx(0.1)


def test_a_goal_behind_a_wall_is_routed_on_the_map():
    """The driver plans around a wall its map shows on the straight segment."""
    scenario, _ = shared_scenario("office", None, 0, 2)
    driver = GoalDriver(scenario.grid, LaserShield(), clearance=0.33, speed=0.3, turn_rate=0.8, tolerance=0.15)
    start, goal = np.array([6.0, 6.0, -math.pi / 2]), np.array([6.0, 3.5])  # through the wall at y = 5
    assert not driver.segment_clear(start[:2], goal)
    driver.start(start, goal)
    assert driver.planned
    route = driver.route(start[:2], goal)
    assert np.allclose(route[0], start[:2]) and np.allclose(route[-1], goal)
    # the route leaves the corridor through a door, not through the wall at x = 6
    assert float(np.max(np.abs(route[:, 0] - 6.0))) > 0.5
    open_start = np.array([8.0, 6.0, 0.0])
    assert driver.segment_clear(open_start[:2], np.array([9.5, 6.0]))


# ---------------------------------------------------------------------- determinism, refusals
def _rollout(seed: int, steps: int) -> list:
    env = make({"time_limit": 20.0})
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [(obs, info)]
    for _ in range(steps):
        step = env.step(env.action_space.sample())
        out.append(step)
        if step[2] or step[3]:
            break
    return out


def _assert_same(a, b) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            _assert_same(a[key], b[key])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    else:
        assert a == b or (a != a and b != b)


def test_same_seed_same_goals_bit_for_bit():
    a, b = _rollout(4, 6), _rollout(4, 6)
    _assert_same(a, b)
    assert all(step[4]["goal_outcome"] in GOAL_OUTCOMES for step in a[1:])
    c = _rollout(5, 2)
    assert not np.array_equal(a[1][0], c[1][0])


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (9, r"action 9 is outside the action space Discrete\(9\)"),
        (-1, r"action -1 is outside"),
        (1.5, r"got 1\.5"),
        (float("nan"), r"got nan"),
        (np.array([0, 1]), r"shape \(2,\)"),
        ("0", r"got '0'"),
    ],
)
def test_bad_actions_are_refused_naming_the_action(action, message):
    env = make(OPEN)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    assert env.unwrapped.world.time == 0.0  # refused before any tick
    *_, info = env.step(np.int64(8))
    assert info["goal_outcome"] in GOAL_OUTCOMES


# ---------------------------------------------------------------------- learning and vector envs
def test_a_short_ppo_run_works_with_goals():
    from stable_baselines3 import PPO

    env = make({"time_limit": 20.0})
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu", verbose=0)
    model.learn(64)
    assert model.num_timesteps >= 64
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))


def test_the_native_vector_env_steps_goals():
    envs = gym.make_vec(
        "coopmcl_env:CoopMCL-Localize-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        config=_merged(FAST, {"action": {"type": "goal"}}),
    )
    assert envs.action_space == spaces.MultiDiscrete([9, 9])
    envs.reset(seed=0)
    ended = np.zeros(2, dtype=bool)
    for actions in ([0, 8], [4, 2], [1, 1], [3, 8]):
        obs, rewards, terminations, truncations, info = envs.step(np.array(actions))
        assert envs.observation_space.contains(obs) and rewards.shape == (2,)
        # an env that ended at the last step is reset at this one (its info has no goal)
        stepped = ~ended
        assert np.array_equal(info["_goal_outcome"], stepped) and np.array_equal(info["_goal_ticks"], stepped)
        assert all(info["goal_outcome"][i] in GOAL_OUTCOMES for i in np.flatnonzero(stepped))
        assert np.all(info["goal_ticks"][stepped] >= 1)
        ended = terminations | truncations
    with pytest.raises(ValueError, match=r"actions\[1\] \(env 1\): action 9 is outside"):
        envs.step(np.array([0, 9]))
    envs.close()


def test_the_path_follower_chooses_goals_and_needs_goal_actions():
    from agents.base import make_policy
    from agents.goal_agents import point_along

    assert point_along(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]]), 1.5).tolist() == [1.0, 0.5]
    assert point_along(np.array([[0.0, 0.0], [1.0, 0.0]]), 5.0).tolist() == [1.0, 0.0]
    with pytest.raises(ValueError, match="needs goal actions"):
        make_policy("path-follower-goals", gym.make("coopmcl_env:CoopMCL-Localize-v0"))
    env = gym.make("coopmcl_env:CoopMCL-Localize-Goal-v0", config={"time_limit": 8.0})
    policy = make_policy("path-follower-goals", env)
    obs, _ = env.reset(seed=1)
    policy.reset(1)
    done = False
    while not done:
        action = policy.act(obs, env.unwrapped.robot_state())
        assert env.action_space.contains(action)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    assert info["time_s"] <= 8.0 + 1e-6
