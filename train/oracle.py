"""Privileged bounds: what knowing the truth is worth to active localization and calibration.

These policies read the simulator's truth (the true pose; the camera's true view), which no
agent may (``agents.base``'s rule), so they are not agents, skills or baselines. They answer one
question an evaluation table cannot: how much faster *could* a policy be if it always knew where
to go? Their times are the room a learned policy has to beat the scripted ones,
measured on the same seeds with the same filter and pair collector. The robot still has to
convince its particle filter, or collect its 200 pairs; only the driving is clairvoyant.

* ``oracle-nearest-view`` — drive the shortest way from the true pose into the nearest camera
  view (a camera's detection is the strongest evidence the office offers): the look-ahead planner
  with a single hypothesis, the truth.
* ``oracle-lookahead`` — the look-ahead planner's own plan (its hypotheses: the belief's modes and
  the laser's aliases), with the true pose added as a hypothesis, driven in the true frame, and
  each target scored by the entropy it leaves *when the truth is the true pose* instead of
  averaged over the hypotheses (:meth:`agents.scripted.LookAheadPlanner.outcome_weights`).
* ``oracle-zigzag`` (``CoopMCL-Calibrate-v0``) — the zig-zag calibration drive that knows where
  the camera sees the marker from the start: no approach, no search for the view's extent; its
  legs are planned on the true view (:meth:`agents.scripted.ZigZagPolicy.known_view`).
* ``oracle-coverage-goals`` (``CoopMCL-Calibrate-v0`` with goal actions) — each decision, the
  goal that covers the most floor of the true view that holds no pair yet per second of turning
  and driving; the way into the view when no goal reaches it. The expert a learned calibration
  policy is cloned from: it knows where to go, and the clone must learn it from its own pairs.

``coopmcl evaluate --policy lookahead,oracle-nearest-view,oracle-lookahead`` (or ``--policy
zigzag,oracle-zigzag --env CoopMCL-Calibrate-v0``) compares them; the table marks privileged rows.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from agents.base import Policy, register_policy, wrap
from agents.belief_modes import Hypotheses
from agents.goal_agents import point_along
from agents.scripted import LookAheadPlanner, ZigZagPolicy
from coopmcl_env.world.appearance import DEFAULT_ROBOT
from filters.geometry import wrap_angle
from filters.mcl.estimates import weighted_mean
from filters.navigation.planner import CostGrid
from filters.visibility import visible_floor_mask

if TYPE_CHECKING:
    import gymnasium as gym

    from filters.robot_state import RobotState

#: A hypothesis of the planner this close to the true pose (m, rad) is the truth itself.
_SAME_XY_M = 1.0
_SAME_HEADING = math.radians(45.0)
#: The least mass the truth gets among the planner's hypotheses when none of them is near it.
_MIN_TRUTH_MASS = 0.1


def simulator_of(env: gym.Env) -> Any:
    """The coopmcl env under ``env``, whose ``world`` and ``scenario`` hold the truth the bounds
    read; a TypeError for any other env."""
    base = env.unwrapped
    if not hasattr(getattr(base, "world", None), "true_pose") or not hasattr(base, "scenario"):
        raise TypeError(f"an oracle policy needs a coopmcl env (one with a simulated world), got {type(base).__name__}")
    return base


class _Clairvoyant(LookAheadPlanner):
    """The look-ahead planner driving in the true frame: its plan's paths start at the true pose."""

    privileged = True

    def __init__(self, env: gym.Env, **options: Any) -> None:
        super().__init__(env, **options)
        self._world = simulator_of(env).world

    def true_pose(self) -> NDArray[np.float64]:
        """The simulator's true pose (the one privileged read)."""
        return np.array(self._world.true_pose, dtype=np.float64)

    def believed_pose(self, state: RobotState) -> NDArray[np.float64]:
        return self.true_pose()


class OracleNearestView(_Clairvoyant):
    """Knows its true pose; drives the shortest way into the nearest camera view."""

    name = "oracle-nearest-view"

    def hypotheses(self, state: RobotState) -> Hypotheses:
        return Hypotheses(self.true_pose()[None, :], np.ones(1), np.full(len(state.weights), -1, dtype=np.int64))


class OracleLookAhead(_Clairvoyant):
    """The look-ahead planner that knows which of its hypotheses is true."""

    name = "oracle-lookahead"

    def hypotheses(self, state: RobotState) -> Hypotheses:
        """The truth first, with the mass of the planner's hypotheses it covers (at least
        ``_MIN_TRUTH_MASS``), then the planner's other hypotheses: the ones the filter must
        still rule out."""
        hyp = super().hypotheses(state)
        truth = self.true_pose()
        same = np.hypot(*(hyp.poses[:, :2] - truth[:2]).T) <= _SAME_XY_M
        same &= np.abs(wrap(hyp.poses[:, 2] - truth[2])) <= _SAME_HEADING
        others = np.flatnonzero(~same)[: self.modes - 1]
        total = float(hyp.mass.sum()) if hyp.mass.size else 1.0
        truth_mass = max(float(hyp.mass[same].sum()) / total if total > 0 else 0.0, _MIN_TRUTH_MASS)
        rest = hyp.mass[others] / total if total > 0 else np.zeros(others.size)
        if rest.sum() > 0:
            rest = rest * (1.0 - truth_mass) / rest.sum()
        return Hypotheses(np.vstack([truth[None, :], hyp.poses[others]]), np.r_[truth_mass, rest], hyp.labels)

    def outcome_weights(self, mass: NDArray[np.float64]) -> NDArray[np.float64]:
        truth = np.zeros_like(mass)
        truth[0] = 1.0
        return truth


class OracleZigZag(ZigZagPolicy):
    """The zig-zag calibration drive, told where the camera being calibrated sees the marker."""

    name = "oracle-zigzag"
    privileged = True

    def __init__(self, env: gym.Env, **options: Any) -> None:
        super().__init__(env, **options)
        self._scenario = simulator_of(env).scenario

    def known_view(self, state: RobotState) -> NDArray[np.bool_] | None:
        camera = self._scenario.camera(state.task["camera"])
        return visible_floor_mask(camera, state.grid, float(DEFAULT_ROBOT.marker_height))


class OracleCoverageGoals(Policy):
    """Calibration through goal actions, told where the camera being calibrated sees the marker.

    Each decision scores every driving goal of the env's table by the floor along its straight
    segment (from the estimate, clear of the robot's map) that lies in the camera's true view:
    floor with no kept pair within :attr:`FRESH_M` counts fully, floor already holding pairs
    :attr:`COVERED_WEIGHT` (more pairs there still count, but spread pairs calibrate better),
    divided by the goal's time (its turn at ``angular_speed``, its drive at ``linear_speed``). The
    best goal is driven when it reaches at least :attr:`MIN_VALUE_M` of view; otherwise the goal
    nearest the bearing of the shortest route (on the robot's map) into the nearest fresh floor of
    the view, as ``path-follower-goals`` follows its route. A goal is left out when its first
    :attr:`PROBE_M` pass within the robot's radius of a return of the latest scan (a person, a
    chair the map lacks: the shield would stop it), or when it repeats a bearing that just got the
    robot less than :attr:`STUCK_M` from about here."""

    name = "oracle-coverage-goals"
    privileged = True
    uses_robot_state = True
    #: A floor point this far from every kept pair holds none yet (m).
    FRESH_M = 0.3
    #: The worth of in-view floor that already holds pairs, relative to fresh floor.
    COVERED_WEIGHT = 0.25
    #: A goal whose segment scores less view than this (m) is not worth driving: route instead.
    MIN_VALUE_M = 0.2
    #: Sampling step along a goal's segment (m).
    STEP_M = 0.05
    #: A goal whose first metres pass this close to a return of the latest scan is in the way
    #: (a person, furniture the map lacks): the shield would stop it.
    PROBE_M = 0.7
    #: A drive that got the robot less far than this (m) was blocked: not tried again at once.
    STUCK_M = 0.1

    def __init__(self, env: gym.Env, **options: Any) -> None:
        super().__init__()
        base = simulator_of(env)
        action_type = base.action_type
        if getattr(action_type, "name", None) != "goal":
            raise ValueError(f"policy {self.name!r} needs goal actions (config action.type = 'goal')")
        state = base.robot_state()
        if state.task.get("collector") is None:
            raise ValueError(f"policy {self.name!r} calibrates a camera: use CoopMCL-Calibrate-v0")
        self._scenario = base.scenario
        goals = np.asarray(action_type.goals, dtype=np.float64)
        self.drives = np.flatnonzero(goals[:, 1] > 0)
        turns = np.flatnonzero(goals[:, 1] == 0)
        self.turn = int(turns[0]) if turns.size else int(self.drives[0])
        self.headings = goals[self.drives, 0]
        self.lengths = goals[self.drives, 1]
        self.reach = float(self.lengths.max())
        self.tolerance = float(action_type.tolerance)
        self.seconds = np.abs(wrap_angle(self.headings)) / action_type.turn_rate + self.lengths / action_type.speed
        self.grid = state.grid
        self.costs = CostGrid(state.grid, radius=action_type.clearance)
        self.clearance = float(action_type.clearance)
        # (goal, sample) offsets along each segment, in the robot's frame before its heading
        n = math.ceil(self.reach / self.STEP_M)
        s = (np.arange(1, n + 1) * self.STEP_M)[None, :]
        self._along = np.minimum(s, self.lengths[:, None])
        self.shield = action_type.shield
        self.margin = float(state.robot_radius) + 0.05
        probe = np.arange(1, math.ceil(self.PROBE_M / self.STEP_M) + 1) * self.STEP_M
        # (goal, sample, 2): the first metres of each driving goal in the robot's frame
        self._probe = np.minimum(probe[None, :], self.lengths[:, None])[..., None] * np.stack(
            [np.cos(self.headings), np.sin(self.headings)], axis=-1
        )[:, None, :]
        self._views: dict[str, NDArray[np.bool_]] = {}
        self.reset()

    @classmethod
    def env_interface(cls, env_id: str, **options: Any) -> dict[str, Any]:
        """Goal actions."""
        return {"action": {"type": "goal"}}

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._last: tuple[NDArray[np.float64], float] | None = None  # the last drive: start, map bearing
        self._stuck: list[tuple[NDArray[np.float64], float]] = []

    def _free(self, pose: NDArray[np.float64], state: RobotState) -> NDArray[np.bool_]:
        """(goals,) whether each driving goal's first metres are clear of the latest scan and of
        the bearings that just got stuck from about here."""
        free = np.ones(len(self.drives), dtype=bool)
        points = self.shield.points(state.scan)
        if len(points):
            gap = np.hypot(self._probe[:, :, None, 0] - points[None, None, :, 0],
                           self._probe[:, :, None, 1] - points[None, None, :, 1])
            free &= ~np.any(gap < self.margin, axis=(1, 2))
        for where, bearing in self._stuck:
            if float(np.hypot(*(pose[:2] - where))) < 0.5:
                free &= np.abs(wrap_angle(pose[2] + self.headings - bearing)) > math.radians(30.0)
        return free

    def _remember(self, pose: NDArray[np.float64], action: int) -> int:
        """Note the drive chosen (its start and map bearing), to tell next time whether it got stuck."""
        k = np.flatnonzero(self.drives == action)
        self._last = (pose[:2].copy(), float(pose[2] + self.headings[k[0]])) if k.size else None
        return action

    def view(self, camera_id: str) -> NDArray[np.bool_]:
        """The camera's true view on the map (the one privileged read), per camera once."""
        if camera_id not in self._views:
            camera = self._scenario.camera(camera_id)
            self._views[camera_id] = visible_floor_mask(camera, self.grid, float(DEFAULT_ROBOT.marker_height))
        return self._views[camera_id]

    def _worth(
        self, points: NDArray[np.float64], view: NDArray[np.bool_], pairs: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Per point (…, 2): 1 on fresh floor of the view, COVERED_WEIGHT on covered floor of it, else 0."""
        flat = points.reshape(-1, 2)
        rc = self.grid.world_to_cell(flat)
        rows, cols = view.shape
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
        seen = np.zeros(len(flat), dtype=bool)
        seen[inside] = view[rc[inside, 0], rc[inside, 1]]
        fresh = np.ones(len(flat), dtype=bool)
        if len(pairs):
            gaps = np.hypot(flat[:, None, 0] - pairs[None, :, 0], flat[:, None, 1] - pairs[None, :, 1])
            nearest = gaps.min(axis=1)
            fresh = nearest > self.FRESH_M
        worth = np.where(seen, np.where(fresh, 1.0, self.COVERED_WEIGHT), 0.0)
        return worth.reshape(points.shape[:-1])

    def act(self, observation: Any, robot_state: RobotState | None = None) -> Any:
        if robot_state is None:
            raise ValueError(f"policy {self.name!r} plans on the robot's state: pass env.unwrapped.robot_state()")
        pose = weighted_mean(robot_state.particles, robot_state.weights)
        if self._last is not None and float(np.hypot(*(pose[:2] - self._last[0]))) < self.STUCK_M:
            self._stuck = [*self._stuck[-3:], self._last]
        free = self._free(pose, robot_state)
        view = self.view(robot_state.task["camera"])
        collector = robot_state.task["collector"]
        pairs = np.asarray(collector.world, dtype=np.float64).reshape(-1, 2)
        bearing = pose[2] + self.headings[:, None]  # the table's offsets, in radians
        points = pose[None, None, :2] + self._along[..., None] * np.stack([np.cos(bearing), np.sin(bearing)], axis=-1)
        ahead = self._along > self.clearance  # as the driver's own check: a robot at a wall may leave it
        blocked = ~self.costs.passable[self.costs.cell_of(points.reshape(-1, 2))].reshape(points.shape[:2])
        free &= ~np.any(blocked & ahead, axis=1)
        value = np.where(free, self._worth(points, view, pairs).sum(axis=1) * self.STEP_M, 0.0)
        if value.max() >= self.MIN_VALUE_M:
            return self._remember(pose, int(self.drives[np.argmax(value / self.seconds)]))
        return self._remember(pose, self._toward_view(pose, view, pairs, free))

    def _toward_view(
        self, pose: NDArray[np.float64], view: NDArray[np.bool_], pairs: NDArray[np.float64], free: NDArray[np.bool_]
    ) -> int:
        """The goal along the shortest route into the view's nearest fresh floor (any of the view
        when none is fresh); the turn in place when nothing of the view is reachable."""
        paths = self.costs.dijkstra(pose[:2])
        cells = np.flatnonzero(self.costs.passable & np.isfinite(paths.dist))
        worth = self._worth(self.costs.centres_flat[cells], view, pairs)
        for wanted in (worth == 1.0, worth > 0.0):
            if wanted.any():
                target = cells[wanted][np.argmin(paths.dist[cells[wanted]])]
                goal = point_along(np.vstack([pose[None, :2], paths.path_to(int(target))]), self.reach)
                offset = goal - pose[:2]
                if float(np.hypot(*offset)) <= self.tolerance:
                    break
                if not free.any():
                    break
                bearing = math.atan2(offset[1], offset[0]) - pose[2]
                miss = np.where(free, np.abs(wrap_angle(self.headings - bearing)), np.inf)
                return int(self.drives[np.argmin(miss)])
        return self.turn


register_policy(OracleNearestView.name, OracleNearestView)
register_policy(OracleLookAhead.name, OracleLookAhead)
register_policy(OracleZigZag.name, OracleZigZag)
register_policy(OracleCoverageGoals.name, OracleCoverageGoals)
