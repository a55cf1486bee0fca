"""Action types (HighwayEnv's ``action.py`` pattern): chosen by ``config["action"]["type"]``,
each with ``space()`` and ``command(action) -> (v, ω)``.

* ``"discrete"`` (default): ``Discrete(n)`` over a list of (v, ω) pairs given as fractions of
  ``linear_speed`` and ``angular_speed`` — by default forward, forward-left, forward-right, turn
  left, turn right. A list is data (JSON), so a variant with "stop" or "reverse" is config only.
* ``"continuous"``: ``Box(-1, 1, (2,), float32)``, (v, ω) scaled by the same two speeds.

An action outside the space, or a NaN, is a ``ValueError`` naming it — never a silent clip: a
policy that emits garbage should fail loudly (SB3 clips its Box actions to the space itself).

A type is a subclass of :class:`ActionType` with a ``name`` (the ``action.type`` that selects
it) and its own ``default_config()``; defining the class registers it. An action drives the robot
for one env step through :meth:`ActionType.ticks`: the (v, ω) of each world tick of the step. A
command-level type holds one command for ``action_repeat`` ticks; a type whose action is a goal
may steer on the robot's own estimate and scans tick by tick, and end the step when it is done.
"""

from __future__ import annotations

import itertools
import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from coopmcl_env.world.robot import RobotConfig
from filters.registry import Registered, Registry
from filters.runtime import RobotRuntime

#: name → class of every defined :class:`ActionType` (filled as the classes are defined).
ACTION_TYPES = Registry("action type")


class ActionType(Registered, ABC):
    """An action encoding, chosen by ``config["action"]["type"] == name``.

    A subclass sets :attr:`name`, declares its keys of the ``action`` config section in
    :meth:`default_config` (a key two types share must have one default), and implements
    :meth:`space` and :meth:`command`; a type whose action spans more than a held command
    overrides :meth:`ticks`. Defining it registers it.
    """

    registry = ACTION_TYPES

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """The type's own keys of the ``action`` section, with their defaults."""
        return {"linear_speed": 0.3, "angular_speed": 0.8}

    def __init__(self, config: Mapping[str, Any], robot: RobotConfig) -> None:
        self.config = config

    @abstractmethod
    def space(self) -> spaces.Space:
        """The action space."""

    @abstractmethod
    def command(self, action: Any) -> tuple[float, float]:
        """The (v, ω) the action starts with; a ``ValueError`` for an action outside the space."""

    def ticks(self, action: Any, robot: RobotRuntime, repeat: int) -> Iterator[tuple[float, float]]:
        """The (v, ω) of each world tick of one env step (default: the command, held ``repeat``
        ticks). The action is checked now, before any tick: a refused action changes nothing."""
        return itertools.repeat(self.command(action), repeat)


class DiscreteAction(ActionType):
    """``Discrete(len(actions))``: action ``k`` drives ``actions[k]`` × (linear_speed, angular_speed)."""

    name = "discrete"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {
            **super().default_config(),
            "actions": [[1.0, 0.0], [1.0, 0.5], [1.0, -0.5], [0.0, 1.0], [0.0, -1.0]],
        }

    def __init__(self, config: Mapping[str, Any], robot: RobotConfig) -> None:
        super().__init__(config, robot)
        table = np.asarray(config["actions"], dtype=np.float64)
        if table.ndim != 2 or table.shape[1] != 2 or table.shape[0] < 1 or not np.all(np.isfinite(table)):
            raise ValueError(
                f"config key 'action.actions' must be a non-empty list of [v, w] pairs, got {config['actions']!r}"
            )
        if np.any(np.abs(table) > 1.0):
            raise ValueError(
                "config key 'action.actions': each [v, w] is a fraction of linear_speed and "
                f"angular_speed, in [-1, 1]; got {config['actions']!r}"
            )
        self.commands = [(float(v) * config["linear_speed"], float(w) * config["angular_speed"]) for v, w in table]
        self.n = len(self.commands)

    def space(self) -> spaces.Discrete:
        return spaces.Discrete(self.n)

    def command(self, action: Any) -> tuple[float, float]:
        value = action
        if isinstance(value, np.ndarray):
            if value.size != 1:
                raise ValueError(f"action must be one integer in [0, {self.n}), got an array of shape {value.shape}")
            value = value.reshape(()).item()
        if isinstance(value, (bool, np.bool_)):  # True is not action 1
            raise ValueError(f"action must be an integer in [0, {self.n}), got the boolean {action!r}")
        if not isinstance(value, numbers.Integral):
            if isinstance(value, numbers.Real) and math.isfinite(value) and float(value).is_integer():
                value = int(value)
            else:
                raise ValueError(f"action must be an integer in [0, {self.n}), got {action!r}")
        if not 0 <= int(value) < self.n:
            raise ValueError(f"action {int(value)} is outside the action space Discrete({self.n})")
        return self.commands[int(value)]


class ContinuousAction(ActionType):
    """``Box(-1, 1, (2,), float32)``: (v, ω) = action × (linear_speed, angular_speed)."""

    name = "continuous"

    def __init__(self, config: Mapping[str, Any], robot: RobotConfig) -> None:
        super().__init__(config, robot)
        self.scale = np.array([config["linear_speed"], config["angular_speed"]], dtype=np.float64)

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def command(self, action: Any) -> tuple[float, float]:
        try:
            a = np.asarray(action, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise ValueError(f"action must be two numbers (v, w) in [-1, 1], got {action!r}") from None
        if a.shape != (2,):
            raise ValueError(f"action must be two numbers (v, w) in [-1, 1], got shape {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or inf: {a.tolist()}")
        # float32 actions round-trip through float64: allow the representation error at the bounds.
        if np.any(np.abs(a) > 1.0 + 1e-6):
            raise ValueError(f"action {a.tolist()} is outside the action space Box(-1, 1, (2,))")
        v, w = np.clip(a, -1.0, 1.0) * self.scale
        return float(v), float(w)


def action_defaults() -> dict[str, Any]:
    """The ``action`` section's defaults: the default type and every type's own keys."""
    return ACTION_TYPES.section_defaults(DiscreteAction.name)


def make_action(config: Mapping[str, Any], robot: RobotConfig) -> ActionType:
    """The action type named by ``config["type"]``."""
    return ACTION_TYPES.lookup(config["type"], "config key 'action.type'")(config, robot)
