"""``train/imitation.py``: demonstrations, behaviour cloning, and DAgger through ``coopmcl train``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import coopmcl_env  # noqa: F401  (registers the ids)
from train.imitation import ARRAY_KEY, aggregate, clone, collect_demonstrations
from train.ppo_config import load_hyperparams
from train.train_ppo import TrainingError, make_vec_env, train

ENV_ID = "CoopMCL-Localize-Goal-v0"
GOAL_TINY = {
    "n_envs": 1,
    "n_timesteps": 64,
    "policy": "MlpPolicy",
    "policy_kwargs": "dict(net_arch=dict(pi=[32], vf=[32]))",
    "env_wrapper": [{"coopmcl_env.wrappers.ShapedReward": {"time_cost": 0.2, "success_bonus": 5.0}}],
    "n_steps": 32,
    "batch_size": 32,
    "n_epochs": 1,
    "learning_rate": 1e-3,
}
#: Short episodes on the fast laser model, with the robot's map pose in the observation.
CONFIG = {"time_limit": 6.0, "filter": {"laser_model": "likelihood_field"}, "observation": {"map_pose": True}}
GAMMA = 0.9


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    path = tmp_path_factory.mktemp("hyper") / "ppo.yml"
    path.write_text(yaml.safe_dump({ENV_ID: GOAL_TINY}))
    return load_hyperparams(ENV_ID, path)


@pytest.fixture(scope="module")
def expert_demos(spec):
    return collect_demonstrations("path-follower-goals", spec, CONFIG, 3, 100_500, GAMMA)


def _model(spec, seed: int = 0):
    from stable_baselines3 import PPO

    return PPO(spec.policy, make_vec_env(spec, CONFIG, 1, 1000, "dummy"), seed=seed, device="cpu",
               **spec.ppo_kwargs)


def test_demonstrations_are_seeded_expert_episodes(spec, expert_demos):
    obs = expert_demos["observations"][ARRAY_KEY]
    actions, returns = expert_demos["actions"], expert_demos["returns"]
    assert obs.ndim == 2 and len(obs) == len(actions) == len(returns) >= 3
    assert np.all((actions >= 0) & (actions < 17))
    # Seeded episodes: a second collection is the same, state for state.
    again = collect_demonstrations("path-follower-goals", spec, CONFIG, 3, 100_500, GAMMA)
    assert np.array_equal(again["actions"], actions) and np.array_equal(again["returns"], returns)
    assert 0.0 <= expert_demos["success_rate"] <= 1.0
    # Each episode is its seed's alone: the episodes after the first are the same when they come first.
    later = collect_demonstrations("path-follower-goals", spec, CONFIG, 2, 100_501, GAMMA)
    n = len(later["actions"])
    assert 0 < n < len(actions)
    assert np.array_equal(later["actions"], actions[-n:])
    assert np.array_equal(later["observations"][ARRAY_KEY], obs[-n:])


def test_cloning_fits_the_demonstrations(spec, expert_demos):
    import torch as th

    model = _model(spec)
    obs = th.as_tensor(expert_demos["observations"][ARRAY_KEY])

    def agreement() -> float:
        with th.no_grad():
            return float(np.mean(model.policy.get_distribution(obs).mode().numpy() == expert_demos["actions"]))

    before = agreement()
    fit = clone(model, expert_demos, epochs=60, seed=0)
    assert fit["accuracy"] == pytest.approx(agreement(), abs=0.15)
    assert agreement() > max(before, 0.6)


def test_cloning_a_continuous_expert_reports_its_action_error(tmp_path):
    """A command-level expert on continuous actions: the clone's mode comes close to its (v, ω)."""
    import torch as th

    env_id = "CoopMCL-Localize-v0"
    path = tmp_path / "ppo.yml"
    path.write_text(yaml.safe_dump({env_id: {**GOAL_TINY, "env_wrapper": []}}))
    continuous = load_hyperparams(env_id, path)
    config = {**CONFIG, "time_limit": 3.0, "action": {"type": "continuous"}, "observation": {"type": "hypotheses",
                                                                                           "map_pose": True}}
    demos = collect_demonstrations("path-follower", continuous, config, 2, 100_500, GAMMA)
    actions = demos["actions"]
    assert actions.dtype == np.float32 and actions.shape[1:] == (2,) and np.all(np.abs(actions) <= 1.0)
    from stable_baselines3 import PPO

    model = PPO(continuous.policy, make_vec_env(continuous, config, 1, 1000, "dummy"), seed=0, device="cpu",
                **continuous.ppo_kwargs)
    obs = th.as_tensor(demos["observations"][ARRAY_KEY])

    def error() -> float:
        with th.no_grad():
            return float(np.mean(np.abs(model.policy.get_distribution(obs).mode().numpy() - actions)))

    before = error()
    fit = clone(model, demos, epochs=80, seed=0)
    assert "accuracy" not in fit
    assert fit["action_error"] == pytest.approx(error(), abs=0.1)
    assert error() < 0.5 * before


def test_a_learner_that_never_drives_leaves_the_experts_episodes_unchanged(spec, expert_demos, tmp_path):
    learner = tmp_path / "learner.zip"
    _model(spec, seed=3).save(learner)
    mixed = collect_demonstrations("path-follower-goals", spec, CONFIG, 3, 100_500, GAMMA,
                                   learner_path=str(learner), beta=1.0)
    assert np.array_equal(mixed["actions"], expert_demos["actions"])
    assert np.array_equal(mixed["observations"][ARRAY_KEY], expert_demos["observations"][ARRAY_KEY])


def test_when_the_learner_drives_the_expert_still_labels(spec, expert_demos, tmp_path):
    from stable_baselines3 import PPO

    learner = tmp_path / "learner.zip"
    _model(spec, seed=3).save(learner)
    driven = collect_demonstrations("path-follower-goals", spec, CONFIG, 3, 100_500, GAMMA,
                                    learner_path=str(learner), beta=0.0)
    obs = driven["observations"][ARRAY_KEY]
    # The states are the learner's (its drive differs from the expert's) ...
    n = min(len(obs), len(expert_demos["actions"]))
    assert not np.array_equal(obs[:n], expert_demos["observations"][ARRAY_KEY][:n])
    # ... and the labels are not what the learner did there.
    own, _ = PPO.load(learner, device="cpu").predict(obs, deterministic=True)
    assert np.mean(own == driven["actions"]) < 0.9
    both = aggregate(expert_demos, driven)
    assert len(both["actions"]) == len(expert_demos["actions"]) + len(driven["actions"])


def test_train_runs_dagger_rounds_and_records_them(spec, tmp_path):
    hyper = tmp_path / "ppo.yml"
    hyper.write_text(yaml.safe_dump({ENV_ID: GOAL_TINY}))
    out = tmp_path / "run"
    # the native vector env, which `coopmcl train` chooses for this recipe
    record = train(env_id=ENV_ID, hyperparams=hyper, vec="native", out=out, eval_freq=0, progress=False, config=CONFIG,
                   expert="path-follower-goals", expert_episodes=1, expert_epochs=2, dagger_rounds=2,
                   dagger_episodes=1)
    rounds = json.loads((out / "run.json").read_text())["imitation"]["dagger"]
    assert [r["round"] for r in rounds] == [1, 2] and [r["beta"] for r in rounds] == [0.5, 0.25]
    assert rounds[0]["samples"] < rounds[1]["samples"]
    assert record["imitation"]["samples"] < rounds[0]["samples"]
    assert Path(out / "checkpoints" / "ppo_0_steps.zip").is_file()
    with pytest.raises(TrainingError, match="--dagger-rounds needs --expert"):
        train(env_id=ENV_ID, hyperparams=hyper, vec="dummy", out=tmp_path / "other", dagger_rounds=1, progress=False)
