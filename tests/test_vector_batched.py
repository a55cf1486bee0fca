"""The batched stepping of the native vector env (``coopmcl_env.envs.batched``): env ``i`` of a
vector env stepped together is, bit for bit, the single env stepped alone, for every id in
geometric mode, several N, with resets and autoresets; with the beam model (the default laser
model, whose scan likelihoods go through one compiled call for all envs) as well."""

from __future__ import annotations

import numpy as np
import pytest

import coopmcl_env  # noqa: F401  (registers the ids)
from tests.test_vector_env import ENV_IDS, TEN_STEPS, replay_side_by_side


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_id_stepped_together_is_each_env_alone(env_id):
    config = {**TEN_STEPS, "cameras": {"mode": "geometric"}}
    replay_side_by_side(env_id, 3, config, seed=5, steps=14, mask_at=3, masked=np.arange(3) % 2 == 0)


@pytest.mark.parametrize(("env_id", "n"), [("CoopMCL-Localize-v0", 1), ("CoopMCL-Localize-v0", 4),
                                           ("CoopMCL-Localize-Goal-v0", 3)])
def test_beam_model_stepped_together_is_each_env_alone(env_id, n):
    config = {"particles": 200, "time_limit": 1.5, "cameras": {"mode": "geometric"}}
    replay_side_by_side(env_id, n, config, seed=2, steps=20, mask_at=6, masked=np.arange(n) % 2 == 0)
