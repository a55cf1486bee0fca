"""The ``"hypotheses"`` observation type: robot-centred features for a small network, and its
optional egocentric raster; and the compiled belief modes it reads."""

from __future__ import annotations

import dataclasses
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from mcl_fixtures import RectangleCamera

from agents import belief_modes
from coopmcl_env.envs.observations import (
    CAMERA_VIEW_FIELDS,
    HYPOTHESIS_FIELDS,
    BeliefSnapshot,
    HypothesesObservation,
)
from filters.mcl import modes

FAST = {"filter": {"laser_model": "likelihood_field"}}
K = 4
RANGE_M = 10.0
N_HYP = len(HYPOTHESIS_FIELDS)
N_VIEW = len(CAMERA_VIEW_FIELDS)


def make(**observation) -> gym.Env:
    return gym.make("coopmcl_env:CoopMCL-Localize-v0", config={"observation": {"type": "hypotheses", **observation},
                                                               **FAST})


@pytest.fixture(scope="module")
def context():
    """The office env's observation context (its map, its two calibrated cameras)."""
    return make().unwrapped.observation_type.context


def observation_type(context, **config) -> HypothesesObservation:
    return HypothesesObservation(context, {**HypothesesObservation.default_config(), **config})


def snapshot(poses, weights=None, mean=(5.0, 5.0, 0.3), n_cameras: int = 2) -> BeliefSnapshot:
    poses = np.asarray(poses, dtype=np.float64)
    weights = np.full(len(poses), 1.0 / len(poses)) if weights is None else np.asarray(weights, dtype=np.float64)
    return BeliefSnapshot(
        poses=poses, weights=weights, mean=np.asarray(mean, dtype=np.float64), cov=np.eye(3) * 0.01,
        entropy=0.0, ess=float(len(poses)), n_particles=len(poses), time=1.0, collided=False,
        command=(0.0, 0.0), scan=None, frame_now=np.zeros(n_cameras, bool), detected=np.zeros(n_cameras, bool),
        last_positive=np.full(n_cameras, -np.inf), task=np.zeros(0, np.float32), view=None,
    )


def cluster(rng, centre, n, sigma=(0.05, 0.05, 0.02)) -> np.ndarray:
    return np.asarray(centre, dtype=np.float64) + rng.normal(0.0, sigma, (n, 3))


def slots(vector: np.ndarray) -> np.ndarray:
    return vector[: K * N_HYP].reshape(K, N_HYP)


# ---------------------------------------------------------------------- the space
@pytest.mark.parametrize("egocentric_size", [0, 36])
def test_the_space_contains_every_observation_of_a_rollout(egocentric_size):
    env = make(egocentric_size=egocentric_size)
    space = env.observation_space
    assert isinstance(space, spaces.Dict if egocentric_size else spaces.Box)
    vector_space = space["vector"] if egocentric_size else space
    assert vector_space.dtype == np.float32 and np.isfinite(vector_space.low).all()
    assert np.isfinite(vector_space.high).all()
    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(25):
        assert space.contains(obs)
        vector = obs["vector"] if egocentric_size else obs
        weights = slots(vector)[:, 0]
        assert weights.sum() <= 1.0 + 1e-6 and np.all(np.diff(weights) <= 0)
        obs, *_ = env.step(env.action_space.sample())
    if egocentric_size:
        assert obs["raster"].shape == (4 + 2, egocentric_size, egocentric_size)


# ---------------------------------------------------------------------- the hypotheses
def test_one_concentrated_hypothesis_at_a_known_offset(context):
    rng = np.random.default_rng(0)
    estimate = np.array([5.0, 5.0, 0.3])
    forward, left, turn = 2.0, -1.5, 0.5
    c, s = math.cos(estimate[2]), math.sin(estimate[2])
    centre = estimate + np.array([c * forward - s * left, s * forward + c * left, turn])
    vector = observation_type(context).observe(snapshot(cluster(rng, centre, 300), mean=estimate))
    first = slots(vector)[0]
    assert first[0] == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(first[1:3], [forward / RANGE_M, left / RANGE_M], atol=0.01)
    np.testing.assert_allclose(first[3:5], [math.cos(turn), math.sin(turn)], atol=0.01)
    assert 0.0 < first[5] < 0.2 and 0.0 < first[6] < 0.1  # a tight mode: small spreads
    assert not slots(vector)[1:].any()  # no other hypothesis


def test_offsets_beyond_the_range_are_clipped(context):
    rng = np.random.default_rng(1)
    far = cluster(rng, (5.0 + 3 * RANGE_M, 5.0, 0.0), 100)
    vector = observation_type(context).observe(snapshot(far, mean=(5.0, 5.0, 0.0)))
    assert slots(vector)[0, 1] == 1.0


def test_weights_sum_to_at_most_one_and_are_sorted(context):
    rng = np.random.default_rng(2)
    # four modes of 40, 100, 160 and 100 particles, and 100 particles scattered too thinly to count
    poses = np.concatenate([
        cluster(rng, (3.0, 3.0, 0.0), 40),
        cluster(rng, (8.0, 4.0, 1.0), 100),
        cluster(rng, (12.0, 6.0, -2.0), 160),
        cluster(rng, (16.0, 9.0, 2.5), 100),
        np.c_[rng.uniform(0, 25, (100, 2)), rng.uniform(-math.pi, math.pi, 100)],
    ])
    weights = slots(observation_type(context).observe(snapshot(poses)))[:, 0]
    assert np.all(np.diff(weights) <= 0) and weights.sum() <= 1.0 + 1e-6
    np.testing.assert_allclose(weights, [0.32, 0.2, 0.2, 0.08], atol=0.01)
    few = slots(observation_type(context, hypotheses=2).observe(snapshot(poses)))
    assert few.shape == (K, N_HYP) and few[:2, 0].tolist() == pytest.approx(weights[:2].tolist())


# ---------------------------------------------------------------------- the cameras
def test_a_camera_whose_view_contains_the_estimate_sets_the_inside_flag(context):
    grid = context.grid
    x0, y0 = grid.origin[0] + 2.0, grid.origin[1] + 2.0
    camera = RectangleCamera("cam1", rect=(x0, y0, x0 + 3.0, y0 + 2.0))
    own = dataclasses.replace(context, cameras={"cam1": camera})  # cam2 uncalibrated
    obs_type = observation_type(own)
    seen = grid.cell_to_world(np.argwhere(grid.free))
    seen = seen[camera.sees(seen)]
    assert seen.size, "the test rectangle lies on free floor"
    start = K * N_HYP
    inside = snapshot(np.tile([[0.0, 0.0, 0.0]], (10, 1)), mean=(*seen.mean(axis=0), 0.0))
    views = obs_type.observe(inside)[start : start + 2 * N_VIEW].reshape(2, N_VIEW)
    assert views[0, 0] == 1.0 and views[0, 3] == 0.0
    np.testing.assert_allclose(views[0, 1:3], 0.0, atol=0.02)  # at its centroid
    assert views[1].tolist() == [0.0, 0.0, 0.0, 1.0]  # no model, no view
    outside = snapshot(inside.poses, mean=(x0 + 4.5, y0 + 1.0, math.pi / 2))  # 3 m to the view's right
    views = obs_type.observe(outside)[start : start + N_VIEW]
    assert views[0] == 0.0 and views[3] == pytest.approx(1.5 / RANGE_M, abs=0.01)
    centroid = seen.mean(axis=0) - outside.mean[:2]  # heading +y: forward = dy, left = −dx
    np.testing.assert_allclose(views[1:3], [centroid[1] / RANGE_M, -centroid[0] / RANGE_M], atol=1e-6)


# ---------------------------------------------------------------------- the egocentric raster
def test_the_egocentric_raster_is_in_the_estimates_frame(context):
    rng = np.random.default_rng(3)
    estimate = np.array([6.0, 6.0, 1.0])
    ahead = estimate + np.array([2.0 * math.cos(1.0), 2.0 * math.sin(1.0), 0.0])  # 2 m ahead, same heading
    obs_type = observation_type(context, egocentric_size=40, egocentric_cell_m=0.25)
    raster = obs_type.observe(snapshot(cluster(rng, ahead, 200, (0.02, 0.02, 0.02)), mean=estimate))["raster"]
    assert raster.shape == (6, 40, 40) and raster.dtype == np.uint8
    row, col = np.unravel_index(np.argmax(raster[0]), (40, 40))  # channel 0: aligned with the estimate
    assert row in (11, 12) and col in (19, 20)  # 2 m ahead of the centre (row 20), not to a side
    assert not raster[1:4].any()
    far = observation_type(context, egocentric_size=40, egocentric_cell_m=2.0)  # an 80 m window
    raster = far.observe(snapshot(cluster(rng, ahead, 10), mean=estimate))["raster"]
    assert raster[4, 0, 0] == 255 and raster[5, 0, 0] == 0  # outside the map: blocked, unseen


# ---------------------------------------------------------------------- the map pose
def test_the_map_pose_locates_the_estimate_on_the_map(context):
    rng = np.random.default_rng(4)
    plain = observation_type(context)
    with_pose = observation_type(context, map_pose=True)
    grid = context.grid
    side = max(grid.width_m, grid.height_m)
    corner = (grid.origin[0] - 0.5 * (side - grid.width_m), grid.origin[1] - 0.5 * (side - grid.height_m))
    for estimate in ([5.0, 5.0, 0.3], [corner[0] + 0.25 * side, corner[1] + 0.75 * side, -2.0]):
        belief = snapshot(cluster(rng, estimate, 100), mean=estimate)
        vector = with_pose.observe(belief)
        assert with_pose.space().contains(vector) and vector.shape == (plain.space().shape[0] + 4,)
        assert np.array_equal(vector[:-4], plain.observe(belief))  # the other entries stay where they were
        x, y, theta = estimate
        expected = [2 * (x - corner[0]) / side - 1, 2 * (y - corner[1]) / side - 1, math.cos(theta), math.sin(theta)]
        assert vector[-4:] == pytest.approx(expected, abs=1e-6)
    assert with_pose.observe(snapshot(cluster(rng, (1.0, 1.0, 0.0), 10), mean=(1.0, 1.0, 0.0)))[-4] == pytest.approx(
        2 * (1.0 - corner[0]) / side - 1, abs=1e-6)


# ---------------------------------------------------------------------- config
@pytest.mark.parametrize(
    ("key", "value"),
    [("hypotheses", 0), ("relative_range_m", 0.0), ("egocentric_size", 4), ("egocentric_cell_m", -1.0),
     ("map_pose", "yes")],
)
def test_a_bad_value_is_refused_naming_its_key(key, value):
    extra = {"egocentric_size": 36} if key == "egocentric_cell_m" else {}
    with pytest.raises(ValueError, match=f"observation.{key}"):
        make(**extra, **{key: value})


# ---------------------------------------------------------------------- learning libraries
@pytest.mark.parametrize("egocentric_size", [0, 36])
def test_sb3_check_env(egocentric_size):
    from stable_baselines3.common.env_checker import check_env

    env = make(egocentric_size=egocentric_size)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, warn=True)
    messages = [str(w.message) for w in caught]
    assert not messages, messages


@pytest.mark.parametrize(("egocentric_size", "policy"), [(0, "MlpPolicy"), (36, "MultiInputPolicy")])
def test_a_short_ppo_run(egocentric_size, policy):
    from stable_baselines3 import PPO

    env = make(egocentric_size=egocentric_size)
    model = PPO(policy, env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=64)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))


# ---------------------------------------------------------------------- the compiled modes
def test_the_planners_modes_are_the_robots():
    assert belief_modes.hypotheses is modes.hypotheses and belief_modes.Hypotheses is modes.Hypotheses


def test_the_compiled_modes_are_the_numpy_modes():
    rng = np.random.default_rng(4)
    for trial in range(60):
        k = int(rng.integers(1, 6))
        centres = np.c_[rng.uniform(0, 20, (k, 2)), rng.uniform(-math.pi, math.pi, k)]
        poses = centres[rng.integers(0, k, 400)] + rng.normal(0, [0.3, 0.3, 0.2], (400, 3)) * rng.uniform(0.2, 2)
        poses[:, 2] = np.remainder(poses[:, 2] + math.pi, 2 * math.pi) - math.pi
        weights = rng.random(400) if trial % 2 else np.ones(400)
        reference = modes.hypotheses(poses, weights, max_modes=4)
        compiled = modes.mode_estimates(poses, weights, max_modes=4)
        np.testing.assert_array_equal(compiled.labels, reference.labels)
        np.testing.assert_allclose(compiled.mass, reference.mass, rtol=0, atol=1e-12)
        np.testing.assert_allclose(compiled.poses, reference.poses, rtol=0, atol=1e-9)
        for j, centre in enumerate(reference.poses):
            member = reference.labels == j
            w = weights[member] / weights[member].sum()
            gap = np.remainder(poses[member, 2] - centre[2] + math.pi, 2 * math.pi) - math.pi
            expected = [math.sqrt(w @ np.sum((poses[member, :2] - centre[:2]) ** 2, axis=1)), math.sqrt(w @ gap**2)]
            np.testing.assert_allclose(compiled.spread[j], expected, rtol=1e-9)


def test_the_compiled_modes_leave_out_non_finite_particles():
    rng = np.random.default_rng(5)
    poses = cluster(rng, (2.0, 2.0, 0.0), 50)
    poses[3] = [np.nan, 2.0, 0.0]
    found = modes.mode_estimates(poses, np.ones(50))
    assert found.labels[3] == -1 and len(found.mass) == 1 and found.mass[0] == pytest.approx(49 / 50)
    empty = modes.mode_estimates(np.zeros((0, 3)), np.zeros(0))
    assert empty.poses.shape == (0, 3) and empty.mass.shape == (0,) and empty.labels.shape == (0,)


# ---------------------------------------------------------------------- Calibrate's pairs
def test_on_calibrate_the_egocentric_view_channel_shows_the_kept_pairs_where_they_lie():
    """What the learned calibration drive sees of its own progress: each kept pair lights the
    egocentric raster's view channel at its place relative to the estimate (the camera's view
    itself is what the robot is calibrating, so it is not shown)."""
    config = {"action": {"type": "goal"},
              "observation": {"type": "hypotheses", "egocentric_size": 36, "map_pose": True}}
    import train.oracle  # noqa: F401  (the teacher drives into the view)
    from agents.base import make_policy

    env = gym.make("coopmcl_env:CoopMCL-Calibrate-v0", config=config).unwrapped
    teacher = make_policy("oracle-coverage-goals", env)
    obs, info = env.reset(seed=3)
    teacher.reset(3)
    assert not obs["raster"][-1].any(), "no pair yet"
    while info["pairs"] < 5:
        obs, _, terminated, truncated, info = env.step(teacher.act(obs, env.robot_state()))
        assert not (terminated or truncated)
    raster, size, cell = obs["raster"][-1], 36, 0.25
    mx, my, mt = env.estimate_mean
    lit = np.zeros_like(raster, dtype=bool)
    for x, y in np.asarray(env.collector.world):
        forward = math.cos(mt) * (x - mx) + math.sin(mt) * (y - my)
        left = -math.sin(mt) * (x - mx) + math.cos(mt) * (y - my)
        row, col = int((size * cell / 2 - forward) // cell), int((size * cell / 2 - left) // cell)
        if 0 <= row < size and 0 <= col < size:
            window = raster[max(row - 2, 0): row + 3, max(col - 2, 0): col + 3]  # the pair view is coarser
            assert window.max() == 255, f"pair at ({x:.2f}, {y:.2f}) not shown near ({row}, {col})"
            lit[max(row - 2, 0): row + 3, max(col - 2, 0): col + 3] = True
    assert lit.any() and not raster[~lit].any(), "lit only where pairs lie"
