"""Action types (HighwayEnv's ``action.py`` pattern): chosen by ``config["action"]["type"]``,
each with ``space()`` and the ticks one action drives.

* ``"discrete"`` (default): ``Discrete(n)`` over a list of (v, ω) pairs given as fractions of
  ``linear_speed`` and ``angular_speed`` — by default forward, forward-left, forward-right, turn
  left, turn right. A list is data (JSON), so a variant with "stop" or "reverse" is config only.
* ``"continuous"``: ``Box(-1, 1, (2,), float32)``, (v, ω) scaled by the same two speeds.
* Either command type with ``shield: true`` drives each tick's command through the robot's laser
  shield on its latest scans (:class:`CommandAction`), as the goal type always does: the policy
  chooses where to go, the robot's safety layer keeps it off what the scan shows.
* ``"goal"``: ``Discrete(len(goals))`` over goals relative to the robot's estimated pose — a
  (heading offset, distance) to drive to, or a turn in place — each driven by the robot's own
  controller until it is reached, blocked or timed out (:class:`RelativeGoalAction`).

An action outside the space, or a NaN, is a ``ValueError`` naming it — never a silent clip: a
policy that emits garbage should fail loudly (SB3 clips its Box actions to the space itself).

A type is a subclass of :class:`ActionType` with a ``name`` (the ``action.type`` that selects
it) and its own ``default_config()``; defining the class registers it. An action drives the robot
for one env step through :meth:`ActionType.ticks`: the (v, ω) of each world tick of the step. A
command-level type holds one command for ``action_repeat`` ticks; a type whose action is a goal
steers on the robot's own estimate and scans tick by tick, and ends the step when it is done or
when the env says the episode would end at that tick.
"""

from __future__ import annotations

import itertools
import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from coopmcl_env.world.robot import RobotConfig
from filters.geometry import compose, relative
from filters.navigation.goal import GoalDriver
from filters.navigation.shield import LaserShield, ShieldedCommands
from filters.registry import Registered, Registry
from filters.runtime import RobotRuntime

#: name → class of every defined :class:`ActionType` (filled as the classes are defined).
ACTION_TYPES = Registry("action type")
#: The (v, ω) of each world tick of one env step, as an action drives it.
Ticks = Iterator[tuple[float, float]]
#: The env's question, asked between ticks, whether the episode would end at this tick.
EpisodeOver = Callable[[], bool]


class ActionType(Registered, ABC):
    """An action encoding, chosen by ``config["action"]["type"] == name``.

    A subclass sets :attr:`name`, declares its keys of the ``action`` config section in
    :meth:`default_config` (a key two types share must have one default), and implements
    :meth:`space` and either :meth:`command` (a command held for the step) or, for an action
    that spans more than a held command, :meth:`check` and :meth:`ticks`. Defining it registers
    it.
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

    def command(self, action: Any) -> tuple[float, float]:
        """The (v, ω) the action holds; a ``ValueError`` for an action outside the space."""
        raise TypeError(f"action type {self.name!r} has no single command: its actions are driven by ticks()")

    def check(self, action: Any) -> None:
        """Refuse an action outside the space (``ValueError`` naming it), driving nothing."""
        self.command(action)

    def ticks(self, action: Any, robot: RobotRuntime, repeat: int, episode_over: EpisodeOver | None = None) -> Ticks:
        """The (v, ω) of each world tick of one env step (default: the command, held ``repeat``
        ticks). The action is checked now, before any tick: a refused action changes nothing.
        ``episode_over`` is the env's question, asked between ticks, whether the episode would
        end at this tick; a type whose step lasts as long as its action needs stops there."""
        return itertools.repeat(self.command(action), repeat)

    def step_info(self) -> dict[str, Any]:
        """What the type adds to the info of the step it just drove (default: nothing)."""
        return {}


def _discrete_index(action: Any, n: int) -> int:
    """``action`` as an index of ``Discrete(n)``; a ``ValueError`` naming it otherwise."""
    value = action
    if isinstance(value, np.ndarray):
        if value.size != 1:
            raise ValueError(f"action must be one integer in [0, {n}), got an array of shape {value.shape}")
        value = value.reshape(()).item()
    if isinstance(value, (bool, np.bool_)):  # True is not action 1
        raise ValueError(f"action must be an integer in [0, {n}), got the boolean {action!r}")
    if not isinstance(value, numbers.Integral):
        if isinstance(value, numbers.Real) and math.isfinite(value) and float(value).is_integer():
            value = int(value)
        else:
            raise ValueError(f"action must be an integer in [0, {n}), got {action!r}")
    if not 0 <= int(value) < n:
        raise ValueError(f"action {int(value)} is outside the action space Discrete({n})")
    return int(value)


class CommandAction(ActionType):
    """A type whose action is one (v, ω) command held for ``action_repeat`` ticks.

    With ``shield`` on, each tick's command passes the laser shield on the robot's latest scans
    (:meth:`ShieldedCommands.guard`): as it is when safe, else the same arc slower, else its turn
    alone in place. A policy then need not learn to stop at a wall the scan already shows, which
    a real robot's safety layer would not let it hit either; the observation's last command is
    the one driven. Off (the default), the command is driven as given.
    """

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {**super().default_config(), "shield": False}

    def __init__(self, config: Mapping[str, Any], robot: RobotConfig) -> None:
        super().__init__(config, robot)
        if not isinstance(config["shield"], (bool, np.bool_)):
            raise ValueError(f"config key 'action.shield' must be true or false, got {config['shield']!r}")
        self.guard = ShieldedCommands(LaserShield(radius=robot.radius)) if config["shield"] else None

    def ticks(self, action: Any, robot: RobotRuntime, repeat: int, episode_over: EpisodeOver | None = None) -> Ticks:
        command = self.command(action)  # checked before any tick
        if self.guard is None:
            return itertools.repeat(command, repeat)
        guard = self.guard
        return (guard.guard(command, robot.recent_scans) for _ in range(repeat))


class DiscreteAction(CommandAction):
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
        return self.commands[_discrete_index(action, self.n)]


class ContinuousAction(CommandAction):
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


#: How a goal ended (``info["goal_outcome"]``): at the goal; the shield refused forward motion for
#: ``goal_blocked_ticks`` ticks; after ``goal_timeout_s``; cut short because the episode ended.
GOAL_OUTCOMES = ("reached", "blocked", "timeout", "episode_end")
#: The poses a goal is steered from: the step's start estimate carried forward with the odometry,
#: or the filter's estimate at every tick.
GOAL_TRACKING = ("odometry", "estimate")


#: The default goal table's headings (degrees, counter-clockwise from the robot's heading).
DEFAULT_GOAL_HEADINGS_DEG: tuple[float, ...] = tuple(22.5 * k if k <= 8 else 22.5 * (k - 16) for k in range(16))


class RelativeGoalAction(ActionType):
    """``Discrete(len(goals))``: action ``k`` drives to ``goals[k]`` = [heading offset (degrees),
    distance (m)] relative to the robot's estimated pose at the step's start, or, with distance
    0, turns in place by the heading offset (360: a full circle, counter-clockwise).

    The goal is fixed in the map frame from the filter's weighted mean when the step starts
    (never the truth) and driven by the robot's own controller (:class:`GoalDriver`: pure
    pursuit on the straight segment, or on a route planned on the robot's map when the segment
    crosses a wall there; every command through the laser shield on the latest scans) at up to
    ``linear_speed`` and ``angular_speed``. It steers from the start estimate carried forward
    with the odometry (``goal_tracking = "odometry"``: the drive keeps its meaning while the
    belief is still spread over several places) or from the filter's estimate at each tick
    (``"estimate"``). A turn in place is timed: ``|offset| / angular_speed`` seconds.

    The step ends when the goal is reached (within ``goal_tolerance`` m), when the shield has
    refused forward motion for ``goal_blocked_ticks`` ticks, after ``goal_timeout_s``, or at the
    tick the episode ends (the env's ``episode_over``); a step lasts at least one tick, and
    ``action_repeat`` does not apply. :meth:`step_info` reports ``goal_outcome`` (one of
    :data:`GOAL_OUTCOMES`; "reached" wins over an episode end at the same tick) and
    ``goal_ticks``.
    """

    name = "goal"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {
            **super().default_config(),
            # Sixteen headings 22.5 degrees apart, 1 m each, and a full turn in place: the path
            # follower driven through this table keeps up with its own command-level drive, where
            # eight headings of 1.5 m fall behind it (docs/learning.md).
            "goals": [[float(h), 1.0] for h in DEFAULT_GOAL_HEADINGS_DEG] + [[360.0, 0.0]],
            "goal_tolerance": 0.15,
            "goal_timeout_s": 10.0,
            "goal_blocked_ticks": 10,
            "goal_tracking": "odometry",
        }

    def __init__(self, config: Mapping[str, Any], robot: RobotConfig) -> None:
        super().__init__(config, robot)
        tolerance = config["goal_tolerance"]
        for key in ("goal_tolerance", "goal_timeout_s"):
            if not (math.isfinite(config[key]) and config[key] > 0):
                raise ValueError(f"config key 'action.{key}' must be > 0, got {config[key]!r}")
        blocked = config["goal_blocked_ticks"]
        if isinstance(blocked, bool) or not isinstance(blocked, numbers.Integral) or blocked < 1:
            raise ValueError(f"config key 'action.goal_blocked_ticks' must be an integer >= 1, got {blocked!r}")
        if config["goal_tracking"] not in GOAL_TRACKING:
            raise ValueError(
                f"config key 'action.goal_tracking' must be one of {GOAL_TRACKING}, got {config['goal_tracking']!r}"
            )
        try:
            table = np.asarray(config["goals"], dtype=np.float64)
        except (TypeError, ValueError):
            table = np.zeros((0, 0))
        if table.ndim != 2 or table.shape[1] != 2 or table.shape[0] < 1 or not np.all(np.isfinite(table)):
            raise ValueError(
                "config key 'action.goals' must be a non-empty list of [heading offset (deg), distance (m)] "
                f"pairs, got {config['goals']!r}"
            )
        for k, (heading, distance) in enumerate(table.tolist()):
            if distance < 0 or (distance == 0 and heading == 0) or 0 < distance <= tolerance:
                raise ValueError(
                    f"config key 'action.goals': goal {k} {[heading, distance]} must drive further than "
                    f"goal_tolerance ({tolerance} m), or turn in place (distance 0, a heading offset other than 0)"
                )
        self.goals = [(math.radians(heading), distance) for heading, distance in table.tolist()]
        self.n = len(self.goals)
        self.dt = float(robot.dt)
        self.speed = float(config["linear_speed"])
        self.turn_rate = float(config["angular_speed"])
        self.tolerance = float(tolerance)
        self.max_ticks = max(1, math.ceil(config["goal_timeout_s"] / self.dt - 1e-9))
        self.blocked_ticks = int(blocked)
        self.tracking = str(config["goal_tracking"])
        self.shield = LaserShield(radius=robot.radius)
        #: Cells closer to a wall than this are impassable to the planner (as the scripted agents').
        self.clearance = float(robot.radius) + 0.08
        self._driver: GoalDriver | None = None
        self._driver_map: Any = None
        self.last_outcome: str | None = None
        self.last_ticks = 0

    def space(self) -> spaces.Discrete:
        return spaces.Discrete(self.n)

    def check(self, action: Any) -> None:
        _discrete_index(action, self.n)

    def ticks(self, action: Any, robot: RobotRuntime, repeat: int, episode_over: EpisodeOver | None = None) -> Ticks:
        heading, distance = self.goals[_discrete_index(action, self.n)]
        over = _never if episode_over is None else episode_over
        self.last_outcome, self.last_ticks = None, 0
        if distance == 0.0:
            return self._turn(heading, over)
        start = np.array(robot.filter.estimate().mean, dtype=np.float64)
        bearing = start[2] + heading
        goal = start[:2] + distance * np.array([math.cos(bearing), math.sin(bearing)])
        driver = self._driver_on(robot)
        driver.start(start, goal)
        return self._drive(driver, start, robot, over)

    def step_info(self) -> dict[str, Any]:
        return {"goal_outcome": self.last_outcome, "goal_ticks": self.last_ticks}

    def _driver_on(self, robot: RobotRuntime) -> GoalDriver:
        """The controller on the robot's map (built once per map)."""
        grid = robot.filter.grid
        if self._driver is None or self._driver_map is not grid:
            self._driver = GoalDriver(grid, self.shield, self.clearance, self.speed, self.turn_rate, self.tolerance)
            self._driver_map = grid
        return self._driver

    def _outcome(self, ticks: int, reached: bool, blocked: bool, episode_over: EpisodeOver) -> str | None:
        """How the goal ends after ``ticks`` ticks (None: it goes on); the env is asked last but
        one, so that a goal reached at the episode's last tick counts as reached."""
        if reached:
            return "reached"
        if episode_over():
            return "episode_end"
        if blocked:
            return "blocked"
        if ticks >= self.max_ticks:
            return "timeout"
        return None

    def _turn(self, angle: float, episode_over: EpisodeOver) -> Ticks:
        """Turn in place by ``angle`` (rad): whole ticks at up to ``angular_speed``."""
        n = max(1, math.ceil(abs(angle) / (self.turn_rate * self.dt) - 1e-9))
        w = angle / (n * self.dt)
        ticks = 0
        while True:
            if ticks:
                outcome = self._outcome(ticks, ticks >= n, False, episode_over)
                if outcome is not None:
                    self.last_outcome, self.last_ticks = outcome, ticks
                    return
            yield 0.0, w
            ticks += 1

    def _drive(self, driver: GoalDriver, start: np.ndarray, robot: RobotRuntime, episode_over: EpisodeOver) -> Ticks:
        """Steer ``driver`` tick by tick from the tracked pose (see the class docstring)."""
        odometry_start = None if robot.last_odometry is None else robot.last_odometry.pose
        ticks = 0
        while True:
            if self.tracking == "estimate":
                pose = robot.filter.estimate().mean
            elif robot.last_odometry is None:
                pose = start
            else:
                if odometry_start is None:  # the episode's first step: its odometry starts here
                    odometry_start = robot.last_odometry.pose_before
                pose = compose(start, relative(odometry_start, robot.last_odometry.pose))
            if ticks:
                blocked = driver.refused >= self.blocked_ticks
                outcome = self._outcome(ticks, driver.reached(pose), blocked, episode_over)
                if outcome is not None:
                    self.last_outcome, self.last_ticks = outcome, ticks
                    return
            yield driver.command(pose, robot.recent_scans)
            ticks += 1


def _never() -> bool:
    return False


def action_defaults() -> dict[str, Any]:
    """The ``action`` section's defaults: the default type and every type's own keys."""
    return ACTION_TYPES.section_defaults(DiscreteAction.name)


def make_action(config: Mapping[str, Any], robot: RobotConfig) -> ActionType:
    """The action type named by ``config["type"]``."""
    return ACTION_TYPES.lookup(config["type"], "config key 'action.type'")(config, robot)
