"""The batched stepping of the native vector env (``coopmcl_env.envs.batched``): env ``i`` of a
vector env stepped together is, bit for bit, the single env stepped alone, for every id in
geometric mode, several N, with resets and autoresets; with the beam model (the default laser
model, whose scan likelihoods go through one compiled call for all envs) as well."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import coopmcl_env  # noqa: F401  (registers the ids)
from tests.test_vector_env import ENV_IDS, TEN_STEPS, assert_env_info, assert_same_obs, assert_same_value, make_vec, row


def _replay(env_id: str, n: int, config: dict, seed: int, steps: int, mask_at: int) -> None:
    """Step a vector env and n single envs side by side, with random actions, a masked reset at
    ``mask_at`` and the autoresets, and compare every observation, reward, flag and info."""
    vec = make_vec(env_id, n, config=config)
    singles = [gym.make(f"coopmcl_env:{env_id}", config=config) for _ in range(n)]
    obs, info = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        want_obs, want_info = env.reset(seed=seed + i)
        assert_same_obs(row(obs, i), want_obs)
        assert_env_info(info, i, want_info)
    rng = np.random.default_rng(seed)
    pending = np.zeros(n, dtype=bool)
    for t in range(steps):
        if t == mask_at:
            mask = np.arange(n) % 2 == 0
            obs, info = vec.reset(options={"reset_mask": mask})
            for i in np.flatnonzero(mask):
                want_obs, want_info = singles[i].reset()
                assert_same_obs(row(obs, i), want_obs)
                assert_env_info(info, i, want_info)
                pending[i] = False
        actions = rng.integers(0, vec.single_action_space.n, size=n)
        obs, rewards, terminations, truncations, info = vec.step(actions)
        for i, env in enumerate(singles):
            where = f"{env_id}, step {t}, env {i}"
            if pending[i]:
                want_obs, want_info = env.reset()
                want = (0.0, False, False)
            else:
                want_obs, reward, terminated, truncated, want_info = env.step(actions[i])
                want = (reward, terminated, truncated)
            assert_same_obs(row(obs, i), want_obs, where)
            assert_same_value(rewards[i], float(want[0]), f"{where}: reward")
            assert (bool(terminations[i]), bool(truncations[i])) == want[1:], where
            assert_env_info(info, i, want_info, where)
            pending[i] = want[1] or want[2]
    vec.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_id_stepped_together_is_each_env_alone(env_id):
    _replay(env_id, 3, {**TEN_STEPS, "cameras": {"mode": "geometric"}}, seed=5, steps=14, mask_at=3)


@pytest.mark.parametrize(("env_id", "n"), [("CoopMCL-Localize-v0", 1), ("CoopMCL-Localize-v0", 4),
                                           ("CoopMCL-Localize-Goal-v0", 3)])
def test_beam_model_stepped_together_is_each_env_alone(env_id, n):
    config = {"particles": 200, "time_limit": 1.5, "cameras": {"mode": "geometric"}}
    _replay(env_id, n, config, seed=2, steps=20, mask_at=6)
