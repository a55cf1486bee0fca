"""Action types (HighwayEnv's ``action.py`` pattern): chosen by ``config["action"]["type"]``,
each with ``space()`` and ``command(action) -> (v, ω)``.

* ``"discrete"`` (default): ``Discrete(n)`` over a list of (v, ω) pairs given as fractions of
  ``linear_speed`` and ``angular_speed`` — by default forward, forward-left, forward-right, turn
  left, turn right. A list is data (JSON), so a variant with "stop" or "reverse" is config only.
* ``"continuous"``: ``Box(-1, 1, (2,), float32)``, (v, ω) scaled by the same two speeds.

An action outside the space, or a NaN, is a ``ValueError`` naming it — never a silent clip: a
policy that emits garbage should fail loudly (SB3 clips its Box actions to the space itself).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from coopmcl_env.world.robot import RobotConfig

ACTION_TYPES = ("discrete", "continuous")


class DiscreteAction:
    """``Discrete(len(actions))``: action ``k`` drives ``actions[k]`` × (linear_speed, angular_speed)."""

    def __init__(self, config: Mapping[str, Any], robot: RobotConfig) -> None:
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
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
            if isinstance(value, numbers.Real) and math.isfinite(value) and float(value).is_integer():
                value = int(value)
            else:
                raise ValueError(f"action must be an integer in [0, {self.n}), got {action!r}")
        if not 0 <= int(value) < self.n:
            raise ValueError(f"action {int(value)} is outside the action space Discrete({self.n})")
        return self.commands[int(value)]


class ContinuousAction:
    """``Box(-1, 1, (2,), float32)``: (v, ω) = action × (linear_speed, angular_speed)."""

    def __init__(self, config: Mapping[str, Any], robot: RobotConfig) -> None:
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


def make_action(config: Mapping[str, Any], robot: RobotConfig) -> DiscreteAction | ContinuousAction:
    """The action type named by ``config["type"]``."""
    kind = config["type"]
    if kind == "discrete":
        return DiscreteAction(config, robot)
    if kind == "continuous":
        return ContinuousAction(config, robot)
    raise ValueError(f"config key 'action.type' must be one of {ACTION_TYPES}, got {kind!r}")
