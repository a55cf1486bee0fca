"""The robot's own state, as a policy may read it: the contract every scripted policy plans on.

It lives on the robot side because everything in it is the robot's: its belief, its map, its
calibrated camera models, its latest reports. Nothing of the simulator's truth is in it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters.mcl.camera_interface import CameraModel
from filters.mcl.config import MCLConfig
from filters.messages import LaserScan


@dataclass(frozen=True)
class RobotState:
    """What the robot itself knows at this step — for scripted policies that plan on the robot's
    own models (an environment's ``robot_state()`` returns it). Never the world's truth: no true
    pose, no true camera, no simulator object; everything here is computed from the robot's
    messages and its own models, so a policy that uses it could run on the real robot.

    ``particles`` (N, 3) and ``weights`` (N,) are read-only copies of the filter's belief;
    ``grid`` the map the robot knows; ``cameras`` its *calibrated* camera models
    (:class:`filters.mcl.camera_interface.CameraModel`, e.g. :class:`filters.cameras.CalibratedCamera`);
    ``filter_config`` its filter's settings (beam-model parameters, bins); ``scan`` the latest
    laser scan it received (None before the first); ``frames_now`` the cameras that reported a
    frame in this step and ``detections`` the marker pixel each camera's latest report gave (None:
    the latest frame did not see the marker; a camera without any report is absent);
    ``commands`` the (v, ω) of each discrete action (None for a continuous action space) and
    ``command_scale`` the (linear, angular) speeds a continuous action in [−1, 1] is scaled by;
    ``step_s`` the duration of one env step; ``robot_radius`` the robot's own size;
    ``places`` / ``paths`` the named places of the map and its named paths as (K, 2) waypoints
    (annotations the robot is given, e.g. the paper's A → B → C); ``task`` task-specific
    robot-side state (Calibrate: the camera being calibrated and the pair collector holding the
    robot's *estimated* positions and marker pixels — read it, do not change it).
    """

    time: float
    particles: NDArray[np.float64]
    weights: NDArray[np.float64]
    grid: Any
    cameras: Mapping[str, CameraModel]
    camera_ids: tuple[str, ...]
    filter_config: MCLConfig
    scan: LaserScan | None
    frames_now: frozenset[str]
    detections: Mapping[str, NDArray[np.float64] | None]
    commands: tuple[tuple[float, float], ...] | None
    command_scale: tuple[float, float]
    step_s: float
    robot_radius: float
    places: Mapping[str, tuple[float, float, float]]
    paths: Mapping[str, NDArray[np.float64]]
    task: Mapping[str, Any] = field(default_factory=dict)


def readonly_copy(a: NDArray[Any]) -> NDArray[Any]:
    """A copy of ``a`` that cannot be written: what a policy gets must not change the robot."""
    out = np.array(a, copy=True)
    out.flags.writeable = False
    return out

