"""The laser models behind one interface: a new model is one class, selectable by name from the
env's config; the built-in models give exactly what their kernels give; unknown names are refused."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from mcl_fixtures import BoxRanges, box_grid
from numpy.typing import NDArray

from filters.mcl import CoopMCL, MCLConfig
from filters.mcl.beam_model import BeamModelParams, beam_log_likelihoods
from filters.mcl.laser_models import (
    BeamModel,
    LaserBackend,
    LaserModel,
    LikelihoodFieldModel,
    laser_model_class,
    laser_model_from_config,
    laser_model_names,
)
from filters.mcl.likelihood_field import LikelihoodField, likelihood_field_range_finder_model
from filters.raycast import RangeTable, cast_rays

GRID = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0)])


class NearBeamsModel(LikelihoodFieldModel):
    """The likelihood field on the beams that returned within ``NEAR`` metres only; counts its calls."""

    name = "test_near_beams"
    NEAR = 3.0
    calls = 0

    def log_likelihoods(
        self, poses: NDArray[np.float64], z: NDArray[np.float64], beam_angles: NDArray[np.float64], range_max: float
    ) -> NDArray[np.float64]:
        type(self).calls += 1
        near = z < self.NEAR
        return super().log_likelihoods(poses, z[near], beam_angles[near], range_max)


class FlatModel(LaserModel):
    """Every pose explains every scan equally: the laser carries no information."""

    name = "test_flat"

    def log_likelihoods(
        self, poses: NDArray[np.float64], z: NDArray[np.float64], beam_angles: NDArray[np.float64], range_max: float
    ) -> NDArray[np.float64]:
        return np.zeros(poses.shape[0])


def _scan_and_poses(seed: int, n: int = 500) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    rng = np.random.default_rng(seed)
    true = np.array([1.2, 2.9, 0.4])
    angles = np.linspace(-math.pi / 2, math.pi / 2, 41)
    z = cast_rays(GRID.blocked, GRID.resolution, GRID.origin, true[0], true[1], true[2] + angles, 8.0)
    z = np.clip(z + rng.normal(0.0, 0.05, z.size), 0.0, 8.0)
    z[::7] = 8.0  # some max-range readings
    poses = np.c_[rng.uniform(-0.5, 6.5, n), rng.uniform(-0.5, 4.5, n), rng.uniform(-7, 7, n)]
    return poses, z, angles


def test_the_built_in_models_are_registered_with_their_backends():
    assert {"beam", "likelihood_field", "test_near_beams", "test_flat"} <= set(laser_model_names())
    assert laser_model_class("beam") is BeamModel and BeamModel.backend is LaserBackend.RANGE_TABLE
    assert laser_model_class("likelihood_field") is LikelihoodFieldModel
    assert LikelihoodFieldModel.backend is LaserBackend.DISTANCE_FIELD
    assert NearBeamsModel.backend is LaserBackend.DISTANCE_FIELD and FlatModel.backend is LaserBackend.NONE


@pytest.mark.parametrize("laser_pose", [(0.0, 0.0, 0.0), (0.1, -0.05, 0.2)])
@pytest.mark.parametrize("backend", ["table", "two_pass"])
def test_beam_model_gives_exactly_the_kernels_log_likelihoods(laser_pose, backend):
    config = MCLConfig(laser_beams=20, laser_pose=laser_pose)  # τ = 10/20
    expected = RangeTable.for_grid(GRID, 8.0, 90) if backend == "table" else BoxRanges.for_box(GRID, 8.0)
    poses, z, angles = _scan_and_poses(0)
    model = laser_model_from_config(config, GRID, expected)
    assert type(model) is BeamModel
    params = BeamModelParams(config.z_hit, config.z_short, config.z_max, config.z_rand, config.sigma_hit,
                             config.lambda_short, 8.0, config.max_range_bin)
    reference = beam_log_likelihoods(expected, poses, z, angles, params, 0.5, laser_pose, config.range_quantum)
    assert np.array_equal(model.log_likelihoods(poses, z, angles, 8.0), reference, equal_nan=True)


@pytest.mark.parametrize("laser_pose", [(0.0, 0.0, 0.0), (0.1, -0.05, 0.2)])
def test_likelihood_field_model_gives_exactly_the_kernels_log_likelihoods(laser_pose):
    config = MCLConfig(laser_model="likelihood_field", laser_beams=20, laser_pose=laser_pose)
    poses, z, angles = _scan_and_poses(1)
    model = laser_model_from_config(config, GRID)
    assert type(model) is LikelihoodFieldModel
    field = LikelihoodField.for_grid(GRID, config.z_hit + config.z_short, config.z_rand, config.sigma_hit, 8.0,
                                     config.likelihood_field_max_distance)
    reference = likelihood_field_range_finder_model(field, poses, z, angles, config.z_max, config.z_rand,
                                                    config.max_range_bin, 0.5, laser_pose)
    assert np.array_equal(model.log_likelihoods(poses, z, angles, 8.0), reference)


def test_the_filter_weighs_scans_with_its_configured_model():
    poses, z, angles = _scan_and_poses(2)
    for name in ("beam", "likelihood_field", "test_flat"):
        config = MCLConfig(laser_model=name)
        mcl = CoopMCL(GRID, config)
        assert type(mcl.laser_model) is laser_model_class(name)
        reference = laser_model_from_config(config, GRID).log_likelihoods(poses, z, angles, 8.0)
        assert np.array_equal(mcl._scan_log_likelihood(poses, z, angles, 8.0), reference, equal_nan=True)


def test_planning_density_is_the_gaussian_hit_part_plus_the_random_floor():
    config = MCLConfig()
    model = laser_model_from_config(config, GRID)
    z, z_exp = np.array([1.0, 2.0, 7.5]), np.array([1.0, 2.4, 3.0])
    for sigma in (None, 0.3):
        s = config.sigma_hit if sigma is None else sigma
        hit = config.z_hit * np.exp(-0.5 * ((z - z_exp) / s) ** 2) / (math.sqrt(2 * math.pi) * s)
        np.testing.assert_allclose(model.planning_log_density(z, z_exp, 8.0, sigma),
                                   np.log(hit + config.z_rand / 8.0), rtol=1e-12)


def test_unknown_laser_model_is_refused_naming_the_key_and_the_registered_names():
    with pytest.raises(ValueError, match=r"MCLConfig\.laser_model must be one of") as caught:
        MCLConfig(laser_model="sonar")
    message = str(caught.value)
    assert "'sonar'" in message
    for name in laser_model_names():
        assert repr(name) in message
    with pytest.raises(ValueError, match=r"MCLConfig\.laser_model"):
        MCLConfig.from_dict({"laser_model": None})
    with pytest.raises(ValueError, match=r"MCLConfig\.laser_model"):
        replace(MCLConfig(), laser_model="beams")


def test_a_name_cannot_be_taken_twice():
    with pytest.raises(ValueError, match=r"'beam' .* already taken by filters\.mcl\.laser_models\.BeamModel"):
        type("OtherBeam", (BeamModel,), {"name": "beam"})


def test_a_model_defined_here_drives_the_env():
    import gymnasium as gym

    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config={"filter": {"laser_model": NearBeamsModel.name}})
    try:
        mcl = env.unwrapped.filter
        assert type(mcl.laser_model) is NearBeamsModel
        assert mcl.laser_model.expected_ranges is None  # no range table asked for
        env.action_space.seed(0)
        env.reset(seed=0)
        before = NearBeamsModel.calls
        for _ in range(10):
            env.step(env.action_space.sample())
        assert NearBeamsModel.calls > before
        assert np.isfinite(mcl.log_weights).any()
    finally:
        env.close()
