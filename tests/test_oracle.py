"""The privileged bounds of train/oracle.py — what knowing the true pose is worth."""

from __future__ import annotations

import dataclasses
import json
import math

import gymnasium as gym
import numpy as np
import pytest

import coopmcl_env  # noqa: F401  (registers the ids)
import train.oracle  # registers the bounds
from agents.base import POLICIES, make_policy
from agents.scripted import LookAheadPlanner, _Predictor
from agents.skills import SkillActions
from train.cli import main
from train.evaluate import evaluate, privileged_policy
from train.oracle import OracleLookAhead, OracleNearestView

BOUNDS = ("oracle-nearest-view", "oracle-lookahead")


def _env(time_limit: float = 30.0) -> gym.Env:
    return gym.make("coopmcl_env:CoopMCL-Localize-v0", config={"time_limit": time_limit})


def test_the_bounds_are_registered_and_marked_privileged_and_the_agents_are_not():
    for name in BOUNDS:
        assert privileged_policy(name)
    for name in ("lookahead", "entropy-greedy", "path-follower", "ppo", "ppo-skills"):
        assert name in POLICIES and not privileged_policy(name)


def test_the_oracles_drive_in_the_true_frame_not_the_belief():
    env = _env()
    env.reset(seed=13)
    state = env.unwrapped.robot_state()
    truth = np.array(env.unwrapped.world.true_pose)
    honest = LookAheadPlanner(env).believed_pose(state)
    assert math.hypot(*(honest[:2] - truth[:2])) > 1.0, "a global start: the belief is not yet at the truth"
    for cls in (OracleNearestView, OracleLookAhead):
        assert np.allclose(cls(env).believed_pose(state), truth)


def test_the_clairvoyant_planner_puts_the_truth_first_and_scores_for_it_alone():
    env = _env()
    env.reset(seed=13)
    state = env.unwrapped.robot_state()
    oracle = OracleLookAhead(env)
    oracle._predictor = _Predictor(state, oracle.beams)  # built on the first plan
    hyp = oracle.hypotheses(state)
    truth = np.array(env.unwrapped.world.true_pose)
    assert np.allclose(hyp.poses[0], truth)
    assert hyp.mass.sum() == pytest.approx(1.0) and np.all(hyp.mass > 0)
    rest = hyp.poses[1:]
    near = (np.hypot(*(rest[:, :2] - truth[:2]).T) <= 1.0) & (
        np.abs(np.angle(np.exp(1j * (rest[:, 2] - truth[2])))) <= math.radians(45.0)
    )
    assert len(rest) >= 1 and not near.any(), "the other hypotheses are the ones the filter must still rule out"
    assert np.array_equal(oracle.outcome_weights(hyp.mass), np.r_[1.0, np.zeros(len(rest))])
    assert np.array_equal(LookAheadPlanner(env).outcome_weights(hyp.mass), hyp.mass)


def test_the_nearest_view_oracle_drives_the_shortest_way_into_a_camera_view():
    """Seed 33 starts 4.1 m of driving from the nearest view: the oracle closes that distance at
    about the robot's speed (0.3 m/s) and is in a view well within twice the straight-line time."""
    env = _env()
    env.reset(seed=33)
    oracle = make_policy("oracle-nearest-view", env)
    oracle.reset(33)
    views = oracle._view_cells

    def to_view() -> float:
        pose = np.array(env.unwrapped.world.true_pose)
        return float(np.min(oracle.costs.dijkstra(pose[:2], max_cost=30.0).dist[views]))

    start = to_view()
    assert start > 3.0
    obs, distances = None, []
    for _ in range(int(2 * start / 0.3 / 0.1)):
        obs, _, terminated, truncated, _ = env.step(oracle.act(obs, env.unwrapped.robot_state()))
        distances.append(to_view())
        if distances[-1] == 0.0 or terminated or truncated:
            break
    assert distances[-1] == 0.0 or terminated, f"never reached a view: {distances[-1]:.2f} m left"
    assert distances[9] < start - 0.15, "the first second closes the distance"


def test_a_skill_may_not_read_the_truth():
    with pytest.raises(ValueError, match=r"oracle-lookahead.*simulator.s truth"):
        SkillActions(_env(), skills=("lookahead", "oracle-lookahead"))


def test_an_oracle_needs_a_simulated_world():
    env = gym.make("CartPole-v1")
    with pytest.raises(TypeError, match=r"oracle policy needs a coopmcl env.*CartPoleEnv"):
        train.oracle.simulator_of(env)


def test_evaluate_marks_the_privileged_rows(capsys, tmp_path):
    out = tmp_path / "report.json"
    code = main(["evaluate", "--policy", "lookahead,oracle-nearest-view", "--episodes", "1", "--seed", "1",
                 "--json", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "privileged (read the simulator's truth; bounds, not agents): oracle-nearest-view" in text
    assert json.loads(out.read_text())["privileged"] == ["oracle-nearest-view"]


@pytest.mark.slow
def test_knowing_the_truth_localizes_at_least_as_often_and_not_slower_seed_by_seed():
    """Seeds 0–29: the clairvoyant planner succeeds at least as often as the look-ahead, and is
    faster on at least as many seeds as it is slower (the bound is a bound)."""
    report = evaluate(["lookahead", "oracle-lookahead"], ["CoopMCL-Localize-v0"], None, 30, 0, 2)
    summary = report["summary"]
    honest = summary["lookahead @ CoopMCL-Localize-v0"]
    oracle = summary["oracle-lookahead @ CoopMCL-Localize-v0"]
    assert oracle["success_rate"]["estimate"] >= honest["success_rate"]["estimate"]
    (pair,) = report["paired"]
    if pair["policy"] == "lookahead":
        faster, slower = pair["slower"], pair["faster"]
    else:
        faster, slower = pair["faster"], pair["slower"]
    assert faster >= slower, pair


def test_a_known_view_starts_the_sweep_at_once_and_plans_legs_on_it():
    """ZigZagCalibrator(known_view=...): no approach, and the first leg lies in the view given."""
    from filters.calibration.self_calibration import PairCollector
    from filters.navigation.zigzag import ZigZagCalibrator
    from tests.mcl_fixtures import box_grid

    grid = box_grid(8.0, 6.0)
    xy = grid.cell_to_world(np.indices(grid.shape).reshape(2, -1).T)
    view = ((xy[:, 0] > 4.5) & (xy[:, 0] < 7.0) & (xy[:, 1] > 1.5) & (xy[:, 1] < 4.5)).reshape(grid.shape)
    agent = ZigZagCalibrator(grid, approach_path=[[1.0, 3.0], [2.0, 3.0]],
                             collector=PairCollector((200, 200), target=100), known_view=view)
    assert agent.phase == "sweep"
    agent.command(np.array([1.0, 3.0, 0.0]), False)
    start = agent._leg.start
    assert 4.2 <= start[0] <= 7.3 and 1.2 <= start[1] <= 4.8, f"the first leg starts in the view, at {start}"
    with pytest.raises(ValueError, match=r"known_view must be a non-empty mask of the map's shape"):
        ZigZagCalibrator(grid, known_view=np.ones((3, 3), dtype=bool))


GOALS = {"action": {"type": "goal"}}


def _calibrate(policy: str, seed: int, config: dict | None = None) -> dict:
    """One Calibrate episode of ``policy`` from ``seed``: the last step's info."""
    env = gym.make("coopmcl_env:CoopMCL-Calibrate-v0", config=config)
    obs, info = env.reset(seed=seed)
    agent = make_policy(policy, env)
    agent.reset(seed)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, env.unwrapped.robot_state()))
        done = terminated or truncated
    return info


def test_the_view_oracle_calibrates_sooner_than_the_zigzag_on_its_seed():
    """Seed 1 (camera 1, the 2 m corridor): the zig-zag first searches along the scenario's path
    (its first pair at 21.5 s); told the view, the drive sweeps at once, calibrates as well, and
    is done sooner."""
    honest, oracle = _calibrate("zigzag", 1), _calibrate("oracle-zigzag", 1)
    assert honest["camera"] == oracle["camera"] == "cam1"
    assert oracle["is_success"] and oracle["floor_rms_m"] < 0.05
    assert oracle["time_s"] < honest["time_s"]


# ---------------------------------------------------------------------- the coverage expert
@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 4])
def test_the_coverage_expert_calibrates_each_camera_through_goal_actions(seed):
    """Told the view, one goal at a time onto floor without pairs: the camera is calibrated in
    about the zig-zag's time (the pairs alone are 133 s of driving), as accurately."""
    info = _calibrate("oracle-coverage-goals", seed, GOALS)
    assert info["camera"] == {1: "cam1", 4: "cam2"}[seed]
    assert info["is_success"] and info["floor_rms_m"] < 0.02
    assert 133.0 < info["time_s"] < 330.0


def test_the_coverage_expert_needs_goal_actions_and_a_camera_to_calibrate():
    with pytest.raises(ValueError, match=r"oracle-coverage-goals.*needs goal actions"):
        make_policy("oracle-coverage-goals", gym.make("coopmcl_env:CoopMCL-Calibrate-v0"))
    with pytest.raises(ValueError, match=r"oracle-coverage-goals.*calibrates a camera: use CoopMCL-Calibrate-v0"):
        make_policy("oracle-coverage-goals", gym.make("coopmcl_env:CoopMCL-Localize-Goal-v0"))


def test_the_coverage_expert_leaves_out_goals_the_scan_shows_blocked():
    env = gym.make("coopmcl_env:CoopMCL-Calibrate-v0", config=GOALS)
    env.reset(seed=4)
    agent = make_policy("oracle-coverage-goals", env)
    state = env.unwrapped.robot_state()
    pose = np.array([*state.particles[:, :2].mean(axis=0), 0.0])
    open_floor = agent._free(pose, dataclasses.replace(state, scan=None))
    assert open_floor.all(), "no scan: nothing is known to be in the way"
    scan = state.scan
    wall = dataclasses.replace(scan, ranges=np.where(np.abs(scan.angles) < 0.3, 0.5, scan.range_max))
    ahead = agent._free(pose, dataclasses.replace(state, scan=wall))
    straight = int(np.argmin(np.abs(agent.headings)))
    assert not ahead[straight] and ahead[np.argmin(np.abs(agent.headings - math.pi / 2))]
