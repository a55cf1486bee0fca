"""Faults of the simulated world: a camera network and a laser that can be wrong.

The world, not the robot, misbehaves here. A :class:`FaultConfig` (``WorldConfig.faults``, the
envs' ``world.faults``) lists the faults of an episode, each kind optional:

``camera_moved``
    a camera is knocked at ``time_s``: from then on it renders (image mode) and detects
    (geometric mode) from its pose moved by ``offset_m`` (x, y in the map) and turned by
    ``rotation_deg`` (yaw). The robot's calibrated model of it is not told.
``false_detections``
    from ``start_s``, each frame's report is, with probability ``rate``, replaced by a spurious
    detection at a uniformly random pixel with a true detection's confidence (image mode: a
    marker-coloured blob painted there, which the robot's detector finds).
``dropped_frames``
    from ``start_s``, each frame is lost with probability ``share``; and bursts start as a Poisson
    process of ``burst_rate_hz`` and lose every frame for ``burst_length_s``.
``latency_jitter``
    from ``start_s``, each frame arrives up to ``max_s`` later (uniform), so frames arrive late
    and out of order; their stamps stay the capture times.
``clock_offset``
    from ``start_s``, a camera's stamps are off by ``offset_s`` (its clock is wrong; the frames
    arrive when they would).
``laser_blackout``
    for ``duration_s`` from ``time_s``, every scan reads all maximum range (``mode="max"``) or all
    zeros (``mode="zero"``).

``camera`` is a camera id, ``"random"`` (one of the world's cameras drawn per episode) or, for
every kind but ``camera_moved``, ``None`` (all cameras). ``draw_one_per_episode`` makes every
episode draw one fault of a random kind with parameters from :data:`DRAWN_RANGES`, its onset
uniform in ``[0, draw_window_s]`` (the Faulty variant); it may be combined with listed faults.

Every fault draws from a generator of its own, spawned from the episode's generator only when a
fault is configured: a world without faults draws exactly what it drew before faults existed.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import cv2
import numpy as np

from coopmcl_env.world.appearance import DEFAULT_ROBOT
from filters.messages import CameraDetection, CameraFrame, LaserScan

RANDOM_CAMERA = "random"
BLACKOUT_MODES = ("max", "zero")
#: Radius (px) of the blob a false detection paints into an image-mode frame.
FALSE_BLOB_RADIUS_PX = 4
#: Confidence of a geometric-mode false detection: what a true detection reports.
FALSE_DETECTION_CONFIDENCE = 1.0

#: The ranges the Faulty variant draws one fault's parameters from (uniform; a sign, a direction
#: and a camera drawn too where they apply). The onset is uniform in ``[0, draw_window_s]``.
DRAWN_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "camera_moved": {"offset_m": (0.2, 0.5), "rotation_deg": (3.0, 10.0)},
    "false_detections": {"rate": (0.02, 0.1)},
    "dropped_frames": {"share": (0.2, 0.5), "burst_length_s": (1.0, 3.0), "burst_rate_hz": (0.05, 0.2)},
    "latency_jitter": {"max_s": (0.2, 0.6)},
    "clock_offset": {"offset_s": (0.3, 1.0)},
    "laser_blackout": {"duration_s": (2.0, 6.0)},
}
FAULT_KINDS = tuple(DRAWN_RANGES)


# ---------------------------------------------------------------------- checks
def _number(where: str, value: Any, minimum: float = -math.inf, maximum: float = math.inf,
            what: str = "a finite number") -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise ValueError(f"{where} must be {what}, got {value!r}")
    if not minimum <= float(value) <= maximum:
        raise ValueError(f"{where} must be {what}, got {value!r}")
    return float(value)


def _camera(where: str, value: Any, allow_all: bool) -> str | None:
    if value is None and allow_all:
        return None
    if not isinstance(value, str) or not value:
        also = ", " + repr(RANDOM_CAMERA) + " or None (all cameras)" if allow_all else f" or {RANDOM_CAMERA!r}"
        raise ValueError(f"{where} must be a camera id{also}, got {value!r}")
    return value


# ---------------------------------------------------------------------- the kinds
@dataclass(frozen=True)
class CameraMoved:
    """Camera ``camera`` moved by ``offset_m`` (x, y) and turned by ``rotation_deg`` (yaw) at ``time_s``."""

    camera: str
    offset_m: tuple[float, float] = (0.0, 0.0)
    rotation_deg: float = 0.0
    time_s: float = 0.0

    def __post_init__(self) -> None:
        where = "world.faults.camera_moved"
        _camera(f"{where}.camera", self.camera, allow_all=False)
        offset = self.offset_m
        if not (isinstance(offset, (list, tuple)) and len(offset) == 2
                and all(not isinstance(v, bool) and isinstance(v, numbers.Real) and math.isfinite(v)
                        for v in offset)):
            raise ValueError(f"{where}.offset_m must be a list of 2 finite numbers, got {offset!r}")
        object.__setattr__(self, "offset_m", (float(offset[0]), float(offset[1])))
        _number(f"{where}.rotation_deg", self.rotation_deg, -180.0, 180.0, "a number of degrees in [-180, 180]")
        _number(f"{where}.time_s", self.time_s, 0.0, what="a time >= 0 s")

    @property
    def onset_s(self) -> float:
        return float(self.time_s)


@dataclass(frozen=True, kw_only=True)
class _CameraFault:
    """What the camera faults share: the camera they strike (None: every camera, or
    :data:`RANDOM_CAMERA`) and the time from which they act."""

    kind: ClassVar[str]
    camera: str | None = None
    start_s: float = 0.0

    def __post_init__(self) -> None:
        where = f"world.faults.{self.kind}"
        _camera(f"{where}.camera", self.camera, allow_all=True)
        _number(f"{where}.start_s", self.start_s, 0.0, what="a time >= 0 s")

    @property
    def onset_s(self) -> float:
        return float(self.start_s)


@dataclass(frozen=True)
class FalseDetections(_CameraFault):
    """Each frame's report replaced by a spurious detection with probability ``rate``."""

    kind: ClassVar[str] = "false_detections"
    rate: float

    def __post_init__(self) -> None:
        _number(f"world.faults.{self.kind}.rate", self.rate, 0.0, 1.0, "a probability in [0, 1]")
        super().__post_init__()


@dataclass(frozen=True)
class DroppedFrames(_CameraFault):
    """Frames lost with probability ``share``, and in bursts of ``burst_length_s`` at ``burst_rate_hz``."""

    kind: ClassVar[str] = "dropped_frames"
    share: float = 0.0
    burst_length_s: float = 0.0
    burst_rate_hz: float = 0.0

    def __post_init__(self) -> None:
        where = f"world.faults.{self.kind}"
        _number(f"{where}.share", self.share, 0.0, 1.0, "a probability in [0, 1]")
        _number(f"{where}.burst_length_s", self.burst_length_s, 0.0, what="a duration >= 0 s")
        _number(f"{where}.burst_rate_hz", self.burst_rate_hz, 0.0, what="a rate >= 0 per second")
        if (self.burst_length_s > 0) != (self.burst_rate_hz > 0):
            raise ValueError(
                f"{where}: burst_length_s and burst_rate_hz must both be > 0 for bursts (or both 0), "
                f"got {self.burst_length_s!r} and {self.burst_rate_hz!r}"
            )
        super().__post_init__()


@dataclass(frozen=True)
class LatencyJitter(_CameraFault):
    """Each frame delivered an extra uniform ``[0, max_s]`` seconds late."""

    kind: ClassVar[str] = "latency_jitter"
    max_s: float

    def __post_init__(self) -> None:
        _number(f"world.faults.{self.kind}.max_s", self.max_s, 0.0, what="a delay >= 0 s")
        super().__post_init__()


@dataclass(frozen=True)
class ClockOffset(_CameraFault):
    """A camera's stamps off by ``offset_s`` seconds."""

    kind: ClassVar[str] = "clock_offset"
    offset_s: float

    def __post_init__(self) -> None:
        _number(f"world.faults.{self.kind}.offset_s", self.offset_s)
        super().__post_init__()


@dataclass(frozen=True)
class LaserBlackout:
    """Every scan in ``[time_s, time_s + duration_s)`` all maximum range or all zeros."""

    time_s: float
    duration_s: float
    mode: str = "max"

    def __post_init__(self) -> None:
        where = "world.faults.laser_blackout"
        _number(f"{where}.time_s", self.time_s, 0.0, what="a time >= 0 s")
        _number(f"{where}.duration_s", self.duration_s, 0.0, what="a duration >= 0 s")
        if self.mode not in BLACKOUT_MODES:
            raise ValueError(f"{where}.mode must be one of {BLACKOUT_MODES}, got {self.mode!r}")

    @property
    def onset_s(self) -> float:
        return float(self.time_s)

    @property
    def camera(self) -> None:
        return None


Fault = CameraMoved | FalseDetections | DroppedFrames | LatencyJitter | ClockOffset | LaserBlackout
_KIND_CLASSES: dict[str, type] = {
    "camera_moved": CameraMoved,
    "false_detections": FalseDetections,
    "dropped_frames": DroppedFrames,
    "latency_jitter": LatencyJitter,
    "clock_offset": ClockOffset,
    "laser_blackout": LaserBlackout,
}


@dataclass(frozen=True)
class FaultConfig:
    """The faults of every episode (see the module docstring); the default has none."""

    camera_moved: CameraMoved | None = None
    false_detections: FalseDetections | None = None
    dropped_frames: DroppedFrames | None = None
    latency_jitter: LatencyJitter | None = None
    clock_offset: ClockOffset | None = None
    laser_blackout: LaserBlackout | None = None
    draw_one_per_episode: bool = False
    draw_window_s: float = 20.0

    def __post_init__(self) -> None:
        for kind, cls in _KIND_CLASSES.items():
            value = getattr(self, kind)
            if value is not None and not isinstance(value, cls):
                raise ValueError(f"world.faults.{kind} must be a {cls.__name__} or None, got {value!r}")
        if not isinstance(self.draw_one_per_episode, (bool, np.bool_)):
            raise ValueError(
                f"world.faults.draw_one_per_episode must be True or False, got {self.draw_one_per_episode!r}"
            )
        _number("world.faults.draw_window_s", self.draw_window_s, 0.0, what="a time >= 0 s")

    @property
    def active(self) -> bool:
        """Whether any fault is configured."""
        return self.draw_one_per_episode or any(getattr(self, kind) is not None for kind in FAULT_KINDS)

    def listed(self) -> tuple[tuple[str, Fault], ...]:
        """(kind, fault) of the faults configured explicitly, in :data:`FAULT_KINDS` order."""
        return tuple((kind, getattr(self, kind)) for kind in FAULT_KINDS if getattr(self, kind) is not None)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> FaultConfig:
        """From the envs' ``world.faults`` dict: ``{kind: {parameter: value}}`` and the two draw
        keys; unknown keys and bad values are ``ValueError`` naming the key."""
        if values is None:
            return cls()
        if not isinstance(values, Mapping):
            raise ValueError(f"world.faults must be a dict, got {type(values).__name__}")
        out: dict[str, Any] = {}
        for key, value in values.items():
            if key in ("draw_one_per_episode", "draw_window_s"):
                out[key] = value
                continue
            kind_class = _KIND_CLASSES.get(key)
            if kind_class is None:
                raise ValueError(
                    f"unknown config key 'world.faults.{key}'; valid keys here: "
                    f"{sorted([*FAULT_KINDS, 'draw_one_per_episode', 'draw_window_s'])}"
                )
            if value is None:
                continue
            if not isinstance(value, Mapping):
                raise ValueError(f"world.faults.{key} must be a dict of its parameters, got {value!r}")
            known = [f.name for f in dataclasses.fields(kind_class)]
            unknown = sorted(set(value) - set(known))
            if unknown:
                raise ValueError(f"unknown config key 'world.faults.{key}.{unknown[0]}'; valid keys here: {known}")
            try:
                out[key] = kind_class(**value)
            except TypeError as err:
                missing = [f.name for f in dataclasses.fields(kind_class)
                           if f.default is dataclasses.MISSING and f.name not in value]
                raise ValueError(f"world.faults.{key} needs {missing}, got {dict(value)!r}") from err
        return cls(**out)


def fault_info(kind: str, fault: Fault) -> dict[str, Any]:
    """The small dict an env reports of a fault: its kind, its camera (None: all, or the laser)
    and its onset time (s)."""
    return {"kind": kind, "camera": fault.camera, "time": fault.onset_s}


# ---------------------------------------------------------------------- one episode's faults
class EpisodeFaults:
    """The faults of one episode, their cameras resolved, applied to the world's messages.

    The world asks :meth:`camera_pose_moved` which cameras render from a moved pose, passes every
    camera message through :meth:`on_frame` (which may drop it, or change it, its stamp and its
    arrival time) and every scan through :meth:`on_scan`.
    """

    def __init__(self, config: FaultConfig, camera_ids: Sequence[str], rng: np.random.Generator) -> None:
        self.config = config
        self.camera_ids = tuple(camera_ids)
        draw_rng, *self._rngs = rng.spawn(1 + len(FAULT_KINDS))
        self._rng = dict(zip(FAULT_KINDS, self._rngs, strict=True))
        faults = dict(config.listed())
        self.drawn: tuple[str, Fault] | None = None
        if config.draw_one_per_episode:
            kind, fault = draw_fault(draw_rng, self.camera_ids, config.draw_window_s)
            self.drawn = (kind, fault)
            faults[kind] = fault  # the drawn fault replaces a listed one of its kind
        self.faults: dict[str, Fault] = {
            kind: self._resolved(kind, fault, draw_rng) for kind, fault in faults.items()
        }
        if self.drawn is not None:
            self.drawn = (self.drawn[0], self.faults[self.drawn[0]])
        dropped = self.faults.get("dropped_frames")
        self._burst_end = -math.inf
        self._next_burst = math.inf
        if isinstance(dropped, DroppedFrames) and dropped.burst_rate_hz > 0:
            self._next_burst = dropped.start_s + self._rng["dropped_frames"].exponential(1.0 / dropped.burst_rate_hz)

    def _resolved(self, kind: str, fault: Fault, rng: np.random.Generator) -> Fault:
        camera = fault.camera
        if camera == RANDOM_CAMERA:
            if not self.camera_ids:
                raise ValueError(f"world.faults.{kind}.camera is 'random' but the world has no camera")
            return dataclasses.replace(fault, camera=self.camera_ids[int(rng.integers(len(self.camera_ids)))])
        if camera is not None and camera not in self.camera_ids:
            raise ValueError(
                f"world.faults.{kind}.camera is {camera!r}, not one of the world's cameras {self.camera_ids}"
            )
        return fault

    def _applies(self, kind: str, camera_id: str, stamp: float) -> Fault | None:
        fault = self.faults.get(kind)
        if fault is None or stamp + 1e-9 < fault.onset_s or fault.camera not in (None, camera_id):
            return None
        return fault

    def info(self) -> list[dict[str, Any]]:
        """:func:`fault_info` of every fault of the episode."""
        return [fault_info(kind, fault) for kind, fault in self.faults.items()]

    # ------------------------------------------------------------------ cameras
    def camera_pose_moved(self, camera_id: str, stamp: float) -> CameraMoved | None:
        """The move of camera ``camera_id`` in force at ``stamp``, if any."""
        moved = self._applies("camera_moved", camera_id, stamp)
        return moved if isinstance(moved, CameraMoved) else None

    def on_frame(
        self, message: CameraFrame | CameraDetection, arrival: float, image_size: tuple[int, int]
    ) -> tuple[CameraFrame | CameraDetection, float] | None:
        """A camera's message as the faulty network delivers it, with its arrival time; None if
        it is lost. ``image_size`` (width, height) places a false detection."""
        cid, stamp = message.camera_id, float(message.stamp)
        false = self._applies("false_detections", cid, stamp)
        if isinstance(false, FalseDetections):
            rng = self._rng["false_detections"]
            if rng.random() < false.rate:
                width, height = image_size
                pixel = np.array([rng.random() * width, rng.random() * height]) - 0.5
                message = _with_false_detection(message, pixel)
        offset = self._applies("clock_offset", cid, stamp)
        if isinstance(offset, ClockOffset):
            message = dataclasses.replace(message, stamp=stamp + offset.offset_s)
        jitter = self._applies("latency_jitter", cid, stamp)
        if isinstance(jitter, LatencyJitter):
            arrival = arrival + jitter.max_s * self._rng["latency_jitter"].random()
            message = dataclasses.replace(message, arrival_stamp=arrival)
        dropped = self._applies("dropped_frames", cid, stamp)
        if isinstance(dropped, DroppedFrames) and self._dropped(dropped, stamp):
            return None
        return message, arrival

    def _dropped(self, dropped: DroppedFrames, stamp: float) -> bool:
        rng = self._rng["dropped_frames"]
        while self._next_burst <= stamp:
            self._burst_end = max(self._burst_end, self._next_burst + dropped.burst_length_s)
            self._next_burst += rng.exponential(1.0 / dropped.burst_rate_hz)
        lost = dropped.share > 0 and rng.random() < dropped.share
        return lost or stamp < self._burst_end

    # ------------------------------------------------------------------ laser
    def on_scan(self, scan: LaserScan) -> LaserScan:
        """The scan as the blacked-out laser reports it (the scan itself outside a blackout)."""
        blackout = self.faults.get("laser_blackout")
        if not isinstance(blackout, LaserBlackout):
            return scan
        t = float(scan.stamp)
        if not blackout.time_s - 1e-9 <= t < blackout.time_s + blackout.duration_s - 1e-9:
            return scan
        value = float(scan.range_max) if blackout.mode == "max" else 0.0
        ranges = np.full(len(scan.ranges), value)
        ranges.flags.writeable = False
        return dataclasses.replace(scan, ranges=ranges)


def _with_false_detection(
    message: CameraFrame | CameraDetection, pixel: np.ndarray
) -> CameraFrame | CameraDetection:
    """The frame's report replaced by a detection at ``pixel``: a geometric detection there, or
    an image with a marker-coloured blob painted there."""
    if isinstance(message, CameraDetection):
        return dataclasses.replace(message, marker_pixel=pixel, confidence=FALSE_DETECTION_CONFIDENCE)
    image = np.array(message.image, copy=True)
    centre = (round(float(pixel[0])), round(float(pixel[1])))
    colour = tuple(int(c) for c in DEFAULT_ROBOT.marker_bgr)
    cv2.circle(image, centre, FALSE_BLOB_RADIUS_PX, colour, thickness=-1, lineType=cv2.LINE_8)
    image.flags.writeable = False
    return dataclasses.replace(message, image=image)


def draw_fault(rng: np.random.Generator, camera_ids: Sequence[str], window_s: float) -> tuple[str, Fault]:
    """One fault of a kind drawn uniformly, its parameters from :data:`DRAWN_RANGES` and its onset
    uniform in ``[0, window_s]``; camera faults pick one of ``camera_ids`` (the laser blackout when
    there is none)."""
    kinds = FAULT_KINDS if camera_ids else ("laser_blackout",)
    kind = kinds[int(rng.integers(len(kinds)))]
    onset = float(rng.uniform(0.0, window_s))
    camera = camera_ids[int(rng.integers(len(camera_ids)))] if camera_ids else None
    return kind, draw_fault_of_kind(kind, rng, camera, onset)


def draw_fault_of_kind(kind: str, rng: np.random.Generator, camera: str | None, onset: float) -> Fault:
    """A fault of ``kind`` at ``camera`` from ``onset`` (s), its parameters drawn from ``rng`` in
    :data:`DRAWN_RANGES` (a move in a uniform direction, a turn or clock offset of either sign)."""
    if kind not in DRAWN_RANGES:
        raise ValueError(f"unknown fault kind {kind!r}; the kinds are {FAULT_KINDS}")
    ranges = DRAWN_RANGES[kind]

    def pick(name: str) -> float:
        low, high = ranges[name]
        return float(rng.uniform(low, high))

    sign = 1.0 if rng.random() < 0.5 else -1.0
    if kind == "camera_moved":
        distance, direction = pick("offset_m"), float(rng.uniform(-math.pi, math.pi))
        offset = (distance * math.cos(direction), distance * math.sin(direction))
        return CameraMoved(camera, offset, sign * pick("rotation_deg"), onset)  # type: ignore[arg-type]
    if kind == "false_detections":
        return FalseDetections(pick("rate"), camera=camera, start_s=onset)
    if kind == "dropped_frames":
        return DroppedFrames(pick("share"), pick("burst_length_s"), pick("burst_rate_hz"), camera=camera,
                             start_s=onset)
    if kind == "latency_jitter":
        return LatencyJitter(pick("max_s"), camera=camera, start_s=onset)
    if kind == "clock_offset":
        return ClockOffset(sign * pick("offset_s"), camera=camera, start_s=onset)
    return LaserBlackout(onset, pick("duration_s"), BLACKOUT_MODES[int(rng.integers(len(BLACKOUT_MODES)))])
