"""The camera defence (filter.camera_defence): a far false detection does not drag a concentrated
belief, a moved camera is quarantined and re-calibrated online, a belief concentrated on a twin
place is still corrected by a correct camera, and with the defence off nothing changes."""

from __future__ import annotations

import copy
import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import coopmcl_env  # noqa: F401  (registers the ids)
from filters.messages import CameraDetection
from train.bench_faults import bench_faults_report, format_report, tracking_run
from train.rollout_digest import env_digest

QUIET = {"world": {"people": False}, "time_limit": 60.0}


def _localized_env(defence: bool, pose_name: str = "B", belief=None):
    """The Localize env with the robot at a place, its belief concentrated at ``belief`` (default:
    the truth)."""
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0",
                   config={**QUIET, "filter": {"camera_defence": defence}}).unwrapped
    env.reset(seed=3, options={"pose": list(env.scenario.places[pose_name])})
    centre = env.world.true_pose if belief is None else np.asarray(belief, dtype=np.float64)
    env.filter.reset_tracking(centre, np.square([0.05, 0.05, 0.03]), env.filter_rng)
    env.robot.clear()
    for _ in range(5):
        env.step(3)
    return env


def _false_detection(env, offset):
    """A detection of camera 1 at the pixel where the robot would be ``offset`` (m) from the truth."""
    camera = env.robot.cameras["cam1"]
    target = env.world.true_pose[:2] + np.asarray(offset, dtype=np.float64)
    assert camera.sees(target[None])[0]
    pixel = np.asarray(camera.world_to_pixel(target), dtype=np.float64)
    stamp = float(env.world.time)
    return CameraDetection("cam1", stamp, stamp, pixel, 1.0)


@pytest.mark.parametrize("defence", [False, True])
def test_one_far_false_detection_moves_the_belief_only_without_the_defence(defence):
    env = _localized_env(defence)
    before = env.filter.estimate().mean.copy()
    env.robot.receive([_false_detection(env, (2.0, 0.0))])
    moved = math.hypot(*(env.filter.estimate().mean[:2] - before[:2]))
    if defence:
        assert moved < 0.01
        assert env.robot.health.gated == {"cam1": 1}
        assert env.robot.health.quarantined == []
    else:
        assert moved > 0.2  # the sensor reset put particles at the detection


def test_a_moved_camera_is_quarantined_soon_after_the_robot_enters_its_view():
    record = tracking_run("camera_moved", seed=0, defence=True, duration=30.0)
    assert record["entered_view_s"] is not None
    assert record["quarantine_s"] is not None and record["quarantine_s"] <= 30.0
    assert record["stayed_localized"]


def test_a_belief_concentrated_on_a_twin_place_is_corrected_by_a_correct_camera():
    # (3.9, 6.07) heading along the corridor explains the scan at B almost as well as B itself
    env = _localized_env(True, "B", belief=[3.9, 6.07, 0.0])
    errors = []
    for k in range(60):
        _, _, _, _, info = env.step(3 if (k // 20) % 2 else 4)
        errors.append(info["pose_error_m"])
    assert errors[-1] < 0.3
    assert info["quarantined_cameras"] == []


def test_online_recalibration_swaps_in_a_model_close_to_the_moved_camera():
    record = tracking_run("camera_moved", seed=6, defence=True, duration=40.0)
    assert record["recalibrated"]
    assert record["floor_rms_m"] < 0.06


def test_the_defence_off_leaves_rollouts_unchanged_and_adds_no_info():
    off = {"filter": {"camera_defence": False}}
    assert env_digest("CoopMCL-Localize-v0", off, (0,), 15) == env_digest("CoopMCL-Localize-v0", None, (0,), 15)
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0")
    _, info = env.reset(seed=0)
    assert "quarantined_cameras" not in info and env.unwrapped.robot.health is None


def test_bench_faults_reports_each_kind_with_targets():
    report = bench_faults_report(runs=1, kinds=("false_detections",))
    entry = report["faults"]["false_detections"]
    assert entry["runs"] == 1
    assert set(entry["stayed_localized"]) == {"on", "off"}
    assert set(entry["global_success"]) == {"on", "off"}
    target = report["targets"]["false_detections_stayed_localized"]
    assert set(target) == {"measured", "target", "met"} and target["target"] == 0.95
    assert "false_detections" in format_report(report)


def test_after_a_model_swap_the_observation_shows_the_view_the_robot_now_uses():
    """The defence swaps a re-calibrated model into the filter: the observation's camera-view
    slots follow it, and a new episode's original models bring the first view back."""
    from coopmcl_env.envs.observations import make_observation

    config = {**QUIET, "filter": {"camera_defence": True}}
    env = gym.make("coopmcl_env:CoopMCL-Localize-Goal-v0", config=config).unwrapped
    env.reset(seed=3, options={"pose": list(env.scenario.places["B"])})
    first = env.observation_type
    before = first.camera_views(env.belief_snapshot()).copy()
    # cam1's slot given cam2's model: a view elsewhere, as a badly moved camera's new model would be
    moved = copy.copy(env.robot.cameras["cam2"])
    moved._id = "cam1"  # (a test: the model of another camera under cam1's id)
    env.filter.add_camera(moved)
    env.robot.health.models_version += 1
    obs, *_ = env.step(16)
    models = dict(env.robot.cameras)
    assert env.observation_type is not first
    context = dataclasses.replace(env._observation_context, cameras=models)
    fresh = make_observation(context, env.config["observation"]).observe(env.belief_snapshot())
    assert np.array_equal(obs, fresh)
    assert not np.allclose(env.observation_type.camera_views(env.belief_snapshot())[0], before[0])
    env.reset(seed=3, options={"pose": list(env.scenario.places["B"])})
    assert env.observation_type is first
