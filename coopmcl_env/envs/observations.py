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

``"hypotheses"`` — one flat ``Box`` for a small network, robot-centred: the belief's strongest
hypotheses (modes) and the cameras' calibrated views in the estimate's frame, the scan, the
summary fields that need no map frame and the camera reports; with ``egocentric_size`` > 0 a
``Dict`` of that vector and a belief raster in the estimate's frame. Its index table is
:class:`HypothesesObservation`'s.

Every value is clipped into its declared bounds, which are finite (Gymnasium's checker warns on
infinite ones). Other views are wrappers (:mod:`coopmcl_env.wrappers`), e.g. a crop of the
``belief`` raster around the estimate.

A type is a subclass of :class:`ObservationType` with a ``name`` (the ``observation.type`` that
selects it) and its own ``default_config()``; defining the class registers it. It is built once
from the env's fixed facts (:class:`ObservationContext`) and, each step, encodes one
:class:`BeliefSnapshot` — it reads nothing else of the env.
"""

from __future__ import annotations

import math
import threading
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numba
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from filters.maps import OccupancyGrid
from filters.mcl.camera_interface import CameraModel
from filters.mcl.estimates import belief_raster, belief_raster_uint8, belief_rasters_uint8
from filters.mcl.modes import MODE_HEADING_RAD, MODE_RADIUS_M, mode_estimates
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


def write_batch_row(space: spaces.Space, batch: Any, row: int, value: Any) -> None:
    """Write one observation of ``space`` into row ``row`` of ``batch`` (``space`` batched, as
    :func:`gymnasium.vector.utils.batch_space` lays it out: a Dict's and a Tuple's parts each
    batched)."""
    if isinstance(space, spaces.Dict):
        for key, sub in space.spaces.items():
            write_batch_row(sub, batch[key], row, value[key])
    elif isinstance(space, spaces.Tuple):
        for sub, part, item in zip(space.spaces, batch, value, strict=True):
            write_batch_row(sub, part, row, item)
    else:
        batch[row] = value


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
        values = np.array(self._summary_values(b), dtype=np.float32)
        # np.clip's bounds, as two ufuncs in place (np.clip's dispatch costs more than the work)
        return np.minimum(np.maximum(values, self.summary_low, out=values), self.summary_high, out=values)

    def _summary_values(self, b: BeliefSnapshot) -> list[float]:
        """The summary's fields in float64, before the cast to float32 and the clip."""
        c = self.context
        m, cov = b.mean, b.cov
        sx = math.sqrt(max(cov[0, 0], 0.0))
        sy = math.sqrt(max(cov[1, 1], 0.0))
        rho = cov[0, 1] / (sx * sy) if sx > 0 and sy > 0 else 0.0
        h = (b.entropy - c.entropy_min) / (c.entropy_max - c.entropy_min)
        v, w = b.command
        return [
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
        ]

    def _beams_of(self, count: int) -> NDArray[np.intp]:
        """The indices of the observed beams in a scan of ``count`` beams (kept for the last count)."""
        if self._beam_count != count:
            self._beam_index = np.round(np.linspace(0, count - 1, self.n_beams)).astype(np.intp)
            self._beam_count = count
        return self._beam_index  # type: ignore[return-value]

    def laser(self, b: BeliefSnapshot) -> NDArray[np.float32]:
        scan = b.scan
        if scan is None:
            return np.ones(self.n_beams, dtype=np.float32)
        ranges = scan.ranges
        z = ranges[self._beams_of(ranges.size)] * (1.0 / scan.range_max)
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

    # Many beliefs' parts at once (a vector env's step), each row as the method above makes it.
    def summaries(self, beliefs: Sequence[BeliefSnapshot]) -> NDArray[np.float32]:
        """:meth:`summary` of each belief, one row each."""
        values = np.array([self._summary_values(b) for b in beliefs], dtype=np.float32).reshape(
            len(beliefs), len(SUMMARY_FIELDS)
        )
        return np.minimum(np.maximum(values, self.summary_low, out=values), self.summary_high, out=values)

    def lasers(self, beliefs: Sequence[BeliefSnapshot]) -> NDArray[np.float32]:
        """:meth:`laser` of each belief, one row each."""
        out = np.empty((len(beliefs), self.n_beams), dtype=np.float32)
        scans = [b.scan for b in beliefs]
        kinds = {None if scan is None else (scan.ranges.shape, scan.ranges.dtype) for scan in scans}
        kind = kinds.pop() if len(kinds) == 1 else None
        if kind is None or len(kind[0]) != 1 or kind[1] != np.float64:
            for k, b in enumerate(beliefs):  # a belief without a scan, or scans of several kinds
                out[k] = self.laser(b)
            return out
        ranges = np.array([scan.ranges for scan in scans])[:, self._beams_of(kind[0][0])]  # type: ignore[union-attr]
        z = ranges * np.array([[1.0 / scan.range_max] for scan in scans])  # type: ignore[union-attr]
        out[:] = np.minimum(np.maximum(z, 0.0, out=z), 1.0, out=z)
        return out

    def cameras_rows(self, beliefs: Sequence[BeliefSnapshot]) -> NDArray[np.float32]:
        """:meth:`cameras` of each belief, one row each."""
        n = len(self.context.camera_ids)
        out = np.zeros((len(beliefs), self.max_cameras, CAMERA_FIELDS), dtype=np.float32)
        out[:, :n, 0] = self.calibrated
        out[:, :n, 1] = np.array([b.frame_now for b in beliefs]).reshape(len(beliefs), n)
        out[:, :n, 2] = np.array([b.detected for b in beliefs]).reshape(len(beliefs), n)
        times = np.array([b.time for b in beliefs], dtype=np.float64)
        last = np.array([b.last_positive for b in beliefs], dtype=np.float64).reshape(len(beliefs), n)
        out[:, :n, 3] = np.exp(-(times[:, None] - last) / RECENCY_S)
        return out.reshape(len(beliefs), -1)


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

    @classmethod
    def observe_rows(
        cls,
        types: Sequence[ObservationType],
        beliefs: Sequence[BeliefSnapshot],
        space: spaces.Space,
        batch: Any,
        rows: NDArray[np.intp],
    ) -> None:
        """Write ``types[k].observe(beliefs[k])`` into row ``rows[k]`` of ``batch`` (the arrays of
        ``space`` batched, as :func:`gymnasium.vector.utils.batch_space` lays them out): a vector
        env's step. A type may override it to encode all the rows in a few passes."""
        for obs_type, belief, row in zip(types, beliefs, rows, strict=True):
            write_batch_row(space, batch, int(row), obs_type.observe(belief))




#: Below this many rows :meth:`BeliefObservation.observe_rows` encodes them one by one: the
#: passes' fixed numpy overhead outweighs what they save on a few rows.
_FEWEST_BATCHED_ROWS = 4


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

    @classmethod
    def observe_rows(
        cls,
        types: Sequence[ObservationType],
        beliefs: Sequence[BeliefSnapshot],
        space: spaces.Space,
        batch: Any,
        rows: NDArray[np.intp],
    ) -> None:
        """:meth:`observe` of every belief written into its row of the batch in place: the
        belief channels of all the rasters in one compiled call, the vectors in numpy passes over
        the rows. A row's static channels are the type's own raster's, written there by the
        env's reset (the row's full observation) and again whenever a task's view replaces one."""
        first = types[0]
        if len(types) < _FEWEST_BATCHED_ROWS or not all(
            type(t) is cls and (t.size, t.headings) == (first.size, first.headings) for t in types
        ):
            super().observe_rows(types, beliefs, space, batch, rows)
            return
        k = first.headings
        raster = batch["raster"]
        for obs_type, belief, row in zip(types, beliefs, rows, strict=True):
            if belief.view is not None:
                obs_type._raster[k + 1] = belief.view  # type: ignore[attr-defined]
                raster[row, k:] = obs_type._raster[k:]  # type: ignore[attr-defined]
        f = first.features
        belief_rasters_uint8([b.poses for b in beliefs], [b.weights for b in beliefs], f.origin, (f.side, f.side),
                             raster, rows, k)
        batch["summary"][rows] = f.summaries(beliefs)
        batch["laser"][rows] = f.lasers(beliefs)
        batch["cameras"][rows] = f.cameras_rows(beliefs)
        if f.n_task:
            batch["task"][rows] = [f.task(b) for b in beliefs]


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


#: Per hypothesis slot of the ``"hypotheses"`` type: (name, low, high).
HYPOTHESIS_FIELDS: tuple[tuple[str, float, float], ...] = (
    ("weight: the hypothesis' share of the belief mass (0: an empty slot)", 0.0, 1.0),
    ("forward: its mean ahead of the estimate / relative_range_m", -1.0, 1.0),
    ("left: its mean to the estimate's left / relative_range_m", -1.0, 1.0),
    ("cos Δθ of its mean heading relative to the estimate's", -1.0, 1.0),
    ("sin Δθ", -1.0, 1.0),
    ("RMS distance of its particles from its mean / the mode radius", 0.0, 1.0),
    ("RMS heading residual of its particles / the mode heading gate", 0.0, 1.0),
)
#: Per camera slot of the ``"hypotheses"`` type, from the robot's calibrated model: (name, low, high).
CAMERA_VIEW_FIELDS: tuple[tuple[str, float, float], ...] = (
    ("inside: the estimate's map cell is in the calibrated view (0/1)", 0.0, 1.0),
    ("forward: the view's centroid ahead of the estimate / relative_range_m", -1.0, 1.0),
    ("left: the view's centroid to the estimate's left / relative_range_m", -1.0, 1.0),
    ("distance from the estimate's cell to the view's nearest cell / relative_range_m", 0.0, 1.0),
)
#: The summary fields that do not depend on the map frame (entropy … last angular command).
FRAME_FREE_SUMMARY = slice(8, len(SUMMARY_FIELDS))


class HypothesesObservation(ObservationType):
    """Robot-centred features for a small network: the belief's strongest hypotheses and the
    cameras' views relative to the estimate, the scan, and the frame-free summary.

    One flat ``Box`` (float32), with K = ``hypotheses``, C = ``cameras.max_cameras``, B =
    ``laser_beams``, R = ``relative_range_m``, L = 7K + 4C. "The estimate" is the belief's
    weighted mean pose; a position relative to it is (forward, left) in its frame, divided by R
    and clipped to [−1, 1] (a mode beyond R keeps its direction's signs):

    ============================ =================================================================
    index                        content
    ============================ =================================================================
    7k, k < K                    hypothesis k's weight, its share of the belief mass: the modes of
                                 :func:`filters.mcl.modes.mode_estimates` heaviest first; the
                                 slots beyond the modes found are all 0
    7k + 1, 7k + 2               its mean's forward, left / R
    7k + 3, 7k + 4               cos Δθ, sin Δθ of its mean heading relative to the estimate's
    7k + 5                       RMS distance of its particles from its mean / the mode radius
                                 (:data:`filters.mcl.modes.MODE_RADIUS_M`), in [0, 1]
    7k + 6                       RMS heading residual of its particles / the heading gate
                                 (:data:`filters.mcl.modes.MODE_HEADING_RAD`), in [0, 1]
    7K + 4c, c < C               camera slot c: the estimate's map cell is in the camera's view
                                 (0/1), the view being the free cells its calibrated model sees
    7K + 4c + 1, 7K + 4c + 2     the view's centroid: forward, left / R
    7K + 4c + 3                  distance from the estimate's cell to the view's nearest cell / R,
                                 clipped to 1; a slot without a model or view reads [0, 0, 0, 1]
    L … L + B − 1                the latest scan, as the ``belief`` type's ``laser``
    L + B … L + B + 5            :data:`SUMMARY_FIELDS` 8 … 13: entropy, ESS / N, elapsed time,
                                 collided, last linear and angular command
    L + B + 6 + 4c … + 3         camera slot c's reports, as the ``belief`` type's ``cameras``
    L + B + 6 + 4C …             the task's vector (T values), for tasks that have one (Calibrate)
    … + T … + T + 3              with ``map_pose``: the estimate in the map's frame — x and y
                                 scaled to [−1, 1] over the map's square window
                                 (:func:`raster_window`), cos θ, sin θ
    ============================ =================================================================

    ``map_pose`` (default off) is for policies trained on one floor: a route the robot's map
    offers (the scenario's named path, a doorway) lies at fixed map coordinates, which the
    robot-centred slots alone do not locate.

    With ``egocentric_size`` S > 0 the observation is a ``Dict``: ``vector`` (the box above)
    and ``raster``, (H + 2, S, S) uint8 with H = ``headings``, in the estimate's frame (row 0
    ahead, column 0 to the left, ``egocentric_cell_m`` per cell): channel k < H the belief mass
    whose heading is within π/H of the estimate's turned by 2πk/H (channel 0: aligned), scaled
    255·sqrt(m / max m) as the ``belief`` raster; channel H the map (255 = blocked or outside);
    channel H + 1 the floor the cameras see as the robot's models say (or the task's view
    channel). Map and views are sampled from the ``belief`` type's static channels at about the
    cell size, nearest cell. S ≥ 36 lets SB3's NatureCNN apply.
    """

    name = "hypotheses"

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {
            "hypotheses": 4,
            "laser_beams": 32,
            "relative_range_m": 10.0,
            "egocentric_size": 0,
            "egocentric_cell_m": 0.25,
            "headings": 4,
            "map_pose": False,
        }

    def __init__(self, context: ObservationContext, config: Mapping[str, Any]) -> None:
        super().__init__(context, config)
        self.n_hypotheses = _positive(config, "hypotheses", integer=True)
        self.range_m = _positive(config, "relative_range_m")
        self.raster_size = int(config["egocentric_size"])
        if self.raster_size != 0 and not 8 <= self.raster_size <= 512:
            raise ValueError(
                f"config key 'observation.egocentric_size' must be 0 (off) or in [8, 512], got {self.raster_size}"
            )
        if not isinstance(config["map_pose"], bool):
            raise ValueError(f"config key 'observation.map_pose' must be true or false, got {config['map_pose']!r}")
        self.map_pose = config["map_pose"]
        self.features = _Features(context, config)
        self._init_views(context)
        self._window_origin, self._window_side = raster_window(context.grid)
        parts = self.features.spaces()
        summary = parts["summary"]
        bounds = [
            np.tile([[f[1], f[2]] for f in HYPOTHESIS_FIELDS], (self.n_hypotheses, 1)),
            np.tile([[f[1], f[2]] for f in CAMERA_VIEW_FIELDS], (context.max_cameras, 1)),
            np.stack([parts["laser"].low, parts["laser"].high], axis=1),
            np.stack([summary.low[FRAME_FREE_SUMMARY], summary.high[FRAME_FREE_SUMMARY]], axis=1),
            np.stack([parts["cameras"].low, parts["cameras"].high], axis=1),
        ]
        if "task" in parts:
            bounds.append(np.stack([parts["task"].low, parts["task"].high], axis=1))
        if self.map_pose:
            bounds.append(np.tile([-1.0, 1.0], (4, 1)))
        low, high = np.concatenate(bounds).astype(np.float32).T
        self.low, self.high = np.ascontiguousarray(low), np.ascontiguousarray(high)
        self._hypotheses = np.zeros((self.n_hypotheses, len(HYPOTHESIS_FIELDS)))
        if self.raster_size:
            self._init_raster(context, config)

    def _init_views(self, context: ObservationContext) -> None:
        """Each calibrated camera's view on the map's free cells: its centroid, and per cell the
        distance to its nearest seen cell in 255ths of R (uint8, rounded up: 0 only inside)."""
        grid = context.grid
        rows, cols = np.indices(grid.shape)
        centres = grid.cell_to_world(np.stack([rows.ravel(), cols.ravel()], axis=1))
        free = grid.free.ravel()
        self._views = np.zeros((context.max_cameras, len(CAMERA_VIEW_FIELDS)))
        self._views[:, 3] = 1.0
        slots, centroids, distances = [], [], []
        for slot, camera_id in enumerate(context.camera_ids):
            model = context.cameras.get(camera_id)
            if model is None:
                continue
            seen = np.zeros(free.size, dtype=bool)
            seen[free] = np.asarray(model.sees(centres[free]), dtype=bool).reshape(-1)
            if not seen.any():
                continue
            metres = grid.resolution * cv2.distanceTransform(
                (~seen).reshape(grid.shape).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
            )
            slots.append(slot)
            centroids.append(centres[seen].mean(axis=0))
            distances.append(np.ceil(255.0 * np.minimum(metres / self.range_m, 1.0)).astype(np.uint8))
        self._view_slots = slots
        self._view_centroids = [tuple(float(v) for v in centroid) for centroid in centroids]
        self._view_distance = np.array(distances, dtype=np.uint8).reshape(-1, *grid.shape)

    def _init_raster(self, context: ObservationContext, config: Mapping[str, Any]) -> None:
        """The egocentric raster's fixed parts: its pixel centres in the estimate's frame and the
        static map and view channels at about its cell size."""
        cell = _positive(config, "egocentric_cell_m")
        self.headings = int(config["headings"])
        size = self.raster_size
        self.raster_side = size * cell
        offsets = self.raster_side / 2.0 - (np.arange(size) + 0.5) * cell
        # each pixel centre's (forward, left): row 0 ahead, column 0 to the left
        self._pixel_offsets = np.ascontiguousarray(np.stack(np.meshgrid(offsets, offsets, indexing="ij"), axis=-1))
        self._static = static_channels(context, max(8, math.ceil(self._window_side / cell)))
        self._raster = np.empty((self.headings + 2, size, size), dtype=np.uint8)
        self._relative_poses = np.empty((0, 3))

    def space(self) -> spaces.Space:
        vector = spaces.Box(self.low, self.high, dtype=np.float32)
        if not self.raster_size:
            return vector
        shape = (self.headings + 2, self.raster_size, self.raster_size)
        return spaces.Dict({"vector": vector, "raster": spaces.Box(0, 255, shape=shape, dtype=np.uint8)})

    def observe(self, belief: BeliefSnapshot) -> NDArray[np.float32] | dict[str, NDArray]:
        f = self.features
        parts = [
            self.hypotheses(belief).reshape(-1),
            self.camera_views(belief).reshape(-1),
            f.laser(belief),
            f.summary(belief)[FRAME_FREE_SUMMARY],
            f.cameras(belief),
        ]
        if f.n_task:
            parts.append(f.task(belief))
        if self.map_pose:
            parts.append(self.pose_on_map(belief))
        vector = np.concatenate(parts).astype(np.float32)
        vector = np.minimum(np.maximum(vector, self.low, out=vector), self.high, out=vector)
        if not self.raster_size:
            return vector
        return {"vector": vector, "raster": self.raster(belief)}

    def hypotheses(self, belief: BeliefSnapshot) -> NDArray[np.float64]:
        """(K, 7) the hypothesis slots (:data:`HYPOTHESIS_FIELDS`), unclipped."""
        modes = mode_estimates(belief.poses, belief.weights, self.n_hypotheses)
        mx, my, mt = belief.mean.tolist()
        _hypothesis_slots(modes.poses, modes.mass, modes.spread, mx, my, mt, 1.0 / self.range_m,
                          1.0 / MODE_RADIUS_M, 1.0 / MODE_HEADING_RAD, self._hypotheses)
        return self._hypotheses

    def pose_on_map(self, belief: BeliefSnapshot) -> NDArray[np.float64]:
        """(4,) the estimate's x, y scaled to [−1, 1] over the map's window, cos θ, sin θ."""
        mx, my, mt = belief.mean.tolist()
        scale = 2.0 / self._window_side
        return np.array([(mx - self._window_origin[0]) * scale - 1.0, (my - self._window_origin[1]) * scale - 1.0,
                         math.cos(mt), math.sin(mt)])

    def camera_views(self, belief: BeliefSnapshot) -> NDArray[np.float64]:
        """(C, 4) the camera view slots (:data:`CAMERA_VIEW_FIELDS`), unclipped."""
        out = self._views
        if not self._view_slots:
            return out
        mx, my, mt = belief.mean.tolist()
        grid = self.context.grid
        on_map = math.isfinite(mx) and math.isfinite(my)
        if on_map:
            row = math.floor((my - grid.origin[1]) / grid.resolution)
            col = math.floor((mx - grid.origin[0]) / grid.resolution)
            on_map = 0 <= row < grid.shape[0] and 0 <= col < grid.shape[1]
        c, s = math.cos(mt), math.sin(mt)
        to_range = 1.0 / self.range_m
        for i, slot in enumerate(self._view_slots):  # a loop over the calibrated cameras
            distance = int(self._view_distance[i, row, col]) if on_map else 255
            dx, dy = self._view_centroids[i][0] - mx, self._view_centroids[i][1] - my
            out[slot] = (distance == 0, (c * dx + s * dy) * to_range, (c * dy - s * dx) * to_range, distance / 255.0)
        return out

    def raster(self, belief: BeliefSnapshot) -> NDArray[np.uint8]:
        """(H + 2, S, S) the egocentric raster of the class docstring."""
        mx, my, mt = belief.mean.tolist()
        if self._relative_poses.shape != belief.poses.shape:
            self._relative_poses = np.empty(belief.poses.shape)
        # raster x = −left, raster y = −forward (row 0 ahead, column 0 to the left); the heading
        # shifted by π/H so that channel 0 is centred on the estimate's
        _egocentric_poses(np.ascontiguousarray(belief.poses, dtype=np.float64), mx, my, mt,
                          mt - math.pi / self.headings + math.pi, self._relative_poses)
        half = 0.5 * self.raster_side
        belief_raster_uint8(self._relative_poses, belief.weights, (-half, -half),
                            (self.raster_side, self.raster_side), self._raster[: self.headings])
        view = self._static[1] if belief.view is None else np.ascontiguousarray(belief.view)
        window = (self._window_origin[0], self._window_origin[1], self._window_side)
        _sample_egocentric(self._static[0], mx, my, mt, self._pixel_offsets, window, 255, self._raster[self.headings])
        _sample_egocentric(view, mx, my, mt, self._pixel_offsets, window, 0, self._raster[self.headings + 1])
        return self._raster.copy()


@numba.njit(cache=True)
def _hypothesis_slots(poses, mass, spread, mx, my, mt, to_range, to_radius, to_heading, out):  # pragma: no cover
    """``out`` (K, 7): the modes (``poses``, ``mass``, ``spread`` of
    :func:`filters.mcl.modes.mode_estimates`) heaviest first (equal masses in their order) in
    the frame of the pose (mx, my, mt), scaled as :data:`HYPOTHESIS_FIELDS`; 0 past the modes."""
    out[:] = 0.0
    c = math.cos(mt)
    s = math.sin(mt)
    order = np.argsort(-mass, kind="mergesort")
    for slot in range(min(order.shape[0], out.shape[0])):
        k = order[slot]
        dx = poses[k, 0] - mx
        dy = poses[k, 1] - my
        out[slot, 0] = mass[k]
        out[slot, 1] = (c * dx + s * dy) * to_range
        out[slot, 2] = (c * dy - s * dx) * to_range
        out[slot, 3] = math.cos(poses[k, 2] - mt)
        out[slot, 4] = math.sin(poses[k, 2] - mt)
        out[slot, 5] = spread[k, 0] * to_radius
        out[slot, 6] = spread[k, 1] * to_heading


@numba.njit(cache=True)
def _egocentric_poses(poses, mx, my, mt, heading_origin, out):  # pragma: no cover - compiled
    """``out`` (N, 3): each particle as (−left, −forward, θ − ``heading_origin``) in the frame
    of the pose (mx, my, mt)."""
    c = math.cos(mt)
    s = math.sin(mt)
    for i in range(poses.shape[0]):
        dx = poses[i, 0] - mx
        dy = poses[i, 1] - my
        out[i, 0] = s * dx - c * dy
        out[i, 1] = -c * dx - s * dy
        out[i, 2] = poses[i, 2] - heading_origin


@numba.njit(cache=True)
def _sample_egocentric(layer, mx, my, mt, offsets, window, fill, out):  # pragma: no cover - compiled
    """``out`` (S, S): ``layer`` (a square raster over ``window`` = (x0, y0, side)) at the pixel
    centres ``offsets`` (S, S, 2: forward, left in metres) of the pose (mx, my, mt), nearest
    cell; ``fill`` outside the window."""
    c = math.cos(mt)
    s = math.sin(mt)
    n = layer.shape[0]
    scale = n / window[2]
    for v in range(out.shape[0]):
        for u in range(out.shape[1]):
            forward = offsets[v, u, 0]
            left = offsets[v, u, 1]
            col = math.floor((mx + c * forward - s * left - window[0]) * scale)
            row = math.floor((my + s * forward + c * left - window[1]) * scale)
            out[v, u] = layer[row, col] if 0 <= row < n and 0 <= col < n else fill


def _positive(config: Mapping[str, Any], key: str, integer: bool = False) -> Any:
    """``config[key]``, refused unless it is > 0 (an observation type checks its own keys)."""
    value = config[key]
    if not value > 0:
        raise ValueError(f"config key 'observation.{key}' must be {'an integer' if integer else 'a number'} > 0, "
                         f"got {value!r}")
    return int(value) if integer else float(value)


def observation_defaults() -> dict[str, Any]:
    """The ``observation`` section's defaults: the default type and every type's own keys."""
    return OBSERVATION_TYPES.section_defaults(BeliefObservation.name)


def make_observation(context: ObservationContext, config: Mapping[str, Any]) -> ObservationType:
    """The observation type named by ``config["type"]``."""
    return OBSERVATION_TYPES.lookup(config["type"], "config key 'observation.type'")(context, config)
