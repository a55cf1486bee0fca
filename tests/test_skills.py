"""Scripted skills as a learned policy's actions (agents/skills.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import yaml

import coopmcl_env  # noqa: F401  (registers the ids)
from agents.base import make_policy
from agents.features import BeliefPolicy
from agents.skills import DEFAULT_SKILLS, SkillActions, SkillPPOPolicy, SkillSchedule
from train.ppo_config import load_hyperparams

SKILLS_YAML = "train/hyperparams/ppo_skills.yml"


def _env(time_limit: float = 20.0) -> gym.Env:
    return gym.make("coopmcl_env:CoopMCL-Localize-v0", config={"time_limit": time_limit})


def test_one_action_is_one_second_of_the_chosen_skill_driving():
    """Choosing the look-ahead every time is the look-ahead driving alone, step for step
    (its seed: the first draw of the wrapper's generator, seeded by the episode)."""
    seed = 5
    wrapped = SkillActions(_env(), skills=("lookahead", "wall-follower"), hold_s=1.0)
    obs, _ = wrapped.reset(seed=seed)
    times, rewards = [], []
    done = False
    while not done:
        obs, reward, terminated, truncated, info = wrapped.step(0)
        assert info["skill"] == "lookahead"
        times.append(info["time_s"])
        rewards.append(reward)
        done = terminated or truncated
    assert all(t == pytest.approx(1.0 * (i + 1)) for i, t in enumerate(times[:-1])), "each choice drives 1 s"

    alone = _env()
    planner = make_policy("lookahead", alone)
    obs, _ = alone.reset(seed=seed)
    planner.reset(int(np.random.default_rng(seed).integers(2**31)))
    reference, total, steps, done = [], 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = alone.step(planner.act(obs, alone.unwrapped.robot_state()))
        total += reward
        steps += 1
        done = terminated or truncated
        if done or steps % 10 == 0:  # 1 s of 0.1 s steps
            reference.append((info["time_s"], total))
            total = 0.0
    assert [t for t, _ in reference] == pytest.approx(times)
    assert [r for _, r in reference] == pytest.approx(rewards)


def test_switching_skills_changes_the_drive_and_is_reproducible():
    def rollout(actions):
        env = SkillActions(_env(8.0), hold_s=0.5)
        env.reset(seed=2)
        poses = []
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            poses.append(env.unwrapped.world.true_pose.copy())
            if terminated or truncated:
                break
        return np.array(poses)

    mixed = [0, 2, 2, 1, 0, 2, 1, 1, 2, 0]
    a, b = rollout(mixed), rollout(mixed)
    assert np.array_equal(a, b)
    other = rollout([0] * len(mixed))
    n = min(len(a), len(other))
    assert not np.allclose(a[:n], other[:n]), "a different skill drives differently"


@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
def test_the_wrapper_passes_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    env = SkillActions(_env(3.0))
    check_env(env, skip_render_check=True)
    assert env.action_space == gym.spaces.Discrete(len(DEFAULT_SKILLS))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"skills": ("lookahead", "teleport")}, "unknown policy 'teleport'"),
        ({"skills": ()}, "non-empty list"),
        ({"skills": "lookahead"}, "non-empty list"),
        ({"skills": ("lookahead", "lookahead")}, "each skill once"),
        ({"hold_s": 0.0}, "hold_s must be a number of seconds > 0"),
        ({"hold_s": float("nan")}, "hold_s must be"),
    ],
)
def test_bad_skill_arguments_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SkillActions(_env(), **kwargs)


def test_an_action_outside_the_skills_is_refused():
    env = SkillActions(_env())
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action 3 is not in Discrete\(3\)"):
        env.step(3)


def test_the_skills_file_parses_into_ppo_arguments():
    spec = load_hyperparams("CoopMCL-Localize-v0", SKILLS_YAML)
    assert [cls for cls, _ in spec.env_wrappers][-1] is SkillActions
    with open(SKILLS_YAML) as f:
        entry = yaml.safe_load(f)["CoopMCL-Localize-v0"]
    assert entry["env_wrapper"][-1]["agents.skills.SkillActions"]["skills"] == list(DEFAULT_SKILLS)
    env = spec.wrap(_env(3.0))
    assert env.action_space == gym.spaces.Discrete(3)


def _tiny_model(tmp_path, wrappers):
    from stable_baselines3 import PPO

    env = SkillActions(_env(3.0), hold_s=1.0)
    model = PPO(BeliefPolicy, env, n_steps=64, batch_size=64, device="cpu", seed=0)
    model.coopmcl_wrappers = wrappers
    path = tmp_path / "skills.zip"
    model.save(path)
    return path


def test_a_skill_model_drives_through_the_policy_interface(tmp_path):
    path = _tiny_model(tmp_path, [{"agents.skills.SkillActions": {"skills": list(DEFAULT_SKILLS), "hold_s": 1.0}}])
    env = _env(6.0)
    policy = make_policy("ppo-skills", env, path=path)
    assert policy.uses_robot_state
    obs, _ = env.reset(seed=1)
    policy.reset(1)
    chosen, done = set(), False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy.act(obs, env.unwrapped.robot_state()))
        chosen.add(policy.info()["skill"])
        done = terminated or truncated
    assert chosen <= set(DEFAULT_SKILLS) and chosen


def test_skill_model_files_that_do_not_fit_are_named(tmp_path):
    env = _env()
    with pytest.raises(FileNotFoundError, match=r"nowhere\.zip"):
        SkillPPOPolicy(env, path=tmp_path / "nowhere.zip")
    plain = _tiny_model(tmp_path, [])
    with pytest.raises(ValueError, match=r"was not trained with agents\.skills\.SkillActions"):
        SkillPPOPolicy(env, path=plain)
    two = _tiny_model(tmp_path, [{"agents.skills.SkillActions": {"skills": ["lookahead", "entropy-greedy"]}}])
    with pytest.raises(ValueError, match=r"action space Discrete\(3\) is not Discrete\(2\)"):
        SkillPPOPolicy(env, path=two)


def test_the_schedule_hands_over_at_its_switch_time():
    env = _env(6.0)
    policy = make_policy("entropy-greedy-then-lookahead", env)
    obs, info = env.reset(seed=11)
    policy.reset(11)
    drivers = []
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs, env.unwrapped.robot_state()))
        drivers.append((round(info["time_s"], 6), policy.info()["skill"]))
        done = terminated or truncated
    assert drivers[-1][0] > 2.5, "this start takes longer than the entropy-greedy phase"
    assert {s for t, s in drivers if t <= 2.0} == {"entropy-greedy"}
    assert {s for t, s in drivers if t > 2.0} == {"lookahead"}


@pytest.mark.parametrize("switch_s", [(), (2.0, 3.0), (0.0,), (-1.0,)])
def test_a_bad_schedule_is_named(switch_s):
    with pytest.raises(ValueError, match="switch_s: 1 increasing times > 0"):
        SkillSchedule(_env(), skills=("entropy-greedy", "lookahead"), switch_s=switch_s)


def test_under_a_map_curriculum_each_map_has_its_own_skills():
    from coopmcl_env.wrappers import MapCurriculum

    curriculum = MapCurriculum(
        gym.make("coopmcl_env:CoopMCL-Localize-LaserOnly-v0", config={"time_limit": 2.0}),
        maps=["office", "procedural-office-0"],
    )
    env = SkillActions(curriculum, hold_s=1.0)
    seen = {}
    env.reset(seed=0)
    for _ in range(8):
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(1)
            done = terminated or truncated
        planner = env.skills.policies[1]
        seen.setdefault(info["map"], planner)
        assert seen[info["map"]] is planner, "a map keeps its skills"
        assert env.unwrapped.scenario.grid.name == info["map"]
        env.reset()
    assert len(seen) == 2 and seen["office"] is not seen["procedural-office-0"]


def test_the_shipped_skill_policy_loads_and_drives_an_episode():
    assert SkillPPOPolicy.SHIPPED.is_file(), f"the shipped policy {SkillPPOPolicy.SHIPPED} is missing"
    assert SkillPPOPolicy.SHIPPED.stat().st_size < 5 * 2**20, "shipped policies stay small"
    env = _env(10.0)
    policy = make_policy("ppo-skills", env)
    assert not policy.deterministic, "shipped to choose by sampling (its mode is the look-ahead everywhere)"
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs, env.unwrapped.robot_state()))
        done = terminated or truncated
    assert info["time_s"] <= 10.0 + 1e-6
