"""The policy interface every coopmcl agent follows, scripted or learned, and the registry of policies.

What a policy sees:

* **The Gym observation** (``raster``, ``summary``, ``laser``, ``cameras``; Calibrate adds ``task``)
  is the honest interface: it is all a learned policy (PPO) gets, and all it needs to be
  deployed.
* **Scripted agents may also read the robot's own state** through one explicit accessor of the
  env, :meth:`coopmcl_env.envs.base.CoopMCLEnv.robot_state` → :class:`~filters.robot_state.RobotState`:
  the filter's particles and weights, the map, the *calibrated* camera models, the filter's
  settings, the latest laser scan and camera reports, the action table, the map's named places.
  It carries nothing of the world's truth (no true pose, no true camera, no simulator object;
  ``tests/test_agents.py`` checks it), so a scripted agent is a planner the real robot could run
  on its own models — the one rule of ``docs/design.md`` (the robot sees only what a real robot would) extended to
  the policy.
  A policy says whether it wants that state with :attr:`Policy.uses_robot_state`; the evaluation
  harness passes ``robot_state=None`` to the others.

Why the robot state and not a richer observation: the planners need the particle set itself
(hypotheses, simulated sensor readings per particle) and the camera models as functions, neither
of which fits a fixed-shape Gymnasium space without throwing information away.

A policy is made by a factory ``factory(env, **options) -> Policy`` registered under a name in
:data:`POLICIES` (``coopmcl evaluate --policy NAME``); the factory sees the env once (its action
space, its map) — a learned policy's factory loads its weights and checks the spaces. Provider
modules register on import; :func:`available_policies` imports the known providers
(:data:`PROVIDERS`: the scripted agents, the learned policies and the skills).

Scripted agents think in (v, ω) commands; :class:`CommandEncoder` turns a command into an action of
the env's space — scaled for a continuous space; for the default ``Discrete(5)`` by error diffusion
(the chosen actions' running mean follows the wanted command, as a PWM does), restricted to the
actions a laser check (:mod:`filters.navigation.shield`) finds safe.
"""

from __future__ import annotations

import importlib
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from gymnasium import spaces

if TYPE_CHECKING:
    import gymnasium as gym

    from filters.robot_state import RobotState

#: Modules that register policies when imported (missing optional ones are skipped).
PROVIDERS: tuple[str, ...] = ("agents.scripted", "agents.goal_agents", "agents.ppo", "agents.skills")


class Policy(ABC):
    """Observation (and, for scripted agents, the robot's state) → action, with a per-episode reset.

    Subclasses set :attr:`name`, implement :meth:`act`, and override :meth:`reset` when they keep
    episode state. Every random draw of a policy comes from a Generator seeded in :meth:`reset`,
    so that an evaluation episode is reproducible from its seed.
    """

    #: The registry name (``coopmcl evaluate --policy NAME``).
    name: ClassVar[str] = "policy"
    #: Whether :meth:`act` needs ``robot_state`` (see the module docstring); learned policies: False.
    uses_robot_state: ClassVar[bool] = False
    #: Whether the policy reads the simulator's truth (the bounds of ``train.oracle``): a reference
    #: for what knowing the truth is worth, never an agent, a skill or a baseline to beat.
    privileged: ClassVar[bool] = False

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (call after ``env.reset``); ``seed`` seeds the policy's own draws."""
        self.rng = np.random.default_rng(seed)

    @abstractmethod
    def act(self, observation: Any, robot_state: RobotState | None = None) -> Any:
        """The action for this step, an element of the env's action space."""

    def info(self) -> dict[str, Any]:
        """Figures the policy wants in the episode record (e.g. the planner's current target)."""
        return {}


PolicyFactory = Callable[..., Policy]
#: name → factory(env, **options) -> Policy.
POLICIES: dict[str, PolicyFactory] = {}


def register_policy(name: str, factory: PolicyFactory) -> None:
    """Register (or replace) a policy factory under ``name``."""
    if not name or not isinstance(name, str):
        raise ValueError(f"policy name must be a non-empty string, got {name!r}")
    POLICIES[name] = factory


def available_policies() -> list[str]:
    """Names of all registered policies, after importing the provider modules."""
    for module in PROVIDERS:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:  # the provider exists but something it needs is missing
                raise
    return sorted(POLICIES)


def policy_interface(name: str, env_id: str, **options: Any) -> dict[str, Any]:
    """The env config a policy needs on top of a floor's (e.g. goal actions and the observation
    it was trained on): its factory's ``env_interface(env_id, **options)``, or nothing. A floor
    (map, sensors, cameras) is then evaluated with each policy in the interface it acts through,
    and starts stay paired by seed."""
    names = available_policies()
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; choose from {', '.join(names)}")
    interface = getattr(POLICIES[name], "env_interface", None)
    return dict(interface(env_id, **options)) if interface is not None else {}


def make_policy(name: str, env: gym.Env, **options: Any) -> Policy:
    """The policy ``name`` for ``env``; an unknown name is a ``ValueError`` listing the valid ones."""
    names = available_policies()
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; choose from {', '.join(names)}")
    return POLICIES[name](env, **options)


# ---------------------------------------------------------------------- commands → actions
class CommandEncoder:
    """(v, ω) → an action of the env's space.

    ``Box`` (continuous): v / linear_speed, ω / angular_speed, clipped to [−1, 1]. ``Discrete``:
    the table's (v, ω) in units of the two speeds; each step the action nearest to the wanted
    command plus the carried error is chosen among the allowed ones, and the difference is
    carried to the next step (error diffusion), so that e.g. a gentle left curve alternates
    "forward" and "forward-left". The carried error is bounded, so that a long stretch of an
    unreachable command cannot wind it up.
    """

    def __init__(
        self,
        action_space: spaces.Space,
        commands: Sequence[tuple[float, float]] | None,
        scale: tuple[float, float],
    ) -> None:
        self.space = action_space
        self.scale = np.asarray(scale, dtype=np.float64)
        if isinstance(action_space, spaces.Discrete):
            if commands is None or len(commands) != action_space.n:
                raise ValueError("a Discrete action space needs its (v, w) table")
            self.commands = np.asarray(commands, dtype=np.float64)
        elif isinstance(action_space, spaces.Box) and action_space.shape == (2,):
            self.commands = None
        else:
            raise ValueError(f"scripted agents drive Discrete or Box(2,) action spaces, not {action_space}")
        self._error = np.zeros(2)

    @property
    def discrete(self) -> bool:
        return self.commands is not None

    def reset(self) -> None:
        self._error[:] = 0.0

    def candidates(self) -> np.ndarray:
        """(K, 2) commands the encoder can emit (the discrete table; for a continuous space a
        fan of representative commands used when the wanted one is unsafe)."""
        if self.commands is not None:
            return self.commands
        v, w = self.scale
        return np.array([[v, 0.0], [v, 0.5 * w], [v, -0.5 * w], [0.5 * v, w], [0.5 * v, -w], [0.0, w], [0.0, -w]])

    def encode(self, v: float, w: float, allowed: np.ndarray | None = None, wanted_safe: bool = True) -> Any:
        """The action for the command (v, ω); ``allowed`` (K,) bool masks :meth:`candidates`, and
        ``wanted_safe`` says whether (v, ω) itself passed the safety check (continuous spaces:
        an unsafe command is replaced by the nearest allowed candidate)."""
        if self.commands is None:
            a = np.clip(np.array([v, w]) / self.scale, -1.0, 1.0)
            if not wanted_safe and allowed is not None:
                cands = self.candidates()[allowed] / self.scale
                a = cands[int(np.argmin(np.hypot(*(cands - a).T)))] if len(cands) else np.array([0.0, a[1]])
            return a.astype(np.float32)
        table = self.commands / self.scale
        want = np.array([v, w]) / self.scale + self._error
        d = np.hypot(*(table - want).T)
        if allowed is not None and allowed.any():
            d = np.where(allowed, d, np.inf)
        k = int(np.argmin(d))
        self._error = np.clip(want - table[k], -1.0, 1.0)
        if allowed is not None and not allowed[k]:
            self._error[:] = 0.0
        return k

    def command_of(self, action: Any) -> tuple[float, float]:
        """The (v, ω) an action stands for (for logging and tests)."""
        if self.commands is not None:
            v, w = self.commands[int(action)]
            return float(v), float(w)
        a = np.asarray(action, dtype=np.float64).reshape(2) * self.scale
        return float(a[0]), float(a[1])


def wrap(angle: float | np.ndarray) -> Any:
    """Angle(s) wrapped to (−π, π]."""
    return np.remainder(np.asarray(angle) + math.pi, 2.0 * math.pi) - math.pi
