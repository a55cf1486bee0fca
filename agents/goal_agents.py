"""Scripted agents for goal actions (``action.type = "goal"``): a decision picks one of the env's
relative goals (:class:`coopmcl_env.envs.actions.RelativeGoalAction`), which the robot's own
controller then drives.

They serve as baselines at the learner's decision scale, and as experts whose demonstrations
warm-start a learned goal policy (``coopmcl train --expert path-follower-goals``).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.base import Policy, register_policy
from agents.scripted import NamedPathRoute, heaviest_cluster_pose
from filters.geometry import wrap_angle
from filters.navigation.planner import CostGrid
from filters.robot_state import RobotState


class GoalPathFollower(Policy):
    """The path follower (:class:`agents.scripted.PathFollower`) at the scale of goal actions:
    each decision takes the follower's route from the believed pose and chooses the driving goal
    whose heading offset is nearest the bearing of the route's point one goal length ahead (the
    turn in place when the route is shorter than the goal tolerance).

    The heading offset is physical: a goal turns the robot by it from its own heading and drives
    on odometry, so the bearing is taken in the believed pose's frame."""

    name: ClassVar[str] = "path-follower-goals"
    uses_robot_state: ClassVar[bool] = True

    def __init__(self, env: gym.Env, path: str | None = None) -> None:
        super().__init__()
        action_type = env.unwrapped.action_type
        if getattr(action_type, "name", None) != "goal":
            raise ValueError(f"policy {self.name!r} needs goal actions (config action.type = 'goal')")
        goals = np.asarray(action_type.goals, dtype=np.float64)
        self.drives = np.flatnonzero(goals[:, 1] > 0)
        turns = np.flatnonzero(goals[:, 1] == 0)
        if self.drives.size == 0:
            raise ValueError(f"policy {self.name!r}: the env's goal table has no goal that drives")
        self.headings = goals[self.drives, 0]
        self.reach = float(goals[self.drives, 1].max())
        self.tolerance = float(action_type.tolerance)
        self.turn = int(turns[0]) if turns.size else int(self.drives[0])
        state = env.unwrapped.robot_state()
        # The path follower's clearance, so that both plan the same routes.
        self.plan = NamedPathRoute(state, CostGrid(state.grid, radius=state.robot_radius + 0.08), path, self.name)

    @classmethod
    def env_interface(cls, env_id: str, **options: Any) -> dict[str, Any]:
        """Goal actions on any Localize floor."""
        return {"action": {"type": "goal"}}

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.plan.reset()

    def act(self, observation: Any, robot_state: RobotState | None = None) -> Any:
        if robot_state is None:
            raise ValueError(f"policy {self.name!r} plans on the robot's state: pass env.unwrapped.robot_state()")
        pose = heaviest_cluster_pose(robot_state)
        target = point_along(self.plan.route(pose), self.reach)
        offset = target - pose[:2]
        if float(np.hypot(*offset)) <= self.tolerance:
            return self.turn
        bearing = math.atan2(offset[1], offset[0]) - pose[2]
        return int(self.drives[np.argmin(np.abs(wrap_angle(self.headings - bearing)))])


def point_along(route: NDArray[np.float64], distance: float) -> NDArray[np.float64]:
    """The point ``distance`` metres along a polyline from its first point (its end if shorter)."""
    pts = np.asarray(route, dtype=np.float64)[:, :2]
    if len(pts) == 1:
        return pts[0]
    lengths = np.hypot(*np.diff(pts, axis=0).T)
    reached = np.concatenate([[0.0], np.cumsum(lengths)])
    if distance >= reached[-1]:
        return pts[-1]
    i = int(np.searchsorted(reached, distance, side="right")) - 1
    t = (distance - reached[i]) / max(lengths[i], 1e-12)
    return pts[i] + t * (pts[i + 1] - pts[i])


register_policy(GoalPathFollower.name, GoalPathFollower)
