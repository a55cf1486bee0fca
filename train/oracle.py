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

``coopmcl evaluate --policy lookahead,oracle-nearest-view,oracle-lookahead`` (or ``--policy
zigzag,oracle-zigzag --env CoopMCL-Calibrate-v0``) compares them; the table marks privileged rows.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from agents.base import register_policy, wrap
from agents.belief_modes import Hypotheses
from agents.scripted import LookAheadPlanner, ZigZagPolicy
from coopmcl_env.world.appearance import DEFAULT_ROBOT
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


register_policy(OracleNearestView.name, OracleNearestView)
register_policy(OracleLookAhead.name, OracleLookAhead)
register_policy(OracleZigZag.name, OracleZigZag)
