"""Scripted agents as the actions of a learned policy: a skill chosen every ``hold_s`` seconds.

HighwayEnv's meta-actions and the *options* of Sutton, Precup and Singh (1999): instead of a
(v, ω) command every 0.1 s, the learner chooses which scripted skill (:mod:`agents.scripted`:
``lookahead``, ``entropy-greedy``, ``path-follower``, …) drives for the next ``hold_s`` seconds.
Why: no single planner is best from every start (the per-seed best of the look-ahead and
entropy-greedy beats either alone: ``docs/learning.md``); which one suits a start shows in the
belief, which is what the learner sees.

* :class:`SkillActions` — the training view: a wrapper whose action space is ``Discrete(K)``
  over the skills (rl-zoo3's ``env_wrapper`` can name it).
* :class:`SkillPPOPolicy` (``coopmcl evaluate --policy ppo-skills``) — a PPO model trained inside
  it, behind the common :class:`~agents.base.Policy`: the network sees only the Gym observation;
  the skills it chooses plan on the robot's own state, as they do when they drive alone.

A skill that takes over from another starts afresh (its plan is reset with a seed from the
wrapper's own generator); one chosen again goes on with its plan.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from agents.base import POLICIES, Policy, available_policies, make_policy, register_policy
from agents.ppo import POLICY_DIR, acts_deterministically, load_model, seed_sampling, trained_wrapper_options

#: The skills a learner chooses among by default.
DEFAULT_SKILLS: tuple[str, ...] = ("lookahead", "entropy-greedy", "wall-follower")


def _check_skills(skills: Sequence[str]) -> tuple[str, ...]:
    if isinstance(skills, str) or not skills:
        raise ValueError(f"skills must be a non-empty list of policy names, got {skills!r}")
    names = available_policies()
    for name in skills:
        if name not in names:
            raise ValueError(f"skills: unknown policy {name!r}; choose from {', '.join(names)}")
        if getattr(POLICIES[name], "privileged", False):
            raise ValueError(f"skills: {name!r} reads the simulator's truth; a skill must be one the robot can run")
    if len(set(skills)) != len(skills):
        raise ValueError(f"skills: each skill once, got {list(skills)!r}")
    return tuple(skills)


def hold_steps_for(env: gym.Env, hold_s: float) -> int:
    """Env steps in ``hold_s`` seconds (at least one); ``hold_s`` must be a positive number."""
    if not isinstance(hold_s, (int, float)) or isinstance(hold_s, bool) or not (math.isfinite(hold_s) and hold_s > 0):
        raise ValueError(f"hold_s must be a number of seconds > 0, got {hold_s!r}")
    step_s = float(env.unwrapped.robot_state().step_s)
    return max(1, round(hold_s / step_s))


class _Skills:
    """The skill objects of one env and which one drives; shared by the wrapper and the policy."""

    def __init__(self, env: gym.Env, skills: Sequence[str]) -> None:
        self.names = _check_skills(skills)
        self.policies: list[Policy] = [make_policy(name, env) for name in self.names]
        self.active: int | None = None
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)
        self.active = None

    def select(self, k: int) -> Policy:
        if k != self.active:
            self.policies[k].reset(int(self.rng.integers(2**31)))
            self.active = k
        return self.policies[k]


class SkillActions(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Action ``k`` lets skill ``skills[k]`` drive for ``hold_s`` seconds (fewer if the episode ends).

    Args:
        env: a coopmcl env (the skills plan on its ``robot_state()``).
        skills: registered policy names (:data:`agents.base.POLICIES`), each once.
        hold_s: how long a chosen skill drives before the next choice.

    The reward is the sum over the held steps, ``info["reward_terms"]`` the per-term sums, the
    observation and the rest of ``info`` those of the last step, plus ``info["skill"]``.
    """

    def __init__(self, env: gym.Env, skills: Sequence[str] = DEFAULT_SKILLS, hold_s: float = 1.0) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, skills=tuple(skills), hold_s=hold_s)
        gym.Wrapper.__init__(self, env)
        self.skills = _Skills(env, skills)
        # Skills plan on the map they were made for: under a MapCurriculum, one set per map's env.
        self._skill_sets: list[tuple[gym.Env, _Skills]] = [(env.unwrapped, self.skills)]
        self.steps = hold_steps_for(env, hold_s)
        self.action_space = gym.spaces.Discrete(len(self.skills.names))
        self._observation: Any = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        # The skills' seeds: from the episode's seed, else the next draw of the last episode's generator.
        seed = seed if seed is not None else int(self.skills.rng.integers(2**31))
        base = self.env.unwrapped
        found = [skills for env, skills in self._skill_sets if env is base]
        if found:
            self.skills = found[0]
        else:
            self.skills = _Skills(self.env, self.skills.names)
            self._skill_sets.append((base, self.skills))
        self.skills.reset(seed)
        self._observation = observation
        return observation, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(
                f"SkillActions: action {action!r} is not in {self.action_space} (skills {self.skills.names})"
            )
        skill = self.skills.select(int(action))
        base = self.env.unwrapped
        total = 0.0
        terms: dict[str, float] = {}
        for _ in range(self.steps):
            command = skill.act(self._observation, base.robot_state())
            self._observation, reward, terminated, truncated, info = self.env.step(command)
            total += float(reward)
            for key, value in info.get("reward_terms", {}).items():
                terms[key] = terms.get(key, 0.0) + float(value)
            if terminated or truncated:
                break
        info = {**info, "reward_terms": terms, "skill": self.skills.names[int(action)]}
        return self._observation, total, terminated, truncated, info


class SkillSchedule(Policy):
    """A fixed schedule of skills: ``skills[i]`` drives from ``switch_s[i-1]`` to ``switch_s[i]``.

    The scripted ablation of :class:`SkillPPOPolicy` — what a learned choice must beat to have
    learned more than *when* to hand over. Registered as ``entropy-greedy-then-lookahead``
    (entropy-greedy for the first 2 s, then the look-ahead planner).
    """

    name: ClassVar[str] = "skill-schedule"
    uses_robot_state: ClassVar[bool] = True

    def __init__(self, env: gym.Env, skills: Sequence[str], switch_s: Sequence[float]) -> None:
        super().__init__()
        self.skills = _Skills(env, skills)
        times = [float(t) for t in switch_s]
        if len(times) != len(self.skills.names) - 1 or any(not (t > 0) for t in times) or times != sorted(times):
            raise ValueError(
                f"switch_s: {len(self.skills.names) - 1} increasing times > 0 for skills "
                f"{self.skills.names}, got {list(switch_s)!r}"
            )
        self.switch_steps = [hold_steps_for(env, t) for t in times]
        self._steps = 0

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.skills.reset(seed)
        self._steps = 0

    def act(self, observation: Any, robot_state: Any = None) -> Any:
        k = sum(self._steps >= n for n in self.switch_steps)
        self._steps += 1
        return self.skills.select(k).act(observation, robot_state)

    def info(self) -> dict[str, Any]:
        active = self.skills.active
        return {"skill": None if active is None else self.skills.names[active]}


class SkillPPOPolicy(Policy):
    """A PPO model trained inside :class:`SkillActions`: every ``hold_s`` it picks the skill to drive.

    Args:
        env: the env to drive.
        path: the model zip (default: the shipped ``agents/policies/ppo_skills_localize.zip``).
        deterministic: the mode of the choice or a sample (default: as the model was trained).
    """

    name: ClassVar[str] = "ppo-skills"
    uses_robot_state: ClassVar[bool] = True  # the skills plan on it; the network sees the observation only

    SHIPPED: ClassVar[Path] = POLICY_DIR / "ppo_skills_localize.zip"

    @classmethod
    def model_path(cls, env_id: str) -> Path:
        """The model this policy loads for ``env_id`` when no path is given."""
        return cls.SHIPPED

    def __init__(self, env: gym.Env, path: str | Path | None = None, deterministic: bool | None = None) -> None:
        super().__init__()
        self.path = Path(path) if path is not None else self.SHIPPED
        self.model = load_model(self.path)
        options = trained_wrapper_options(self.model, "SkillActions")
        if options is None:
            raise ValueError(
                f"PPO policy {self.path} was not trained with agents.skills.SkillActions: use --policy ppo"
            )
        self.skills = _Skills(env, options.get("skills", DEFAULT_SKILLS))
        self.hold_steps = hold_steps_for(env, options.get("hold_s", 1.0))
        for key, want in (
            ("observation", env.observation_space),
            ("action", gym.spaces.Discrete(len(self.skills.names))),
        ):
            have = getattr(self.model, f"{key}_space")
            if have != want:
                raise ValueError(f"PPO skill policy {self.path}: its {key} space {have} is not {want}")
        self.deterministic = acts_deterministically(self.model, deterministic)
        self._age = 0

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.skills.reset(seed)
        self._age = 0
        seed_sampling(self.deterministic, seed)

    def act(self, observation: Any, robot_state: Any = None) -> Any:
        if robot_state is None:
            raise ValueError(
                f"policy {self.name!r}: its skills plan on the robot's state: pass env.unwrapped.robot_state()"
            )
        if self.skills.active is None or self._age >= self.hold_steps:
            k, _ = self.model.predict(observation, deterministic=self.deterministic)
            self.skills.select(int(k))
            self._age = 0
        self._age += 1
        return self.skills.policies[self.skills.active].act(observation, robot_state)

    def info(self) -> dict[str, Any]:
        active = self.skills.active
        return {"model": str(self.path), "skill": None if active is None else self.skills.names[active]}


register_policy(SkillPPOPolicy.name, SkillPPOPolicy)
register_policy(
    "entropy-greedy-then-lookahead",
    lambda env: SkillSchedule(env, skills=("entropy-greedy", "lookahead"), switch_s=(2.0,)),
)
