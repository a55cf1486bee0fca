"""A laser blackout (filter.scan_health): a scan without a single usable beam is refused — not
weighed, not fed to the recovery — and counted; a concentrated belief rides a blackout of either
mode out on the odometry, and without the refusal it does not; ``bench faults --kinds``."""

from __future__ import annotations

import logging
import math

import gymnasium as gym
import numpy as np
import pytest

import coopmcl_env  # noqa: F401  (registers the ids)
import train.bench_faults
from agents.base import make_policy
from coopmcl_env.assets import BUILTIN_MAPS
from coopmcl_env.world.faults import FAULT_KINDS
from coopmcl_env.world.scenario import load_scenario, scenario_path_for_map
from filters.mcl import CoopMCL, MCLConfig
from filters.mcl.batch import update_laser_batch
from filters.messages import LaserScan
from filters.runtime import RobotRuntime
from train.bench_faults import START_STD, parse_kinds
from train.cli import main

BEAMS = 181
RANGE_MAX = 8.0
#: The blackout of the tracking runs: from BLACKOUT_AT for BLACKOUT_S seconds.
BLACKOUT_AT = 5.0
BLACKOUT_S = 4.0
SEEDS = (0, 1, 2, 3)


@pytest.fixture(scope="module")
def office():
    return load_scenario(scenario_path_for_map(BUILTIN_MAPS["office"]))


def _scan(stamp: float, ranges) -> LaserScan:
    return LaserScan(stamp, -math.pi / 2, math.pi / (BEAMS - 1), RANGE_MAX, np.asarray(ranges, dtype=np.float64))


def _tracking_filter(office, **config) -> CoopMCL:
    mcl = CoopMCL(office.grid, MCLConfig(laser_model="likelihood_field", **config))
    mcl.reset_tracking(office.places["A"], [0.01, 0.01, 0.001], np.random.default_rng(0))
    return mcl


# ---------------------------------------------------------------------- the filter refuses
@pytest.mark.parametrize("ranges", [np.full(BEAMS, RANGE_MAX), np.full(BEAMS, np.inf), np.zeros(BEAMS)],
                         ids=["max", "inf", "zero"])
def test_a_scan_without_a_usable_beam_is_refused_and_changes_nothing(office, ranges):
    mcl = _tracking_filter(office)
    poses, logw = mcl.poses.copy(), mcl.log_weights.copy()
    slow, fast = mcl._log_w_slow, mcl._log_w_fast
    result = mcl.update_laser(_scan(0.1, ranges))
    assert result.refused and not result.resampled and result.affected == 0 and result.injected == 0
    np.testing.assert_array_equal(mcl.poses, poses)
    np.testing.assert_array_equal(mcl.log_weights, logw)
    assert (mcl._log_w_slow, mcl._log_w_fast) == (slow, fast)


def test_a_scan_with_one_usable_beam_is_weighed(office):
    mcl = _tracking_filter(office)
    ranges = np.full(BEAMS, RANGE_MAX)
    ranges[BEAMS // 2] = 1.5
    result = mcl.update_laser(_scan(0.1, ranges))
    assert not result.refused and result.affected == mcl.n_particles


def test_the_minimum_range_is_the_configured_one(office):
    mcl = _tracking_filter(office, laser_range_min=0.1)
    assert mcl.update_laser(_scan(0.1, np.full(BEAMS, 0.05))).refused
    assert not mcl.update_laser(_scan(0.2, np.full(BEAMS, 0.15))).refused


def test_without_scan_health_a_blank_scan_is_weighed(office):
    mcl = _tracking_filter(office, scan_health=False)
    result = mcl.update_laser(_scan(0.1, np.zeros(BEAMS)))
    assert not result.refused and result.affected == mcl.n_particles


def test_a_blackout_is_said_once_when_it_starts_and_once_when_it_ends(office, caplog):
    mcl = _tracking_filter(office)
    normal = np.full(BEAMS, 3.0)
    with caplog.at_level(logging.INFO, logger="filters.mcl.filter"):
        mcl.update_laser(_scan(0.1, normal))
        for k in range(5):
            mcl.update_laser(_scan(0.2 + 0.1 * k, np.zeros(BEAMS)))
        mcl.update_laser(_scan(0.7, normal))
        mcl.update_laser(_scan(0.8, normal))
    said = [r.getMessage() for r in caplog.records if "laser" in r.getMessage()]
    assert len(said) == 2
    assert "t=0.20 s" in said[0] and "minimum range" in said[0]
    assert "t=0.70 s" in said[1] and "5 refused" in said[1]


def test_the_runtime_counts_refused_scans_in_both_message_paths(office):
    robots = [RobotRuntime(_tracking_filter(office)) for _ in range(2)]
    blank, normal = _scan(0.1, np.full(BEAMS, RANGE_MAX)), _scan(0.1, np.full(BEAMS, 3.0))
    robots[0].receive([blank])
    assert robots[0].refused_scans == 1
    results = update_laser_batch([r.filter for r in robots], [blank, normal])
    assert [r.refused for r in results] == [True, False]
    robots[0].clear()
    assert robots[0].refused_scans == 0


def test_the_env_reports_refused_scans_only_once_there_are_some():
    blackout = {"laser_blackout": {"time_s": 1.0, "duration_s": 1.0, "mode": "zero"}}
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0",
                   config={"filter": {"laser_model": "likelihood_field"}, "world": {"faults": blackout}})
    _, info = env.reset(seed=0)
    assert "refused_scans" not in info
    counts = []
    for _ in range(30):
        *_, info = env.step(env.action_space.sample())
        counts.append(info.get("refused_scans", 0))
    assert counts[5] == 0 and counts[-1] == 10  # the laser's 10 scans of the blacked-out second
    assert counts == sorted(counts)


# ---------------------------------------------------------------------- a concentrated belief rides it out
def _worst_error_through_blackout(seed: int, mode: str, scan_health: bool) -> float:
    """The largest pose error (m) from the blackout's start to 3 s after its end, of a robot that
    knows its start pose and drives the office's path (defence on, as the faults bench's runs)."""
    blackout = {"time_s": BLACKOUT_AT, "duration_s": BLACKOUT_S, "mode": mode}
    end = BLACKOUT_AT + BLACKOUT_S + 3.0
    config = {"time_limit": end + 1.0, "world": {"faults": {"laser_blackout": blackout}},
              "filter": {"camera_defence": True, "scan_health": scan_health}}
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config=config).unwrapped
    try:
        obs, _ = env.reset(seed=seed, options={"pose": list(env.scenario.places["A"])})
        env.filter.reset_tracking(env.world.true_pose, np.square(START_STD), env.filter_rng)
        env.robot.clear()
        policy = make_policy("path-follower", env)
        policy.reset(seed)
        worst = 0.0
        while env.world.time < end - 1e-9:
            obs, _, _, _, info = env.step(policy.act(obs, env.robot_state()))
            if info["time_s"] >= BLACKOUT_AT:
                worst = max(worst, float(info["pose_error_m"]))
        return worst
    finally:
        env.close()


@pytest.mark.parametrize("mode", ["max", "zero"])
def test_a_concentrated_belief_rides_out_a_blackout_only_with_scan_health(mode):
    defended = [_worst_error_through_blackout(seed, mode, True) for seed in SEEDS]
    assert max(defended) < 0.3, defended
    undefended = [_worst_error_through_blackout(seed, mode, False) for seed in SEEDS]
    assert sum(e > 1.0 for e in undefended) >= len(SEEDS) // 2, undefended


# ---------------------------------------------------------------------- bench faults --kinds
def test_parse_kinds_keeps_the_order_given_once_each():
    assert parse_kinds("laser_blackout") == ("laser_blackout",)
    assert parse_kinds(" clock_offset, laser_blackout,clock_offset ") == ("clock_offset", "laser_blackout")


@pytest.mark.parametrize("text", ["laser_blackot", "laser_blackout,cam_moved", ","])
def test_parse_kinds_names_the_valid_kinds(text):
    with pytest.raises(ValueError, match="the kinds are") as err:
        parse_kinds(text)
    assert all(kind in str(err.value) for kind in FAULT_KINDS)


def test_bench_faults_measures_only_the_kinds_asked_for(monkeypatch, tmp_path):
    asked = {}

    def report(runs: int, kinds=None):
        asked["kinds"] = kinds
        return {"suite": "faults", "affinity": "all cores", "runs": runs, "faults": {}, "targets": {}}

    monkeypatch.setattr(train.bench_faults, "bench_faults_report", report)
    assert main(["bench", "faults", "--kinds", "laser_blackout", "--runs", "1",
                 "--json", str(tmp_path / "out.json")]) == 0
    assert asked["kinds"] == ("laser_blackout",)
    with pytest.raises(SystemExit, match="--kinds: unknown fault kind 'blackout'; the kinds are camera_moved"):
        main(["bench", "faults", "--kinds", "blackout", "--runs", "1"])
