"""Observation types (HighwayEnv's ``observation.py`` pattern): chosen by
``config["observation"]["type"]`` through :func:`make_observation`, each with ``space()`` and
``observe()``.

``"belief"`` (default) — a flat ``Dict`` of fixed-shape boxes that SB3's ``MultiInputPolicy``
takes as it is (no nesting; one image key, so one CNN):

========== ============================ ======= =================================================
key        shape                        dtype   content
========== ============================ ======= =================================================
raster     (K + 2, S, S)                uint8   channels 0..K-1: belief mass per heading sector
                                                k (θ ∈ [−π + 2πk/K, −π + 2π(k+1)/K)), scaled
                                                255·sqrt(m / max m) so that weak hypotheses stay
                                                visible; channel K: the map (255 = blocked or
                                                unknown, fraction per cell); channel K+1: the
                                                floor the cameras see *as the robot's calibrated
                                                models say* (fraction per cell). Channels-first,
                                                S = ``raster_size`` (default 64 ≥ 36, so SB3's
                                                NatureCNN applies); a square window centred on
                                                the map, row 0 at the map's lowest y.
summary    (14,)                        float32 see :data:`SUMMARY_FIELDS`
laser      (B,)                         float32 the latest scan, B beams evenly subsampled,
                                                range / range_max in [0, 1]
cameras    (4 · max_cameras,)           float32 per camera slot: [the robot has its model, a
                                                frame was processed this step, the latest frame
                                                saw the marker, exp(−(t − t_last_seen) / 5 s)]
task       (T,)                         float32 only for tasks that have one (Calibrate)
========== ============================ ======= =================================================

``"vector"`` — ``summary``, ``laser``, ``cameras`` and ``task`` concatenated into one
``Box`` (for MLP policies and scripted agents that do not need the raster).

Every value is clipped into its declared bounds, which are finite (Gymnasium's checker warns on
infinite ones). Alternative views — e.g. a robot-centred crop — are wrappers
(:mod:`coopmcl_env.wrappers`).

A type is a subclass of :class:`ObservationType` with a ``name`` (the ``observation.type`` that
selects it) and its own ``default_config()``; defining the class registers it. It is built once
from the env's fixed facts (:class:`ObservationContext`) and, each step, encodes one
:class:`BeliefSnapshot` — it reads nothing else of the env.
"""

from __future__ import annotations

import math
import threading
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from filters.maps import OccupancyGrid
from filters.mcl.camera_interface import CameraModel
from filters.mcl.estimates import belief_raster, belief_raster_uint8
from filters.messages import LaserScan
from filters.registry import Registered, Registry

#: The summary vector, index by index: (name, low, high).
SUMMARY_FIELDS: tuple[tuple[str, float, float], ...] = (
    ("x: estimated x, 0..1 across the raster window", 0.0, 1.0),
    ("y: estimated y, 0..1 across the raster window", 0.0, 1.0),
    ("cos θ of the estimated heading", -1.0, 1.0),
    ("sin θ of the estimated heading", -1.0, 1.0),
    ("σx / window side", 0.0, 1.0),
    ("σy / window side", 0.0, 1.0),
    ("ρxy, the x-y correlation", -1.0, 1.0),
    ("σθ / π", 0.0, 1.0),
    ("entropy, 0 at one histogram bin, 1 at uniform over the free space", 0.0, 1.0),
    ("effective sample size / N", 0.0, 1.0),
    ("elapsed time / time limit", 0.0, 1.0),
    ("collided in the last step (0/1)", 0.0, 1.0),
    ("last linear command / linear_speed", -1.0, 1.0),
    ("last angular command / angular_speed", -1.0, 1.0),
)
CAMERA_FIELDS = 4
RECENCY_S = 5.0

_LOCK = threading.Lock()
_STATIC: dict[tuple[Any, ...], tuple[NDArray[np.uint8], Any]] = {}


def raster_window(grid: Any) -> tuple[tuple[float, float], float]:
    """(origin, side): the square window (m) centred on the map that the raster covers."""
    side = max(grid.width_m, grid.height_m)
    ox = grid.origin[0] - 0.5 * (side - grid.width_m)
    oy = grid.origin[1] - 0.5 * (side - grid.height_m)
    return (float(ox), float(oy)), float(side)


@dataclass(frozen=True)
class ObservationContext:
    """What an observation type is built from: the env's facts that do not change in an episode.

    ``scenario_key`` identifies the map and scenario (for process-wide caches); ``cameras`` are
    the robot's calibrated models of ``camera_ids`` (all the world's cameras, in slot order);
    ``task_size`` the length of the task's own vector (0: none); ``entropy_min`` /
    ``entropy_max`` the entropy of one histogram bin and of the uniform belief.
    """

    grid: OccupancyGrid
    scenario_key: tuple
    cameras: Mapping[str, CameraModel]
    camera_ids: tuple[str, ...]
    max_cameras: int
    task_size: int
    time_limit: float
    linear_speed: float
    angular_speed: float
    entropy_min: float
    entropy_max: float


@dataclass(slots=True)
class BeliefSnapshot:
    """The robot's belief and reports at one step: everything an observation encodes.

    The env refreshes its one snapshot once per step. ``poses`` (N, 3) and ``weights`` (N,) are
    the filter's particles; ``mean`` / ``cov`` / ``entropy`` / ``ess`` their estimates;
    ``command`` the last (v, ω); ``frame_now`` / ``detected`` / ``last_positive`` per camera
    slot (:class:`filters.runtime.RobotRuntime`); ``task`` the task's vector; ``view`` a task's
    replacement for the raster's camera-view channel (None: keep the static one).
    """

    poses: NDArray[np.float64]
    weights: NDArray[np.float64]
    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    entropy: float
    ess: float
    n_particles: int
    time: float
    collided: bool
    command: tuple[float, float]
    scan: LaserScan | None
    frame_now: NDArray[np.bool_]
    detected: NDArray[np.bool_]
    last_positive: NDArray[np.float64]
    task: NDArray[np.float32]
    view: NDArray[np.uint8] | None


def static_channels(context: ObservationContext, size: int) -> NDArray[np.uint8]:
    """(2, S, S) uint8: the map and the robot-known camera views, cached per process (read-only)."""
    models = context.cameras
    key = (context.scenario_key, int(size), tuple(models), tuple(id(m) for m in models.values()))
    with _LOCK:
        hit = _STATIC.get(key)
    if hit is not None:
        return hit[0]
    grid = context.grid
    (ox, oy), side = raster_window(grid)
    rows, cols = np.indices(grid.shape)
    centres = grid.cell_to_world(np.stack([rows.ravel(), cols.ravel()], axis=1))
    rc = np.floor((centres[:, 1] - oy) * (size / side)).astype(np.int64).clip(0, size - 1)
    cc = np.floor((centres[:, 0] - ox) * (size / side)).astype(np.int64).clip(0, size - 1)
    flat = rc * size + cc
    count = np.bincount(flat, minlength=size * size).astype(np.float64)
    blocked = np.bincount(flat, weights=~grid.free.ravel(), minlength=size * size)
    occupancy = np.where(count > 0, blocked / np.maximum(count, 1), 1.0)
    seen = np.zeros(centres.shape[0], dtype=bool)
    free = grid.free.ravel()
    for model in models.values():
        seen[free] |= np.asarray(model.sees(centres[free]), dtype=bool).reshape(-1)
    view = np.bincount(flat, weights=seen, minlength=size * size) / np.maximum(count, 1)
    out = np.stack([occupancy, view]).reshape(2, size, size)
    layers = np.round(255.0 * out).astype(np.uint8)
    layers.flags.writeable = False
    with _LOCK:
        # The models ride along in the value so that their id() stays theirs while cached.
        return _STATIC.setdefault(key, (layers, tuple(models.values())))[0]


class _Features:
    """The vector parts every observation type shares: summary, laser, cameras, task."""

    def __init__(self, context: ObservationContext, config: Mapping[str, Any]) -> None:
        self.context = context
        self.n_beams = int(config["laser_beams"])
        self.max_cameras = int(context.max_cameras)
        self.origin, self.side = raster_window(context.grid)
        self.n_task = context.task_size
        self.calibrated = np.array([cid in context.cameras for cid in context.camera_ids], dtype=np.float32)
        lows = np.array([f[1] for f in SUMMARY_FIELDS], dtype=np.float32)
        highs = np.array([f[2] for f in SUMMARY_FIELDS], dtype=np.float32)
        self.summary_low, self.summary_high = lows, highs
        self._beam_index: NDArray[np.intp] | None = None
        self._beam_count = -1

    def spaces(self) -> dict[str, spaces.Box]:
        out = {
            "summary": spaces.Box(self.summary_low, self.summary_high, dtype=np.float32),
            "laser": spaces.Box(0.0, 1.0, shape=(self.n_beams,), dtype=np.float32),
            "cameras": spaces.Box(0.0, 1.0, shape=(CAMERA_FIELDS * self.max_cameras,), dtype=np.float32),
        }
        if self.n_task:
            out["task"] = spaces.Box(0.0, 1.0, shape=(self.n_task,), dtype=np.float32)
        return out

    def summary(self, b: BeliefSnapshot) -> NDArray[np.float32]:
        c = self.context
        m, cov = b.mean, b.cov
        sx = math.sqrt(max(cov[0, 0], 0.0))
        sy = math.sqrt(max(cov[1, 1], 0.0))
        rho = cov[0, 1] / (sx * sy) if sx > 0 and sy > 0 else 0.0
        h = (b.entropy - c.entropy_min) / (c.entropy_max - c.entropy_min)
        v, w = b.command
        values = np.array(
            [
                (m[0] - self.origin[0]) / self.side,
                (m[1] - self.origin[1]) / self.side,
                math.cos(m[2]),
                math.sin(m[2]),
                sx / self.side,
                sy / self.side,
                rho,
                math.sqrt(max(cov[2, 2], 0.0)) / math.pi,
                h,
                b.ess / max(b.n_particles, 1),
                b.time / c.time_limit,
                float(b.collided),
                v / c.linear_speed,
                w / c.angular_speed,
            ],
            dtype=np.float32,
        )
        # np.clip's bounds, as two ufuncs in place (np.clip's dispatch costs more than the work)
        return np.minimum(np.maximum(values, self.summary_low, out=values), self.summary_high, out=values)

    def laser(self, b: BeliefSnapshot) -> NDArray[np.float32]:
        scan = b.scan
        if scan is None:
            return np.ones(self.n_beams, dtype=np.float32)
        ranges = scan.ranges
        if self._beam_count != ranges.size:
            self._beam_index = np.round(np.linspace(0, ranges.size - 1, self.n_beams)).astype(np.intp)
            self._beam_count = ranges.size
        z = ranges[self._beam_index] * (1.0 / scan.range_max)
        return np.minimum(np.maximum(z, 0.0, out=z), 1.0, out=z).astype(np.float32)

    def cameras(self, b: BeliefSnapshot) -> NDArray[np.float32]:
        n = len(self.context.camera_ids)
        out = np.zeros((self.max_cameras, CAMERA_FIELDS), dtype=np.float32)
        out[:n, 0] = self.calibrated
        out[:n, 1] = b.frame_now
        out[:n, 2] = b.detected
        out[:n, 3] = np.exp(-(b.time - b.last_positive) / RECENCY_S)  # stamps <= now: no overflow
        return out.reshape(-1)

    def task(self, b: BeliefSnapshot) -> NDArray[np.float32]:
        return np.clip(b.task, 0.0, 1.0).astype(np.float32)


#: name → class of every defined :class:`ObservationType` (filled as the classes are defined).
OBSERVATION_TYPES = Registry("observation type")


class ObservationType(Registered, ABC):
    """An observation encoding, chosen by ``config["observation"]["type"] == name``.

    A subclass sets :attr:`name`, declares its config keys in :meth:`default_config` (merged into
    the env's ``observation`` section; a key two types share must have one default), and
    implements :meth:`space` and :meth:`observe`. Defining it registers it.
    """

    registry = OBSERVATION_TYPES

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """The type's own keys of the ``observation`` section, with their defaults."""
        return {}

    def __init__(self, context: ObservationContext, config: Mapping[str, Any]) -> None:
        self.context = context

    @abstractmethod
    def space(self) -> spaces.Space:
        """The observation space."""

    @abstractmethod
    def observe(self, belief: BeliefSnapshot) -> Any:
        """The observation of ``belief``, an element of :meth:`space`."""




class BeliefObservation(ObservationType):
    """The default: raster image + summary + laser + cameras (+ task); see the module docstring."""

    name = "belief"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {"raster_size": 64, "headings": 4, "laser_beams": 32}

    def __init__(self, context: ObservationContext, config: Mapping[str, Any]) -> None:
        super().__init__(context, config)
        self.size = int(config["raster_size"])
        self.headings = int(config["headings"])
        self.features = _Features(context, config)
        self.static = static_channels(context, self.size)
        self._raster = np.empty((self.headings + 2, self.size, self.size), dtype=np.uint8)
        self._raster[self.headings :] = self.static

    def space(self) -> spaces.Dict:
        shape = (self.headings + 2, self.size, self.size)
        return spaces.Dict({"raster": spaces.Box(0, 255, shape=shape, dtype=np.uint8), **self.features.spaces()})

    def belief_channels(self, belief: BeliefSnapshot) -> NDArray[np.float32]:
        """(K, S, S) particle mass over the window (float, sums to <= 1)."""
        return belief_raster(
            belief.poses,
            belief.weights,
            self.features.origin,
            (self.features.side, self.features.side),
            (self.size, self.size),
            self.headings,
        )

    def observe(self, belief: BeliefSnapshot) -> dict[str, NDArray]:
        # belief_channels() scaled to 255·sqrt(m / max m), in one compiled pass
        side = self.features.side
        belief_raster_uint8(belief.poses, belief.weights, self.features.origin, (side, side),
                            self._raster[: self.headings])
        if belief.view is not None:
            self._raster[self.headings + 1] = belief.view
        f = self.features
        obs = {
            "raster": self._raster.copy(),
            "summary": f.summary(belief),
            "laser": f.laser(belief),
            "cameras": f.cameras(belief),
        }
        if f.n_task:
            obs["task"] = f.task(belief)
        return obs


class VectorObservation(ObservationType):
    """One flat ``Box``: summary, laser, cameras and task concatenated."""

    name = "vector"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {"laser_beams": 32}

    def __init__(self, context: ObservationContext, config: Mapping[str, Any]) -> None:
        super().__init__(context, config)
        self.features = _Features(context, config)
        parts = self.features.spaces()
        self.low = np.concatenate([s.low for s in parts.values()]).astype(np.float32)
        self.high = np.concatenate([s.high for s in parts.values()]).astype(np.float32)

    def space(self) -> spaces.Box:
        return spaces.Box(self.low, self.high, dtype=np.float32)

    def observe(self, belief: BeliefSnapshot) -> NDArray[np.float32]:
        f = self.features
        parts = [f.summary(belief), f.laser(belief), f.cameras(belief)]
        if f.n_task:
            parts.append(f.task(belief))
        return np.concatenate(parts)


def observation_defaults() -> dict[str, Any]:
    """The ``observation`` section's defaults: the default type and every type's own keys."""
    return OBSERVATION_TYPES.section_defaults(BeliefObservation.name)


def make_observation(context: ObservationContext, config: Mapping[str, Any]) -> ObservationType:
    """The observation type named by ``config["type"]``."""
    return OBSERVATION_TYPES.lookup(config["type"], "config key 'observation.type'")(context, config)
